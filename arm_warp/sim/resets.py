"""Episodes, resets and the watchdog: which worlds finished, why, and putting the physics of a reset world back.

``Episodes`` keeps each world's episode count and step and, after a step, its done flag: a termination (the task's), a
time-out (the time limit; rsl_rl's ``time_outs``, bootstrapped in TD targets) or an unstable world (the watchdog).
``Watchdog`` marks a world whose joint state is non-finite or faster than ``max_joint_speed``, or whose MuJoCo contact
or constraint buffers overflowed (Newton can drop contacts when a gripper closes, newton-physics/newton #3702), so
that it is reset at the end of the step instead of crashing the run. Such an episode is cut short by the simulator,
not ended by the task: neither a termination nor a time-out, it is flagged ``unstable``, its step's reward is 0 and
its final observation is the new episode's first (``ArmEnv``), so that a learner can drop the transition.
``restart_physics`` brings the reset worlds' body poses in line with their new joint coordinates and clears MuJoCo's
per-world buffers.
"""

from __future__ import annotations

import newton
import numpy as np
import warp as wp


@wp.kernel
def begin_episodes_kernel(done: wp.array[wp.int32], episode: wp.array[wp.int32], episode_step: wp.array[wp.int32]):
    world = wp.tid()
    if done[world] == 0:
        return
    episode[world] += 1
    episode_step[world] = 0


@wp.kernel
def finish_step_kernel(
    # Data in:
    terminated: wp.array[wp.int32],
    time_out: wp.array[wp.int32],
    unstable: wp.array[wp.int32],
    episode_step: wp.array[wp.int32],
    # Data out:
    done: wp.array[wp.int32],
    episode_length: wp.array[wp.int32],
):
    """Mark finished worlds and keep the length of their episode."""
    world = wp.tid()
    finished = wp.where(terminated[world] == 1 or time_out[world] == 1 or unstable[world] == 1, 1, 0)
    done[world] = finished
    if finished == 1:
        episode_length[world] = episode_step[world]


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
    # Data out:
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
        wp.atomic_add(watchdog_resets, 0, 1)


@wp.kernel
def reset_masks_kernel(
    # Model:
    articulation_world: wp.array[wp.int32],
    # Data in:
    done: wp.array[wp.int32],
    # Data out:
    articulation_mask: wp.array[wp.bool],
    world_mask: wp.array[wp.bool],
):
    a = wp.tid()
    articulation_mask[a] = done[articulation_world[a]] == 1
    if a < done.shape[0]:
        world_mask[a] = done[a] == 1


class Episodes:
    """Per-world episode bookkeeping, each array shape ``(world_count,)``, int32."""

    def __init__(self, world_count: int, device):
        def zeros():
            return wp.zeros(world_count, dtype=wp.int32, device=device)

        self.world_count = world_count
        self.episode = zeros()
        """Episodes each world has started."""
        self.step = zeros()
        """Control steps into each world's current episode."""
        self.done = zeros()
        """1 where the last step ended the world's episode (``terminated``, ``time_out`` or ``unstable``)."""
        self.terminated = zeros()
        """1 where the task ended the episode (a terminal state: no bootstrap)."""
        self.time_out = zeros()
        """1 where the episode reached its time limit."""
        self.unstable = zeros()
        """1 where the watchdog found the world blown up (non-finite, too fast, or a solver overflow)."""
        self.length = zeros()
        """Length of each world's last finished episode [steps]."""

    def begin(self) -> None:
        """Start a new episode in the worlds where ``done`` is 1."""
        wp.launch(
            begin_episodes_kernel,
            dim=self.world_count,
            inputs=[self.done, self.episode, self.step],
            device=self.done.device,
        )

    def finish(self) -> None:
        """Set ``done`` from this step's terminations, time-outs and unstable worlds."""
        wp.launch(
            finish_step_kernel,
            dim=self.world_count,
            inputs=[self.terminated, self.time_out, self.unstable, self.step],
            outputs=[self.done, self.length],
            device=self.done.device,
        )


class Watchdog:
    """Marks blown-up worlds as ``unstable`` and counts them.

    Args:
        model: The Newton model of the worlds.
        max_joint_speed: A joint speed above this [rad/s or m/s] counts as a blown-up world.
    """

    def __init__(self, model: newton.Model, *, world_count: int, max_joint_speed: float):
        self.world_count = world_count
        self.max_joint_speed = max_joint_speed
        self.device = model.device
        joint_world = model.joint_world.numpy()
        q_start, qd_start = model.joint_q_start.numpy(), model.joint_qd_start.numpy()
        first = [np.flatnonzero(joint_world == w)[0] for w in range(world_count)]
        self.world_q_start = wp.array([*q_start[first], model.joint_coord_count], dtype=wp.int32, device=self.device)
        """Where each world's coordinates start in ``joint_q``, and where the last one's end, ``(world_count + 1,)``."""
        self.world_qd_start = wp.array([*qd_start[first], model.joint_dof_count], dtype=wp.int32, device=self.device)
        """Where each world's speeds start in ``joint_qd``, and the end of the last world's."""
        self.resets = wp.zeros(1, dtype=wp.int32, device=self.device)
        """Worlds marked unstable since construction."""

    def check(self, state, overflow: wp.array, episodes: Episodes) -> None:
        """Mark the worlds of ``state`` that blew up (``overflow``: MuJoCo's per-world flag) as unstable."""
        wp.launch(
            watchdog_kernel,
            dim=self.world_count,
            inputs=[
                self.world_q_start,
                self.world_qd_start,
                self.max_joint_speed,
                state.joint_q,
                state.joint_qd,
                overflow,
            ],
            outputs=[episodes.unstable, self.resets],
            device=self.device,
        )


class PhysicsRestart:
    """Puts the physics of reset worlds in line with the joint coordinates a reset wrote.

    Args:
        model: The Newton model of the worlds.
        solver: Its MuJoCo solver.
    """

    def __init__(self, model: newton.Model, solver, *, world_count: int):
        self.model = model
        self.solver = solver
        dev = model.device
        self._articulation_world = wp.array(model.articulation_world.numpy(), dtype=wp.int32, device=dev)
        self._articulation_mask = wp.zeros(model.articulation_count, dtype=wp.bool, device=dev)
        self._world_mask = wp.zeros(world_count + 1, dtype=wp.bool, device=dev)
        """Worlds to reset, in the layout of Newton's reset masks (a last entry for global entities, kept False)."""
        assert model.articulation_count >= world_count

    def restart(self, state, done: wp.array) -> None:
        """Forward kinematics of the worlds where ``done`` is 1, and a clean slate for MuJoCo's buffers there."""
        wp.launch(
            reset_masks_kernel,
            dim=self.model.articulation_count,
            inputs=[self._articulation_world, done],
            outputs=[self._articulation_mask, self._world_mask],
            device=self.model.device,
        )
        newton.eval_fk(self.model, state.joint_q, state.joint_qd, state, mask=self._articulation_mask)
        # MuJoCo's own per-world buffers (warm start, applied forces) would carry a blown-up world's NaNs into its
        # next episode; clear them without touching the state just written.
        self.solver.reset(state, world_mask=self._world_mask, flags=0)
