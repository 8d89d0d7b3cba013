"""``ArmVecEnv``: ``ArmEnv`` as an ``rsl_rl.env.VecEnv`` — the one place where torch meets Warp.

Every observation group, the reward, the done and time-out flags and the final observations are torch views of
``ArmEnv``'s Warp arrays, made once with ``wp.to_torch`` (zero-copy: the tensors share memory with the arrays, so a
step changes them in place and nothing is copied between devices or buffers). On CUDA, torch and Warp share one stream
(Warp's stream of the device becomes torch's current stream), so the policy's kernels and the simulation's are
ordered without a host synchronisation, and not on CUDA's legacy default stream, on which no graph can be captured.

rsl_rl's contract (``rsl_rl/env/vec_env.py``): ``step(actions)`` returns ``(obs, rewards, dones, extras)`` with
``obs`` a ``TensorDict`` of groups; ``extras`` holds

* ``time_outs`` — 1 where the episode hit its time limit (not a termination), ``(num_envs,)``;
* ``final_obs`` — the groups as they were at the end of every finished episode (valid where ``dones`` is 1): the
  next state of a TD target, since the returned ``obs`` of a finished world already belongs to its new episode;
* ``success`` — 1 where the world's episode has succeeded at some step so far (latched until the episode ends, so
  where ``dones`` is 1 it says whether the finished episode succeeded);
* ``close_turn`` — the fingers' turn from the target's narrow side at the episode's first close near it [deg], -1
  where none (as ``success``, the finished episode's where ``dones`` is 1; the learner averages it per iteration);
* ``unstable`` — 1 where the watchdog cut the episode short: a transition to drop (its reward is 0 and its final
  observation the new episode's first);
* ``log`` — device tensors the runner's logger averages: the mean of each reward term, the success rate and the
  mean realised occlusion of the episodes that finished in this step (NaN-free: 0 when none did), and the
  watchdog's reset count.

``BlockVecEnv`` is the same contract for one run of a population (``ArmEnv``'s ``seeds``): every tensor is a view of
the rows of the run's block of worlds in the shared env's tensors (a slice: no copy), its ``step`` writes the block's
rows of the action, and the shared env steps once, when every block has written its actions; ``results`` then gives
each block what ``step`` returns (``split`` makes the blocks).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch
import warp as wp
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from ..sim.env import ArmEnv
from ..sim.scripted import scripted
from ..sim.tasks import REWARD_TERMS


class ArmVecEnv(VecEnv):
    """rsl_rl's vectorised environment over ``ArmEnv`` (see the module docstring).

    Args:
        env: The batched environment; its device is the torch device of every tensor here.
    """

    def __init__(self, env: ArmEnv):
        self.env = env
        self.num_envs = env.world_count
        self.num_actions = env.action_dim
        self.max_episode_length = env.max_episode_steps
        self.device = str(env.device) if env.device.is_cuda else "cpu"
        self.cfg = dataclasses.asdict(env.config)
        self.step_dt = env.config.control_dt
        """Control period [s] (read by rsl_rl's curiosity extensions)."""
        if env.device.is_cuda:
            torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(env.device)))

        self.obs_torch = TensorDict(
            {k: wp.to_torch(v) for k, v in env.observations().items()}, batch_size=[self.num_envs], device=self.device
        )
        """Every observation group as a view of its Warp array."""
        self.final_obs_torch = TensorDict(
            {k: wp.to_torch(v) for k, v in env.final_observations().items()},
            batch_size=[self.num_envs],
            device=self.device,
        )
        self.actions_torch = wp.to_torch(env.actions)
        self.reward_torch = wp.to_torch(env.reward)
        self.done_torch = wp.to_torch(env.done)
        self.time_out_torch = wp.to_torch(env.time_out)
        self.success_torch = wp.to_torch(env.success)
        self.close_turn_torch = wp.to_torch(env.close_turn)
        self.unstable_torch = wp.to_torch(env.unstable)
        """1 where the watchdog cut the world's episode short (neither a termination nor a time-out)."""
        self.reward_terms_torch = wp.to_torch(env.reward_terms)
        self.episode_occlusion_torch = wp.to_torch(env.episode_occlusion)
        """Mean realised occlusion of each world's last finished episode."""
        self.occlusion_torch = wp.to_torch(env.occlusion)
        """Realised occlusion at the last step."""
        self.occlusion_ratio_torch = wp.to_torch(env.disturbances.occlusion_ratio)
        """The occlusion ratio drawn for each world's current episode (Table 3; SR-hard counts by it)."""
        self.watchdog_resets_torch = wp.to_torch(env.watchdog_resets)
        self.vision_confidence_torch = wp.to_torch(env.vision_confidence)
        """The env's input of c_vision for the next step (eq. 3's R_perception), which the learner writes."""
        reward = env.config.reward
        self.vision_reward_weight = reward.w_perception * reward.perception_weights[0]
        """What the reward pays per unit of that c_vision (ω1 · 0.5)."""
        self._episode_step_torch = wp.to_torch(env.episode_step)

    # --- rsl_rl.env.VecEnv --------------------------------------------------------------------------------------

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Steps into the current episode of every world (a view; assigning writes into the env)."""
        return self._episode_step_torch

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self._episode_step_torch.copy_(value.to(self._episode_step_torch))

    def get_observations(self) -> TensorDict:
        return self.obs_torch

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        self.actions_torch.copy_(actions)
        self.env.step()
        return self.obs_torch, self.reward_torch, self.done_torch, self._extras()

    def reset(self) -> None:
        """Every world of the env to the start of a new episode, with new draws (a block's: every block's)."""
        self.env.reset()

    def scripted(self, mode: str = "aligned") -> Callable[[], torch.Tensor]:
        """The task's scripted controller (``arm_warp.sim.scripted``: the grasp, or the place or assembly after it; its
        ``mode`` of turning the wrist) planned from every world's current episode: each call gives the actions of the
        next control step, ``(num_envs, num_actions)``, a view of the controller's Warp array."""
        controller = scripted(self.env, mode=mode)
        return lambda: wp.to_torch(controller.act())

    # --- helpers -------------------------------------------------------------------------------------------------

    def _extras(self) -> dict:
        done = self.done_torch.bool()
        finished = done.sum().clamp(min=1).float()
        log = {f"reward/{name}": self.reward_terms_torch[:, i].mean() for i, name in enumerate(REWARD_TERMS)}
        log["success_rate"] = (self.success_torch.bool() & done).sum() / finished
        log["realised_occlusion"] = (self.episode_occlusion_torch * done).sum() / finished
        log["watchdog_resets"] = self.watchdog_resets_torch[0].float()
        return {
            "time_outs": self.time_out_torch,
            "final_obs": self.final_obs_torch,
            "success": self.success_torch,
            "close_turn": self.close_turn_torch,
            "unstable": self.unstable_torch,
            "log": log,
        }


class BlockVecEnv(ArmVecEnv):
    """One run's block of the worlds of a population env, as an ``rsl_rl.env.VecEnv`` (see the module docstring).

    Args:
        population: The shared env of ``block_count`` equal blocks of consecutive worlds.
        block: Which block, in [0, ``block_count``).
        block_count: Blocks of the population (its runs).
        acted: The blocks that have written their actions for the coming step, shared by the population's blocks.
    """

    def __init__(self, population: ArmVecEnv, block: int, block_count: int, acted: set[int]):
        if population.num_envs % block_count:
            raise ValueError(f"{population.num_envs} worlds do not split into {block_count} equal blocks")
        assert 0 <= block < block_count
        self.population = population
        self.block = block
        n = population.num_envs // block_count
        rows = slice(block * n, (block + 1) * n)
        self.rows = rows
        """The block's worlds in the shared env."""
        self.env = population.env
        self.num_envs = n
        self.num_actions = population.num_actions
        self.max_episode_length = population.max_episode_length
        self.device = population.device
        self.cfg = dict(population.cfg, seed=population.env.seeds[block])
        self.step_dt = population.step_dt
        self.vision_reward_weight = population.vision_reward_weight
        self.obs_torch = population.obs_torch[rows]
        """Every observation group of the block, a view of the shared env's."""
        self.final_obs_torch = population.final_obs_torch[rows]
        for name in (
            "actions",
            "reward",
            "done",
            "time_out",
            "success",
            "close_turn",
            "unstable",
            "reward_terms",
            "episode_occlusion",
            "occlusion",
            "occlusion_ratio",
            "vision_confidence",
        ):
            setattr(self, f"{name}_torch", getattr(population, f"{name}_torch")[rows])
        self.watchdog_resets_torch = population.watchdog_resets_torch
        """The watchdog's reset count of the whole env."""
        self._episode_step_torch = population._episode_step_torch[rows]
        self._acted = acted
        self._block_count = block_count

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """``act``, then the block's step results (rsl_rl's contract); they are current only once the last block has
        acted: the others read ``results`` after the population's step."""
        self.act(actions)
        return self.obs_torch, self.reward_torch, self.done_torch, self._extras()

    def act(self, actions: torch.Tensor) -> None:
        """Writes the block's actions; the shared env steps once every block of the population has written its own."""
        assert self.block not in self._acted, f"block {self.block} acted twice in one step of the population"
        self.actions_torch.copy_(actions)
        self._acted.add(self.block)
        if len(self._acted) == self._block_count:
            self._acted.clear()
            self.env.step()

    def results(self) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """The block's ``(obs, rewards, dones, extras)`` of the last step of the shared env."""
        assert not self._acted, "the population has not stepped: some blocks have not acted"
        return self.obs_torch, self.reward_torch, self.done_torch, self._extras()


def split(population: ArmVecEnv, block_count: int) -> list[BlockVecEnv]:
    """The ``block_count`` runs' views of a population env (block r: worlds ``[r·N, (r+1)·N)``, drawn from
    ``population.env.seeds[r]``)."""
    if len(population.env.seeds) != block_count:
        raise ValueError(f"the env has {len(population.env.seeds)} seeds, one a run, not {block_count}")
    acted: set[int] = set()
    return [BlockVecEnv(population, r, block_count, acted) for r in range(block_count)]
