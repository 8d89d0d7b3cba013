"""``ArmEnv``: N worlds of one task on preallocated Warp arrays — reset, step, auto-reset, time-outs, watchdog.

Per control step (``step``): the action (eq. 2: six joint torques in [-1, 1], scaled to the UR5e limits, and the
three perception gains α, which pass through to the learner) is applied; the gripper target moves at the 2F-85's
speed towards the command of the reflex (or of a tenth action); the occluders move; ``substeps`` physics steps of
SolverMuJoCo run with Newton's collision pipeline; then the observations, the realised occlusion, the task's
reward terms and done flags, and the watchdog are evaluated, the observation of every finished world is kept in
``final_*`` (for TD targets), and finished worlds are reset. Nothing in ``step`` allocates or reads back to the
host; on CUDA the whole step is captured once as a CUDA graph and replayed.

Observation arrays (``(world_count, …)``, float32, overwritten every step):

* ``proprio`` (25): joint angles θ (6) [rad], joint speeds θ̇ (6) [rad/s], TCP position (3) [m] and orientation
  (quaternion x, y, z, w), TCP twist (linear (3) [m/s], angular (3) [rad/s]) — eq. 1 without the confidences.
* ``gripper`` (2): the fingers' closure (their mean travel as a fraction of the stroke's half, 0 open, 1 shut on
  nothing) and the gripper command that acts in the next step (1 closed, 0 open: the reflex's or the policy's) — the
  state of the 2F-85, which eq. 1 leaves out; without it no value function can tell a held object from a missed one.
* ``privileged`` (7): the target object's true pose (position, quaternion x, y, z, w) in the world frame.
* ``gains`` (3): the α of the last action.
* ``confidence`` (3): c_vision, c_force, c_lidar of eq. 3 — c_force and c_lidar written by the signal statistics,
  c_vision by the learner (into this same array) before the step.
* ``object_id``: the variant (object or peg) of each world's episode, int32 (for the contrastive positives).

With the sensors (``observations()`` gives every group by name): ``depth``, ``rgb``, ``wrench``, ``lidar``,
``quality`` (see ``arm_warp.sensors``) and ``target_camera`` (7), the target's true pose in the camera frame at the
last frame, for the pose losses. With ``sensors.full_frame_worlds`` K, the camera of worlds 0 … K−1 also renders the
full 640×480 frame at its rate into ``camera.frame_rgb`` and ``camera.frame_depth`` (K rows; not a group).

Watchdog: a world whose joint state is non-finite or faster than ``max_joint_speed``, or whose MuJoCo contact or
constraint buffers overflowed (Newton can drop contacts when a gripper closes, newton-physics/newton #3702), is
reset at the end of the step and counted in ``watchdog_resets`` instead of crashing the run.
"""

from __future__ import annotations

import newton
import numpy as np
import warp as wp

# The ray-shape intersections of Newton's own ray caster (not re-exported publicly in Newton 1.8).
from newton._src.geometry.raycast import map_ray_to_local, ray_intersect_mesh, ray_intersect_shape
from newton.sensors import SensorCamera

from ..sensors import camera as camera_sensor
from ..sensors import force_torque, lidar, quality
from ..sensors.frames import site_transform
from . import randomization, scene, tasks
from .config import EnvConfig
from .robot_spec import GRIPPER_SPEED, ROBOTIQ_STROKE

PROPRIO_DIM = 25
PRIVILEGED_DIM = 7
GRIPPER_DIM = 2
OCCLUSION_RAYS = (24, 18)
"""Rays of the occlusion test across the wrist camera's field of view (width, height)."""
CAMERA_FOV = tuple(np.radians(camera_sensor.FOV_DEG))
"""Horizontal and vertical field of view of the wrist camera [rad] (the camera sensor's, Table 2)."""
OCCLUDER_HEIGHT = (0.12, 0.16)
"""Height of each occluder's path above the object's spawn point [m]."""
OCCLUDER_HALF_PATH = 0.12
"""Half-length of an occluder's back-and-forth path [m]."""


# --- kernels -------------------------------------------------------------------------------------------------------


@wp.kernel
def apply_actions_kernel(
    # Model:
    action_dim: int,
    arm_qd_start: wp.array[wp.int32],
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
    for i in range(6):
        torque_command[world, i] = wp.clamp(actions[world, i], -1.0, 1.0) * torque_limit[i]
    for i in range(3):
        gains[world, i] = actions[world, 6 + i]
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
        p = wp.vec3(0.0, 2.0 + float(k), -0.7)
        v = wp.vec3(0.0)
    qs = occluder_q_start[world, k]
    vs = occluder_qd_start[world, k]
    q = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), heading)
    joint_q[qs + 0] = p[0]
    joint_q[qs + 1] = p[1]
    joint_q[qs + 2] = p[2]
    joint_q[qs + 3] = q[0]
    joint_q[qs + 4] = q[1]
    joint_q[qs + 5] = q[2]
    joint_q[qs + 6] = q[3]
    for i in range(3):
        joint_qd[vs + i] = v[i]
        joint_qd[vs + 3 + i] = 0.0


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
        proprio[world, i] = joint_q[arm_q_start[world] + i]
        proprio[world, 6 + i] = joint_qd[arm_qd_start[world] + i]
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
        proprio[world, 12 + i] = p[i]
        proprio[world, 19 + i] = v[i]
        proprio[world, 22 + i] = omega[i]
    for i in range(4):
        proprio[world, 15 + i] = q[i]
    target = body_q[target_body[world]]
    tp = wp.transform_get_translation(target)
    tq = wp.transform_get_rotation(target)
    for i in range(3):
        privileged[world, i] = tp[i]
    for i in range(4):
        privileged[world, 3 + i] = tq[i]


@wp.func
def _ray_hit(
    shape: int,
    origin: wp.vec3,
    direction: wp.vec3,
    body_q: wp.array[wp.transform],
    shape_body: wp.array[int],
    shape_transform: wp.array[wp.transform],
    shape_type: wp.array[int],
    shape_scale: wp.array[wp.vec3],
    shape_source_ptr: wp.array[wp.uint64],
) -> float:
    """Distance along a unit ray to a shape (primitive or mesh), or -1 for a miss."""
    if shape < 0:
        return -1.0
    pose = site_transform(body_q, shape_body, shape_transform, shape)
    kind = shape_type[shape]
    if kind == newton.GeoType.MESH or kind == newton.GeoType.CONVEX_MESH:
        local_o, local_d = map_ray_to_local(pose, origin, direction)
        mesh = shape_source_ptr[shape]
        t, _n, _u, _v, _f = ray_intersect_mesh(local_o, local_d, shape_scale[shape], mesh, False, 10.0)
        return t
    t, _n = ray_intersect_shape(pose, shape_scale[shape], kind, origin, direction, False)
    return t


@wp.kernel
def measure_occlusion_kernel(
    # Model:
    shape_body: wp.array[int],
    shape_transform: wp.array[wp.transform],
    shape_type: wp.array[int],
    shape_scale: wp.array[wp.vec3],
    shape_source_ptr: wp.array[wp.uint64],
    camera_shape: wp.array[wp.int32],
    target_shapes: wp.array2d[wp.int32],
    occluder_shapes: wp.array2d[wp.int32],
    tan_half_fov: wp.vec2,
    # Data in:
    body_q: wp.array[wp.transform],
    # Data out:
    visible_count: wp.array[wp.int32],
    hidden_count: wp.array[wp.int32],
):
    """Cast a grid of camera rays; count those that reach the object and those an occluder stops first."""
    world, ix, iy = wp.tid()
    width = float(wp.static(OCCLUSION_RAYS[0]))
    height = float(wp.static(OCCLUSION_RAYS[1]))
    camera = site_transform(body_q, shape_body, shape_transform, camera_shape[world])
    x = (2.0 * (float(ix) + 0.5) / width - 1.0) * tan_half_fov[0]
    y = (1.0 - 2.0 * (float(iy) + 0.5) / height) * tan_half_fov[1]
    direction = wp.normalize(wp.transform_vector(camera, wp.vec3(x, y, -1.0)))  # cameras look along -Z
    origin = wp.transform_get_translation(camera)
    t_target = float(-1.0)
    for r in range(target_shapes.shape[1]):
        t = _ray_hit(target_shapes[world, r], origin, direction, body_q, shape_body, shape_transform, shape_type,
                     shape_scale, shape_source_ptr)  # fmt: skip
        if t >= 0.0 and (t_target < 0.0 or t < t_target):
            t_target = t
    if t_target < 0.0:
        return
    wp.atomic_add(visible_count, world, 1)
    for k in range(occluder_shapes.shape[1]):
        t = _ray_hit(occluder_shapes[world, k], origin, direction, body_q, shape_body, shape_transform, shape_type,
                     shape_scale, shape_source_ptr)  # fmt: skip
        if t >= 0.0 and t < t_target:
            wp.atomic_add(hidden_count, world, 1)
            return


@wp.kernel
def accumulate_occlusion_kernel(
    visible_count: wp.array[wp.int32],
    hidden_count: wp.array[wp.int32],
    occlusion: wp.array[float],
    occlusion_sum: wp.array[float],
    occlusion_steps: wp.array[wp.int32],
):
    world = wp.tid()
    seen = visible_count[world]
    value = wp.where(seen > 0, float(hidden_count[world]) / float(wp.max(seen, 1)), 0.0)
    occlusion[world] = value
    if seen > 0:
        occlusion_sum[world] += value
        occlusion_steps[world] += 1
    visible_count[world] = 0
    hidden_count[world] = 0


@wp.kernel
def watchdog_kernel(
    # Model:
    world_q_start: wp.array[wp.int32],
    world_qd_start: wp.array[wp.int32],
    max_speed: float,
    # Data in:
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    overflow: wp.array[wp.int32],
    # Data in/out:
    done: wp.array[wp.int32],
    unstable: wp.array[wp.int32],
    watchdog_resets: wp.array[wp.int32],
):
    world = wp.tid()
    bad = int(0)
    for i in range(world_q_start[world], world_q_start[world + 1]):
        if not wp.isfinite(joint_q[i]):
            bad = 1
    for i in range(world_qd_start[world], world_qd_start[world + 1]):
        v = joint_qd[i]
        if not wp.isfinite(v) or wp.abs(v) > max_speed:
            bad = 1
    if overflow[world] != 0:
        bad = 1
    unstable[world] = bad
    if bad == 1:
        done[world] = 1
        wp.atomic_add(watchdog_resets, 0, 1)


@wp.kernel
def finish_step_kernel(
    # Data in:
    success: wp.array[wp.int32],
    terminated: wp.array[wp.int32],
    time_out: wp.array[wp.int32],
    unstable: wp.array[wp.int32],
    proprio: wp.array2d[float],
    privileged: wp.array2d[float],
    occlusion_sum: wp.array[float],
    occlusion_steps: wp.array[wp.int32],
    episode_step: wp.array[wp.int32],
    # Data out:
    done: wp.array[wp.int32],
    final_proprio: wp.array2d[float],
    final_privileged: wp.array2d[float],
    episode_occlusion: wp.array[float],
    episode_length: wp.array[wp.int32],
):
    """Mark finished worlds and keep their last observation and episode statistics."""
    world = wp.tid()
    finished = wp.where(terminated[world] == 1 or time_out[world] == 1 or unstable[world] == 1, 1, 0)
    done[world] = finished
    if finished == 0:
        return
    for i in range(proprio.shape[1]):
        final_proprio[world, i] = proprio[world, i]
    for i in range(privileged.shape[1]):
        final_privileged[world, i] = privileged[world, i]
    episode_occlusion[world] = occlusion_sum[world] / float(wp.max(occlusion_steps[world], 1))
    episode_length[world] = episode_step[world]


@wp.kernel
def observe_gripper_kernel(
    finger_q: wp.array2d[wp.int32],
    finger_limit: float,
    joint_q: wp.array[float],
    gripper_closed: wp.array[wp.int32],
    gripper: wp.array2d[float],
):
    """The ``gripper`` group: the fingers' mean closure in [0, 1] and the command of the next step."""
    world = wp.tid()
    closure = 0.5 * (joint_q[finger_q[world, 0]] + joint_q[finger_q[world, 1]]) / finger_limit
    gripper[world, 0] = closure
    gripper[world, 1] = float(gripper_closed[world])


@wp.kernel
def keep_final_kernel(done: wp.array[wp.int32], current: wp.array2d[float], final: wp.array2d[float]):
    """Copy a finished world's observation row (one group, flattened) before its reset overwrites it."""
    world, i = wp.tid()
    if done[world] == 1:
        final[world, i] = current[world, i]


@wp.kernel
def begin_reset_kernel(
    # Data in:
    done: wp.array[wp.int32],
    target_body: wp.array[wp.int32],
    variant: wp.array[wp.int32],
    # Data out:
    variant_select: wp.array[wp.int32],
    variant_body: wp.array[wp.int32],
):
    world = wp.tid()
    variant_body[world] = target_body[world]
    variant_select[world] = wp.where(done[world] == 1, variant[world], -1)


@wp.kernel
def randomize_physics_kernel(
    # Model:
    target_body: wp.array[wp.int32],
    target_shapes: wp.array2d[wp.int32],
    # Data in:
    done: wp.array[wp.int32],
    mass_scale: wp.array[float],
    friction: wp.array[float],
    material: wp.array[wp.int32],
    # Data out:
    body_mass: wp.array[float],
    body_inv_mass: wp.array[float],
    body_inertia: wp.array[wp.mat33],
    body_inv_inertia: wp.array[wp.mat33],
    shape_material_mu: wp.array[float],
    shape_surface: wp.array[wp.int32],
):
    """Scale the freshly selected variant's mass and inertia by the episode's material, set its friction, and make
    it glossy for the camera when it is metal."""
    world = wp.tid()
    if done[world] == 0:
        return
    b = target_body[world]
    s = mass_scale[world]
    body_mass[b] = body_mass[b] * s
    body_inv_mass[b] = body_inv_mass[b] / s
    body_inertia[b] = body_inertia[b] * s
    body_inv_inertia[b] = body_inv_inertia[b] * (1.0 / s)
    for r in range(target_shapes.shape[1]):
        shape = target_shapes[world, r]
        if shape >= 0:
            shape_material_mu[shape] = friction[world]
            shape_surface[shape] = wp.where(
                material[world] == 0, camera_sensor.SURFACE_METAL, camera_sensor.SURFACE_DIFFUSE
            )


@wp.kernel
def reset_masks_kernel(
    # Model:
    articulation_world: wp.array[wp.int32],
    # Data in:
    done: wp.array[wp.int32],
    # Data out:
    articulation_mask: wp.array[wp.bool],
):
    a = wp.tid()
    articulation_mask[a] = done[articulation_world[a]] == 1


@wp.kernel
def world_mask_kernel(done: wp.array[wp.int32], world_mask: wp.array[wp.bool]):
    world = wp.tid()
    world_mask[world] = done[world] == 1


@wp.kernel
def clear_episode_kernel(
    done: wp.array[wp.int32],
    episode: wp.array[wp.int32],
    episode_step: wp.array[wp.int32],
    gripper_closed: wp.array[wp.int32],
    milestone: wp.array[wp.int32],
    occlusion_sum: wp.array[float],
    occlusion_steps: wp.array[wp.int32],
):
    world = wp.tid()
    if done[world] == 0:
        return
    episode[world] += 1
    episode_step[world] = 0
    gripper_closed[world] = 0
    milestone[world] = 0
    occlusion_sum[world] = 0.0
    occlusion_steps[world] = 0


class ArmEnv:
    """N worlds of one task; see the module docstring for the step and the observation arrays."""

    def __init__(self, config: EnvConfig, world_count: int, *, device: str | None = None):
        config.validate()
        if world_count < 1:
            raise ValueError(f"world_count must be at least 1, got {world_count}")
        if config.sensors.full_frame_worlds > world_count:
            raise ValueError(f"full_frame_worlds ({config.sensors.full_frame_worlds}) exceeds the {world_count} worlds")
        self.config = config
        self.world_count = world_count
        self.scene = scene.build_scene(config.task, world_count, device=device)
        self.model = model = self.scene.model
        self.device = model.device
        self.task_id = tasks.TASK_IDS[config.task]
        self.action_dim = 10 if config.gripper_action else 9
        """Action width: 6 torques, 3 gains (eq. 2), and the gripper command if ``gripper_action``."""
        self.max_episode_steps = config.max_episode_steps

        if config.gravity_compensation:
            gravcomp = model.mujoco.gravcomp.numpy()
            robot_bodies = [i for i, label in enumerate(model.body_label) if label.startswith("/ur5e/")]
            gravcomp[robot_bodies] = 1.0
            model.mujoco.gravcomp.assign(gravcomp)
        self.solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=False, cone="elliptic", impratio=10.0)
        self.pipeline = newton.CollisionPipeline(model)
        self.contacts = self.pipeline.contacts()
        self.observables = self.solver.observables(
            [self.solver.ObservableKind.BODY_PARENT_F, self.solver.ObservableKind.OVERFLOW]
        )
        self.state_0, self.state_1 = model.state(), model.state()
        self.control = model.control()

        n, dev = world_count, self.device

        def zeros(shape, dtype=float):
            return wp.zeros(shape, dtype=dtype, device=dev)

        self.actions = zeros((n, self.action_dim))
        """Input: the actions of the next ``step`` (write into it, or pass an array to ``step``)."""
        self.torque_command = zeros((n, 6))
        """The policy's arm torque commands [N·m] of this control step, before the motors' back-EMF."""
        self.confidence = zeros((n, 3))
        """Input: c_vision, c_force, c_lidar of eq. 3 in [0, 1], supplied by the sensors and the learner."""
        self.proprio = zeros((n, PROPRIO_DIM))
        self.privileged = zeros((n, PRIVILEGED_DIM))
        self.gripper = zeros((n, GRIPPER_DIM))
        self.gains = zeros((n, 3))
        self.final_proprio = zeros((n, PROPRIO_DIM))
        self.final_privileged = zeros((n, PRIVILEGED_DIM))
        self.reward = zeros(n)
        self.reward_terms = zeros((n, len(tasks.REWARD_TERMS)))
        self.success = zeros(n, wp.int32)
        self.terminated = zeros(n, wp.int32)
        self.time_out = zeros(n, wp.int32)
        self.unstable = zeros(n, wp.int32)
        self.done = zeros(n, wp.int32)
        self.episode = zeros(n, wp.int32)
        self.episode_step = zeros(n, wp.int32)
        self.episode_length = zeros(n, wp.int32)
        """Length of each world's last finished episode [steps]."""
        self.episode_occlusion = zeros(n)
        """Mean realised occlusion of each world's last finished episode [-]."""
        self.occlusion = zeros(n)
        """Realised occlusion at the last step: share of the object's camera rays an occluder stops [-]."""
        self.occlusion_sum = zeros(n)
        self.occlusion_steps = zeros(n, wp.int32)
        self.visible_count = zeros(n, wp.int32)
        self.hidden_count = zeros(n, wp.int32)
        self.gripper_closed = zeros(n, wp.int32)
        self.milestone = zeros(n, wp.int32)
        self.spawn_height = zeros(n)
        self.watchdog_resets = zeros(1, wp.int32)
        """Worlds reset by the watchdog since construction."""
        self.disturbances = randomization.allocate(n, dev)
        self._variant_select = zeros(n, wp.int32)
        self._variant_body = zeros(n, wp.int32)
        self._articulation_mask = zeros(model.articulation_count, wp.bool)
        self._world_mask = zeros(n + 1, wp.bool)
        """Worlds to reset, in the layout of Newton's reset masks (a last entry for global entities, kept False)."""
        self._articulation_world = wp.array(model.articulation_world.numpy(), dtype=wp.int32, device=dev)
        self._variant_material = wp.array(self._authored_materials(), dtype=wp.int32, device=dev)
        self._material_density = wp.array(randomization.MATERIAL_DENSITY, dtype=float, device=dev)
        self._material_friction = wp.array(randomization.MATERIAL_FRICTION, dtype=float, device=dev)
        self.disturbance_level = wp.full(1, -1.0, dtype=float, device=dev)
        """Held disturbance level in [0, 1] for the episodes that start from now on, or -1 for the draws of Table 3
        (see ``randomization``; an array, so that captured graphs read the current value; ``set_disturbance_level``)."""
        self._home_q = wp.array(tasks.HOME_Q, dtype=float, device=dev)
        joint_world = model.joint_world.numpy()
        q_start, qd_start = model.joint_q_start.numpy(), model.joint_qd_start.numpy()
        starts_q = [q_start[np.flatnonzero(joint_world == w)[0]] for w in range(n)] + [model.joint_coord_count]
        starts_qd = [qd_start[np.flatnonzero(joint_world == w)[0]] for w in range(n)] + [model.joint_dof_count]
        self._world_q_start = wp.array(starts_q, dtype=wp.int32, device=dev)
        self._world_qd_start = wp.array(starts_qd, dtype=wp.int32, device=dev)
        self._occluder_shapes = wp.array(self._occluder_shape_table(), dtype=wp.int32, device=dev)
        self._tan_half_fov = wp.vec2(float(np.tan(CAMERA_FOV[0] / 2)), float(np.tan(CAMERA_FOV[1] / 2)))
        self._finger_limit = float(ROBOTIQ_STROKE / 2)
        self._graphs: dict[tuple, object] = {}
        """CUDA graphs of ``step``, one per pattern of sensor updates over its substeps (a few distinct ones)."""
        self._graphs_ready = False
        self._physics_step = 0
        """Physics steps since construction: the sensors' clock (host arithmetic, no device read)."""
        self._build_sensors()

        self.reset()

    # --- public API ----------------------------------------------------------------------------------------------

    def set_disturbance_level(self, level: float | None) -> None:
        """Hold the disturbances of the episodes that start from now on at ``level`` ∈ [0, 1] of their range, or
        draw them from Table 3 again (``None``)."""
        if level is not None and not 0.0 <= level <= 1.0:
            raise ValueError(f"the disturbance level must lie in [0, 1], got {level}")
        self.disturbance_level.fill_(-1.0 if level is None else float(level))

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
        return dict(self._final_groups)

    # --- the step ------------------------------------------------------------------------------------------------

    def _step_launches(self, pattern: tuple) -> None:
        cfg, sc, model, d = self.config, self.scene, self.model, self.disturbances
        wp.launch(
            apply_actions_kernel,
            dim=self.world_count,
            inputs=[self.action_dim, sc.arm_qd_start, sc.arm_torque_limit, sc.finger_q,
                    GRIPPER_SPEED * cfg.control_dt, self._finger_limit, self.actions, self.gripper_closed],
            outputs=[self.torque_command, self.control.joint_target_q, self.gains],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            move_occluders_kernel,
            dim=(self.world_count, scene.OCCLUDER_COUNT),
            inputs=[cfg.control_dt, cfg.seed, sc.occluder_q_start, sc.occluder_qd_start, d.object_pose,
                    d.occlusion_ratio, d.occluder_speed, self.episode, self.episode_step],
            outputs=[self.state_0.joint_q, self.state_0.joint_qd],
            device=self.device,
        )  # fmt: skip
        for ft_due, camera_due, lidar_due in pattern:
            wp.launch(
                limit_torque_kernel,
                dim=(self.world_count, 6),
                inputs=[sc.arm_qd_start, sc.arm_torque_limit, cfg.motor_no_load_speed, self.torque_command,
                        self.state_0.joint_qd],
                outputs=[self.control.joint_f],
                device=self.device,
            )  # fmt: skip
            self.pipeline.collide(self.state_0, self.contacts)
            self.solver.step(self.state_0, self.state_1, self.control, self.contacts, cfg.physics_dt,
                             observables=self.observables)  # fmt: skip
            self.state_0, self.state_1 = self.state_1, self.state_0
            self._sense(ft_due, camera_due, lidar_due)
        if self.sensors_enabled:
            self.quality.update_force(self.force_torque.window)
        self._observe()
        r = cfg.reward
        wp.launch(
            tasks.evaluate_task_kernel,
            dim=self.world_count,
            inputs=[self.task_id, self.max_episode_steps, cfg.lift_height, cfg.reflex_radius,
                    0 if cfg.gripper_action else 1,
                    wp.vec4(r.grasp_success, r.place_success, r.assembly_success, 0.0),
                    wp.vec4(r.w_reach, r.w_grasped, r.w_lift, r.w_goal), wp.vec3(*r.perception_weights),
                    r.w_perception, r.w_energy, int(r.dense),
                    wp.vec3(r.reach_distance, r.w_reach_fine, r.reach_distance_fine), model.shape_body,
                    model.shape_transform, model.body_com, sc.site_shape["tcp"], sc.target_body, sc.prop_body,
                    sc.finger_q, self._finger_limit,
                    self.state_0.body_q, self.state_0.body_qd, self.state_0.joint_q, self.actions,
                    self.confidence, d.variant, self.spawn_height, self.episode_step, self.gripper_closed,
                    self.milestone, self.success],
            outputs=[self.reward, self.reward_terms, self.terminated, self.time_out],
            device=self.device,
        )  # fmt: skip
        self._observe_gripper()  # the command the task evaluation just set, also in a finished world's final row
        # (the reset refreshes it for the worlds it resets: ``_reset_done``)
        wp.launch(
            watchdog_kernel,
            dim=self.world_count,
            inputs=[self._world_q_start, self._world_qd_start, cfg.max_joint_speed, self.state_0.joint_q,
                    self.state_0.joint_qd, self.observables.overflow],
            outputs=[self.terminated, self.unstable, self.watchdog_resets],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            finish_step_kernel,
            dim=self.world_count,
            inputs=[self.success, self.terminated, self.time_out, self.unstable, self.proprio, self.privileged,
                    self.occlusion_sum, self.occlusion_steps, self.episode_step],
            outputs=[self.done, self.final_proprio, self.final_privileged, self.episode_occlusion,
                     self.episode_length],
            device=self.device,
        )  # fmt: skip
        for current, final in self._final_rows:
            wp.launch(keep_final_kernel, dim=current.shape, inputs=[self.done, current], outputs=[final],
                      device=self.device)  # fmt: skip
        self._reset_done()
        self._observe()

    def _observe_gripper(self) -> None:
        wp.launch(
            observe_gripper_kernel,
            dim=self.world_count,
            inputs=[self.scene.finger_q, self._finger_limit, self.state_0.joint_q, self.gripper_closed],
            outputs=[self.gripper],
            device=self.device,
        )

    def _observe(self) -> None:
        sc, model = self.scene, self.model
        wp.launch(
            observe_kernel,
            dim=self.world_count,
            inputs=[model.shape_body, model.shape_transform, model.body_com, sc.site_shape["tcp"], sc.arm_q_start,
                    sc.arm_qd_start, sc.target_body, self.state_0.body_q, self.state_0.body_qd,
                    self.state_0.joint_q, self.state_0.joint_qd],
            outputs=[self.proprio, self.privileged],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            measure_occlusion_kernel,
            dim=(self.world_count, *OCCLUSION_RAYS),
            inputs=[model.shape_body, model.shape_transform, model.shape_type, model.shape_scale,
                    model.shape_source_ptr, sc.site_shape["wrist_camera"], sc.target_shapes, self._occluder_shapes,
                    self._tan_half_fov, self.state_0.body_q],
            outputs=[self.visible_count, self.hidden_count],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            accumulate_occlusion_kernel,
            dim=self.world_count,
            inputs=[self.visible_count, self.hidden_count, self.occlusion, self.occlusion_sum, self.occlusion_steps],
            device=self.device,
        )

    def _reset_done(self) -> None:
        """Reset every world whose ``done`` is 1: new draws, new object, new poses, zero velocities."""
        cfg, sc, model, d = self.config, self.scene, self.model, self.disturbances
        wp.launch(
            clear_episode_kernel,
            dim=self.world_count,
            inputs=[self.done, self.episode, self.episode_step, self.gripper_closed, self.milestone,
                    self.occlusion_sum, self.occlusion_steps],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            randomization.sample_disturbances_kernel,
            dim=self.world_count,
            inputs=[cfg.seed, len(sc.variant_names), self._variant_material, self._material_density,
                    self._material_friction, self.disturbance_level, self.done, self.episode],
            outputs=[d],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            begin_reset_kernel,
            dim=self.world_count,
            inputs=[self.done, sc.target_body, d.variant],
            outputs=[self._variant_select, self._variant_body],
            device=self.device,
        )
        flags = model.select_body_variants(self._variant_select, bodies=self._variant_body)
        wp.launch(
            randomize_physics_kernel,
            dim=self.world_count,
            inputs=[sc.target_body, sc.target_shapes, self.done, d.mass_scale, d.friction, d.material],
            outputs=[model.body_mass, model.body_inv_mass, model.body_inertia, model.body_inv_inertia,
                     model.shape_material_mu, self.shape_surface],
            device=self.device,
        )  # fmt: skip
        self.solver.notify_model_changed(flags)
        wp.launch(
            tasks.reset_worlds_kernel,
            dim=self.world_count,
            inputs=[self.task_id, self._home_q, sc.arm_q_start, sc.arm_qd_start, sc.finger_q, sc.finger_qd,
                    sc.target_q_start, sc.target_qd_start, sc.prop_q_start, sc.prop_qd_start, cfg.seed, self.done,
                    self.episode, d.object_pose, d.prop_pose],
            outputs=[self.state_0.joint_q, self.state_0.joint_qd, self.control.joint_target_q, self.spawn_height],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            move_occluders_kernel,
            dim=(self.world_count, scene.OCCLUDER_COUNT),
            inputs=[cfg.control_dt, cfg.seed, sc.occluder_q_start, sc.occluder_qd_start, d.object_pose,
                    d.occlusion_ratio, d.occluder_speed, self.episode, self.episode_step],
            outputs=[self.state_0.joint_q, self.state_0.joint_qd],
            device=self.device,
        )  # fmt: skip
        wp.launch(
            reset_masks_kernel,
            dim=model.articulation_count,
            inputs=[self._articulation_world, self.done],
            outputs=[self._articulation_mask],
            device=self.device,
        )
        wp.launch(
            world_mask_kernel, dim=self.world_count, inputs=[self.done], outputs=[self._world_mask], device=self.device
        )
        newton.eval_fk(model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._articulation_mask)
        # MuJoCo's own per-world buffers (warm start, applied forces) would carry a blown-up world's NaNs into its
        # next episode; clear them without touching the state just written.
        self.solver.reset(self.state_0, world_mask=self._world_mask, flags=0)
        self._observe_gripper()  # open and still, with the open command
        if self.sensors_enabled:
            # A new episode starts with fresh camera and lidar readings and an empty F/T window, not with the last
            # readings of the one before (those went to ``final_observations``).
            self.force_torque.clear(self.done)
            self._sense(False, True, True, world_mask=self.done)
            self.quality.update_force(self.force_torque.window)

    def _sensor_pattern(self) -> tuple:
        """Which sensors update after each substep of the next control step: ((F/T, camera, lidar), …)."""
        if not self.sensors_enabled:
            return ((False, False, False),) * self.config.substeps
        rates = (self.force_torque.rate, self.camera.rate, self.lidar.rate)
        steps = range(self._physics_step + 1, self._physics_step + self.config.substeps + 1)
        return tuple(tuple(r.due(k) for r in rates) for k in steps)

    def _sense(self, ft_due: bool, camera_due: bool, lidar_due: bool, *, world_mask: wp.array | None = None) -> None:
        """Run the sensors that are due on the current state (all worlds, or those where ``world_mask`` is 1)."""
        d = self.disturbances
        if ft_due:
            self.force_torque.update(self.state_0, self.observables.body_parent_f, d.force_drift)
        if camera_due or lidar_due:
            self.model.bvh_refit_shapes(self.state_0)
        if camera_due:
            self.camera.update(self.state_0, d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise,
                               world_mask=world_mask)  # fmt: skip
            image = self._groups["rgb"] if self.camera.rgb_enabled else self._groups["depth"]
            self.quality.update_vision(image, world_mask=world_mask)
        if lidar_due:
            self.lidar.update(self.state_0, world_mask=world_mask)
            self.quality.update_lidar(self.lidar.ranges, self.lidar.valid, self.lidar.beam_directions,
                                      self.lidar.beams_per_row, world_mask=world_mask)  # fmt: skip

    # --- construction helpers ------------------------------------------------------------------------------------

    def _build_sensors(self) -> None:
        """The wrist camera, F/T sensor and lidar on the robot's sites, and the observation groups."""
        cfg, sc, model, n, dev = self.config.sensors, self.scene, self.model, self.world_count, self.device
        self.sensors_enabled = cfg.enabled
        surface = np.full(model.shape_count, camera_sensor.SURFACE_DIFFUSE, dtype=np.int32)
        surface[[i for i, label in enumerate(model.shape_label) if label in scene.BACKGROUND_SHAPES]] = (
            camera_sensor.SURFACE_BACKGROUND
        )
        self.shape_surface = wp.array(surface, dtype=wp.int32, device=dev)
        """Surface class of every shape for the camera's shading (``arm_warp.sensors.camera.SURFACE_*``)."""
        self._groups = {"proprio": self.proprio, "gripper": self.gripper, "gains": self.gains,
                        "privileged": self.privileged, "confidence": self.confidence,
                        "object_id": self.disturbances.variant}  # fmt: skip
        # The gains and the object are not touched by a reset before the next step: their final value is the current.
        final_gripper = wp.zeros_like(self.gripper)
        self._final_groups = {"proprio": self.final_proprio, "privileged": self.final_privileged, "gains": self.gains,
                              "object_id": self.disturbances.variant, "gripper": final_gripper}  # fmt: skip
        self._final_rows = [(self.gripper, final_gripper)]
        if not cfg.enabled:
            return
        physics_dt, seed = self.config.physics_dt, self.config.seed
        tracer = SensorCamera(model, load_textures=False)
        self.camera = camera_sensor.WristCamera(
            model, sc.site_shape["wrist_camera"], physics_dt=physics_dt, shape_surface=self.shape_surface,
            width=cfg.camera_width, height=cfg.camera_height, rgb=cfg.camera_rgb, rate_hz=cfg.camera_rate_hz,
            seed=seed + 11, target_body=sc.target_body, tracer=tracer, full_frame_views=cfg.full_frame_worlds,
        )  # fmt: skip
        self.force_torque = force_torque.WristForceTorque(
            model, sc.gripper_body, sc.site_shape["ft_sensor"], physics_dt=physics_dt, rate_hz=cfg.ft_rate_hz,
            window=cfg.ft_window, seed=seed + 12, target_body=sc.target_body,
        )  # fmt: skip
        self.lidar = lidar.EndEffectorLidar(
            model, sc.site_shape["ee_lidar"], physics_dt=physics_dt, horizontal_fov_deg=cfg.lidar_horizontal_fov_deg,
            vertical_fov_deg=cfg.lidar_vertical_fov_deg, rate_hz=cfg.lidar_rate_hz, seed=seed + 13,
            target_body=sc.target_body, tracer=tracer,
        )  # fmt: skip
        self.quality = quality.SignalQuality(n, self.confidence, device=dev)
        h, w = cfg.camera_height, cfg.camera_width
        self._groups["depth"] = self.camera.depth.reshape((n, 1, h, w))
        if cfg.camera_rgb:
            self._groups["rgb"] = self.camera.rgb
        self._groups["wrench"] = self.force_torque.window
        self._groups["lidar"] = self.lidar.scan
        self._groups["quality"] = self.quality.stats
        self._groups["target_camera"] = self.camera.target_pose
        for name in ("depth", "rgb", "wrench", "lidar", "quality", "target_camera", "confidence"):
            if name in self._groups:
                current = self._groups[name]
                final = wp.zeros_like(current)
                self._final_groups[name] = final
                self._final_rows.append((current.reshape((n, -1)), final.reshape((n, -1))))

    def _authored_materials(self) -> np.ndarray:
        """Per variant, the index of the material it is authored in (its density is the one the mass scales)."""
        from .props_usd import PEGS, object_library

        names = self.scene.variant_names
        if self.config.task == "assembly":
            assert names == [f"peg_{p}" for p in PEGS]
            return np.zeros(len(names), dtype=np.int32)  # pegs are metal
        authored = {name: material for name, material, _ in object_library()}
        return np.array([randomization.MATERIAL_NAMES.index(authored[n]) for n in names], dtype=np.int32)

    def _occluder_shape_table(self) -> np.ndarray:
        shape_body = self.model.shape_body.numpy()
        bodies = self.scene.occluder_body.numpy()
        out = np.full(bodies.shape, -1, dtype=np.int32)
        for w in range(bodies.shape[0]):
            for k in range(bodies.shape[1]):
                out[w, k] = np.flatnonzero(shape_body == bodies[w, k])[0]
        return out
