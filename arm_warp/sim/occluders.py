"""The occluder: Table 3's moving obstruction of the target, and the occlusion it realises in the wrist camera's view.

Each world has one kinematic panel (visible to the ray-traced sensors, colliding with nothing). It stands across the
line of sight from the wrist camera to the target, at a share of the room between ``OCCLUDER_NEAREST`` from the
camera (within the depth camera's near limit it reads as invalid depth, as a real obstruction there would) and the
target — ``OCCLUDER_GAP`` in front of its bounding sphere or, where the camera is nearer than that leaves room for,
``SURFACE_GAP`` in front of its nearest visible point — the share drawn uniformly per episode, so that the panel's
range says little of the target's (a panel at a fixed gap in front of the target would be a beacon for the lidar and
the depth image). Its straight edge cuts the target's view so that the episode's drawn occlusion ratio of the
target's visible area lies behind it; at a ratio of 0 the edge runs along the target's rim, hiding none of it, so
that the panel is in every episode's scene. The edge turns about the
line of sight at the drawn occluder speed (its crossing of the target's rim moves at that speed, in a direction and
from a phase drawn per episode), so what it hides keeps changing while how much it hides does not.

``Occluders.measure`` casts ``OCCLUSION_RAYS``² rays from the camera across the target's bounding disc and records the
target's visibility: a ray sees the target if it lies in the camera's field of view and reaches the target before the
bench top or the floor (an occluder in front still counts as in view); the realised occlusion is the share of those an
occluder stops first. The same rays, binned by their position across the edge, place the panel through the next
control step (``Occluders.move``): the edge goes where the drawn share of the visible rays lies beyond it. The env
poses the panel anew after every physics substep that the camera or the lidar reads, and after the step's last,
from the camera's pose then (the solver moves a kinematic body only where its coordinates are written), so that the
sensors see it where it should stand however near the camera it is;
the rays' staleness within a step shows as a small error of the realised occlusion against the drawn ratio.
The ``visibility`` observation group holds both numbers; it masks the pose losses and bins the evaluation's
perception error.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..sensors import camera as camera_sensor
from ..sensors.frames import site_transform
from ..sensors.streams import RandomStreams, stream_seed, stream_world
from .prop_spec import OCCLUDER_SIZE
from .raycast import RayScene, ray_hit, ray_scene
from .scene import BACKGROUND_SHAPES

OCCLUSION_RAYS = 24
"""Rays of the visibility and occlusion test along each side of the square that holds the target's bounding disc."""
DISC_RAYS = int(
    sum(
        (2 * (i + 0.5) / OCCLUSION_RAYS - 1) ** 2 + (2 * (j + 0.5) / OCCLUSION_RAYS - 1) ** 2 <= 1
        for i in range(OCCLUSION_RAYS)
        for j in range(OCCLUSION_RAYS)
    )
)
"""Of those, the rays inside the disc: the rays cast at each target."""
EDGE_BINS = 64
"""Bins of the rays' position across the occluder's edge, which places it."""
CAMERA_FOV = tuple(np.radians(camera_sensor.FOV_DEG))
"""Horizontal and vertical field of view of the wrist camera [rad] (the camera sensor's, Table 2)."""
OCCLUDER_GAP = 0.03
"""Distance of the panel in front of the target's bounding sphere along the line of sight [m]."""
SURFACE_GAP = 0.01
"""Least distance of the panel in front of the target's nearest visible point along the line of sight [m]."""
OCCLUDER_NEAREST = 0.03
"""Nearest the panel comes to the camera [m]."""
RIM_MIN = 0.02
"""Smallest radius at which the edge's speed is reckoned, bounding its turn rate to the speed over 2 cm [m]."""
TAN_MAX = 2.0
"""Tangent of the largest half-angle of the ray disc (when the camera is inside the target's bounding sphere)."""
_FAR = 1.0e6
"""A depth beyond any target [m]: the nearest-point minimum starts from it."""


@wp.func
def _line_of_sight(camera: wp.vec3, center: wp.vec3, radius: float):
    """From the camera to the target's bounding sphere: the unit axis, two unit vectors across it, the distance [m],
    and the tangent of the half-angle under which the sphere is seen."""
    line = center - camera
    distance = wp.length(line)
    axis = line / wp.max(distance, 1.0e-6)
    up = wp.where(wp.abs(axis[2]) < 0.9, wp.vec3(0.0, 0.0, 1.0), wp.vec3(1.0, 0.0, 0.0))
    across = wp.normalize(wp.cross(up, axis))
    across_2 = wp.cross(axis, across)
    clearance = wp.max(distance * distance - radius * radius, 1.0e-12)
    tan_half = wp.where(distance > radius, wp.min(radius / wp.sqrt(clearance), wp.static(TAN_MAX)), wp.static(TAN_MAX))
    return axis, across, across_2, distance, tan_half


@wp.func
def _episode_state(streams: RandomStreams, world: int, episode: int):
    """The random state of the occluder's draws of ``episode`` of ``world``: the edge's phase and turn, then the
    panel's depth share."""
    return wp.rand_init(stream_seed(streams, world) + 2, stream_world(streams, world) * 7919 + episode * 104729)


@wp.func
def _edge_angle(
    streams: RandomStreams, world: int, episode: int, step: int, speed: float, radius: float, control_dt: float
):
    """Direction of the occluder edge's normal about the line of sight [rad] at ``step`` of the episode."""
    state = _episode_state(streams, world, episode)
    phase = wp.randf(state, 0.0, 2.0 * wp.pi)
    turn = wp.where(wp.randf(state) < 0.5, -1.0, 1.0)
    return phase + turn * speed / wp.max(radius, wp.static(RIM_MIN)) * float(step) * control_dt


@wp.func
def _depth_share(streams: RandomStreams, world: int, episode: int) -> float:
    """Where in the room between ``OCCLUDER_NEAREST`` and the target the panel stands this episode, in [0, 1]."""
    state = _episode_state(streams, world, episode)
    wp.randf(state)  # the edge's phase
    wp.randf(state)  # and turn
    return wp.randf(state)


@wp.func
def _disc_edge(ratio: float) -> float:
    """Where a straight edge leaves ``ratio`` of a unit disc's area beyond it, as its distance from the centre."""
    lo = float(-1.0)
    hi = float(1.0)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        beyond = (wp.acos(mid) - mid * wp.sqrt(1.0 - mid * mid)) / wp.pi
        if beyond > ratio:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@wp.func
def _target_center(
    body_q: wp.array[wp.transform],
    target_body: wp.array[wp.int32],
    variant_center: wp.array[wp.vec3],
    variant: wp.array[wp.int32],
    world: int,
) -> wp.vec3:
    return wp.transform_point(body_q[target_body[world]], variant_center[variant[world]])


@wp.kernel
def move_occluder_kernel(
    # Model:
    control_dt: float,
    streams: RandomStreams,
    at_reset: int,
    camera_shape: wp.array[wp.int32],
    target_body: wp.array[wp.int32],
    variant_center: wp.array[wp.vec3],
    variant_radius: wp.array[float],
    occluder_body: wp.array[wp.int32],
    occluder_q_start: wp.array[wp.int32],
    occluder_qd_start: wp.array[wp.int32],
    # Data in:
    scene: RayScene,
    done: wp.array[wp.int32],
    variant: wp.array[wp.int32],
    ratio: wp.array[float],
    speed: wp.array[float],
    episode: wp.array[wp.int32],
    episode_step: wp.array[wp.int32],
    edge_histogram: wp.array2d[wp.int32],
    near_depth: wp.array[float],
    # Data out:
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    body_q: wp.array[wp.transform],
):
    """Place each world's panel from its camera's pose now and the last measure's rays (at a reset, only the reset
    worlds', with the edge where it would leave the drawn share of the target's bounding disc beyond it, as no rays of
    the new scene were cast)."""
    world = wp.tid()
    if at_reset == 1 and done[world] == 0:
        return
    shape = camera_shape[world]
    camera = site_transform(scene.body_q, scene.shape_body, scene.shape_transform, shape)
    eye = wp.transform_get_translation(camera)
    radius = variant_radius[variant[world]]
    center = _target_center(scene.body_q, target_body, variant_center, variant, world)
    axis, across, across_2, distance, tan_half = _line_of_sight(eye, center, radius)
    angle = _edge_angle(streams, world, episode[world], episode_step[world], speed[world], radius, control_dt)
    normal = wp.cos(angle) * across + wp.sin(angle) * across_2
    total = int(0)
    for b in range(wp.static(EDGE_BINS)):
        total += edge_histogram[world, b]
    edge = _disc_edge(ratio[world])
    plane = distance - radius - wp.static(OCCLUDER_GAP)
    if at_reset == 0 and total > 0:
        plane = wp.min(plane, near_depth[world] - wp.static(SURFACE_GAP))
        # From the far side of the target inwards, to the bin where the drawn share of its visible rays is reached.
        wanted = ratio[world] * float(total)
        passed = float(0.0)
        width = 2.0 / float(wp.static(EDGE_BINS))
        for k in range(wp.static(EDGE_BINS)):
            b = wp.static(EDGE_BINS) - 1 - k
            count = float(edge_histogram[world, b])
            if passed + count >= wanted and count > 0.0:
                edge = -1.0 + width * (float(b) + 1.0 - (wanted - passed) / count)
                break
            passed += count
    room = wp.max(plane - wp.static(OCCLUDER_NEAREST), 0.0)
    plane = wp.static(OCCLUDER_NEAREST) + _depth_share(streams, world, episode[world]) * room
    half_width = wp.static(0.5 * OCCLUDER_SIZE[0])
    p = eye + plane * axis + (plane * tan_half * edge + half_width) * normal
    q = wp.quat_from_matrix(wp.matrix_from_cols(normal, wp.cross(axis, normal), axis))
    if not wp.isfinite(p[0] + p[1] + p[2] + q[0] + q[1] + q[2] + q[3]):
        return  # a world blown up within the step (the watchdog resets it): the panel keeps its last finite pose
    qs = occluder_q_start[world]
    vs = occluder_qd_start[world]
    for i in range(3):
        joint_q[qs + i] = p[i]
    for i in range(4):
        joint_q[qs + 3 + i] = q[i]
    for i in range(6):
        joint_qd[vs + i] = 0.0
    body_q[occluder_body[world]] = wp.transform(p, q)  # what the sensors see before the next physics step


@wp.kernel
def measure_occlusion_kernel(
    # Model:
    control_dt: float,
    streams: RandomStreams,
    camera_shape: wp.array[wp.int32],
    target_body: wp.array[wp.int32],
    target_shapes: wp.array2d[wp.int32],
    occluder_shape: wp.array[wp.int32],
    blocker_shapes: wp.array2d[wp.int32],
    variant_center: wp.array[wp.vec3],
    variant_radius: wp.array[float],
    tan_half_fov: wp.vec2,
    # Data in:
    scene: RayScene,
    variant: wp.array[wp.int32],
    speed: wp.array[float],
    episode: wp.array[wp.int32],
    episode_step: wp.array[wp.int32],
    # Data out:
    visible_count: wp.array[wp.int32],
    hidden_count: wp.array[wp.int32],
    edge_histogram: wp.array2d[wp.int32],
    near_depth: wp.array[float],
):
    """Cast the rays across the target's bounding disc; count those in the field of view that reach the target before
    the bench or the floor, bin them across the occluder's edge of the coming step, and count the ones an occluder
    stops first."""
    world, ix, iy = wp.tid()
    u = 2.0 * (float(ix) + 0.5) / float(wp.static(OCCLUSION_RAYS)) - 1.0
    v = 2.0 * (float(iy) + 0.5) / float(wp.static(OCCLUSION_RAYS)) - 1.0
    if u * u + v * v > 1.0:
        return
    camera = site_transform(scene.body_q, scene.shape_body, scene.shape_transform, camera_shape[world])
    origin = wp.transform_get_translation(camera)
    radius = variant_radius[variant[world]]
    center = _target_center(scene.body_q, target_body, variant_center, variant, world)
    axis, across, across_2, _distance, tan_half = _line_of_sight(origin, center, radius)
    direction = wp.normalize(axis + tan_half * (u * across + v * across_2))
    seen = wp.transform_vector(wp.transform_inverse(camera), direction)  # cameras look along -Z
    if seen[2] >= 0.0 or wp.abs(seen[0]) > -seen[2] * tan_half_fov[0] or wp.abs(seen[1]) > -seen[2] * tan_half_fov[1]:
        return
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
    wp.atomic_min(near_depth, world, t_target * wp.dot(direction, axis))
    angle = _edge_angle(streams, world, episode[world], episode_step[world], speed[world], radius, control_dt)
    across_edge = u * wp.cos(angle) + v * wp.sin(angle)
    b = wp.clamp(int((across_edge + 1.0) * 0.5 * float(wp.static(EDGE_BINS))), 0, wp.static(EDGE_BINS) - 1)
    wp.atomic_add(edge_histogram, world, b, 1)
    t = ray_hit(scene, occluder_shape[world], origin, direction)
    if t >= 0.0 and t < t_target:
        wp.atomic_add(hidden_count, world, 1)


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
    visibility[world, 0] = float(seen) / float(wp.static(DISC_RAYS))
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
    """The occluder panel of every world and the realised occlusion of the target.

    Args:
        scene: The worlds (occluder joints and shapes, the camera site, the target's shapes and bounding spheres).
        control_dt: Control period [s].
        streams: The worlds' random streams (``arm_warp.sensors.streams``), whence the edges' phases and turning
            directions, drawn per world and episode.
    """

    def __init__(self, scene, *, control_dt: float, streams: RandomStreams):
        self.scene = scene
        self.model = scene.model
        self.world_count = n = scene.world_count
        self.device = dev = scene.model.device
        self.control_dt = control_dt
        self.streams = streams
        self.occluder_shape = wp.array(_occluder_shape_table(scene), dtype=wp.int32, device=dev)
        """The panel shape of each world, ``(world_count,)``."""
        self.blocker_shapes = wp.array(_blocker_shape_table(scene), dtype=wp.int32, device=dev)
        """The shapes behind which the target is out of view (the bench top, the floor), ``(world_count, 2)``."""
        self.visibility = wp.zeros((n, 2), dtype=float, device=dev)
        """The ``visibility`` group: the share of the rays across the target's bounding disc that see it (0: out of
        view) and the realised occlusion at the last step [-], ``(world_count, 2)``."""
        self.tan_half_fov = wp.vec2(float(np.tan(CAMERA_FOV[0] / 2)), float(np.tan(CAMERA_FOV[1] / 2)))
        self.occlusion = wp.zeros(n, dtype=float, device=dev)
        """Realised occlusion at the last step: share of the target's visible camera rays an occluder stops [-]."""
        self.episode_occlusion = wp.zeros(n, dtype=float, device=dev)
        """Mean realised occlusion of each world's last finished episode, over the steps the target was in view [-]."""
        self.occlusion_sum = wp.zeros(n, dtype=float, device=dev)
        """Sum of the realised occlusion over the steps of the current episode with the target in view [-]."""
        self.occlusion_steps = wp.zeros(n, dtype=wp.int32, device=dev)
        """Steps of the current episode with the target in view."""
        self.edge_histogram = wp.zeros((n, EDGE_BINS), dtype=wp.int32, device=dev)
        """The last measurement's visible rays binned by their position across the coming step's edge, from the
        edge's far side (bin 0) to the side the panel covers (``(world_count, EDGE_BINS)``)."""
        self.near_depth = wp.zeros(n, dtype=float, device=dev)
        """The last measurement's nearest visible point of the target along the line of sight from the camera [m]."""
        self._visible_count = wp.zeros(n, dtype=wp.int32, device=dev)
        self._hidden_count = wp.zeros(n, dtype=wp.int32, device=dev)

    def move(self, state, disturbances, episode: wp.array, episode_step: wp.array, *, reset: wp.array | None = None):
        """Place every panel from its camera's pose in ``state`` (its coordinates and velocities there) and the last
        ``measure``; with ``reset`` (int32, 1 where a world was just reset), only those worlds', before any measure of
        their new scene (after their forward kinematics)."""
        sc, d = self.scene, disturbances
        wp.launch(
            move_occluder_kernel,
            dim=self.world_count,
            inputs=[
                self.control_dt,
                self.streams,
                int(reset is not None),
                sc.site_shape["wrist_camera"],
                sc.target_body,
                sc.variant_center,
                sc.variant_radius,
                sc.occluder_body,
                sc.occluder_q_start,
                sc.occluder_qd_start,
                ray_scene(self.model, state),
                reset if reset is not None else self._visible_count,
                d.variant,
                d.occlusion_ratio,
                d.occluder_speed,
                episode,
                episode_step,
                self.edge_histogram,
                self.near_depth,
            ],
            outputs=[state.joint_q, state.joint_qd, state.body_q],
            device=self.device,
        )

    def measure(self, state, disturbances, episode: wp.array, episode_step: wp.array) -> None:
        """The visibility and realised occlusion of ``state`` into ``visibility`` and ``occlusion``, into the
        episode's sums where the target is in view, and the rays that place the next step's panels."""
        sc, d = self.scene, disturbances
        self.edge_histogram.zero_()
        self.near_depth.fill_(_FAR)
        wp.launch(
            measure_occlusion_kernel,
            dim=(self.world_count, OCCLUSION_RAYS, OCCLUSION_RAYS),
            inputs=[
                self.control_dt,
                self.streams,
                sc.site_shape["wrist_camera"],
                sc.target_body,
                sc.target_shapes,
                self.occluder_shape,
                self.blocker_shapes,
                sc.variant_center,
                sc.variant_radius,
                self.tan_half_fov,
                ray_scene(self.model, state),
                d.variant,
                d.occluder_speed,
                episode,
                episode_step,
            ],
            outputs=[self._visible_count, self._hidden_count, self.edge_histogram, self.near_depth],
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
    return np.array([np.flatnonzero(shape_body == b)[0] for b in scene.occluder_body.numpy()], dtype=np.int32)
