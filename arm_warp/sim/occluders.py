"""Occluders: the moving panels of Table 3's occlusion, and the occlusion they realise in the wrist camera's view.

Each world has ``scene.OCCLUDER_COUNT`` kinematic panels (visible to the ray-traced sensors, colliding with nothing).
``Occluders.move`` sets their poses and velocities for the coming control step from the episode's occlusion ratio and
occluder speed; ``Occluders.measure`` casts a grid of the wrist camera's rays and records the target's visibility: the
share of the rays that reach it — in the camera's field of view and not behind the bench or the floor; an occluder in
front still counts as in view — and the share of those an occluder stops first, the realised occlusion (averaged over
each episode too). The ``visibility`` observation group holds both; it masks the pose losses and bins the evaluation's
perception error.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..sensors import camera as camera_sensor
from ..sensors.frames import site_transform
from .raycast import RayScene, ray_hit, ray_scene
from .scene import BACKGROUND_SHAPES, OCCLUDER_COUNT, PARKED

OCCLUSION_RAYS = (24, 18)
"""Rays of the visibility and occlusion test across the wrist camera's field of view (width, height)."""
CAMERA_FOV = tuple(np.radians(camera_sensor.FOV_DEG))
"""Horizontal and vertical field of view of the wrist camera [rad] (the camera sensor's, Table 2)."""
OCCLUDER_HEIGHT = (0.12, 0.16)
"""Height of each occluder's path above the object's spawn point [m]."""
OCCLUDER_HALF_PATH = 0.12
"""Half-length of an occluder's back-and-forth path [m]."""


@wp.func
def _triangle(x: float) -> float:
    """Triangle wave of period 4 and amplitude 1."""
    m = x - 4.0 * wp.floor(x / 4.0)
    return wp.where(m < 2.0, m - 1.0, 3.0 - m)


@wp.kernel
def move_occluders_kernel(
    # Model:
    control_dt: float,
    seed: int,
    occluder_q_start: wp.array2d[wp.int32],
    occluder_qd_start: wp.array2d[wp.int32],
    # Data in:
    object_pose: wp.array[wp.vec3],
    ratio: wp.array[float],
    speed: wp.array[float],
    episode: wp.array[wp.int32],
    episode_step: wp.array[wp.int32],
    # Data out:
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
):
    """Each occluder sweeps back and forth through the line between the object and the camera above it.

    The path crosses the vertical through the object at a lateral offset that shrinks as the episode's occlusion
    ratio grows (0.1 m at 0 %, through the object's axis at 70 %); the second occluder is used above a 35 % ratio.
    """
    world, k = wp.tid()
    state = wp.rand_init(seed + 2, world * 7919 + episode[world] * 104729 + k)
    heading = wp.randf(state, 0.0, wp.pi) + float(k) * 0.5 * wp.pi
    phase = wp.randf(state, 0.0, 4.0)
    direction = wp.vec3(wp.cos(heading), wp.sin(heading), 0.0)
    side = wp.vec3(-direction[1], direction[0], 0.0)
    pose = object_pose[world]
    height = wp.where(k == 0, wp.static(OCCLUDER_HEIGHT[0]), wp.static(OCCLUDER_HEIGHT[1]))
    offset = 0.1 * (1.0 - wp.clamp(ratio[world] / 0.7, 0.0, 1.0))
    center = wp.vec3(pose[0], pose[1], height) + offset * side
    active = k == 0 or ratio[world] > 0.35
    t = float(episode_step[world]) * control_dt
    half = wp.static(OCCLUDER_HALF_PATH)
    s0 = half * _triangle(phase + speed[world] * t / half)
    s1 = half * _triangle(phase + speed[world] * (t + control_dt) / half)
    p = center + s0 * direction
    v = (s1 - s0) / control_dt * direction
    if not active:
        p = wp.vec3(wp.static(PARKED[0]), wp.static(PARKED[1]) + float(k), wp.static(PARKED[2]))  # out of view
        v = wp.vec3(0.0)
    qs = occluder_q_start[world, k]
    vs = occluder_qd_start[world, k]
    q = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), heading)
    for i in range(3):
        joint_q[qs + i] = p[i]
    for i in range(4):
        joint_q[qs + 3 + i] = q[i]
    for i in range(3):
        joint_qd[vs + i] = v[i]
        joint_qd[vs + 3 + i] = 0.0


@wp.kernel
def measure_occlusion_kernel(
    # Model:
    camera_shape: wp.array[wp.int32],
    target_shapes: wp.array2d[wp.int32],
    occluder_shapes: wp.array2d[wp.int32],
    blocker_shapes: wp.array2d[wp.int32],
    tan_half_fov: wp.vec2,
    # Data in:
    scene: RayScene,
    # Data out:
    visible_count: wp.array[wp.int32],
    hidden_count: wp.array[wp.int32],
):
    """Cast a grid of camera rays; count those that reach the object before the bench or the floor, and of those the
    ones an occluder stops first."""
    world, ix, iy = wp.tid()
    width = float(wp.static(OCCLUSION_RAYS[0]))
    height = float(wp.static(OCCLUSION_RAYS[1]))
    camera = site_transform(scene.body_q, scene.shape_body, scene.shape_transform, camera_shape[world])
    x = (2.0 * (float(ix) + 0.5) / width - 1.0) * tan_half_fov[0]
    y = (1.0 - 2.0 * (float(iy) + 0.5) / height) * tan_half_fov[1]
    direction = wp.normalize(wp.transform_vector(camera, wp.vec3(x, y, -1.0)))  # cameras look along -Z
    origin = wp.transform_get_translation(camera)
    t_target = float(-1.0)
    for r in range(target_shapes.shape[1]):
        t = ray_hit(scene, target_shapes[world, r], origin, direction)
        if t >= 0.0 and (t_target < 0.0 or t < t_target):
            t_target = t
    if t_target < 0.0:
        return
    for k in range(blocker_shapes.shape[1]):
        t = ray_hit(scene, blocker_shapes[world, k], origin, direction)
        if t >= 0.0 and t < t_target:
            return  # the target is behind the bench or below the floor: out of view
    wp.atomic_add(visible_count, world, 1)
    for k in range(occluder_shapes.shape[1]):
        t = ray_hit(scene, occluder_shapes[world, k], origin, direction)
        if t >= 0.0 and t < t_target:
            wp.atomic_add(hidden_count, world, 1)
            return


@wp.kernel
def accumulate_occlusion_kernel(
    # Data in/out:
    visible_count: wp.array[wp.int32],
    hidden_count: wp.array[wp.int32],
    # Data out:
    occlusion: wp.array[float],
    occlusion_sum: wp.array[float],
    occlusion_steps: wp.array[wp.int32],
    visibility: wp.array2d[float],
):
    world = wp.tid()
    seen = visible_count[world]
    value = wp.where(seen > 0, float(hidden_count[world]) / float(wp.max(seen, 1)), 0.0)
    occlusion[world] = value
    visibility[world, 0] = float(seen) / float(wp.static(OCCLUSION_RAYS[0] * OCCLUSION_RAYS[1]))
    visibility[world, 1] = value
    if seen > 0:
        occlusion_sum[world] += value
        occlusion_steps[world] += 1
    visible_count[world] = 0
    hidden_count[world] = 0


@wp.kernel
def finish_occlusion_kernel(
    # Data in:
    done: wp.array[wp.int32],
    occlusion_sum: wp.array[float],
    occlusion_steps: wp.array[wp.int32],
    # Data out:
    episode_occlusion: wp.array[float],
):
    """A finished world's mean realised occlusion over its episode."""
    world = wp.tid()
    if done[world] == 0:
        return
    episode_occlusion[world] = occlusion_sum[world] / float(wp.max(occlusion_steps[world], 1))


@wp.kernel
def clear_occlusion_kernel(
    done: wp.array[wp.int32], occlusion_sum: wp.array[float], occlusion_steps: wp.array[wp.int32]
):
    world = wp.tid()
    if done[world] == 1:
        occlusion_sum[world] = 0.0
        occlusion_steps[world] = 0


class Occluders:
    """The occluder panels of every world and the realised occlusion of the target.

    Args:
        scene: The worlds (occluder joints and shapes, the camera site, the target's shapes).
        control_dt: Control period [s].
        seed: Seed of the panels' headings and phases, drawn per world and episode.
    """

    def __init__(self, scene, *, control_dt: float, seed: int):
        self.scene = scene
        self.model = scene.model
        self.world_count = n = scene.world_count
        self.device = dev = scene.model.device
        self.control_dt = control_dt
        self.seed = seed
        self.occluder_shapes = wp.array(_occluder_shape_table(scene), dtype=wp.int32, device=dev)
        """The panel shape of each world's occluders, shape ``(world_count, OCCLUDER_COUNT)``."""
        self.blocker_shapes = wp.array(_blocker_shape_table(scene), dtype=wp.int32, device=dev)
        """The shapes behind which the target is out of view (the bench top, the floor), ``(world_count, 2)``."""
        self.visibility = wp.zeros((n, 2), dtype=float, device=dev)
        """The ``visibility`` group: the share of the camera's rays that reach the target (0: out of view) and the
        realised occlusion at the last step [-], ``(world_count, 2)``."""
        self.tan_half_fov = wp.vec2(float(np.tan(CAMERA_FOV[0] / 2)), float(np.tan(CAMERA_FOV[1] / 2)))
        self.occlusion = wp.zeros(n, dtype=float, device=dev)
        """Realised occlusion at the last step: share of the object's camera rays an occluder stops [-]."""
        self.episode_occlusion = wp.zeros(n, dtype=float, device=dev)
        """Mean realised occlusion of each world's last finished episode, over the steps the target was in view [-]."""
        self.occlusion_sum = wp.zeros(n, dtype=float, device=dev)
        """Sum of the realised occlusion over the steps of the current episode with the target in view [-]."""
        self.occlusion_steps = wp.zeros(n, dtype=wp.int32, device=dev)
        """Steps of the current episode with the target in view."""
        self._visible_count = wp.zeros(n, dtype=wp.int32, device=dev)
        self._hidden_count = wp.zeros(n, dtype=wp.int32, device=dev)

    def move(self, state, disturbances, episode: wp.array, episode_step: wp.array) -> None:
        """Place every panel for the coming control step (its coordinates and velocities in ``state``)."""
        sc, d = self.scene, disturbances
        wp.launch(
            move_occluders_kernel,
            dim=(self.world_count, OCCLUDER_COUNT),
            inputs=[
                self.control_dt,
                self.seed,
                sc.occluder_q_start,
                sc.occluder_qd_start,
                d.object_pose,
                d.occlusion_ratio,
                d.occluder_speed,
                episode,
                episode_step,
            ],
            outputs=[state.joint_q, state.joint_qd],
            device=self.device,
        )

    def measure(self, state) -> None:
        """The realised occlusion of ``state`` into ``occlusion``, and into the episode's sums where the target is
        in view."""
        sc = self.scene
        wp.launch(
            measure_occlusion_kernel,
            dim=(self.world_count, *OCCLUSION_RAYS),
            inputs=[
                sc.site_shape["wrist_camera"],
                sc.target_shapes,
                self.occluder_shapes,
                self.blocker_shapes,
                self.tan_half_fov,
                ray_scene(self.model, state),
            ],
            outputs=[self._visible_count, self._hidden_count],
            device=self.device,
        )
        wp.launch(
            accumulate_occlusion_kernel,
            dim=self.world_count,
            inputs=[self._visible_count, self._hidden_count],
            outputs=[self.occlusion, self.occlusion_sum, self.occlusion_steps, self.visibility],
            device=self.device,
        )

    def finish(self, done: wp.array) -> None:
        """Close the episodes of the worlds where ``done`` is 1: their mean into ``episode_occlusion``."""
        wp.launch(
            finish_occlusion_kernel,
            dim=self.world_count,
            inputs=[done, self.occlusion_sum, self.occlusion_steps],
            outputs=[self.episode_occlusion],
            device=self.device,
        )

    def clear(self, done: wp.array) -> None:
        """Start the episode sums again in the worlds where ``done`` is 1."""
        wp.launch(
            clear_occlusion_kernel,
            dim=self.world_count,
            inputs=[done, self.occlusion_sum, self.occlusion_steps],
            device=self.device,
        )


def _blocker_shape_table(scene) -> np.ndarray:
    """Per world, its bench top and the floor (one shape shared by every world)."""
    labels = list(scene.model.shape_label)
    shape_world = scene.model.shape_world.numpy()
    out = np.full((scene.world_count, len(BACKGROUND_SHAPES)), -1, dtype=np.int32)
    for k, label in enumerate(BACKGROUND_SHAPES):
        for shape in (i for i, name in enumerate(labels) if name == label):
            worlds = range(scene.world_count) if shape_world[shape] < 0 else [shape_world[shape]]
            for w in worlds:
                out[w, k] = shape
    assert (out >= 0).all(), "every world has a bench top and the floor"
    return out


def _occluder_shape_table(scene) -> np.ndarray:
    shape_body = scene.model.shape_body.numpy()
    bodies = scene.occluder_body.numpy()
    out = np.full(bodies.shape, -1, dtype=np.int32)
    for w in range(bodies.shape[0]):
        for k in range(bodies.shape[1]):
            out[w, k] = np.flatnonzero(shape_body == bodies[w, k])[0]
    return out
