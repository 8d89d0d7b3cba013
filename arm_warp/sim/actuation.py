"""Actuation: the policy's action (eq. 2) becomes the arm's motor torques and the gripper's finger targets.

Once a control step (``Actuation.apply``): the six torque commands in [-1, 1] are scaled to the UR5e's limits, the
three perception gains α pass through to the ``gains`` group, and each finger's position target moves at the 2F-85's
speed towards the gripper command (closed or open; the task's reflex or the policy decides it). Every physics substep
(``Actuation.drive``): each joint's motor delivers its command less its back-EMF at the present speed.
"""

from __future__ import annotations

import warp as wp

from .robot_spec import GRIPPER_SPEED, ROBOTIQ_STROKE
from .scene import Scene

TORQUES = 6
"""Arm torque commands at the head of an action, each in [-1, 1] of its joint's limit."""
GAINS = 3
"""Perception gains α (vision, force, lidar) after the torques (eq. 2)."""
FINGER_LIMIT = ROBOTIQ_STROKE / 2
"""Travel of each finger from open to shut on nothing [m]."""


@wp.kernel
def apply_actions_kernel(
    # Model:
    torque_limit: wp.array[float],
    finger_q: wp.array2d[wp.int32],
    finger_step: float,
    finger_limit: float,
    # Data in:
    actions: wp.array2d[float],
    gripper_closed: wp.array[wp.int32],
    # Data out:
    torque_command: wp.array2d[float],
    joint_target_q: wp.array[float],
    gains: wp.array2d[float],
):
    world = wp.tid()
    for i in range(wp.static(TORQUES)):
        torque_command[world, i] = wp.clamp(actions[world, i], -1.0, 1.0) * torque_limit[i]
    for i in range(wp.static(GAINS)):
        gains[world, i] = actions[world, wp.static(TORQUES) + i]
    goal = wp.where(gripper_closed[world] == 1, finger_limit, 0.0)
    for i in range(2):
        q = finger_q[world, i]  # joint_target_q has the coordinate layout of joint_q, not that of joint_qd
        joint_target_q[q] = wp.clamp(goal, joint_target_q[q] - finger_step, joint_target_q[q] + finger_step)


@wp.kernel
def limit_torque_kernel(
    # Model:
    arm_qd_start: wp.array[wp.int32],
    torque_limit: wp.array[float],
    no_load_speed: float,
    # Data in:
    torque_command: wp.array2d[float],
    joint_qd: wp.array[float],
    # Data out:
    joint_f: wp.array[float],
):
    """The torque a joint's motor delivers at the present speed: the command less the back-EMF, τ = τ_cmd − τ_max ω/ω₀,
    within ±τ_max (a DC motor's torque–speed line through ±τ_max at rest and 0 at the no-load speed ω₀ for a
    full command). The speed feedback damps every joint, commanded or not: a constant command u τ_max settles at
    the speed u ω₀, and a zero command brakes the joint to rest."""
    world, i = wp.tid()
    dof = arm_qd_start[world] + i
    tau = torque_command[world, i]
    if no_load_speed > 0.0:
        limit = torque_limit[i]
        tau = wp.clamp(tau - limit * joint_qd[dof] / no_load_speed, -limit, limit)
    joint_f[dof] = tau


class Actuation:
    """The arm's motors and the gripper's drive of every world.

    Args:
        scene: The worlds (joint indices, torque limits).
        control_dt: Control period [s]: the fingers' targets move ``GRIPPER_SPEED · control_dt`` a step.
        no_load_speed: ω₀ of the motors' back-EMF [rad/s]; 0 for pure torque.
    """

    def __init__(self, scene: Scene, *, control_dt: float, no_load_speed: float):
        self.scene = scene
        self.world_count = scene.world_count
        self.device = scene.model.device
        self.no_load_speed = no_load_speed
        self.finger_step = GRIPPER_SPEED * control_dt
        """Largest move of a finger's position target in one control step [m]."""
        self.torque_command = wp.zeros((self.world_count, TORQUES), dtype=float, device=self.device)
        """The policy's arm torque commands of this control step [N·m], before the motors' back-EMF."""
        self.gains = wp.zeros((self.world_count, GAINS), dtype=float, device=self.device)
        """The α of the last action (the ``gains`` group)."""

    def apply(self, actions: wp.array, gripper_closed: wp.array, control) -> None:
        """Take one control step's ``actions`` and the gripper command; move the fingers' targets in ``control``."""
        sc = self.scene
        wp.launch(
            apply_actions_kernel,
            dim=self.world_count,
            inputs=[sc.arm_torque_limit, sc.finger_q, self.finger_step, FINGER_LIMIT, actions, gripper_closed],
            outputs=[self.torque_command, control.joint_target_q, self.gains],
            device=self.device,
        )

    def drive(self, state, control) -> None:
        """The motors' torques at the speeds of ``state`` into ``control.joint_f`` (before each physics substep)."""
        sc = self.scene
        wp.launch(
            limit_torque_kernel,
            dim=(self.world_count, TORQUES),
            inputs=[sc.arm_qd_start, sc.arm_torque_limit, self.no_load_speed, self.torque_command, state.joint_qd],
            outputs=[control.joint_f],
            device=self.device,
        )
