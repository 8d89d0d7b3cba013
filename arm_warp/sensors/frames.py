"""Sensor mounts, update rates on the simulation clock, and the true target pose in a sensor frame.

A sensor is mounted on a *site* (a shape with ``ShapeFlags.SITE``) of a body; its frame is the site's. Each sensor
updates at its own rate on the physics clock and holds its last reading in between (``SensorRate``), and
exposes the true pose of the task's target body in its own frame at every update, so that a learner's pose
estimate can be scored (in mm) in the frame the sensor saw it from.
"""

from __future__ import annotations

import warp as wp
from newton.sensors import SensorCamera

from .streams import RandomStreams, random_streams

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


@wp.kernel
def advance_counter_kernel(count: wp.array[wp.int32]):
    count[0] = count[0] + 1


class MountedSensor:
    """What every sensor here shares: its mount per world, the true target pose in its frame, an update counter, the
    worlds' random streams.

    Args:
        model: The Newton model of ``world_count`` worlds.
        mount_site: The sensor's site shape per world, ``(world_count,)``.
        target_body: The task's target body per world, for ``target_pose``; ``None`` leaves it zero.
        streams: The worlds' random streams (``streams.RandomStreams``); ``None``: one run of seed 0.
    """

    def __init__(self, model, mount_site: wp.array, target_body: wp.array | None, streams: RandomStreams | None):
        self.world_count = model.world_count
        if mount_site.shape != (self.world_count,):
            raise ValueError("mount_site must have one site per world")
        if streams is None:
            streams = random_streams([0], self.world_count, model.device)
        if streams.seed.shape[0] * streams.block_world_count != self.world_count:
            raise ValueError(f"the random streams must cover the {self.world_count} worlds of the model")
        self.streams = streams
        """The worlds' random streams: a world's noise is keyed by its run's seed and its index in its run."""
        self.model = model
        self.device = model.device
        self.mount_site = mount_site
        self.target_body = target_body
        n, dev = self.world_count, self.device
        self.mount_transform = wp.zeros(n, dtype=wp.transformf, device=dev)
        """World pose of each sensor frame at its last update."""
        self.target_pose = wp.zeros((n, POSE_DIM), dtype=float, device=dev)
        """True pose of the target in the sensor frame at the last update [m, quaternion x, y, z, w]."""
        self.update_count = wp.zeros(1, dtype=wp.int32, device=dev)
        """Updates so far, on the device (the noise counter: it differs between replays of a CUDA graph). Every world
        shares it, and it advances on the physics clock whichever worlds an update covers, so that it is the same in
        a solo env and in a population."""
        self._no_mask = wp.zeros(0, dtype=wp.int32, device=dev)
        self._world_indices = wp.zeros(n, dtype=wp.int32, device=dev)

    def _locate(self, state) -> None:
        """Put every sensor frame where its site is in ``state``."""
        model = self.model
        wp.launch(
            mount_transforms_kernel,
            dim=self.world_count,
            inputs=[model.shape_body, model.shape_transform, self.mount_site, state.body_q],
            outputs=[self.mount_transform],
            device=self.device,
        )

    def _mask(self, world_mask: wp.array | None) -> wp.array:
        """The mask kernels read: ``world_mask``, or an empty array for every world."""
        return world_mask if world_mask is not None else self._no_mask

    def _views(self, world_mask: wp.array | None) -> wp.array | None:
        """``SensorCamera.update``'s ``world_indices`` that trace only the masked worlds (``None``: all)."""
        if world_mask is None:
            return None
        wp.launch(
            preserve_unmasked_kernel,
            dim=self.world_count,
            inputs=[world_mask],
            outputs=[self._world_indices],
            device=self.device,
        )
        return self._world_indices

    def _finish(self, state, world_mask: wp.array | None) -> None:
        """Record the target's true pose in the sensor frames and count the update."""
        if self.target_body is not None:
            wp.launch(
                target_pose_kernel,
                dim=self.world_count,
                inputs=[self.target_body, state.body_q, self.mount_transform, self._mask(world_mask)],
                outputs=[self.target_pose],
                device=self.device,
            )
        self.count_update()

    def count_update(self) -> None:
        """Advance ``update_count`` as an update does (also for an update that covers no world)."""
        wp.launch(advance_counter_kernel, dim=1, outputs=[self.update_count], device=self.device)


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
