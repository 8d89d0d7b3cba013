"""Grasp, place and assembly: reset poses, the gripper reflex, success predicates and the reward terms (Warp kernels).

Success:

* **grasp** — the object is held (gripper closed, its centre within 5 cm of the TCP, the fingers stalled on it)
  and has been lifted ``lift_height`` (0.2 m) above where it spawned. Pays ``grasp_success`` (+1.0).
* **place** — pays ``grasp_success`` once when the object is first held 5 cm up, then ``place_success`` (+0.5) when
  the object's centre is inside the container's walls, below its rim, slower than 5 cm/s, and released.
* **assembly** — the peg's bottom is inside its matching slot (within the clearance, laterally) and at least
  20 mm below the slot's rim. Pays ``assembly_success`` (+1.0; the method states no value).

Success does not end an episode: it is latched (``success`` stays 1 from the step it is first reached to the end of
the episode) and paid once, and every episode runs to its time limit (a time-out, not a termination; only the
watchdog terminates). Ending on success would make success a loss to the learner: the per-step terms (the
perception reward of eq. 3 and the shaping of a held, lifted object) are worth more over the rest of an episode
than the one-off payment, so a critic would learn to hold just short of it. The gripper reflex (used unless the policy
commands the gripper): close once the object's centre is within ``reflex_radius`` of the TCP; for place, open
again once the object is over the container's inside and within 4 cm above its floor; for assembly, once the peg
is 10 mm into its slot; and in every task, open again once it has closed on nothing — both fingers at their closed
limit, the 2F-85's "no object detected" — with the TCP more than ``reflex_radius`` from the object, so that a missed
grasp can be tried again instead of leaving the gripper shut for the rest of the episode.

Reward terms, in the order of ``REWARD_TERMS`` and logged by these names: ``task`` (the sparse payments),
``perception`` (ω1 R_perception of eq. 3, from the confidences the caller supplies), ``energy`` (−ω2 ‖τ/τ_max‖²),
and, when dense shaping is on, ``reach`` (a coarse and a fine term), ``grasped``, ``lift`` and ``goal`` (see
``RewardConfig``).
"""

from __future__ import annotations

import warp as wp

from ..sensors.frames import site_transform
from .config import TASKS
from .props_usd import BASE_SIZE, CONTAINER_INNER, CONTAINER_WALL, PEGS, SLOT_OFFSETS

REWARD_TERMS = ("task", "perception", "energy", "reach", "grasped", "lift", "goal")
TASK_IDS = {name: i for i, name in enumerate(TASKS)}
assert list(PEGS) == ["square", "round"], "the slot of variant 0 is the square one"
HOME_Q = (-0.27, -1.577, 1.381, -1.375, -1.571, -0.27)
"""Arm configuration at reset [rad]: the TCP 0.42 m above the bench centre (0.5, 0), the gripper pointing down and
closing along y, so that the wrist camera looks down on the spawn area."""
HOME_NOISE = wp.constant(0.05)
"""Uniform noise added to each arm joint at reset [rad]."""
HOLD_RADIUS = wp.constant(0.05)
"""Largest TCP–object distance at which a closed gripper counts as holding the object [m]."""
# Prop geometry, from the props' own definitions (see props_usd).
CONTAINER_HALF_INNER = wp.constant(CONTAINER_INNER[0] / 2)
CONTAINER_FLOOR = wp.constant(CONTAINER_WALL)
CONTAINER_RIM = wp.constant(CONTAINER_WALL + CONTAINER_INNER[2])
SLOT_TOP = wp.constant(BASE_SIZE[2])
SLOT_SQUARE_X = wp.constant(SLOT_OFFSETS["square"])
"""Slot centre of the square peg (variant 0) along the base's x axis [m]."""
SLOT_ROUND_X = wp.constant(SLOT_OFFSETS["round"])
"""Slot centre of the round peg (variant 1) along the base's x axis [m]."""
SLOT_TOLERANCE = wp.constant(0.004)
"""Lateral distance of the peg's axis from the slot's centre that still counts as inserted [m]."""


@wp.func
def _yaw_quat(yaw: float) -> wp.quat:
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)


@wp.func
def _goal_position(task: int, prop: wp.transform, variant: int) -> wp.vec3:
    if task == 1:
        return wp.transform_point(prop, wp.vec3(0.0, 0.0, 0.5 * (CONTAINER_FLOOR + CONTAINER_RIM)))
    x = wp.where(variant == 0, SLOT_SQUARE_X, SLOT_ROUND_X)
    return wp.transform_point(prop, wp.vec3(x, 0.0, SLOT_TOP))


@wp.kernel
def reset_worlds_kernel(
    # Model:
    task: int,
    home_q: wp.array[float],
    arm_q_start: wp.array[wp.int32],
    arm_qd_start: wp.array[wp.int32],
    finger_q: wp.array2d[wp.int32],
    finger_qd: wp.array2d[wp.int32],
    target_q_start: wp.array[wp.int32],
    target_qd_start: wp.array[wp.int32],
    prop_q_start: wp.array[wp.int32],
    prop_qd_start: wp.array[wp.int32],
    seed: int,
    # Data in:
    reset_mask: wp.array[wp.int32],
    episode: wp.array[wp.int32],
    object_pose: wp.array[wp.vec3],
    prop_pose: wp.array[wp.vec3],
    # Data out:
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    joint_target_q: wp.array[float],
    spawn_height: wp.array[float],
):
    world = wp.tid()
    if reset_mask[world] == 0:
        return
    state = wp.rand_init(seed + 1, world * 7919 + episode[world] * 104729)
    for i in range(6):
        joint_q[arm_q_start[world] + i] = home_q[i] + wp.randf(state, -HOME_NOISE, HOME_NOISE)
        joint_qd[arm_qd_start[world] + i] = 0.0
    for i in range(2):
        joint_q[finger_q[world, i]] = 0.0
        joint_qd[finger_qd[world, i]] = 0.0
        joint_target_q[finger_q[world, i]] = 0.0  # the coordinate layout of joint_q
    pose = object_pose[world]
    q = _yaw_quat(pose[2])
    start = target_q_start[world]
    joint_q[start + 0] = pose[0]
    joint_q[start + 1] = pose[1]
    joint_q[start + 2] = 0.0005  # the variant's frame is its bottom centre: resting on the bench top
    joint_q[start + 3] = q[0]
    joint_q[start + 4] = q[1]
    joint_q[start + 5] = q[2]
    joint_q[start + 6] = q[3]
    spawn_height[world] = 0.0005
    for i in range(6):
        joint_qd[target_qd_start[world] + i] = 0.0
    if prop_q_start[world] >= 0:
        p = prop_pose[world]
        pq = _yaw_quat(p[2])
        s = prop_q_start[world]
        joint_q[s + 0] = p[0]
        joint_q[s + 1] = p[1]
        joint_q[s + 2] = 0.0
        joint_q[s + 3] = pq[0]
        joint_q[s + 4] = pq[1]
        joint_q[s + 5] = pq[2]
        joint_q[s + 6] = pq[3]
        for i in range(6):
            joint_qd[prop_qd_start[world] + i] = 0.0


@wp.kernel
def evaluate_task_kernel(
    # Model:
    task: int,
    max_steps: int,
    lift_height: float,
    reflex_radius: float,
    use_reflex: int,
    rewards: wp.vec4,
    shaping: wp.vec4,
    perception_weights: wp.vec3,
    w_perception: float,
    w_energy: float,
    dense: int,
    reach: wp.vec3,  # the coarse length scale; the fine term's weight and length scale
    shape_body: wp.array[int],
    shape_transform: wp.array[wp.transform],
    body_com: wp.array[wp.vec3],
    tcp_shape: wp.array[wp.int32],
    target_body: wp.array[wp.int32],
    prop_body: wp.array[wp.int32],
    finger_q: wp.array2d[wp.int32],
    finger_limit: float,
    # Data in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    joint_q: wp.array[float],
    actions: wp.array2d[float],
    confidence: wp.array2d[float],
    variant: wp.array[wp.int32],
    spawn_height: wp.array[float],
    # Data in/out:
    episode_step: wp.array[wp.int32],
    gripper_closed: wp.array[wp.int32],
    milestone: wp.array[wp.int32],
    success: wp.array[wp.int32],
    # Data out:
    reward: wp.array[float],
    reward_terms: wp.array2d[float],
    terminated: wp.array[wp.int32],
    time_out: wp.array[wp.int32],
):
    world = wp.tid()
    tcp = site_transform(body_q, shape_body, shape_transform, tcp_shape[world])
    target = body_q[target_body[world]]
    # Distances are to the object's centre of mass; its frame is its bottom centre.
    target_pos = wp.transform_point(target, body_com[target_body[world]])
    tcp_pos = wp.transform_get_translation(tcp)
    d_tcp = wp.length(target_pos - tcp_pos)
    q_left = joint_q[finger_q[world, 0]]
    q_right = joint_q[finger_q[world, 1]]
    stalled = q_left < finger_limit - 0.002 and q_right < finger_limit - 0.002 and q_left > 0.002
    empty = q_left >= finger_limit - 0.002 and q_right >= finger_limit - 0.002  # closed on nothing
    held = gripper_closed[world] == 1 and d_tcp < HOLD_RADIUS and stalled
    lift = wp.transform_get_translation(target)[2] - spawn_height[world]
    speed = wp.length(wp.spatial_top(body_qd[target_body[world]]))

    # Success is latched for the episode (the flag of its first step starts clear) and paid once, on the step it
    # is first reached; the episode goes on to its time limit.
    succeeded = wp.where(episode_step[world] == 0, 0, success[world])
    r_task = float(0.0)
    reached = int(0)
    goal_dist = float(0.0)
    release = int(0)
    if task == 0:
        if held and lift >= lift_height:
            reached = 1
    else:
        prop = body_q[prop_body[world]]
        goal = _goal_position(task, prop, variant[world])
        goal_dist = wp.length(target_pos - goal)
        local = wp.transform_point(wp.transform_inverse(prop), target_pos)
        if task == 1:
            if milestone[world] == 0 and held and lift >= 0.05:
                milestone[world] = 1
                r_task = rewards[0]
            inside = wp.abs(local[0]) < CONTAINER_HALF_INNER - 0.01 and wp.abs(local[1]) < CONTAINER_HALF_INNER - 0.01
            if inside and local[2] < CONTAINER_FLOOR + 0.04:
                release = 1
            if inside and local[2] < CONTAINER_RIM and speed < 0.05 and gripper_closed[world] == 0:
                reached = 1
        else:
            local = wp.transform_point(wp.transform_inverse(prop), wp.transform_get_translation(target))
            # In the base's frame, the peg's bottom centre (its body frame) against the slot.
            slot_x = wp.where(variant[world] == 0, SLOT_SQUARE_X, SLOT_ROUND_X)
            lateral = wp.length(wp.vec2(local[0] - slot_x, local[1]))
            if lateral < SLOT_TOLERANCE and local[2] < SLOT_TOP - 0.01:
                release = 1
            if lateral < SLOT_TOLERANCE and local[2] < SLOT_TOP - 0.02:
                reached = 1
    if reached == 1 and succeeded == 0:
        r_task = r_task + rewards[task]  # grasp, place, assembly in task order
        succeeded = 1

    # The gripper command for the next step: the reflex, or the policy's tenth action.
    if use_reflex == 1:
        if gripper_closed[world] == 0 and d_tcp < reflex_radius and release == 0:
            gripper_closed[world] = 1
        elif release == 1 or (gripper_closed[world] == 1 and empty and d_tcp > reflex_radius):
            gripper_closed[world] = 0
    else:
        gripper_closed[world] = wp.where(actions[world, 9] > 0.0, 1, 0)

    r_perception = w_perception * (
        perception_weights[0] * confidence[world, 0]
        + perception_weights[1] * confidence[world, 1]
        + perception_weights[2] * confidence[world, 2]
    )
    energy = float(0.0)
    for i in range(6):
        a = wp.clamp(actions[world, i], -1.0, 1.0)
        energy += a * a
    r_energy = -w_energy * energy
    r_reach = float(0.0)
    r_grasped = float(0.0)
    r_lift = float(0.0)
    r_goal = float(0.0)
    if dense == 1:
        r_reach = shaping[0] * (1.0 - wp.tanh(d_tcp / reach[0])) + reach[1] * (1.0 - wp.tanh(d_tcp / reach[2]))
        if held:
            r_grasped = shaping[1]
            r_lift = shaping[2] * wp.clamp(lift / lift_height, 0.0, 1.0)
            if task != 0:
                r_goal = shaping[3] * (1.0 - wp.tanh(10.0 * goal_dist))
    reward_terms[world, 0] = r_task
    reward_terms[world, 1] = r_perception
    reward_terms[world, 2] = r_energy
    reward_terms[world, 3] = r_reach
    reward_terms[world, 4] = r_grasped
    reward_terms[world, 5] = r_lift
    reward_terms[world, 6] = r_goal
    reward[world] = r_task + r_perception + r_energy + r_reach + r_grasped + r_lift + r_goal

    step = episode_step[world] + 1
    episode_step[world] = step
    success[world] = succeeded
    terminated[world] = 0
    time_out[world] = wp.where(step >= max_steps, 1, 0)
