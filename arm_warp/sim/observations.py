"""Observations of the robot and the target, the layout of the ``proprio`` group, and the final observations.

``proprio`` is eq. 1's kinematic state without the confidences; ``PROPRIO`` names its slices, the one definition that
the env writes and the learner reads. ``gripper`` is the 2F-85's state, ``privileged`` the target's true pose (the
simulator's, for pose losses and an asymmetric critic). ``FinalObservations`` keeps every group of a finished world as
it was at the end of its episode, before the reset overwrites it: the next state of a TD target.
"""

from __future__ import annotations

from typing import Any

import warp as wp

PROPRIO_FIELDS = (
    ("joint_pos", 6),  # θ [rad]
    ("joint_vel", 6),  # θ̇ [rad/s]
    ("tcp_pos", 3),  # TCP position in the world frame [m]
    ("tcp_quat", 4),  # TCP orientation, quaternion (x, y, z, w)
    ("tcp_lin_vel", 3),  # TCP linear velocity [m/s]
    ("tcp_ang_vel", 3),  # TCP angular velocity [rad/s]
)
"""The fields of ``proprio`` in order, with their widths."""


def _slices(fields: tuple[tuple[str, int], ...]) -> tuple[dict[str, slice], int]:
    out, start = {}, 0
    for name, width in fields:
        out[name] = slice(start, start + width)
        start += width
    return out, start


PROPRIO, PROPRIO_DIM = _slices(PROPRIO_FIELDS)
"""Slice of each field of ``PROPRIO_FIELDS`` in a ``proprio`` row, and the row's width (25)."""
PRIVILEGED_DIM = 7
"""Width of ``privileged``: the target's position [m] and quaternion (x, y, z, w) in the world frame."""
GRIPPER_DIM = 2
"""Width of ``gripper``: the fingers' closure (0 open, 1 shut on nothing) and the command of the next step."""


@wp.kernel
def observe_kernel(
    # Model:
    shape_body: wp.array[int],
    shape_transform: wp.array[wp.transform],
    body_com: wp.array[wp.vec3],
    tcp_shape: wp.array[wp.int32],
    arm_q_start: wp.array[wp.int32],
    arm_qd_start: wp.array[wp.int32],
    target_body: wp.array[wp.int32],
    # Data in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    # Data out:
    proprio: wp.array2d[float],
    privileged: wp.array2d[float],
):
    world = wp.tid()
    for i in range(6):
        proprio[world, wp.static(PROPRIO["joint_pos"].start) + i] = joint_q[arm_q_start[world] + i]
        proprio[world, wp.static(PROPRIO["joint_vel"].start) + i] = joint_qd[arm_qd_start[world] + i]
    shape = tcp_shape[world]
    body = shape_body[shape]
    tcp = wp.transform_multiply(body_q[body], shape_transform[shape])
    p = wp.transform_get_translation(tcp)
    q = wp.transform_get_rotation(tcp)
    twist = body_qd[body]
    omega = wp.spatial_bottom(twist)
    com = wp.transform_point(body_q[body], body_com[body])
    v = wp.spatial_top(twist) + wp.cross(omega, p - com)
    for i in range(3):
        proprio[world, wp.static(PROPRIO["tcp_pos"].start) + i] = p[i]
        proprio[world, wp.static(PROPRIO["tcp_lin_vel"].start) + i] = v[i]
        proprio[world, wp.static(PROPRIO["tcp_ang_vel"].start) + i] = omega[i]
    for i in range(4):
        proprio[world, wp.static(PROPRIO["tcp_quat"].start) + i] = q[i]
    target = body_q[target_body[world]]
    tp = wp.transform_get_translation(target)
    tq = wp.transform_get_rotation(target)
    for i in range(3):
        privileged[world, i] = tp[i]
    for i in range(4):
        privileged[world, 3 + i] = tq[i]


@wp.kernel
def observe_symmetry_kernel(
    # Model:
    variant_symmetry: wp.array[wp.int32],
    # Data in:
    variant: wp.array[wp.int32],
    # Data out:
    object_symmetry: wp.array[wp.int32],
):
    """The ``object_symmetry`` group: the symmetry class of each world's target (``scene.SYMMETRY_*``)."""
    world = wp.tid()
    object_symmetry[world] = variant_symmetry[variant[world]]


@wp.kernel
def observe_gripper_kernel(
    # Model:
    finger_q: wp.array2d[wp.int32],
    finger_limit: float,
    # Data in:
    joint_q: wp.array[float],
    gripper_closed: wp.array[wp.int32],
    # Data out:
    gripper: wp.array2d[float],
):
    """The ``gripper`` group: the fingers' mean closure in [0, 1] and the command of the next step."""
    world = wp.tid()
    closure = 0.5 * (joint_q[finger_q[world, 0]] + joint_q[finger_q[world, 1]]) / finger_limit
    gripper[world, 0] = closure
    gripper[world, 1] = float(gripper_closed[world])


@wp.kernel
def set_vision_confidence_kernel(
    vision_confidence: wp.array[float], confidence: wp.array2d[float], judged: wp.array2d[float]
):
    """c_vision, as the learner supplies it, into column 0 of the ``confidence`` group, and the confidences of the
    step's s_t — that c_vision and the c_force, c_lidar observed with it — into ``judged``, which eq. 3 reads once the
    step is simulated (when ``confidence`` already holds s_{t+1}'s)."""
    world = wp.tid()
    confidence[world, 0] = vision_confidence[world]
    judged[world, 0] = vision_confidence[world]
    judged[world, 1] = confidence[world, 1]
    judged[world, 2] = confidence[world, 2]


@wp.kernel
def keep_final_kernel(done: wp.array[wp.int32], current: wp.array2d[Any], final: wp.array2d[Any]):
    """Copy a finished world's observation row (one group, flattened, float32 or int32) before its reset overwrites
    it."""
    world, i = wp.tid()
    if done[world] == 1:
        final[world, i] = current[world, i]


class FinalObservations:
    """Every observation group as it was at the end of each finished world's episode.

    Args:
        groups: The observation groups by name, each ``(world_count, …)``.
        unchanged_by_reset: Groups that no reset touches before the next step (their final value is the current one,
            so they are not copied).
    """

    def __init__(self, groups: dict[str, wp.array], *, unchanged_by_reset: tuple[str, ...]):
        self.groups: dict[str, wp.array] = {}
        """The final observations by name, valid where ``done`` is 1."""
        self._rows: list[tuple[wp.array, wp.array]] = []
        for name, current in groups.items():
            if name in unchanged_by_reset:
                self.groups[name] = current
                continue
            final = wp.zeros_like(current)
            self.groups[name] = final
            n = current.shape[0]
            self._rows.append((current.reshape((n, -1)), final.reshape((n, -1))))

    def keep(self, done: wp.array) -> None:
        """Copy the rows of the worlds where ``done`` is 1."""
        for current, final in self._rows:
            wp.launch(keep_final_kernel, dim=current.shape, inputs=[done, current], outputs=[final], device=done.device)
