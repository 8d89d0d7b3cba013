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

Beside each reading the sensor keeps the *tool load*: the force the tool's own mass puts on the sensor given the
arm's motion, ``Σ_b m_b (g − a_b)`` over the bodies the sensor carries (the gripper's base and fingers: the subtree of
the joint it reads), in the sensor frame. It uses only what the robot knows — the tool's masses and centres of mass,
gravity, and the tool's motion from the joint state: each body's centre-of-mass acceleration ``a_b`` is its velocity
differenced over the last physics step, as a 500 Hz controller differences its joint velocities (``track`` keeps the
velocity of every step between readings). The measured force minus the tool load is what payload compensation
leaves: the drift, the noise and the external load (contacts, a held object); the confidence of the force sensor
(``quality``) reads it.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .frames import MountedSensor, SensorRate
from .streams import RandomStreams, stream_seed, stream_world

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


@wp.func
def _tool_load(
    body_mass: wp.array[float],
    gravity: wp.array[wp.vec3],
    tool_body: wp.array2d[wp.int32],
    inv_dt: float,
    body_qd: wp.array[wp.spatial_vector],
    tool_velocity: wp.array2d[wp.vec3],
    world: int,
) -> wp.vec3:
    """Σ m_b (g − a_b) over the tool's bodies [N], world frame, with a_b the velocity change since ``tool_velocity``."""
    g = gravity[wp.min(world, gravity.shape[0] - 1)]
    load = wp.vec3(0.0)
    for k in range(tool_body.shape[1]):
        b = tool_body[world, k]
        v = wp.spatial_top(body_qd[b])
        load += body_mass[b] * (g - (v - tool_velocity[world, k]) * inv_dt)
    return load


@wp.kernel
def record_tool_velocity_kernel(
    # Model:
    tool_body: wp.array2d[wp.int32],
    # Data in:
    body_qd: wp.array[wp.spatial_vector],
    # Data out:
    tool_velocity: wp.array2d[wp.vec3],
):
    """The centre-of-mass velocity of each tool body, for the next step's acceleration."""
    world, k = wp.tid()
    tool_velocity[world, k] = wp.spatial_top(body_qd[tool_body[world, k]])


@wp.kernel
def read_wrench_kernel(
    # Model:
    body_com: wp.array[wp.vec3],
    body_mass: wp.array[float],
    gravity: wp.array[wp.vec3],
    sensor_body: wp.array[wp.int32],
    tool_body: wp.array2d[wp.int32],
    resolution: wp.vec2,
    noise: wp.vec2,
    streams: RandomStreams,
    seed: int,
    inv_dt: float,
    # Data in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    body_parent_f: wp.array[wp.spatial_vector],
    mount_transform: wp.array[wp.transformf],
    drift: wp.array[wp.vec3],
    update_count: wp.array[wp.int32],
    # Data out:
    wrench: wp.array2d[float],
    window: wp.array3d[float],
    load_window: wp.array3d[float],
    tool_velocity: wp.array2d[wp.vec3],
    reading_count: wp.array[wp.int32],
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
    load_s = wp.transform_vector(
        wp.transform_inverse(sensor), _tool_load(body_mass, gravity, tool_body, inv_dt, body_qd, tool_velocity, world)
    )
    for k in range(tool_body.shape[1]):
        tool_velocity[world, k] = wp.spatial_top(body_qd[tool_body[world, k]])
    state = wp.rand_init(
        stream_seed(streams, world) + seed, update_count[0] * streams.block_world_count + stream_world(streams, world)
    )
    taps = window.shape[1]
    for t in range(taps - 1):
        for c in range(6):
            window[world, t, c] = window[world, t + 1, c]
        for c in range(3):
            load_window[world, t, c] = load_window[world, t + 1, c]
    for c in range(6):
        k = c // 3
        value = wp.where(k == 0, force_s[c % 3], torque_s[c % 3]) + noise[k] * wp.randn(state)
        value = wp.round(value / resolution[k]) * resolution[k]
        wrench[world, c] = value
        window[world, taps - 1, c] = value
    for c in range(3):
        load_window[world, taps - 1, c] = load_s[c]
    reading_count[world] = reading_count[world] + 1


@wp.kernel
def clear_window_kernel(
    # Data in:
    world_mask: wp.array[wp.int32],
    # Data out:
    wrench: wp.array2d[float],
    window: wp.array3d[float],
    load_window: wp.array3d[float],
    reading_count: wp.array[wp.int32],
):
    """A world starting a new episode starts with an empty (zero) window and no readings."""
    world, t = wp.tid()
    if world_mask[world] == 0:
        return
    for c in range(6):
        window[world, t, c] = 0.0
        if t == 0:
            wrench[world, c] = 0.0
    for c in range(3):
        load_window[world, t, c] = 0.0
    if t == 0:
        reading_count[world] = 0


def tool_bodies(model, sensor_body: np.ndarray) -> np.ndarray:
    """The bodies the sensor carries: each world's ``sensor_body`` and every body jointed below it, ``(worlds, k)``."""
    parent, child = model.joint_parent.numpy(), model.joint_child.numpy()
    children: dict[int, list[int]] = {}
    for p, c in zip(parent, child, strict=True):
        children.setdefault(int(p), []).append(int(c))
    rows = []
    for root in sensor_body:
        subtree, todo = [], [int(root)]
        while todo:
            body = todo.pop()
            subtree.append(body)
            todo.extend(children.get(body, ()))
        rows.append(sorted(subtree))
    if len({len(r) for r in rows}) != 1:
        raise ValueError("every world's sensor must carry the same number of tool bodies")
    return np.array(rows, dtype=np.int32)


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
        seed: Offset of the noise's seed from each world's stream seed (this sensor's own stream).
        target_body: The task's target body per world, for ``target_pose``; ``None`` leaves it zero.
        streams: The worlds' random streams (``streams.RandomStreams``); ``None``: one run of seed 0.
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
        streams: RandomStreams | None = None,
    ):
        super().__init__(model, mount_site, target_body, streams)
        if sensor_body.shape != (self.world_count,):
            raise ValueError("sensor_body must have one entry per world")
        if window < 1:
            raise ValueError(f"window must hold at least one reading, got {window}")
        if min(resolution) <= 0.0 or min(noise) < 0.0:
            raise ValueError("resolution must be positive and noise non-negative")
        self.rate = SensorRate(rate_hz, physics_dt)
        self.sensor_body = sensor_body
        self.inv_dt = 1.0 / physics_dt
        self.tool_body = wp.array(tool_bodies(model, sensor_body.numpy()), dtype=wp.int32, device=self.device)
        """The bodies the sensor carries (its body and those jointed below it) per world, ``(world_count, k)``."""
        self.seed = seed
        self.resolution = wp.vec2(*resolution)
        self.noise = wp.vec2(*noise)
        n, dev = self.world_count, self.device
        self.wrench = wp.zeros((n, 6), dtype=float, device=dev)
        """Last reading: force (3) [N] and torque (3) [N·m] in the sensor frame, shape ``(world_count, 6)``."""
        self.window = wp.zeros((n, window, 6), dtype=float, device=dev)
        """The last ``window`` readings, oldest first, shape ``(world_count, window, 6)``."""
        self.load_window = wp.zeros((n, window, 3), dtype=float, device=dev)
        """The tool load (see the module docstring) at each reading of ``window``: force [N] in the sensor frame,
        shape ``(world_count, window, 3)``."""
        self.reading_count = wp.zeros(n, dtype=wp.int32, device=dev)
        """Readings since each world's window was last cleared, shape ``(world_count,)``."""
        self.tool_velocity = wp.zeros(self.tool_body.shape, dtype=wp.vec3, device=dev)
        """Centre-of-mass velocity [m/s] of each tool body at the last physics step (``track``), world frame,
        shape ``(world_count, k)``."""

    def track(self, state) -> None:
        """Keep the tool's velocities of ``state``; call after every physics step that takes no reading, so that a
        reading's accelerations span one physics step."""
        wp.launch(
            record_tool_velocity_kernel,
            dim=self.tool_body.shape,
            inputs=[self.tool_body, state.body_qd],
            outputs=[self.tool_velocity],
            device=self.device,
        )

    def update(self, state, body_parent_f: wp.array, drift: wp.array) -> None:
        """Take one reading in every world (and its tool load, from the velocities ``track`` kept).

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
                self.model.body_mass,
                self.model.gravity,
                self.sensor_body,
                self.tool_body,
                self.resolution,
                self.noise,
                self.streams,
                self.seed,
                self.inv_dt,
                state.body_q,
                state.body_qd,
                body_parent_f,
                self.mount_transform,
                drift,
                self.update_count,
            ],
            outputs=[self.wrench, self.window, self.load_window, self.tool_velocity, self.reading_count],
            device=self.device,
        )
        self._finish(state, None)

    def clear(self, world_mask: wp.array) -> None:
        """Empty the window of the worlds where ``world_mask`` (int32) is 1, e.g. on reset."""
        wp.launch(
            clear_window_kernel,
            dim=(self.world_count, self.window.shape[1]),
            inputs=[world_mask],
            outputs=[self.wrench, self.window, self.load_window, self.reading_count],
            device=self.device,
        )
