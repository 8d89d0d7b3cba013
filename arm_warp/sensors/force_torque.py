"""Wrist 6-axis force/torque sensor: the wrench between the tool flange and the gripper, from the joint reaction.

The sensor of Table 2 of the method: on the wrist, 100 Hz, resolution 0.1 N and 0.005 N·m. It reads the reaction
wrench of the fixed joint that holds the gripper on the flange, which the solver reports as the observable
``body_parent_f`` (the wrench the parent applies to the child body through its joint, world frame, about the child's
centre of mass). The sensor measures the opposite — the load the tool side puts on the flange — moved to the sensor
origin and expressed in the sensor frame: a still gripper holding a mass m reads (m_gripper + m)·g along gravity.

Each reading adds the world's drift (Table 3: a constant force offset per episode, in the sensor frame), white
noise of ``FORCE_NOISE`` / ``TORQUE_NOISE``, and is quantised to the resolution. The last ``window`` readings are
kept oldest first in ``window`` (a shift register, so the learner reads a chronological window without
unrolling a ring index).
"""

from __future__ import annotations

import warp as wp

from .frames import MountedSensor, SensorRate

wp.set_module_options({"enable_backward": False})

RATE_HZ = 100
"""Sample rate [Hz] (Table 2)."""
FORCE_RESOLUTION = 0.1
"""[N] (Table 2)."""
TORQUE_RESOLUTION = 0.005
"""[N·m] (Table 2)."""
FORCE_NOISE = 0.05
"""White-noise σ of each force channel [N]: half the resolution, as for a Robotiq FT 300-class sensor."""
TORQUE_NOISE = 0.0025
"""White-noise σ of each torque channel [N·m]."""
WINDOW = 16
"""Readings kept for the learner (0.16 s at 100 Hz)."""


@wp.kernel
def read_wrench_kernel(
    # Model:
    body_com: wp.array[wp.vec3],
    sensor_body: wp.array[wp.int32],
    resolution: wp.vec2,
    noise: wp.vec2,
    seed: int,
    # Data in:
    body_q: wp.array[wp.transform],
    body_parent_f: wp.array[wp.spatial_vector],
    mount_transform: wp.array[wp.transformf],
    drift: wp.array[wp.vec3],
    update_count: wp.array[wp.int32],
    # Data out:
    wrench: wp.array2d[float],
    window: wp.array3d[float],
):
    world = wp.tid()
    body = sensor_body[world]
    f = wp.spatial_top(body_parent_f[body])
    tau_com = wp.spatial_bottom(body_parent_f[body])
    com = wp.transform_point(body_q[body], body_com[body])
    sensor = mount_transform[world]
    origin = wp.transform_get_translation(sensor)
    # The load on the flange is the opposite of the joint's reaction on the gripper, taken about the sensor origin.
    force = -f
    torque = -(tau_com + wp.cross(com - origin, f))
    force_s = wp.transform_vector(wp.transform_inverse(sensor), force) + drift[world]
    torque_s = wp.transform_vector(wp.transform_inverse(sensor), torque)
    state = wp.rand_init(seed, update_count[0] * wrench.shape[0] + world)
    taps = window.shape[1]
    for t in range(taps - 1):
        for c in range(6):
            window[world, t, c] = window[world, t + 1, c]
    for c in range(6):
        k = c // 3
        value = wp.where(k == 0, force_s[c % 3], torque_s[c % 3]) + noise[k] * wp.randn(state)
        value = wp.round(value / resolution[k]) * resolution[k]
        wrench[world, c] = value
        window[world, taps - 1, c] = value


@wp.kernel
def clear_window_kernel(world_mask: wp.array[wp.int32], wrench: wp.array2d[float], window: wp.array3d[float]):
    """A world starting a new episode starts with an empty (zero) window."""
    world, t = wp.tid()
    if world_mask[world] == 0:
        return
    for c in range(6):
        window[world, t, c] = 0.0
        if t == 0:
            wrench[world, c] = 0.0


class WristForceTorque(MountedSensor):
    """The wrist F/T sensor of every world, batched (see the module docstring).

    Args:
        model: The Newton model of ``world_count`` worlds.
        sensor_body: The gripper body per world, whose parent joint (to the flange) it reads, ``(world_count,)``.
        mount_site: The sensor's site per world (its origin and axes), ``(world_count,)``.
        physics_dt: Physics step [s]; the rate runs on this clock.
        rate_hz: Sample rate [Hz].
        window: Readings kept in ``window``.
        noise: White-noise σ of force [N] and torque [N·m].
        resolution: Quantisation step of force [N] and torque [N·m].
        seed: Seed of the noise.
        target_body: The task's target body per world, for ``target_pose``; ``None`` leaves it zero.
    """

    def __init__(
        self,
        model,
        sensor_body: wp.array,
        mount_site: wp.array,
        *,
        physics_dt: float,
        rate_hz: float = RATE_HZ,
        window: int = WINDOW,
        noise: tuple[float, float] = (FORCE_NOISE, TORQUE_NOISE),
        resolution: tuple[float, float] = (FORCE_RESOLUTION, TORQUE_RESOLUTION),
        seed: int = 0,
        target_body: wp.array | None = None,
    ):
        super().__init__(model, mount_site, target_body)
        if sensor_body.shape != (self.world_count,):
            raise ValueError("sensor_body must have one entry per world")
        if window < 1:
            raise ValueError(f"window must hold at least one reading, got {window}")
        if min(resolution) <= 0.0 or min(noise) < 0.0:
            raise ValueError("resolution must be positive and noise non-negative")
        self.rate = SensorRate(rate_hz, physics_dt)
        self.sensor_body = sensor_body
        self.seed = seed
        self.resolution = wp.vec2(*resolution)
        self.noise = wp.vec2(*noise)
        n, dev = self.world_count, self.device
        self.wrench = wp.zeros((n, 6), dtype=float, device=dev)
        """Last reading: force (3) [N] and torque (3) [N·m] in the sensor frame, shape ``(world_count, 6)``."""
        self.window = wp.zeros((n, window, 6), dtype=float, device=dev)
        """The last ``window`` readings, oldest first, shape ``(world_count, window, 6)``."""

    def update(self, state, body_parent_f: wp.array, drift: wp.array) -> None:
        """Take one reading in every world.

        Args:
            state: The state after the physics step that computed ``body_parent_f``.
            body_parent_f: The solver observable, world frame, about each body's centre of mass, ``(body_count,)``.
            drift: Force drift per world in the sensor frame [N], ``(world_count,)`` of ``vec3``.
        """
        self._locate(state)
        wp.launch(
            read_wrench_kernel,
            dim=self.world_count,
            inputs=[
                self.model.body_com,
                self.sensor_body,
                self.resolution,
                self.noise,
                self.seed,
                state.body_q,
                body_parent_f,
                self.mount_transform,
                drift,
                self.update_count,
            ],
            outputs=[self.wrench, self.window],
            device=self.device,
        )
        self._finish(state, None)

    def clear(self, world_mask: wp.array) -> None:
        """Empty the window of the worlds where ``world_mask`` (int32) is 1, e.g. on reset."""
        wp.launch(
            clear_window_kernel,
            dim=(self.world_count, self.window.shape[1]),
            inputs=[world_mask],
            outputs=[self.wrench, self.window],
            device=self.device,
        )
