"""Demonstrations in the replay: the scripted controller's episodes, recorded in a run's own worlds before it trains.

Under the ``paper`` reward arm the grasp pays only its success (eq. 3's R_task, +1 once) beside the small dense
perception and energy terms, and exploration from scratch finds no success to learn from
(``results/sweeps/grasp_paper_occluder``: none in 19,000 training episodes of each of three learners). DDPG from
demonstrations (Večerík et al. 2017; Nair et al. 2018) puts successful episodes in a buffer of their own and draws a
share of every batch from it, so that the critic sees the sparse reward from its first update. Here the demonstrator
is ``arm_warp.sim.scripted``'s controller of the task, which reads the true object pose and lifts ~90 % of the objects
a top-down grasp can hold (``results/sim/scripted_grasp.md``), and on place and assembly carries them on to the
container or the slot (``ScriptedTransfer``; its episodes must not end before it lets go); the learner stores what
its sensors give along the way — the disturbed camera, wrench and lidar of every Table 3 draw — and the controller's
actions (its torques, equal gains, the gripper command), as it stores its own steps. The demonstrations are the same
in every variant and seed's worlds of a run; each variant learns from them with its own modules.

``record`` runs ``demo_episodes`` episodes of every world of an env (a population's: each run stores its block's);
every episode starts with a reset of all worlds (new draws), lasts the env's episode length (the plan's steps — the
grasp's 3.9 s, the transfer's 7 s — and the hold after it), and a world's steps after its episode ended early (a
termination) weigh nothing. The buffer is not saved in checkpoints (as the replay is not): a resumed run records the
same episodes again, its env starting afresh from its seeds.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import torch

from ..sim.config import EnvConfig
from ..sim.scripted import plan_seconds
from ..sim.tasks import REWARD_TERMS
from .config import TrainConfig
from .vec_env import ArmVecEnv, BlockVecEnv


def check(configs: Sequence[TrainConfig], env_config: EnvConfig) -> int:
    """The demonstrated episodes of the runs of one env (all the same); one ``ValueError`` sentence for a setting
    that cannot be recorded."""
    episodes = {config.algorithm.demo_episodes for config in configs}
    if len(episodes) > 1:
        raise ValueError(f"the runs of a population share one env: they need one demo_episodes, not {sorted(episodes)}")
    count = episodes.pop()
    needed = plan_seconds(env_config.task)
    if count and env_config.task != "grasp" and env_config.episode_length_s < needed:
        raise ValueError(
            f"the scripted {env_config.task} takes {needed:g} s and would be cut before it lets go in episodes of "
            f"{env_config.episode_length_s:g} s: give --episode-length-s {needed:g} or more"
        )
    return count


def record(env: ArmVecEnv, blocks: Sequence[BlockVecEnv], learners: Sequence, episodes: int) -> list[dict]:
    """``episodes`` scripted episodes of every world of ``env`` into the demonstrations of each block's learner.

    Args:
        env: The whole env (a solo run's, or the population's).
        blocks: Each run's block of it (``vec_env.split``; a solo run: one block of every world).
        learners: Each block's ``DpgDdpg``.
        episodes: Episodes a world.

    Returns:
        For each block's run summary: the episodes a world, the transitions stored, the successful episodes, the
        mean return of a demonstrated episode (the env's reward summed over its steps, as rsl_rl's logger sums a
        training episode's) and that return by reward term, and the seconds the recording took.
    """
    start = time.perf_counter()
    steps = int(env.max_episode_length)
    for learner in learners:
        learner.begin_demonstrations(episodes * steps)
    successes = [torch.zeros((), dtype=torch.long, device=env.device) for _ in blocks]  # read back once, at the end
    returns = [torch.zeros(len(REWARD_TERMS), device=env.device) for _ in blocks]
    for _ in range(episodes):
        env.reset()
        act = env.scripted()
        running = [torch.ones(block.num_envs, dtype=torch.bool, device=env.device) for block in blocks]
        for _ in range(steps):
            actions = act()
            for block, learner in zip(blocks, learners, strict=True):
                block.act(learner.act(block.get_observations(), actions[block.rows]))
            for r, (block, learner) in enumerate(zip(blocks, learners, strict=True)):
                obs, rewards, dones, extras = block.results()
                learner.store_demonstration(obs, rewards, dones, extras, running[r])
                returns[r] += (block.reward_terms_torch * running[r].unsqueeze(1)).sum(dim=0)
                ended = running[r] & dones.reshape(-1).bool()
                successes[r] += (ended & extras["success"].reshape(-1).bool()).sum()
                running[r] &= ~ended
    wall_s = round(time.perf_counter() - start, 2)
    made = []
    for count, total, block in zip(successes, returns, blocks, strict=True):
        terms = (total / (episodes * block.num_envs)).tolist()
        made.append(
            {
                "episodes": episodes,
                "transitions": episodes * steps * block.num_envs,
                "successes": int(count),
                "return": sum(terms),
                "return_terms": dict(zip(REWARD_TERMS, terms, strict=True)),
                "wall_s": wall_s,
            }
        )
    return made
