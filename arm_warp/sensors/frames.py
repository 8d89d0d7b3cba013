"""Sensor mounts, update rates on the simulation clock, and the true target pose in a sensor frame.

A sensor is mounted on a *site* (a shape with ``ShapeFlags.SITE``) of a body; its frame is the site's. Each sensor
updates at its own rate on the physics clock and holds its last reading in between (``SensorRate``), and
exposes the true pose of the task's target body in its own frame at every update, so that a learner's pose
estimate can be scored (in mm) in the frame the sensor saw it from.
"""

from __future__ import annotations

import warp as wp
from newton.sensors import SensorCamera

wp.set_module_options({"enable_backward": False})

POSE_DIM = 7
"""A pose as position (3) [m] and quaternion (x, y, z, w)."""
_DISABLE_PRESERVE = wp.constant(int(SensorCamera.WorldRenderFlag.DISABLE_PRESERVE))


@wp.func
def masked_out(world_mask: wp.array[wp.int32], world: int) -> bool:
    """Whether an update restricted to ``world_mask`` skips ``world`` (an empty mask skips none)."""
    return world_mask.shape[0] > 0 and world_mask[world] == 0


@wp.func
def site_transform(
    body_q: wp.array[wp.transform],
    shape_body: wp.array[int],
    shape_transform: wp.array[wp.transform],
    site: int,
) -> wp.transform:
    """World transform of a site shape (static sites, on body -1, are in the world frame already)."""
    body = shape_body[site]
    if body < 0:
        return shape_transform[site]
    return wp.transform_multiply(body_q[body], shape_transform[site])


@wp.kernel
def mount_transforms_kernel(
    # Model:
    shape_body: wp.array[int],
    shape_transform: wp.array[wp.transform],
    mount_site: wp.array[wp.int32],
    # Data in:
    body_q: wp.array[wp.transform],
    # Data out:
    mount_transform: wp.array[wp.transformf],
):
    world = wp.tid()
    mount_transform[world] = site_transform(body_q, shape_body, shape_transform, int(mount_site[world]))


@wp.kernel
def target_pose_kernel(
    # Model:
    target_body: wp.array[wp.int32],
    # Data in:
    body_q: wp.array[wp.transform],
    mount_transform: wp.array[wp.transformf],
    world_mask: wp.array[wp.int32],
    # Data out:
    target_pose: wp.array2d[float],
):
    """The target body's pose in the sensor frame, for the worlds being updated."""
    world = wp.tid()
    if masked_out(world_mask, world):
        return
    local = wp.transform_multiply(wp.transform_inverse(mount_transform[world]), body_q[target_body[world]])
    p = wp.transform_get_translation(local)
    q = wp.transform_get_rotation(local)
    for i in range(3):
        target_pose[world, i] = p[i]
    for i in range(4):
        target_pose[world, 3 + i] = q[i]


@wp.kernel
def preserve_unmasked_kernel(world_mask: wp.array[wp.int32], world_indices: wp.array[wp.int32]):
    """Ray-trace only the masked worlds' views; leave the others' outputs as they are."""
    world = wp.tid()
    world_indices[world] = wp.where(world_mask[world] != 0, world, _DISABLE_PRESERVE)


class SensorRate:
    """When a sensor of ``rate_hz`` updates on a physics clock of ``physics_hz`` (both whole numbers).

    Physics step ``k`` (counted from 1, after the step) carries an update when a new sensor period began during it:
    ``floor(k * rate / physics) > floor((k - 1) * rate / physics)`` in integer arithmetic, so a 30 Hz camera on a
    500 Hz clock updates on steps 17, 34, 50, 67, …, 3 times every 50 steps, and the reading is held in between.
    Step 0 (the reset) always carries one. The schedule is host arithmetic on the step count: it needs no device
    read, and a CUDA graph can be captured per distinct pattern.
    """

    def __init__(self, rate_hz: float, physics_dt: float):
        physics_hz = 1.0 / physics_dt
        if abs(physics_hz - round(physics_hz)) > 1e-6 or abs(rate_hz - round(rate_hz)) > 1e-9:
            raise ValueError(f"sensor rate {rate_hz} Hz and physics rate {physics_hz:g} Hz must be whole numbers")
        self.rate_hz = int(round(rate_hz))
        self.physics_hz = int(round(physics_hz))
        if not 0 < self.rate_hz <= self.physics_hz:
            raise ValueError(f"sensor rate must be in (0, {self.physics_hz}] Hz, got {rate_hz}")

    def due(self, step: int) -> bool:
        """Whether physics step ``step`` (>= 0) carries an update."""
        if step <= 0:
            return True
        return (step * self.rate_hz) // self.physics_hz > ((step - 1) * self.rate_hz) // self.physics_hz

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz
