"""What every task shares: the registry, the reset of a world, the gripper's state, the reward terms, the gripper.

A task is one class registered by name (``@register_task("grasp")``) that says which stages its worlds load (the
target's variants, a prop) and supplies an evaluation kernel. That kernel reads the step's physics through
``grip_state``, decides the task's own success (and for the reflex, when to release), and hands both to
``finish_evaluation``, which latches and pays the success, moves the gripper command, and writes the reward terms and
the time-out — the same for every task.

Success does not end an episode: it is latched (``success`` stays 1 from the step it is first reached to the end of
the episode) and paid once, and the episode runs on to its time limit (a time-out). Ending on success would make
success a loss to the learner: the per-step terms (the perception reward of eq. 3 and the shaping of a held, lifted
object) are worth more over the rest of an episode than the one-off payment, so a critic would learn to hold just
short of it. An episode whose target has left the bench ends as a failure (a termination: nothing can be reached
from the floor).

The policy commands the gripper (the action's tenth entry). The true reflex, a diagnostic (``EnvConfig.gripper``):
close once the object's true centre is within ``reflex_radius`` of the TCP; open again when the task says release, and
in every task once it has closed on nothing — both fingers at their closed limit, the 2F-85's "no object detected" —
with the TCP more than ``reflex_radius`` from the object, so that a missed grasp can be tried again.

Reward terms, in the order of ``REWARD_TERMS`` and logged by these names: ``task`` (the sparse payments),
``perception`` (ω1 R_perception of eq. 3, from the confidences the caller supplies), ``energy`` (−ω2 ‖τ/τ_max‖²),
and, in the ``shaped`` reward arm, ``reach`` (a coarse and a fine term), ``grasped``, ``lift`` and ``goal``, in the
``aligned`` arm those and ``align`` (the fingers turned to the target's narrow side near it; see ``RewardConfig``).
The turn itself, ``narrow_turn``, is also an observation that only the simulator has (``Task.observe`` writes it, the
env's ``alignment`` group), for the learner's privileged inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
import warp as wp

from ...sensors.frames import site_transform
from ...sensors.streams import RandomStreams, stream_seed, stream_world
from ..actuation import FINGER_LIMIT, GAINS, TORQUES
from ..config import REWARD_ARMS, EnvConfig
from ..scene import Scene

REWARD_TERMS = ("task", "perception", "energy", "reach", "grasped", "lift", "goal", "align")
"""The reward's terms, in the columns of ``reward_terms``."""
HOME_Q = (-0.27, -1.577, 1.381, -1.375, -1.571, -0.27)
"""Arm configuration at reset [rad]: the TCP 0.42 m above the bench centre (0.5, 0), the gripper pointing down and
closing along y, so that the wrist camera looks down on the spawn area."""
HOME_NOISE = wp.constant(0.05)
"""Uniform noise added to each arm joint at reset [rad]."""
HOLD_RADIUS = wp.constant(0.05)
"""Largest TCP–object distance at which a closed gripper counts as holding the object [m]."""
SPAWN_HEIGHT = wp.constant(0.0005)
"""Height of a spawned target's frame (its bottom centre) above the bench top [m]."""
FINGER_MARGIN = wp.constant(0.002)
"""Travel from a finger's limit within which it counts as at the limit [m]."""
OFF_BENCH_HEIGHT = wp.constant(-0.05)
"""Height of the target's frame (its bottom centre) below the bench top at which it has left the bench [m]."""
GRIPPER_ACTION = TORQUES + GAINS
"""Column of the gripper command in an action that has one (> 0 closes)."""


@wp.struct
class TaskModel:
    """What a task's kernels read of the worlds and the env's configuration."""

    shape_body: wp.array[int]
    shape_transform: wp.array[wp.transform]
    body_com: wp.array[wp.vec3]
    tcp_shape: wp.array[wp.int32]
    target_body: wp.array[wp.int32]
    prop_body: wp.array[wp.int32]
    finger_q: wp.array2d[wp.int32]
    finger_limit: float
    max_steps: int
    lift_height: float
    reflex_radius: float
    use_reflex: int


@wp.struct
class RewardWeights:
    """The weights of eq. 3 and of the shaping (``RewardConfig``), and this task's success payment."""

    success: float
    grasp_success: float
    w_perception: float
    perception: wp.vec3
    w_energy: float
    arm: wp.array[wp.int32]
    """Each world's reward arm, its place in ``config.REWARD_ARMS``: 0 ``paper``, 1 ``shaped`` (the staged shaping on),
    2 ``aligned`` (the staging and the align term)."""
    w_reach: float
    reach_distance: float
    w_reach_fine: float
    reach_distance_fine: float
    w_grasped: float
    w_lift: float
    w_goal: float
    w_align: float
    align_direction: wp.array[wp.vec3]
    """Each target variant's narrowest horizontal direction in its body frame (``target_geometry.narrow_sides``)."""
    align_fold: wp.array[wp.int32]
    """Each variant's fold k of the alignment (0: any yaw holds it)."""


@wp.struct
class TaskState:
    """Per-world state of the current episode, each ``(world_count,)``."""

    episode_step: wp.array[wp.int32]
    gripper_closed: wp.array[wp.int32]
    milestone: wp.array[wp.int32]
    success: wp.array[wp.int32]
    restarted: wp.array[wp.int32]
    spawn_height: wp.array[float]
    close_turn: wp.array[float]
    """The fingers' turn from the target's narrow side [deg], |Δ| of ``narrow_turn`` (0 to 90 for fold 2, to 45 for
    fold 4), at the episode's first step that commands the gripper shut with the TCP within ``HOLD_RADIUS`` of the
    target; -1 before it and for a target that any yaw holds. Cleared as ``success`` is."""


@wp.struct
class StepData:
    """The step's physics and inputs as a task's evaluation reads them."""

    body_q: wp.array[wp.transform]
    body_qd: wp.array[wp.spatial_vector]
    joint_q: wp.array[float]
    actions: wp.array2d[float]
    confidence: wp.array2d[float]
    variant: wp.array[wp.int32]


@wp.struct
class TaskOutput:
    """What an evaluation writes, each ``(world_count,)`` but ``reward_terms`` ``(world_count, len(REWARD_TERMS))``."""

    reward: wp.array[float]
    reward_terms: wp.array2d[float]
    terminated: wp.array[wp.int32]
    time_out: wp.array[wp.int32]


@wp.struct
class Grip:
    """The gripper and the target at the end of a step, for one world."""

    target_pos: wp.vec3
    """The target's centre of mass in the world frame [m] (its body frame is its bottom centre)."""
    d_tcp: float
    """TCP–centre-of-mass distance [m]."""
    held: int
    """The gripper is closed, both fingers stalled short of their limit, the object within ``HOLD_RADIUS``."""
    empty: int
    """Both fingers at their closed limit: closed on nothing."""
    lift: float
    """Height of the target's frame above where it spawned [m]."""
    speed: float
    """The target's linear speed [m/s]."""
    closing: wp.vec3
    """The TCP's closing axis (its x axis) in the world frame."""
    target_rot: wp.quat
    """The target's orientation in the world frame."""


@wp.func
def yaw_quat(yaw: float) -> wp.quat:
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)


@wp.func
def closing_axis(tcp: wp.transform) -> wp.vec3:
    """The fingers' closing axis in the world frame: the TCP's x axis (the one ``scripted.solve_ik`` turns)."""
    return wp.quat_rotate(wp.transform_get_rotation(tcp), wp.vec3(1.0, 0.0, 0.0))


@wp.func
def grip_state(m: TaskModel, data: StepData, s: TaskState, world: int) -> Grip:
    g = Grip()
    tcp = site_transform(data.body_q, m.shape_body, m.shape_transform, m.tcp_shape[world])
    target = data.body_q[m.target_body[world]]
    g.target_pos = wp.transform_point(target, m.body_com[m.target_body[world]])
    g.d_tcp = wp.length(g.target_pos - wp.transform_get_translation(tcp))
    q_left = data.joint_q[m.finger_q[world, 0]]
    q_right = data.joint_q[m.finger_q[world, 1]]
    shut = m.finger_limit - FINGER_MARGIN
    stalled = q_left < shut and q_right < shut and q_left > FINGER_MARGIN
    g.empty = wp.where(q_left >= shut and q_right >= shut, 1, 0)
    g.held = wp.where(s.gripper_closed[world] == 1 and g.d_tcp < HOLD_RADIUS and stalled, 1, 0)
    g.lift = wp.transform_get_translation(target)[2] - s.spawn_height[world]
    g.speed = wp.length(wp.spatial_top(data.body_qd[m.target_body[world]]))
    g.closing = closing_axis(tcp)
    g.target_rot = wp.transform_get_rotation(target)
    return g


@wp.func
def narrow_turn(closing: wp.vec3, narrow: wp.vec3, fold: int) -> wp.vec2:
    """``(cos kΔ, sin kΔ)`` of the signed angle Δ in the bench plane from the closing axis to the narrow direction (both
    in the world frame, Δ counter-clockwise seen from above), k = ``fold`` (2 or 4); ``(1, 0)`` for fold 0 (any yaw
    holds the target); ``(0, 0)`` where either has no horizontal extent."""
    if fold == 0:
        return wp.vec2(1.0, 0.0)
    a = wp.vec2(closing[0], closing[1])
    b = wp.vec2(narrow[0], narrow[1])
    if wp.length(a) * wp.length(b) < 1.0e-6:
        return wp.vec2(0.0, 0.0)
    k_delta = float(fold) * wp.atan2(a[0] * b[1] - a[1] * b[0], wp.dot(a, b))
    return wp.vec2(wp.cos(k_delta), wp.sin(k_delta))


@wp.func
def alignment(closing: wp.vec3, narrow: wp.vec3, fold: int) -> float:
    """``(1 + cos kΔ) / 2`` of ``narrow_turn``'s angle: 1 for fold 0, 0 where either has no horizontal extent."""
    turn = narrow_turn(closing, narrow, fold)
    return wp.where(wp.length_sq(turn) > 0.0, 0.5 * (1.0 + turn[0]), 0.0)


@wp.kernel
def observe_alignment_kernel(
    m: TaskModel,
    w: RewardWeights,
    body_q: wp.array[wp.transform],
    variant: wp.array[wp.int32],
    alignment_out: wp.array2d[float],
):
    """The ``alignment`` group: ``narrow_turn`` of the fingers' closing axis and the target's narrow side."""
    world = wp.tid()
    closing = closing_axis(site_transform(body_q, m.shape_body, m.shape_transform, m.tcp_shape[world]))
    v = variant[world]
    target_rot = wp.transform_get_rotation(body_q[m.target_body[world]])
    turn = narrow_turn(closing, wp.quat_rotate(target_rot, w.align_direction[v]), w.align_fold[v])
    alignment_out[world, 0] = turn[0]
    alignment_out[world, 1] = turn[1]


@wp.func
def finish_evaluation(
    m: TaskModel,
    w: RewardWeights,
    data: StepData,
    s: TaskState,
    out: TaskOutput,
    world: int,
    g: Grip,
    r_task: float,
    reached: int,
    goal_dist: float,
    release: int,
):
    """Latch and pay the success, set the next gripper command, write the reward terms, count the step.

    ``r_task`` is what the task has paid so far this step (a stage), ``reached`` whether its success holds now,
    ``goal_dist`` the object–goal distance [m] for the goal term (-1: the task has no goal), ``release`` whether
    the reflex opens the gripper now.
    """
    # Success is latched for the episode (the flag starts clear at the episode's first evaluation, wherever its step
    # counter starts: rsl_rl's random episode starts move it off 0) and paid once, on the step it is first reached;
    # the episode goes on to its time limit. The flag is cleared here, not at the reset, because the step that ends
    # an episode reports its success after the reset that follows it.
    succeeded = wp.where(s.restarted[world] == 1, 0, s.success[world])
    close_turn = wp.where(s.restarted[world] == 1, -1.0, s.close_turn[world])
    s.restarted[world] = 0
    paid = r_task
    if reached == 1 and succeeded == 0:
        paid = paid + w.success
        succeeded = 1

    if m.use_reflex == 1:
        if s.gripper_closed[world] == 0 and g.d_tcp < m.reflex_radius and release == 0:
            s.gripper_closed[world] = 1
        elif release == 1 or (s.gripper_closed[world] == 1 and g.empty == 1 and g.d_tcp > m.reflex_radius):
            s.gripper_closed[world] = 0
    else:
        s.gripper_closed[world] = wp.where(data.actions[world, wp.static(GRIPPER_ACTION)] > 0.0, 1, 0)
    v = data.variant[world]
    fold = w.align_fold[v]
    narrow = wp.quat_rotate(g.target_rot, w.align_direction[v])
    if close_turn < 0.0 and fold > 0 and s.gripper_closed[world] == 1 and g.d_tcp < HOLD_RADIUS:
        turn = narrow_turn(g.closing, narrow, fold)
        close_turn = wp.abs(wp.atan2(turn[1], turn[0])) * (180.0 / wp.pi) / float(fold)
    s.close_turn[world] = close_turn

    c = data.confidence
    r_perception = w.w_perception * (
        w.perception[0] * c[world, 0] + w.perception[1] * c[world, 1] + w.perception[2] * c[world, 2]
    )
    energy = float(0.0)
    for i in range(wp.static(TORQUES)):
        a = wp.clamp(data.actions[world, i], -1.0, 1.0)
        energy += a * a
    r_energy = -w.w_energy * energy
    r_reach = float(0.0)
    r_grasped = float(0.0)
    r_lift = float(0.0)
    r_goal = float(0.0)
    r_align = float(0.0)
    if w.arm[world] >= 1:
        near = 1.0 - wp.tanh(g.d_tcp / w.reach_distance_fine)
        r_reach = w.w_reach * (1.0 - wp.tanh(g.d_tcp / w.reach_distance)) + w.w_reach_fine * near
        if w.arm[world] == 2:
            r_align = w.w_align * near * alignment(g.closing, narrow, fold)
        if g.held == 1:
            r_grasped = w.w_grasped
            r_lift = w.w_lift * wp.clamp(g.lift / m.lift_height, 0.0, 1.0)
            if goal_dist >= 0.0:
                r_goal = w.w_goal * (1.0 - wp.tanh(10.0 * goal_dist))
    out.reward_terms[world, 0] = paid
    out.reward_terms[world, 1] = r_perception
    out.reward_terms[world, 2] = r_energy
    out.reward_terms[world, 3] = r_reach
    out.reward_terms[world, 4] = r_grasped
    out.reward_terms[world, 5] = r_lift
    out.reward_terms[world, 6] = r_goal
    out.reward_terms[world, 7] = r_align
    out.reward[world] = paid + r_perception + r_energy + r_reach + r_grasped + r_lift + r_goal + r_align

    step = s.episode_step[world] + 1
    s.episode_step[world] = step
    s.success[world] = succeeded
    off_bench = wp.transform_get_translation(data.body_q[m.target_body[world]])[2] < OFF_BENCH_HEIGHT
    out.terminated[world] = wp.where(off_bench, 1, 0)
    out.time_out[world] = wp.where(step >= m.max_steps, 1, 0)


@wp.kernel
def reset_worlds_kernel(
    # Model:
    home_q: wp.array[float],
    arm_q_start: wp.array[wp.int32],
    arm_qd_start: wp.array[wp.int32],
    finger_q: wp.array2d[wp.int32],
    finger_qd: wp.array2d[wp.int32],
    target_q_start: wp.array[wp.int32],
    target_qd_start: wp.array[wp.int32],
    prop_q_start: wp.array[wp.int32],
    prop_qd_start: wp.array[wp.int32],
    streams: RandomStreams,
    # Data in:
    reset_mask: wp.array[wp.int32],
    episode: wp.array[wp.int32],
    object_pose: wp.array[wp.vec3],
    prop_pose: wp.array[wp.vec3],
    # Data out:
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    joint_target_q: wp.array[float],
    s: TaskState,
):
    """The arm at home (with noise), the fingers open, the target and the prop at their drawn poses, all at rest."""
    world = wp.tid()
    if reset_mask[world] == 0:
        return
    s.gripper_closed[world] = 0
    s.milestone[world] = 0
    s.restarted[world] = 1
    state = wp.rand_init(stream_seed(streams, world) + 1, stream_world(streams, world) * 7919 + episode[world] * 104729)
    for i in range(6):
        joint_q[arm_q_start[world] + i] = home_q[i] + wp.randf(state, -HOME_NOISE, HOME_NOISE)
        joint_qd[arm_qd_start[world] + i] = 0.0
    for i in range(2):
        joint_q[finger_q[world, i]] = 0.0
        joint_qd[finger_qd[world, i]] = 0.0
        joint_target_q[finger_q[world, i]] = 0.0  # the coordinate layout of joint_q
    pose = object_pose[world]
    q = yaw_quat(pose[2])
    start = target_q_start[world]
    joint_q[start + 0] = pose[0]
    joint_q[start + 1] = pose[1]
    joint_q[start + 2] = SPAWN_HEIGHT  # the variant's frame is its bottom centre: resting on the bench top
    for i in range(4):
        joint_q[start + 3 + i] = q[i]
    s.spawn_height[world] = SPAWN_HEIGHT
    for i in range(6):
        joint_qd[target_qd_start[world] + i] = 0.0
    if prop_q_start[world] >= 0:
        p = prop_pose[world]
        pq = yaw_quat(p[2])
        ps = prop_q_start[world]
        joint_q[ps + 0] = p[0]
        joint_q[ps + 1] = p[1]
        joint_q[ps + 2] = 0.0
        for i in range(4):
            joint_q[ps + 3 + i] = pq[i]
        for i in range(6):
            joint_qd[prop_qd_start[world] + i] = 0.0


class Task:
    """One task: what its worlds hold, how an episode starts, and how a step is judged and rewarded.

    A subclass sets ``target_stage`` (and ``prop_stage``), ``evaluate_kernel`` (a kernel of the signature
    ``(TaskModel, RewardWeights, StepData, TaskState, TaskOutput)`` over the worlds) and ``success_reward``.

    Args:
        config: The env's configuration.
        scene: The worlds, built from this task's stages.
        episode_step: Control steps into each world's episode (the env's; the evaluation counts them).
        terminated: Where the evaluation marks terminal states.
        time_out: Where the evaluation marks time-outs.
        streams: The worlds' random streams (``arm_warp.sensors.streams``), whence the start poses' noise.
    """

    name: ClassVar[str]
    """The name the task is registered and chosen by."""
    target_stage: ClassVar[tuple[str, str]] = ("objects.usda", "/objects")
    """The stage and root prim whose children are the target's variants (one per object)."""
    prop_stage: ClassVar[str | None] = None
    """The stage of the task's kinematic prop (a container, a slotted base), or None."""
    evaluate_kernel: ClassVar[wp.Kernel]

    def __init__(
        self,
        config: EnvConfig,
        scene: Scene,
        *,
        episode_step: wp.array,
        terminated: wp.array,
        time_out: wp.array,
        streams: RandomStreams,
        reward_arms: Sequence[str] | None = None,
    ):
        self.config = config
        self.scene = scene
        self.streams = streams
        n, dev = scene.world_count, scene.model.device
        self.world_count, self.device = n, dev
        self.state = TaskState()
        """The episode's gripper command (1 closed), stage reached, latched success (and whether it awaits the
        episode's first evaluation to clear) and the target's spawn height."""
        self.state.episode_step = episode_step
        self.state.gripper_closed = wp.zeros(n, dtype=wp.int32, device=dev)
        self.state.milestone = wp.zeros(n, dtype=wp.int32, device=dev)
        self.state.success = wp.zeros(n, dtype=wp.int32, device=dev)
        self.state.restarted = wp.ones(n, dtype=wp.int32, device=dev)
        self.state.spawn_height = wp.zeros(n, dtype=float, device=dev)
        self.state.close_turn = wp.full(n, -1.0, dtype=float, device=dev)
        self.reward = wp.zeros(n, dtype=float, device=dev)
        """The step's reward, the sum of the terms."""
        self.reward_terms = wp.zeros((n, len(REWARD_TERMS)), dtype=float, device=dev)
        """The step's reward by term, columns in the order of ``REWARD_TERMS``."""
        self.alignment = wp.zeros((n, 2), dtype=float, device=dev)
        """``narrow_turn`` of the fingers and the target's narrow side, ``(cos kΔ, sin kΔ)`` (``observe``)."""
        self.output = TaskOutput()
        self.output.reward, self.output.reward_terms = self.reward, self.reward_terms
        self.output.terminated, self.output.time_out = terminated, time_out
        model = scene.model
        self.model = TaskModel()
        for name in ("shape_body", "shape_transform", "body_com"):
            setattr(self.model, name, getattr(model, name))
        self.model.tcp_shape = scene.site_shape["tcp"]
        self.model.target_body = scene.target_body
        self.model.prop_body = scene.prop_body
        self.model.finger_q = scene.finger_q
        self.model.finger_limit = float(FINGER_LIMIT)
        self.model.max_steps = config.max_episode_steps
        self.model.lift_height = config.lift_height
        self.model.reflex_radius = config.reflex_radius
        self.model.use_reflex = 1 if config.gripper == "true_reflex" else 0
        r = config.reward
        self.weights = RewardWeights()
        self.weights.success = self.success_reward(config)
        self.weights.grasp_success = r.grasp_success
        self.weights.w_perception = r.w_perception
        self.weights.perception = wp.vec3(*r.perception_weights)
        self.weights.w_energy = r.w_energy
        arms = (r.arm,) if reward_arms is None else tuple(reward_arms)  # (``ArmEnv`` checks them against its blocks)
        self.reward_arms = arms
        """The reward arm of each block of ``world_count / len(reward_arms)`` consecutive worlds."""
        per_block = n // len(arms)
        arm_index = [REWARD_ARMS.index(arm) for arm in arms for _ in range(per_block)]
        self.weights.arm = wp.array(arm_index, dtype=wp.int32, device=dev)
        for name in (
            "w_reach",
            "reach_distance",
            "w_reach_fine",
            "reach_distance_fine",
            "w_grasped",
            "w_lift",
            "w_goal",
            "w_align",
        ):
            setattr(self.weights, name, getattr(r, name))
        angle, fold = self.narrow_sides()
        direction = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
        self.weights.align_direction = wp.array(direction, dtype=wp.vec3, device=dev)
        self.weights.align_fold = wp.array(fold.astype(np.int32), dtype=wp.int32, device=dev)
        self._home_q = wp.array(HOME_Q, dtype=float, device=dev)

    def narrow_sides(self) -> tuple[np.ndarray, np.ndarray]:
        """Each target variant's narrow direction and fold (``target_geometry.narrow_sides``), in the scene's order."""
        from ..target_geometry import narrow_sides, variant_points  # (target_geometry reads this module's margin)

        return narrow_sides(variant_points(*self.target_stage, self.scene.variant_names))

    @staticmethod
    def success_reward(config: EnvConfig) -> float:
        """What success pays (R_task of eq. 3)."""
        raise NotImplementedError

    def reset(self, state, control, done: wp.array, episode: wp.array, disturbances) -> None:
        """Start the episodes of the worlds where ``done`` is 1: joint coordinates in ``state``, finger targets in
        ``control``, the task's state cleared."""
        sc, d = self.scene, disturbances
        wp.launch(
            reset_worlds_kernel,
            dim=self.world_count,
            inputs=[
                self._home_q,
                sc.arm_q_start,
                sc.arm_qd_start,
                sc.finger_q,
                sc.finger_qd,
                sc.target_q_start,
                sc.target_qd_start,
                sc.prop_q_start,
                sc.prop_qd_start,
                self.streams,
                done,
                episode,
                d.object_pose,
                d.prop_pose,
            ],
            outputs=[state.joint_q, state.joint_qd, control.joint_target_q, self.state],
            device=self.device,
        )

    def void(self, mask: wp.array) -> None:
        """Pay nothing for the step in the worlds where ``mask`` is 1."""
        wp.launch(
            void_rewards_kernel,
            dim=self.world_count,
            inputs=[mask, self.reward, self.reward_terms],
            device=self.device,
        )

    def observe(self, state, variant: wp.array) -> None:
        """Write ``alignment`` for the poses of ``state`` and the targets ``variant``."""
        wp.launch(
            observe_alignment_kernel,
            dim=self.world_count,
            inputs=[self.model, self.weights, state.body_q, variant],
            outputs=[self.alignment],
            device=self.device,
        )

    def evaluate(self, state, actions: wp.array, confidence: wp.array, variant: wp.array) -> None:
        """Judge and reward the step that ended in ``state``; set the gripper command of the next one."""
        data = StepData()
        data.body_q, data.body_qd, data.joint_q = state.body_q, state.body_qd, state.joint_q
        data.actions, data.confidence, data.variant = actions, confidence, variant
        wp.launch(
            type(self).evaluate_kernel,
            dim=self.world_count,
            inputs=[self.model, self.weights, data, self.state],
            outputs=[self.output],
            device=self.device,
        )


@wp.kernel
def void_rewards_kernel(mask: wp.array[wp.int32], reward: wp.array[float], reward_terms: wp.array2d[float]):
    """No reward in the worlds where ``mask`` is 1 (a step the watchdog cut short)."""
    world = wp.tid()
    if mask[world] == 1:
        reward[world] = 0.0
        for i in range(reward_terms.shape[1]):
            reward_terms[world, i] = 0.0


REGISTRY: dict[str, type[Task]] = {}
"""The tasks by name, in the order they were registered."""


def register_task(name: str):
    """Class decorator: register a ``Task`` subclass under ``name``."""

    def register(cls: type[Task]) -> type[Task]:
        if name in REGISTRY:
            raise ValueError(f"a task named {name!r} is registered already")
        cls.name = name
        REGISTRY[name] = cls
        return cls

    return register
