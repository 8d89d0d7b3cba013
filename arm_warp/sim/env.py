"""``ArmEnv``: N worlds of one task on preallocated Warp arrays — reset, step, auto-reset, time-outs, watchdog.

The env orchestrates the stages of a control step, each a module with its own kernels:

1. ``actuation`` — the action (eq. 2: six joint torques in [-1, 1] of the UR5e's limits, three perception gains α that
   pass through to the learner, and the gripper command if the policy has one) drives the motors and fingers;
2. ``occluders`` — the occluder panel moves across the camera's line of sight to the target;
3. ``substeps`` physics steps of SolverMuJoCo with Newton's collision pipeline, the sensors that are due after each
   (``sensing``: camera 30 Hz, F/T 100 Hz, lidar 20 Hz on the 500 Hz clock);
4. ``observations`` and the realised occlusion; the task (``tasks``) judges and rewards the step and sets the next
   gripper command; the watchdog (``resets``) marks blown-up worlds;
5. finished worlds keep their last observation in ``final_observations()`` (for TD targets) and are reset: new draws
   (``randomization``), the task's start poses, fresh sensor readings.

A population of R runs is one env of R·N worlds (``seeds``): block r, the worlds ``[r·N, (r+1)·N)``, draws its
disturbances, start poses, occluder phases and sensor noise from the streams of ``seeds[r]``
(``arm_warp.sensors.streams``), is rewarded under its run's reward arm (``reward_arms``), and behaves as a solo env
of N worlds with that seed and arm given the same actions and vision confidences: the worlds share no state (MuJoCo
solves each world on its own, Newton's collision pipeline finds each world's contacts with its own shapes and the
shared floor), only the sensors' update counters, which advance on the physics clock.
``config.sensors.full_frame_worlds`` renders the full frames of the env's first worlds, i.e. of the first run's.

Nothing in ``step`` allocates or copies to the host; on CUDA the whole step is captured as a CUDA graph, one per
pattern of sensor updates over the substeps (a few distinct ones), chosen by host arithmetic on the step count. On the
CPU, ``step`` reads ``done`` in place and skips the reset launches when no episode ended.

Inputs, written by the caller before ``step``: ``actions`` ``(world_count, action_dim)`` (or pass an array to
``step``) and ``vision_confidence`` ``(world_count,)``, the learner's c_vision for R_perception of eq. 3.

Observation groups (``observations()``, each ``(world_count, …)``, float32, the same arrays every step):

* ``proprio`` (25): θ, θ̇, TCP pose and twist — eq. 1 without the confidences (``observations.PROPRIO``);
* ``gripper`` (2): the fingers' closure and the gripper command of the next step — the state of the 2F-85, which
  eq. 1 leaves out; without it no value function can tell a held object from a missed one;
* ``privileged`` (7): the target's true world pose (for pose losses and an asymmetric critic); ``alignment`` (2):
  cos kΔ, sin kΔ of the turn Δ from the fingers' closing axis to the target's narrow side, k its fold ((1, 0) where any
  yaw holds it; ``tasks.narrow_turn``), privileged too;
* ``gains`` (3): the α of the last action; ``confidence`` (3): c_vision (as supplied), c_force, c_lidar;
* ``object_id``: the episode's variant (object or peg) of each world, int32 (for the contrastive positives), and
  ``object_symmetry``: its rotational symmetry (``scene.SYMMETRY_*``, int32; for the orientation error);
* ``visibility`` (2): the share of the wrist camera's rays across the target that see it and the realised occlusion
  (``occluders``): the pose losses' mask and the evaluation's bins;
* with the sensors: ``depth``, ``rgb``, ``wrench``, ``lidar``, ``quality``, ``target_camera`` (``sensing``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import newton
import warp as wp

from ..sensors.streams import random_streams
from . import randomization, scene
from .actuation import FINGER_LIMIT, GAINS, TORQUES, Actuation
from .config import EnvConfig
from .observations import (
    GRIPPER_DIM,
    PRIVILEGED_DIM,
    PROPRIO_DIM,
    FinalObservations,
    observe_gripper_kernel,
    observe_kernel,
    observe_symmetry_kernel,
    set_vision_confidence_kernel,
)
from .occluders import Occluders
from .resets import Episodes, PhysicsRestart, Watchdog
from .sensing import Sensing, surface_classes
from .tasks import task_class

__all__ = ["PROPRIO_DIM", "ArmEnv"]


class ArmEnv:
    """N worlds of one task; see the module docstring for the step, its inputs and the observation groups.

    Args:
        config: The env's configuration.
        world_count: Worlds.
        device: Warp device (default: Warp's).
        seeds: One seed a run of a population: ``world_count`` splits into ``len(seeds)`` blocks of equal size, block r
            drawing from ``seeds[r]``. ``None``: one run of ``config.seed``.
        reward_arms: One reward arm a run of a population (``RewardConfig.arm``), block r rewarded under
            ``reward_arms[r]``, the rest of ``config.reward`` shared. ``None``: ``config.reward.arm`` in every world.
    """

    def __init__(
        self,
        config: EnvConfig,
        world_count: int,
        *,
        device: str | None = None,
        seeds: Sequence[int] | None = None,
        reward_arms: Sequence[str] | None = None,
    ):
        config.validate()
        if world_count < 1:
            raise ValueError(f"world_count must be at least 1, got {world_count}")
        seeds = (config.seed,) if seeds is None else tuple(seeds)
        if reward_arms is not None:
            for arm in reward_arms:
                dataclasses.replace(config, reward=dataclasses.replace(config.reward, arm=arm)).validate()
            if len(reward_arms) != len(seeds):
                raise ValueError(f"{len(reward_arms)} reward arms for {len(seeds)} runs: give one arm a run")
        streams = random_streams(seeds, world_count, wp.get_device(device))
        if config.sensors.full_frame_worlds > world_count:
            raise ValueError(f"full_frame_worlds ({config.sensors.full_frame_worlds}) exceeds the {world_count} worlds")
        self.config = config
        self.world_count = n = world_count
        self.scene = sc = scene.build_scene(task_class(config.task), world_count, device=device)
        self.model = model = sc.model
        self.device = dev = model.device
        self.seeds = seeds
        """Seed of each run (block of ``world_count / len(seeds)`` consecutive worlds)."""
        self.streams = streams
        """The worlds' random streams: each world's run seed and index in its run (``arm_warp.sensors.streams``)."""
        self.action_dim = TORQUES + GAINS + (1 if config.gripper == "policy" else 0)
        """Action width: 6 torques, 3 gains (eq. 2), and the gripper command (> 0 closes) unless a reflex has it."""
        self.max_episode_steps = config.max_episode_steps

        if config.gravity_compensation:
            gravcomp = model.mujoco.gravcomp.numpy()
            gravcomp[[i for i, label in enumerate(model.body_label) if label.startswith("/ur5e/")]] = 1.0
            model.mujoco.gravcomp.assign(gravcomp)
        self.solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=False, cone="elliptic", impratio=10.0)
        self.pipeline = newton.CollisionPipeline(model)
        self.contacts = self.pipeline.contacts()
        kinds = self.solver.ObservableKind
        self.observables = self.solver.observables([kinds.BODY_PARENT_F, kinds.OVERFLOW])
        self.state_0, self.state_1 = model.state(), model.state()
        self.control = model.control()

        self.actions = wp.zeros((n, self.action_dim), dtype=float, device=dev)
        """Input: the actions of the next ``step`` (write into it, or pass an array to ``step``)."""
        self.vision_confidence = wp.zeros(n, dtype=float, device=dev)
        """Input: c_vision in [0, 1] of each world for the next ``step`` (the learner's, eq. 4), which R_perception of
        eq. 3 reads; it becomes column 0 of ``confidence``."""
        self.confidence = wp.zeros((n, 3), dtype=float, device=dev)
        """c_vision (as supplied), c_force, c_lidar of eq. 3 in [0, 1]; the sensors' statistics write c_force and
        c_lidar."""
        self.judged_confidence = wp.zeros((n, 3), dtype=float, device=dev)
        """The confidences of the step's s_t, which R_perception of eq. 3 reads: the supplied c_vision and the
        c_force, c_lidar observed beside the readings the learner chose its action from."""
        self.proprio = wp.zeros((n, PROPRIO_DIM), dtype=float, device=dev)
        self.privileged = wp.zeros((n, PRIVILEGED_DIM), dtype=float, device=dev)
        self.gripper = wp.zeros((n, GRIPPER_DIM), dtype=float, device=dev)
        self.object_symmetry = wp.zeros(n, dtype=wp.int32, device=dev)

        self.episodes = Episodes(n, dev)
        """Episode counts, steps and the done, termination and time-out flags of every world."""
        self.randomization = randomization.Randomization(sc, streams=streams)
        self.disturbances = self.randomization.disturbances
        """The current episode's draws of every world (Table 3 and the physical ones)."""
        self.actuation = Actuation(sc, control_dt=config.control_dt, no_load_speed=config.motor_no_load_speed)
        self.occluders = Occluders(sc, control_dt=config.control_dt, streams=streams)
        e = self.episodes
        self.task = task_class(config.task)(
            config,
            sc,
            episode_step=e.step,
            terminated=e.terminated,
            time_out=e.time_out,
            streams=streams,
            reward_arms=reward_arms,
        )
        self.reward_arms = self.task.reward_arms
        """Reward arm of each run (block of consecutive worlds), as ``seeds``."""
        self.watchdog = Watchdog(model, world_count=n, max_joint_speed=config.max_joint_speed)
        self.physics_restart = PhysicsRestart(model, self.solver, world_count=n)
        self.shape_surface = surface_classes(model)
        """Surface class of every shape for the camera's shading (``arm_warp.sensors.camera.SURFACE_*``)."""
        self.sensing = None
        """The sensors (``sensing.Sensing``), or None with ``config.sensors.enabled`` off."""
        groups = {
            "proprio": self.proprio,
            "gripper": self.gripper,
            "gains": self.actuation.gains,
            "privileged": self.privileged,
            "alignment": self.task.alignment,
            "confidence": self.confidence,
            "object_id": self.disturbances.variant,
            "object_symmetry": self.object_symmetry,
            "visibility": self.occluders.visibility,
        }
        if config.sensors.enabled:
            self.sensing = Sensing(
                sc,
                config.sensors,
                physics_dt=config.physics_dt,
                streams=streams,
                confidence=self.confidence,
                shape_surface=self.shape_surface,
                disturbances=self.disturbances,
                body_parent_f=self.observables.body_parent_f,
            )
            groups.update(self.sensing.groups)
        self._groups = groups
        # The stages' arrays under the names the learner, the scripts and the tests use.
        t, e, o = self.task, self.episodes, self.occluders
        self.reward, self.reward_terms = t.reward, t.reward_terms
        """The step's reward ``(world_count,)`` and its terms ``(world_count, len(tasks.REWARD_TERMS))``."""
        self.success = t.state.success
        """1 from the step the episode's task succeeded to its end, int32."""
        self.close_turn = t.state.close_turn
        """The fingers' turn from the target's narrow side at the episode's first close near it [deg], -1 where none
        (``tasks.TaskState.close_turn``); like ``success``, the finished episode's until the next step."""
        self.gripper_closed = t.state.gripper_closed
        """The gripper command of the next step (1 closed), int32."""
        self.spawn_height = t.state.spawn_height
        """Height of each target's frame above the bench at its spawn [m]."""
        self.done, self.terminated, self.time_out, self.unstable = e.done, e.terminated, e.time_out, e.unstable
        self.episode, self.episode_step, self.episode_length = e.episode, e.step, e.length
        self.watchdog_resets = self.watchdog.resets
        """Worlds reset by the watchdog since construction, ``(1,)`` int32."""
        self.occlusion, self.episode_occlusion = o.occlusion, o.episode_occlusion
        """Realised occlusion at the last step, and its mean over each world's last finished episode [-]."""
        self.gains = self.actuation.gains
        # The gains are not touched by a reset before the next step: their final value is the current one.
        self._final = FinalObservations(groups, unchanged_by_reset=("gains",))
        self._graphs: dict[tuple, object] = {}
        """CUDA graphs of ``step``, one per pattern of sensor updates over its substeps."""
        self._graphs_ready = False
        self._physics_step = 0
        """Physics steps since construction: the sensors' clock (host arithmetic, no device read)."""
        self.reset()

    # --- public API ----------------------------------------------------------------------------------------------

    def set_disturbance_level(self, level: float | None) -> None:
        """Hold the disturbances of the episodes that start from now on at ``level`` ∈ [0, 1] of their range, or
        draw them from Table 3 again (``None``)."""
        self.randomization.hold(level)

    def reset(self, mask: wp.array | None = None) -> None:
        """Reset the worlds where ``mask`` (int32, ``(world_count,)``) is 1, or every world; draw new disturbances."""
        if mask is None:
            self.done.fill_(1)
        else:
            wp.copy(self.done, mask)
        self._reset_done()
        self._observe()

    def step(self, actions: wp.array | None = None) -> None:
        """Advance every world by one control step (see the module docstring); results are in the arrays."""
        if actions is not None:
            wp.copy(self.actions, actions)
        pattern = self._sensor_pattern()
        self._physics_step += self.config.substeps
        if not self.device.is_cuda or not self._graphs_ready:
            self._step_launches(pattern)  # on CUDA, the first step loads every module outside a capture
            self._graphs_ready = self.device.is_cuda
        elif pattern in self._graphs:
            wp.capture_launch(self._graphs[pattern])
        else:
            with wp.ScopedCapture(device=self.device) as capture:
                self._step_launches(pattern)
            self._graphs[pattern] = capture.graph
            wp.capture_launch(capture.graph)

    def observations(self) -> dict[str, wp.array]:
        """The observation groups (names as in DESIGN.md), each ``(world_count, …)``; the same arrays every step."""
        return dict(self._groups)

    def final_observations(self) -> dict[str, wp.array]:
        """The groups as they were at the end of each finished world's episode (valid where ``done`` is 1)."""
        return dict(self._final.groups)

    # --- the step ------------------------------------------------------------------------------------------------

    def _step_launches(self, pattern: tuple) -> None:
        cfg = self.config
        wp.launch(
            set_vision_confidence_kernel,
            dim=self.world_count,
            inputs=[self.vision_confidence],
            outputs=[self.confidence, self.judged_confidence],
            device=self.device,
        )
        self.actuation.apply(self.actions, self.gripper_closed, self.control)
        last = len(pattern) - 1
        for i, due in enumerate(pattern):
            self.actuation.drive(self.state_0, self.control)
            self.pipeline.collide(self.state_0, self.contacts)
            self.solver.step(
                self.state_0, self.state_1, self.control, self.contacts, cfg.physics_dt, observables=self.observables
            )
            self.state_0, self.state_1 = self.state_1, self.state_0
            if due[1] or due[2] or i == last:
                # The panel posed from the camera's pose of this substep (the edge where the last measure's rays put
                # it) wherever a ray-traced sensor or the step's measure is to see it, so that a panel far in front
                # of the target does not lag the camera's motion (it collides with nothing: no other substep needs it).
                self.occluders.move(self.state_0, self.disturbances, self.episode, self.episode_step)
            if self.sensing is not None:
                self.sensing.sense(self.state_0, due)
        if self.sensing is not None:
            self.sensing.finish_step()
        self._observe()
        self.task.evaluate(self.state_0, self.actions, self.judged_confidence, self.disturbances.variant)
        self._observe_gripper()  # the command the evaluation just set, also in a finished world's final row
        self.watchdog.check(self.state_0, self.observables.overflow, self.episodes)
        self.task.void(self.unstable)
        self.episodes.finish()
        self.occluders.finish(self.done)
        self._final.keep(self.done)
        # The reset launches are masked by ``done``; on the CPU, where ``done`` is read without a copy, a step in which
        # no episode ended skips them but for the sensors' noise counters; a captured graph runs them every step.
        if self.device.is_cuda or self.done.numpy().any():
            self._reset_done()
        elif self.sensing is not None:
            self.sensing.count_restart()
        self._observe()
        # A blown-up world's last observation may hold anything: its final observation is the new episode's first.
        self._final.keep(self.unstable)

    def _observe_gripper(self) -> None:
        wp.launch(
            observe_gripper_kernel,
            dim=self.world_count,
            inputs=[self.scene.finger_q, FINGER_LIMIT, self.state_0.joint_q, self.gripper_closed],
            outputs=[self.gripper],
            device=self.device,
        )

    def _observe(self) -> None:
        sc, model = self.scene, self.model
        wp.launch(
            observe_kernel,
            dim=self.world_count,
            inputs=[
                model.shape_body,
                model.shape_transform,
                model.body_com,
                sc.site_shape["tcp"],
                sc.arm_q_start,
                sc.arm_qd_start,
                sc.target_body,
                self.state_0.body_q,
                self.state_0.body_qd,
                self.state_0.joint_q,
                self.state_0.joint_qd,
            ],
            outputs=[self.proprio, self.privileged],
            device=self.device,
        )
        self.task.observe(self.state_0, self.disturbances.variant)
        self.occluders.measure(self.state_0, self.disturbances, self.episode, self.episode_step)

    def _reset_done(self) -> None:
        """Reset every world whose ``done`` is 1: new draws, new object, new poses, zero velocities."""
        done = self.done
        self.episodes.begin()
        self.occluders.clear(done)
        self.randomization.draw(done, self.episode)
        self.randomization.apply(done, self.solver, self.shape_surface)
        wp.launch(
            observe_symmetry_kernel,
            dim=self.world_count,
            inputs=[self.scene.variant_symmetry, self.disturbances.variant],
            outputs=[self.object_symmetry],
            device=self.device,
        )
        self.task.reset(self.state_0, self.control, done, self.episode, self.disturbances)
        self.physics_restart.restart(self.state_0, done)
        self.occluders.move(self.state_0, self.disturbances, self.episode, self.episode_step, reset=done)
        self._observe_gripper()  # open and still, with the open command
        if self.sensing is not None:
            self.sensing.restart(self.state_0, done)

    def _sensor_pattern(self) -> tuple:
        """Which sensors update after each substep of the next control step: ((F/T, camera, lidar), …)."""
        if self.sensing is None:
            return ((False, False, False),) * self.config.substeps
        return self.sensing.pattern(self._physics_step, self.config.substeps)
