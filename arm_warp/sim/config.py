"""Configuration of the batched environment: frozen dataclasses, units in the field docstrings."""

from __future__ import annotations

import dataclasses
import math

from .robot_spec import UR5E_JOINT_SPEED_DEG

REWARD_ARMS = ("paper", "shaped", "aligned")
"""The reward arms (``RewardConfig.arm``)."""
GRIPPER_MODES = ("policy", "true_reflex")
"""Who commands the gripper (``EnvConfig.gripper``)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """The reward of eq. 3 of the method, and the staged shaping of the ``shaped`` arm.

    ``R = R_task + w_perception * (0.5 c_vision + 0.3 c_force + 0.2 c_lidar) - w_energy * ||tau / tau_max||^2``
    (+ the shaping terms in the ``shaped`` arm). The energy term uses torques normalised by the UR5e limits, so that it
    is dimensionless and of the same order as the other terms; with raw N·m the 150 N·m joints would dominate.
    """

    grasp_success: float = 1.0
    """Paid once when the object is first lifted 0.2 m (grasp task, and the first stage of place) [-]."""
    place_success: float = 0.5
    """Paid when the object rests inside the container (place task) [-]."""
    assembly_success: float = 1.0
    """Paid when the peg is inserted into its slot (assembly task); the method states no value, so as grasp [-]."""
    w_perception: float = 0.1
    """ω1 of eq. 3 [-]."""
    perception_weights: tuple[float, float, float] = (0.5, 0.3, 0.2)
    """Weights of c_vision, c_force, c_lidar in R_perception (eq. 3) [-]."""
    w_energy: float = 0.01
    """ω2 of eq. 3 [-]."""
    arm: str = "shaped"
    """``paper``: eq. 3 as written, its task term sparse; ``shaped``: eq. 3 plus the staged shaping terms below (reach,
    grasped, lift, goal); ``aligned``: ``shaped`` plus the align term (``w_align``). The same for every variant of an
    experiment; every result file records it."""
    w_reach: float = 0.1
    """Per step, times 1 - tanh(d / reach_distance), d the TCP–object distance [m]."""
    reach_distance: float = 0.4
    """Length scale of the reach term [m]: it has fallen to 1 - tanh(1) = 0.24 of its weight at this distance, the
    TCP–object distance at the start of an episode (0.39–0.46 m, measured over 16 worlds), so that the term guides
    the arm from the first step; at 0.1 m it paid 10⁻⁴ there, nothing a critic can tell from noise."""
    w_reach_fine: float = 0.1
    """Per step, times 1 - tanh(d / reach_distance_fine), added to the reach term: the coarse term is flat where the
    reflex needs precision (it gains 0.0074 a step from 5 to 2 cm; this one 0.038), as Isaac Lab's lift task pairs
    a coarse and a fine term (std 0.3 and 0.05 m) for its goal."""
    reach_distance_fine: float = 0.05
    """Length scale of the fine reach term [m]."""
    w_grasped: float = 0.1
    """Per step while the object is held between the closed fingers."""
    w_lift: float = 0.5
    """Per step, times the lift height divided by 0.2 m, clipped to [0, 1], while held."""
    w_goal: float = 0.5
    """Per step while held (place, assembly), times 1 - tanh(10 d), d the object–goal distance [m]."""
    w_align: float = 0.2
    """Under the ``aligned`` arm, per step, times 1 - tanh(d / reach_distance_fine) and the fingers' alignment with the
    target's narrow side: ``(1 + cos kΔ) / 2``, Δ the angle in the bench plane between the TCP's closing axis and the
    target's narrowest horizontal direction, k = 4 for a footprint with two narrowest directions 90° apart (a box), 2
    otherwise, and 1 in place of it for a target that fits the fingers across every direction (``tasks.alignment``):
    the wide objects are held only across their narrow side."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """The wrist camera, wrist F/T sensor and end-effector lidar (Table 2 of the method; ``arm_warp.sensors``)."""

    enabled: bool = True
    """Run the sensors. Off, the step is physics, rewards and resets only (the benchmark's ceiling)."""
    camera_width: int = 80
    """Learning-view width [px]; ray-traced at this resolution with the 57°×43° intrinsics of the 640×480 frame."""
    camera_height: int = 60
    """Learning-view height [px]."""
    camera_rgb: bool = True
    """Shade the colour image (the ``rgb`` group) as well as the depth."""
    full_frame_worlds: int = 0
    """Worlds (0 … K−1) whose camera also renders the full 640×480 colour and depth frame at its rate
    (``ArmEnv.camera.frame_rgb`` / ``frame_depth``, not an observation group): 13.5 MB of device memory a world. The
    env's first worlds: in a population, those of its first run."""
    camera_rate_hz: int = 30
    """[Hz]"""
    ft_rate_hz: int = 100
    """[Hz]"""
    ft_window: int = 16
    """F/T readings kept for the learner (the ``wrench`` group)."""
    lidar_rate_hz: int = 20
    """[Hz]"""
    lidar_horizontal_fov_deg: float = 60.0
    """Width of the lidar fan across the gripper's opening direction [deg] (1° between beams)."""
    lidar_vertical_fov_deg: float = 0.0
    """Height of the lidar fan [deg] (0: one scan line)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """The batched environment ``ArmEnv``."""

    task: str = "grasp"
    """A registered task (``arm_warp.sim.tasks``): ``grasp``, ``place`` or ``assembly``."""
    physics_dt: float = 0.002
    """Physics step [s] (500 Hz)."""
    control_dt: float = 0.02
    """Policy step [s] (50 Hz); a whole, even number of physics steps."""
    episode_length_s: float = 8.0
    """Time limit of an episode [s]; reaching it is a time-out, not a termination."""
    gravity_compensation: bool = True
    """Compensate gravity on the robot's bodies (MuJoCo ``gravcomp``), as the UR controller does under torque
    control; the policy's torques then act on top of it."""
    gripper: str = "policy"
    """``policy``: a tenth action is the gripper command (> 0 closes). ``true_reflex``, a diagnostic, not the method:
    the gripper closes once the object's true centre is within ``reflex_radius`` of the TCP and opens when the task
    releases it or it closed on nothing (``tasks.base``) — it reads the simulator's pose, which no sensor gives."""
    reflex_radius: float = 0.02
    """The reflex closes the gripper once the object's centre is this close to the TCP [m]."""
    lift_height: float = 0.2
    """Lift that counts as a grasp [m]."""
    seed: int = 0
    """Seed of every random draw (per world and episode, in Warp kernels); a population (``ArmEnv(seeds=…)``) gives each
    run's block of worlds its own instead."""
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    sensors: SensorConfig = dataclasses.field(default_factory=SensorConfig)
    motor_no_load_speed: float = math.radians(UR5E_JOINT_SPEED_DEG)
    """No-load speed ω₀ [rad/s] of the joint motors: the drive delivers τ_cmd − τ_max ω/ω₀ within ±τ_max (a DC
    motor's back-EMF: its torque–speed line falls from τ_max at rest to 0 at ω₀ under a full command). It keeps
    the joints near the UR5e's 180°/s under full torque (``tests/test_env.py`` checks the peak) and damps them: a
    constant command settles at a proportional speed, a zero command brakes, so that the policy's torque sets a
    speed rather than an acceleration that coasts on. 0 turns it off (pure torque: the joints run away)."""
    max_joint_speed: float = 500.0
    """Watchdog: a joint speed above this [rad/s or m/s] counts as a blown-up world and resets it. Far above what
    the arm reaches (3.1 rad/s) but not above a small object struck by it, which may spin at tens of rad/s."""

    @staticmethod
    def from_dict(data: dict) -> EnvConfig:
        """The inverse of ``dataclasses.asdict`` (a checkpoint's copy of the run's env config); a reward without the
        fine reach term's weight gets 0, and one with the shaping switch ``dense`` the arm it selected: the reward
        that checkpoint was trained with; one with ``gripper_action`` the gripper mode it selected."""
        data = dict(data)
        if "gripper_action" in data:  # the gripper was the reflex's unless a tenth action commanded it
            data["gripper"] = "policy" if data.pop("gripper_action") else "true_reflex"
        saved = dict(data["reward"])
        if "dense" in saved:  # the reward arm was a switch of the shaping
            saved["arm"] = "shaped" if saved.pop("dense") else "paper"
        reward = {"w_reach_fine": 0.0, **saved, "perception_weights": tuple(saved["perception_weights"])}
        return EnvConfig(**{**data, "reward": RewardConfig(**reward), "sensors": SensorConfig(**data["sensors"])})

    def shared(self) -> EnvConfig:
        """What the runs of one env must agree on: this config without the seed and the reward arm, which a
        population (``ArmEnv(seeds=…, reward_arms=…)``) sets for each run's block of worlds (the arm blanked)."""
        return dataclasses.replace(self, seed=0, reward=dataclasses.replace(self.reward, arm=""))

    @property
    def substeps(self) -> int:
        return round(self.control_dt / self.physics_dt)

    @property
    def max_episode_steps(self) -> int:
        return round(self.episode_length_s / self.control_dt)

    def validate(self) -> None:
        from .tasks import task_class  # the tasks read this module's configs

        task_class(self.task)
        if self.gripper not in GRIPPER_MODES:
            raise ValueError(f"unknown gripper mode {self.gripper!r}; choose one of {', '.join(GRIPPER_MODES)}")
        if self.reward.arm not in REWARD_ARMS:
            raise ValueError(f"unknown reward arm {self.reward.arm!r}; choose one of {', '.join(REWARD_ARMS)}")
        n = self.control_dt / self.physics_dt
        if abs(n - round(n)) > 1e-6 or round(n) % 2:
            raise ValueError(f"control_dt / physics_dt must be a whole, even number, got {n:g}")
        if self.episode_length_s <= 0:
            raise ValueError("episode_length_s must be positive")
        s = self.sensors
        if min(s.camera_width, s.camera_height, s.ft_window) < 1:
            raise ValueError("camera view and F/T window must be at least 1")
        if s.full_frame_worlds < 0:
            raise ValueError(f"full_frame_worlds must not be negative, got {s.full_frame_worlds}")
