"""Scripted, perception-free controllers of the grasp, place and assembly tasks: how much of each task this gripper
and object set allow, and the demonstrations the learners start from.

UR's DH model of the UR5e and a least-squares IK give joint goals along straight TCP waypoints — 15 cm above the
grasp point, down to it, still while the gripper closes (the controller commands it shut once the TCP is within
``CLOSE_RADIUS`` of the grasp point, at the latest there, or the env's true reflex does), then up by 0.3 m — tracked
by a joint PD on the planned joint angles and speeds, plus the back-EMF the motors lose at the planned speed
(``actuation``), whose torques, over the UR5e's limits, are the action; without the speed terms the TCP lags the plan
by ~3 cm at the grasp point when the fingers close. The grasp point is at the height of the object's centre of mass
(the TCP no lower than 22 mm, to keep the pads off the bench, nor than 42 mm below the object's top, to keep the
gripper's base off it), above it across the closing direction and midway between the object's faces along it. The
controller reads the true object pose and shape (an oracle: the ceiling of what a learner can reach, not a policy), so
what it fails is the physics of the grasp, not perception. Two ways of turning the wrist: ``aligned`` closes the
fingers across the object's narrowest horizontal width at its pose (``target_geometry``: a box's faces, a lying
cylinder's axis, a polyhedron's narrowest extent), of equally narrow directions the one nearest the home yaw; ``home``
keeps the wrist at its home yaw, what a policy gets that never learns to turn it.

    controller = ScriptedGrasp(env)          # plans from the env's current episode, every world at once
    while not controller.finished:
        env.step(controller.act())

``ScriptedTransfer`` carries on from the grasp to the place's container or the assembly's slot (``scripted`` picks the
controller of the env's task).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp
from scipy.spatial.transform import Rotation

from .actuation import GAINS, TORQUES
from .observations import PROPRIO
from .prop_spec import BASE_SIZE, CONTAINER_WALL, SLOT_OFFSETS
from .target_geometry import CLOSING_ANGLES, WIDTH_TOLERANCE, closing_widths, variant_points
from .tasks import HOME_Q

UR5E_DH = {
    "d": (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    "a": (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    "alpha": (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
}
"""UR's published DH parameters of the UR5e [m, rad]."""
TCP_OFFSET = 0.0139 + 0.1303
"""The TCP site above the tool flange along the tool's z axis: the coupling and the 2F-85 to the pads' centre [m]."""
KP = np.array([400.0, 400.0, 400.0, 60.0, 60.0, 60.0])
"""Joint PD stiffness [N·m/rad]."""
KD = np.array([60.0, 60.0, 60.0, 6.0, 6.0, 6.0])
"""Joint PD damping [N·m·s/rad]."""
SEGMENTS = ((0.15, 1.0), (0.0, 0.8), (0.0, 0.5), (0.3, 1.6))
"""The waypoints as (height above the grasp point [m], time to get there and stay [s]): the same motion at any control
rate (``segment_steps``)."""
CLOSE_SEGMENT = 2
"""The segment from which the controller commands the gripper shut at the latest (the still one at the grasp point)."""
CLOSE_RADIUS = 0.01
"""From the descent on, the controller commands the gripper shut as soon as the TCP is this close to the grasp point
[m]: a state a policy sees, where the plan's clock is not (a policy cloned from a timed close, which holds still at the
grasp point with the gripper open for a few steps and then shuts it, never shuts it: ``scripts/analysis/
clone_ceiling.py``)."""
MIN_GRASP_HEIGHT = 0.022
"""Lowest TCP height of the grasp [m]: the pads stay off the bench."""
PALM_CLEARANCE = 0.042
"""Most the object's top may stand above the TCP at the grasp [m]: the gripper base's underside, between the open
pads, is 40.3 mm above the TCP, and pressing on a tall object's top tips it over."""


TRANSFER_SEGMENTS = ((0.15, 1.0), (0.0, 0.8), (0.0, 0.5), (0.15, 0.8), (0.12, 1.8), (0.0, 1.0), (0.0, 0.5), (0.1, 0.6))
"""The place and assembly plan (``ScriptedTransfer``), as ``SEGMENTS``: the grasp's approach, descent and close, a lift
of 0.15 m, then — the heights now above the drop point — the carry to 0.12 m over it (slow: a held peg slips in the
fingers under a faster one), the descent to it, the release (the gripper commanded open, still) and a retreat 0.1 m
up. 7 s in all."""
CARRY_SEGMENT = 4
"""The segment of ``TRANSFER_SEGMENTS`` that starts the carry, where the drop point is planned from the held object."""
RELEASE_SEGMENT = 6
"""The segment of ``TRANSFER_SEGMENTS`` from which the gripper is commanded open."""
STEER_GAIN = 0.3
"""Share of the held point's lateral error that moves the descent's path at each control step [-]."""
STEER_ABOVE = 0.03
"""The descent steers while the held point is more than this above its goal [m]: above the slot's rim (the goal is
``INSERT_DEPTH`` below it), above the container's floor."""
PLACE_CLEARANCE = 0.015
"""Place: the held object's lowest point above the container's floor at the drop point [m]."""
INSERT_DEPTH = 0.025
"""Assembly: the peg's bottom below the slot's rim at the drop point [m] (the slot is 40 mm deep; the env's reflex
releases the peg 10 mm in, and it drops to the floor)."""


def segment_steps(control_dt: float, segments=SEGMENTS) -> tuple[int, ...]:
    """Control steps of each of ``segments`` at a policy step of ``control_dt`` [s] (at least one each)."""
    return tuple(max(1, round(duration / control_dt)) for _, duration in segments)


def tool_poses(q: np.ndarray) -> np.ndarray:
    """The tool flange's 4×4 poses in the bench frame (UR's base frame turned by π about z) at joint angles ``q``,
    shape ``(N, 6)`` → ``(N, 4, 4)``."""
    q = np.asarray(q, dtype=float)
    out = np.broadcast_to(np.diag([-1.0, -1.0, 1.0, 1.0]), (len(q), 4, 4))
    for i in range(6):
        ct, st = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = math.cos(UR5E_DH["alpha"][i]), math.sin(UR5E_DH["alpha"][i])
        a, d = UR5E_DH["a"][i], UR5E_DH["d"][i]
        link = np.zeros((len(q), 4, 4))
        link[:, 0] = np.stack([ct, -st * ca, st * sa, a * ct], axis=1)
        link[:, 1] = np.stack([st, ct * ca, -ct * sa, a * st], axis=1)
        link[:, 2, 1:] = (sa, ca, d)
        link[:, 3, 3] = 1.0
        out = out @ link
    return out


def tool_pose(q: np.ndarray) -> np.ndarray:
    """The tool flange's 4×4 pose in the bench frame at joint angles ``q`` (one arm's ``tool_poses``)."""
    return tool_poses(np.asarray(q, dtype=float)[None])[0]


def tcp_positions(q: np.ndarray) -> np.ndarray:
    """The TCPs' positions in the bench frame [m] at joint angles ``q``, ``(N, 6)`` → ``(N, 3)``."""
    t = tool_poses(q)
    return t[:, :3, 3] + TCP_OFFSET * t[:, :3, 2]


def tcp_position(q: np.ndarray) -> np.ndarray:
    """The TCP's position in the bench frame [m] at joint angles ``q``."""
    return tcp_positions(np.asarray(q, dtype=float)[None])[0]


def _ik_residuals(q: np.ndarray, position: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """What keeps each arm off its IK goal (``solve_ik``): the TCP's offset [m], and 0.3 × the tool's z axis off
    straight down and its x axis off the closing direction, ``(N, 9)``."""
    t = tool_poses(q)
    tcp = t[:, :3, 3] + TCP_OFFSET * t[:, :3, 2]
    down = t[:, :3, 2] - np.array([0.0, 0.0, -1.0])
    return np.concatenate([tcp - position, 0.3 * down, 0.3 * (t[:, :3, 0] - closing)], axis=1)


def solve_ik(position: np.ndarray, yaw: np.ndarray | float, q0: np.ndarray, *, iterations: int = 50) -> np.ndarray:
    """Joint angles near ``q0`` putting the TCP at ``position``, the gripper pointing down and closing along ``yaw``:
    the least-squares root of ``_ik_residuals`` by Levenberg–Marquardt from ``q0`` (a numerical Jacobian), every arm
    at once. Each arm iterates until its own step is below 1e-10 rad, so that its answer does not depend on the
    other arms solved with it (a population's worlds move as each run's alone).

    Args:
        position: ``(N, 3)`` or ``(3,)`` [m]. yaw: ``(N,)`` or a number [rad]. q0: ``(N, 6)`` or ``(6,)`` [rad].

    Returns:
        The shape of ``q0``.
    """
    single = np.ndim(q0) == 1
    q = np.atleast_2d(np.asarray(q0, dtype=float)).copy()
    position = np.broadcast_to(np.asarray(position, dtype=float), (len(q), 3))
    yaw = np.broadcast_to(np.asarray(yaw, dtype=float), (len(q),))
    closing = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    r = _ik_residuals(q, position, closing)
    cost = (r * r).sum(axis=1)
    damping = np.full(len(q), 1e-6)
    step, eye = 1e-7, np.eye(6)
    active = np.arange(len(q))
    for _ in range(iterations):
        qa, ra, pa, ca = q[active], r[active], position[active], closing[active]
        jacobian = np.stack([(_ik_residuals(qa + step * eye[j], pa, ca) - ra) / step for j in range(6)], axis=2)
        jt = np.swapaxes(jacobian, 1, 2)
        normal = jt @ jacobian + damping[active, None, None] * eye
        dq = -np.linalg.solve(normal, jt @ ra[:, :, None])[:, :, 0]
        trial = qa + dq
        r_trial = _ik_residuals(trial, pa, ca)
        cost_trial = (r_trial * r_trial).sum(axis=1)
        better = cost_trial < cost[active]
        kept = active[better]
        q[kept], r[kept], cost[kept] = trial[better], r_trial[better], cost_trial[better]
        damping[active] = np.where(better, np.maximum(damping[active] / 3.0, 1e-12), damping[active] * 4.0)
        active = active[(np.abs(dq).max(axis=1) >= 1e-10) & (cost[active] >= 1e-20)]
        if not len(active):
            break
    return q[0] if single else q


def home_yaw() -> float:
    """The direction the fingers close along at the home pose (the tool's x axis) [rad]."""
    home = tool_pose(np.array(HOME_Q))
    return math.atan2(home[1, 0], home[0, 0])


def turn(angles: np.ndarray, toward: np.ndarray | float) -> np.ndarray:
    """The wrist turn from ``toward`` to close along ``angles`` [rad], in [-π/2, π/2): a line has two directions."""
    return (angles - toward + math.pi / 2) % math.pi - math.pi / 2


def narrowest_closing(width: np.ndarray, *, toward: float) -> np.ndarray:
    """The closing direction, an index into ``CLOSING_ANGLES``, across which each object is narrowest.

    Args:
        width: The objects' widths over ``CLOSING_ANGLES`` [m], shape ``(N, len(CLOSING_ANGLES))``.
        toward: Of the local minima within ``WIDTH_TOLERANCE`` of the narrowest (a box's two pairs of faces, a
            standing cylinder's every direction), the one nearest this direction [rad].

    Returns:
        Shape ``(N,)``.
    """
    local = (width <= np.roll(width, 1, axis=1)) & (width <= np.roll(width, -1, axis=1))  # the widths repeat at π
    narrow = local & (width <= width.min(axis=1, keepdims=True) + WIDTH_TOLERANCE)
    return np.argmin(np.where(narrow, np.abs(turn(CLOSING_ANGLES, toward)), np.inf), axis=1)


class ScriptedGrasp:
    """The scripted grasp of every world of ``env``'s current episodes, one control step at a time.

    Args:
        env: A grasp-task ``ArmEnv`` at the start of its episodes.
        mode: ``aligned`` (the fingers across the object's narrowest width) or ``home`` (the wrist at its home yaw).
    """

    segments = SEGMENTS
    """The plan: (height above its goal [m], time [s]) of each segment."""
    release_segment = len(SEGMENTS)
    """The segment from which the gripper is commanded open (none in the grasp)."""

    def __init__(self, env, *, mode: str = "aligned"):
        if mode not in ("aligned", "home"):
            raise ValueError(f"mode must be 'aligned' or 'home', got {mode!r}")
        self.env = env
        n = env.world_count
        pose = env.privileged.numpy().astype(float)
        rotation = Rotation.from_quat(pose[:, 3:7])
        self._com_local = env.model.body_com.numpy()[env.scene.target_body.numpy()].astype(float)
        self.com = pose[:, :3] + rotation.apply(self._com_local)
        """The objects' centres of mass at the start [m]."""
        shape = variant_points(*env.task.target_stage, env.scene.variant_names)[env.disturbances.variant.numpy()]
        shape = np.einsum("nij,npj->npi", rotation.as_matrix(), shape) + pose[:, None, :3]
        width, middle = closing_widths(shape)
        toward = home_yaw()
        if mode == "aligned":
            k = narrowest_closing(width, toward=toward)
        else:
            k = np.full(n, np.argmin(np.abs(turn(CLOSING_ANGLES, toward))))
        worlds = np.arange(n)
        self.yaw = toward + turn(CLOSING_ANGLES[k], toward)
        """The direction the fingers close along in every world [rad]."""
        self.width = width[worlds, k]
        """The object's width across the fingers [m]."""
        closing = np.stack([np.cos(CLOSING_ANGLES[k]), np.sin(CLOSING_ANGLES[k])], axis=1)
        centre = self.com[:, :2] + (middle[worlds, k] - (self.com[:, :2] * closing).sum(axis=1))[:, None] * closing
        height = np.maximum(np.maximum(self.com[:, 2], shape[:, :, 2].max(axis=1) - PALM_CLEARANCE), MIN_GRASP_HEIGHT)
        self.grasp = np.column_stack([centre, height])
        """The TCP's grasp point of every world [m]."""
        self.limits = env.scene.arm_torque_limit.numpy()
        self.q_goal = env.proprio.numpy()[:, PROPRIO["joint_pos"]].astype(float)
        self.qd_goal = np.zeros_like(self.q_goal)
        self.step_count = 0
        self._counts = segment_steps(env.config.control_dt, self.segments)
        self.steps = sum(self._counts)
        """Control steps of the whole plan; after them the controller holds its last goal."""
        self._plan = [(segment, k) for segment, count in enumerate(self._counts) for k in range(count)]
        self._begin = self._goal = None
        self._yaw_begin = self._yaw_goal = self.yaw
        self._segment = 0
        self._close = np.zeros(n, dtype=bool)
        """Where the gripper is commanded shut (once shut, it stays so)."""

    @property
    def finished(self) -> bool:
        return self.step_count >= self.steps

    @property
    def segment(self) -> int:
        """The index in ``SEGMENTS`` of the plan's segment the last action moved along."""
        return self._segment

    @property
    def closing(self) -> np.ndarray:
        """Where the gripper is commanded shut, per world (a copy)."""
        return self._close.copy()

    def goal(self, segment: int) -> tuple[np.ndarray, np.ndarray]:
        """The point [m] that ``segment``'s height is above, ``(N, 3)``, and the fingers' closing direction at its end
        [rad], ``(N,)``; planned as the segment starts. The grasp's: the grasp point, its closing direction."""
        return self.grasp, self.yaw

    def steer(self, segment: int) -> None:
        """Move the running segment's path before its next waypoint (the grasp's: never)."""

    def act(self, *, advance: bool = True) -> wp.array:
        """The actions of the next control step: towards the plan's next goal, or with ``advance`` off (and once the
        plan is done) towards the last one."""
        env, n = self.env, self.env.world_count
        if advance and not self.finished:
            segment, k = self._plan[self.step_count]
            self._segment = segment
            if k == 0:
                self._begin, self._yaw_begin = tcp_positions(self.q_goal), self._yaw_goal
                goal, self._yaw_goal = self.goal(segment)
                self._goal = goal + np.array([0.0, 0.0, self.segments[segment][0]])
            self.steer(segment)
            share = min(1.0, (k + 1) / (0.8 * self._counts[segment]))
            waypoint = self._begin + (self._goal - self._begin) * share
            yaw = self._yaw_begin + (self._yaw_goal - self._yaw_begin) * share
            previous = self.q_goal
            self.q_goal = solve_ik(waypoint, yaw, self.q_goal)
            self.qd_goal = (self.q_goal - previous) / env.config.control_dt
            self.step_count += 1
        else:
            self.qd_goal = np.zeros_like(self.q_goal)
        obs = env.proprio.numpy()
        if self._segment >= self.release_segment:
            self._close[:] = False
        elif self._segment >= CLOSE_SEGMENT:
            self._close[:] = True
        elif self._segment >= 1:
            self._close |= np.linalg.norm(obs[:, PROPRIO["tcp_pos"]] - self.grasp, axis=1) < CLOSE_RADIUS
        tau = KP * (self.q_goal - obs[:, PROPRIO["joint_pos"]]) + KD * (self.qd_goal - obs[:, PROPRIO["joint_vel"]])
        if env.config.motor_no_load_speed > 0.0:  # the back-EMF the motors lose at the planned speed
            tau += self.limits * self.qd_goal / env.config.motor_no_load_speed
        action = np.zeros((n, env.action_dim), dtype=np.float32)
        action[:, :TORQUES] = np.clip(tau / self.limits, -1.0, 1.0)
        action[:, TORQUES : TORQUES + GAINS] = 1.0 / GAINS
        if env.action_dim > TORQUES + GAINS:  # the gripper command
            action[:, TORQUES + GAINS] = np.where(self._close, 1.0, -1.0)
        return wp.array(action, dtype=float, device=env.device)


class ScriptedTransfer(ScriptedGrasp):
    """The scripted place or assembly (``TRANSFER_SEGMENTS``): the grasp's approach, descent and close, a lift, then a
    carry to a drop point, a descent to it, the release and a retreat. The drop point is planned from the true state
    when the carry starts — the held object's offset from the TCP and its reference point's height below it — so that
    a slip in the fingers is carried along, and moved on the descent by what still keeps the held point off its goal
    (``steer``: the joint PD's sag under the load, ~5–10 mm, is more than the slot's 2 mm clearance):

    * place: the object's centre of mass over the container's centre, its lowest point ``PLACE_CLEARANCE`` above the
      floor; the wrist keeps its grasp yaw (the container's 160 mm inside takes every object);
    * assembly: the peg's bottom centre on its slot's axis, ``INSERT_DEPTH`` below the rim; the wrist turns by the
      least turn that lines a square peg's faces up with its slot's (the peg's yaw against the base's, modulo 90°),
      and the peg's offset from the TCP turns with it.

    Args:
        env: A place- or assembly-task ``ArmEnv`` at the start of its episodes. mode: As ``ScriptedGrasp``'s.
    """

    segments = TRANSFER_SEGMENTS
    release_segment = RELEASE_SEGMENT

    def __init__(self, env, *, mode: str = "aligned"):
        if env.config.task not in ("place", "assembly"):
            raise ValueError(f"the scripted transfer places or assembles, not {env.config.task!r}")
        super().__init__(env, mode=mode)
        self._variant = env.disturbances.variant.numpy()
        self._points = variant_points(*env.task.target_stage, env.scene.variant_names)[self._variant]
        self._prop_body = env.scene.prop_body.numpy()
        self._drop = None

    @property
    def turned(self) -> np.ndarray | None:
        """The wrist's turn from its grasp yaw to its yaw at the drop point [rad], ``(N,)``; None before the carry."""
        return None if self._drop is None else self._drop[1] - self.yaw

    def goal(self, segment: int) -> tuple[np.ndarray, np.ndarray]:
        if segment < CARRY_SEGMENT:
            return super().goal(segment)
        if segment == CARRY_SEGMENT:
            self._drop = self._plan_drop()
        return self._drop

    def steer(self, segment: int) -> None:
        """On the descent to the drop point, while the held point is above its goal's rim: the path, and the drop
        point the release and the retreat hold to, moved sideways by ``STEER_GAIN`` of what keeps the held point off
        its goal."""
        if segment != CARRY_SEGMENT + 1:
            return
        held, goal, _ = self._held()
        above = held[:, 2] > goal[:, 2] + STEER_ABOVE
        shift = np.where(above[:, None], STEER_GAIN * (goal[:, :2] - held[:, :2]), 0.0)
        for point in (self._goal, self._begin, self._drop[0]):
            point[:, :2] += shift

    def _held(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the held object's reference point is now and where it goes (each ``(N, 3)``; place: the object's
        centre of mass over the container's floor, at the object's lowest point's height; assembly: the peg's bottom
        centre to its slot's axis, ``INSERT_DEPTH`` below the rim), and the wrist turn that lines the object up
        [rad], ``(N,)``."""
        env = self.env
        pose = env.privileged.numpy().astype(float)
        rotation = Rotation.from_quat(pose[:, 3:7])
        prop = env.state_0.body_q.numpy()[self._prop_body].astype(float)
        prop_rotation = Rotation.from_quat(prop[:, 3:7])
        variant = self._variant
        if env.config.task == "place":
            held = pose[:, :3] + rotation.apply(self._com_local)
            held[:, 2] = np.einsum("nij,npj->npi", rotation.as_matrix(), self._points)[:, :, 2].min(axis=1) + pose[:, 2]
            goal = prop[:, :3] + prop_rotation.apply(np.array([0.0, 0.0, CONTAINER_WALL + PLACE_CLEARANCE]))
            return held, goal, np.zeros(len(pose))
        slot_x = np.where(variant == 0, SLOT_OFFSETS["square"], SLOT_OFFSETS["round"])
        slot = np.column_stack([slot_x, np.zeros_like(slot_x), np.full_like(slot_x, BASE_SIZE[2] - INSERT_DEPTH)])
        yaw = prop_rotation.as_euler("xyz")[:, 2] - rotation.as_euler("xyz")[:, 2]
        delta = np.where(variant == 0, (yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4, 0.0)  # (square: 90° turns)
        return pose[:, :3], prop[:, :3] + prop_rotation.apply(slot), delta  # (the peg's body frame: its bottom centre)

    def _plan_drop(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP's drop point and the wrist's yaw there, from the object and the prop where they are now."""
        held, goal, delta = self._held()
        tcp = self.env.proprio.numpy()[:, PROPRIO["tcp_pos"]].astype(float)
        offset = held[:, :2] - tcp[:, :2]
        c, s = np.cos(delta), np.sin(delta)
        offset = np.column_stack([c * offset[:, 0] - s * offset[:, 1], s * offset[:, 0] + c * offset[:, 1]])
        drop = np.column_stack([goal[:, :2] - offset, goal[:, 2] + tcp[:, 2] - held[:, 2]])
        return drop, self.yaw + delta


CONTROLLERS = {"grasp": ScriptedGrasp, "place": ScriptedTransfer, "assembly": ScriptedTransfer}
"""The scripted controller of each task."""


def scripted(env, *, mode: str = "aligned") -> ScriptedGrasp:
    """The scripted controller of ``env``'s task (``CONTROLLERS``), planned from its current episodes."""
    return CONTROLLERS[env.config.task](env, mode=mode)


def plan_seconds(task: str) -> float:
    """The length of the scripted plan of ``task`` [s]: an episode shorter than it cuts the plan."""
    return sum(duration for _, duration in CONTROLLERS[task].segments)
