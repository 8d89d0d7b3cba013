"""End-effector lidar: a fan of range beams cast with Newton's ray tracer, with range noise and validity flags.

The lidar of Table 2 of the method: at the end effector, range 0.05–2 m, angular resolution 1°, 20 Hz. The scan
pattern is a grid of beams in the sensor frame (which looks along its −Z, as a camera): ``horizontal_fov_deg``
and ``vertical_fov_deg`` at ``resolution_deg`` apart. The default is a single fan of 61 beams from −30° to +30°
across the gripper's opening direction (the site's X axis), in front of the fingers — a 2-D scanner's line, the
form the method's "point cloud density" of a lidar scan makes sense for.

Beams go through Newton's ``SensorCamera`` (the same BVH as the camera), so they see every visible shape at its
current pose: moving occluders and objects included, once the caller has refitted the BVH. A return is the ray
distance plus Gaussian noise σ = a + b r; returns outside 0.05–2 m, and beams that hit nothing, are invalid:
their range reads 0 and ``valid`` 0.
"""

from __future__ import annotations

import numpy as np
import warp as wp
from newton.sensors import SensorCamera

from .frames import MountedSensor, SensorRate, masked_out
from .streams import RandomStreams, stream_seed, stream_world

wp.set_module_options({"enable_backward": False})

RANGE = (0.05, 2.0)
"""Measurement range [m] (Table 2)."""
RESOLUTION_DEG = 1.0
"""Angular resolution [deg] (Table 2)."""
RATE_HZ = 20
"""Scan rate [Hz] (Table 2)."""
HORIZONTAL_FOV_DEG = 60.0
"""Default fan width [deg]."""
RANGE_NOISE = (0.003, 0.005)
"""Range noise σ = a + b r [m, -] (a short-range time-of-flight scanner)."""

_MISS = wp.constant(wp.uint32(0xFFFFFFFF))


@wp.kernel
def read_ranges_kernel(
    # Model:
    range_limits: wp.vec2,
    noise: wp.vec2,
    streams: RandomStreams,
    seed: int,
    # Data in:
    ray_depth: wp.array3d[float],
    shape_index: wp.array3d[wp.uint32],
    update_count: wp.array[wp.int32],
    world_mask: wp.array[wp.int32],
    # Data out:
    ranges: wp.array2d[float],
    valid: wp.array2d[float],
):
    world, row, col = wp.tid()
    if masked_out(world_mask, world):
        return
    cols = ray_depth.shape[2]
    beam = row * cols + col
    local = stream_world(streams, world)
    state = wp.rand_init(
        stream_seed(streams, world) + seed,
        (update_count[0] * streams.block_world_count + local) * ranges.shape[1] + beam,
    )
    r = ray_depth[world, row, col]
    r = r + (noise[0] + noise[1] * r) * wp.randn(state)
    ok = shape_index[world, row, col] != _MISS and r >= range_limits[0] and r <= range_limits[1]
    ranges[world, beam] = wp.where(ok, r, 0.0)
    valid[world, beam] = wp.where(ok, 1.0, 0.0)


def fan_directions(horizontal_fov_deg: float, vertical_fov_deg: float, resolution_deg: float) -> np.ndarray:
    """Unit beam directions in the sensor frame (looking −Z, +X across), shape ``(rows, cols, 3)``."""
    if resolution_deg <= 0.0 or horizontal_fov_deg < 0.0 or vertical_fov_deg < 0.0:
        raise ValueError("lidar fields of view must be non-negative and the resolution positive")
    cols = int(round(horizontal_fov_deg / resolution_deg)) + 1
    rows = int(round(vertical_fov_deg / resolution_deg)) + 1
    az = np.radians((np.arange(cols) - (cols - 1) / 2) * resolution_deg)
    el = np.radians((np.arange(rows) - (rows - 1) / 2) * resolution_deg)
    el, az = np.meshgrid(el, az, indexing="ij")
    return np.stack([np.sin(az) * np.cos(el), np.sin(el), -np.cos(az) * np.cos(el)], axis=-1)


class EndEffectorLidar(MountedSensor):
    """The end-effector lidar of every world, batched (see the module docstring).

    Args:
        model: The Newton model of ``world_count`` worlds.
        mount_site: The lidar's site per world, ``(world_count,)``; beams fan around the site's −Z.
        physics_dt: Physics step [s]; the rate runs on this clock.
        horizontal_fov_deg: Fan width across the site's X axis [deg].
        vertical_fov_deg: Fan height across the site's Y axis [deg] (0: one line).
        resolution_deg: Angle between neighbouring beams [deg].
        rate_hz: Scan rate [Hz].
        range_limits: Valid range [m].
        noise: Range noise σ = a + b r [m, -].
        seed: Offset of the noise's seed from each world's stream seed (this sensor's own stream).
        target_body: The task's target body per world, for ``target_pose``; ``None`` leaves it zero.
        tracer: A ``SensorCamera`` of ``model`` to share (with the camera); one is made if ``None``.
        streams: The worlds' random streams (``streams.RandomStreams``); ``None``: one run of seed 0.
    """

    def __init__(
        self,
        model,
        mount_site: wp.array,
        *,
        physics_dt: float,
        horizontal_fov_deg: float = HORIZONTAL_FOV_DEG,
        vertical_fov_deg: float = 0.0,
        resolution_deg: float = RESOLUTION_DEG,
        rate_hz: float = RATE_HZ,
        range_limits: tuple[float, float] = RANGE,
        noise: tuple[float, float] = RANGE_NOISE,
        seed: int = 0,
        target_body: wp.array | None = None,
        tracer: SensorCamera | None = None,
        streams: RandomStreams | None = None,
    ):
        super().__init__(model, mount_site, target_body, streams)
        if not 0.0 <= range_limits[0] < range_limits[1]:
            raise ValueError(f"range limits must satisfy 0 <= min < max, got {range_limits}")
        if max(horizontal_fov_deg, vertical_fov_deg) >= 180.0:
            raise ValueError("a lidar fan must be narrower than 180 degrees")
        self.rate = SensorRate(rate_hz, physics_dt)
        self.seed = seed
        self.range_limits = wp.vec2(*range_limits)
        self.noise = wp.vec2(*noise)
        self.tracer = tracer if tracer is not None else SensorCamera(model, load_textures=False)
        directions = fan_directions(horizontal_fov_deg, vertical_fov_deg, resolution_deg)
        rows, cols = directions.shape[:2]
        rays = np.zeros((rows, cols, 1, 2, 3), dtype=np.float32)
        rays[:, :, 0, 1] = directions
        n, dev = self.world_count, self.device
        self.rays = wp.array(rays, dtype=wp.vec3f, device=dev)
        self.beam_directions = wp.array(directions.reshape(-1, 3), dtype=wp.vec3, device=dev)
        """Unit direction of each beam in the sensor frame, shape ``(beam_count,)``."""
        self._ray_depth = self.tracer.allocate_image_depth(n, cols, rows)
        self._shape_index = self.tracer.allocate_image_shape_index(n, cols, rows)
        self.scan = wp.zeros((n, 2, rows * cols), dtype=float, device=dev)
        """The last scan: ``ranges`` and ``valid`` side by side, shape ``(world_count, 2, beam_count)``."""
        self.ranges = self.scan[:, 0]
        """Range of each beam [m], 0 where invalid, shape ``(world_count, beam_count)`` (a view into ``scan``)."""
        self.valid = self.scan[:, 1]
        """1 where the beam returned within range, else 0, shape ``(world_count, beam_count)`` (a view)."""

    @property
    def beam_count(self) -> int:
        return self.ranges.shape[1]

    @property
    def beams_per_row(self) -> int:
        return self._ray_depth.shape[2]

    def update(self, state, *, world_mask: wp.array | None = None) -> None:
        """Scan in every world (or in the worlds where ``world_mask`` is 1; the others keep their scan).

        Args:
            state: The state to scan (its BVH refitted by the caller).
            world_mask: int32 ``(world_count,)``; ``None``: all worlds.
        """
        self._locate(state)
        self.tracer.update(
            state,
            self.mount_transform,
            self.rays,
            depth_image=self._ray_depth,
            shape_index_image=self._shape_index,
            world_indices=self._views(world_mask),
        )
        rows, cols = self._ray_depth.shape[1:]
        wp.launch(
            read_ranges_kernel,
            dim=(self.world_count, rows, cols),
            inputs=[
                self.range_limits,
                self.noise,
                self.streams,
                self.seed,
                self._ray_depth,
                self._shape_index,
                self.update_count,
                self._mask(world_mask),
            ],
            outputs=[self.ranges, self.valid],
            device=self.device,
        )
        self._finish(state, world_mask)
