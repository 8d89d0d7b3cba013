"""A population: R runs (the variant × seed cells of a task) trained together in one process over one env.

``train_population`` builds one ``ArmEnv`` of R·N worlds (``seeds``: block r draws as a solo env of run r's seed and
is rewarded under run r's reward arm) and gives each run a ``BlockVecEnv``, the rows of its block, and its own
runner, learner, replay, optimisers, random stream (``DpgDdpg.generator``), checkpoints and ``summary.json``. Each
iteration is rsl_rl's (``OnPolicyRunner.learn``) for all runs at once: every control step, each run acts on its
block, the env steps once, each run processes its step; then each run's gradient steps. No run draws from
another's stream or from the global one, so that each run trains as it would alone with its seed (``train``) — bit
for bit on the CPU.

On a GPU each run's gradient steps of an iteration are launched on a CUDA stream of its own, and none is read back
before all are launched, so that the runs' small kernels (or captured graphs) run side by side.

The runs share the env and its clock, so they share ``steps_per_iteration``, stop together (time limit, signal) and
resume together from checkpoints of one iteration. A resume restores what a solo resume does: each run's
parameters, optimiser states, counters, random stream and curve; the env starts afresh from its seeds and the
replay empty (it refills).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import random
import time
from collections.abc import Sequence

import numpy as np
import torch
from rsl_rl.utils import find_nonfinite, raise_if_nonfinite

from ..cli import write_json
from ..sim.config import EnvConfig
from ..sim.env import ArmEnv
from . import demonstrations, replay
from .config import TrainConfig, to_rsl_rl
from .runner import CheckpointError, DpgRunner, read_checkpoint
from .training import RunRecord, distributed_rank, stop_requests
from .vec_env import ArmVecEnv, split


@dataclasses.dataclass(frozen=True, kw_only=True)
class PopulationRun:
    """One run of a population."""

    config: TrainConfig
    """Its variant, algorithm settings and seed (the seed of its block of worlds too)."""
    log_dir: str
    """Where its checkpoints ``model_<it>.pt``, TensorBoard events and ``summary.json`` go."""
    resume: str | None = None
    """A checkpoint of this run to go on from (every run of a population resumes, or none)."""
    reward_arm: str | None = None
    """The reward arm of its block (``RewardConfig.arm``); None: the env config's. The rest of the env config is
    shared."""


def train_population(
    runs: Sequence[PopulationRun],
    env_config: EnvConfig,
    *,
    num_envs: int,
    device: str,
    max_iterations: int,
    time_limit_s: float | None = None,
) -> list[dict]:
    """Train ``runs`` together, each on ``num_envs`` worlds of ``env_config`` (with the run's seed and reward arm), for
    ``max_iterations`` iterations (after their checkpoints', if resumed); returns each run's summary, which is also
    written to its ``log_dir/summary.json`` in the format of ``train``'s.

    Raises:
        CheckpointError: A run's ``resume`` is not a checkpoint of its variant and settings.
        ValueError: Runs that cannot train together, or whose replays would not fit the GPU (one sentence).
    """
    return Population(runs, env_config, num_envs=num_envs, device=device).learn(max_iterations, time_limit_s)


class Population:
    """The env of a population's worlds, each run's block of it, runner and record (see ``train_population``)."""

    def __init__(
        self,
        runs: Sequence[PopulationRun],
        env_config: EnvConfig,
        *,
        num_envs: int,
        device: str,
        concurrent_updates: bool = True,
    ):
        if not runs:
            raise ValueError("a population needs at least one run")
        if distributed_rank()[0] > 1:
            raise ValueError("a population trains in one process: launch it without torchrun")
        for run in runs:
            run.config.validate()
        self.demo_episodes = demonstrations.check([run.config for run in runs], env_config)
        steps = {run.config.steps_per_iteration for run in runs}
        if len(steps) > 1:
            raise ValueError(f"the runs of a population step together: they need one steps_per_iteration, not {steps}")
        if len({run.log_dir for run in runs}) < len(runs):
            raise ValueError("each run of a population needs its own log_dir")
        if any(run.resume for run in runs) and not all(run.resume for run in runs):
            raise ValueError("a population resumes together: give every run a checkpoint, or none")
        saved = [read_checkpoint(run.resume, "cpu") if run.resume else None for run in runs]
        for run, checkpoint in zip(runs, saved, strict=True):
            if checkpoint is not None and checkpoint.get("variant") != run.config.variant.name:
                raise CheckpointError(
                    f"{run.resume} is a {checkpoint.get('variant')} checkpoint, not a {run.config.variant.name} one"
                )
        if len({checkpoint["iter"] for checkpoint in saved if checkpoint is not None}) > 1:
            raise ValueError("a population resumes together: its checkpoints must be of one iteration")

        self.runs, self.device = list(runs), device
        self.concurrent_updates = concurrent_updates
        """On a GPU, each run's updates on a CUDA stream of its own, all launched before any is read back (off: one
        after another on the current stream, for a measurement)."""
        self.timings: list[tuple[float, float]] = []
        """Each iteration's collection and update seconds (every run's, together), for a benchmark."""
        seeds = [run.config.seed for run in runs]
        random.seed(seeds[0])  # nothing of a run draws from the global streams; seeded for whatever else might
        np.random.seed(seeds[0])  # noqa: NPY002
        torch.manual_seed(seeds[0])
        arms = [run.reward_arm or env_config.reward.arm for run in runs]
        self.env = ArmEnv(env_config, num_envs * len(runs), device=device, seeds=seeds, reward_arms=arms)
        population = ArmVecEnv(self.env)
        self.vec_env = population
        self.blocks = split(population, len(runs))
        self.runners: list[DpgRunner] = []
        self.records: list[RunRecord] = []
        for run, block, checkpoint, arm in zip(runs, self.blocks, saved, arms, strict=True):
            runner = DpgRunner(block, to_rsl_rl(run.config), log_dir=run.log_dir, device=population.device)
            reward = dataclasses.replace(env_config.reward, arm=arm)
            env = dataclasses.replace(self.env.config, seed=run.config.seed, reward=reward)
            record = RunRecord(runner, run.config, env, num_envs=num_envs, world_size=1)
            if checkpoint is not None:
                record.resume(run.resume, checkpoint)
            self.runners.append(runner)
            self.records.append(record)
        self.replay_bytes = [
            replay_bytes(runner.alg, block, demo_episodes=self.demo_episodes)
            for runner, block in zip(self.runners, self.blocks, strict=True)
        ]
        """What each run's replay will take once full (allocated on its first transition) [bytes]."""
        if torch.device(device).type == "cuda":
            free, _ = torch.cuda.mem_get_info(torch.device(device))
            if sum(self.replay_bytes) > free:
                raise ValueError(
                    f"the replays of {len(runs)} runs take {sum(self.replay_bytes) / 1e9:.1f} GB and the GPU has "
                    f"{free / 1e9:.1f} GB free: lower the replay capacity or train fewer runs at once"
                )

    def learn(self, max_iterations: int, time_limit_s: float | None = None) -> list[dict]:
        """``train_population``'s training, checkpoints and summaries."""
        if self.demo_episodes:
            learners = [runner.alg for runner in self.runners]
            made = demonstrations.record(self.vec_env, self.blocks, learners, self.demo_episodes)
            for record, demonstrated in zip(self.records, made, strict=True):
                record.demonstrations = demonstrated
        for record in self.records:
            record.start(self.device)
        with stop_requests() as stopped_by:
            complete = _learn(
                self.runners,
                self.blocks,
                self.records,
                max_iterations,
                time_limit_s,
                stopped_by,
                concurrent=self.concurrent_updates,
                timings=self.timings,
            )
        summaries = []
        for run, record in zip(self.runs, self.records, strict=True):
            summary = record.summary(max_iterations, stopped_by=None if complete else stopped_by["reason"])
            write_json(os.path.join(run.log_dir, "summary.json"), summary)
            summaries.append(summary)
        return summaries


def replay_bytes(alg, env, *, demo_episodes: int = 0) -> int:
    """The bytes of ``alg``'s replay when full, and of its ``demo_episodes`` demonstrated episodes: the slots × worlds
    × ``replay.bytes_per_transition``."""
    obs = env.get_observations()
    per_transition = replay.bytes_per_transition(obs, alg.groups + alg.label_groups, alg.groups, alg.action_dim)
    slots = alg.storage.num_slots + demo_episodes * int(env.max_episode_length)
    return int(slots * alg.num_envs * per_transition)


def _on_stream(stream: torch.cuda.Stream | None):
    """The block of one run's update: on ``stream`` (after what the current stream has queued), or as it is."""
    if stream is None:
        return contextlib.nullcontext()
    stream.wait_stream(torch.cuda.current_stream(stream.device))
    return torch.cuda.stream(stream)


def _learn(
    runners, blocks, records, max_iterations, time_limit_s, stopped_by, *, concurrent: bool, timings: list
) -> bool:
    """rsl_rl's ``OnPolicyRunner.learn`` for every run at once (the worlds' first episodes staggered, as
    ``DpgRunner.learn`` does); False if it stopped early, with every run's checkpoint written."""
    for runner in runners:
        runner.randomize_episode_starts()
        runner.alg.train_mode()
        runner.logger.init_logging_writer()
    obs = [block.get_observations() for block in blocks]
    device = torch.device(blocks[0].device)
    concurrent = concurrent and device.type == "cuda" and len(runners) > 1
    streams = [torch.cuda.Stream(device) if concurrent else None for _ in runners]
    start_it = records[0].first_iteration
    total_it = start_it + max_iterations
    start_time = time.perf_counter()
    try:
        for it in range(start_it, total_it):
            start = time.time()
            nonfinite: list[dict[str, torch.Tensor]] = [{} for _ in runners]
            with torch.inference_mode():
                for _ in range(runners[0].cfg["num_steps_per_env"]):
                    for runner, block, o in zip(runners, blocks, obs, strict=True):
                        block.act(runner.alg.act(o))  # the env steps once, after the last block's actions
                    for r, (runner, block) in enumerate(zip(runners, blocks, strict=True)):
                        obs[r], rewards, dones, extras = block.results()
                        for source, flag in find_nonfinite(obs[r], rewards, dones, extras).items():
                            nonfinite[r][source] = nonfinite[r][source] | flag if source in nonfinite[r] else flag
                        step_dict = runner.alg.process_env_step(obs[r], rewards, dones, extras)
                        runner.logger.process_env_step(dones, extras, step_dict)
                for flags in nonfinite:
                    raise_if_nonfinite(flags)
                for runner, o in zip(runners, obs, strict=True):
                    runner.alg.compute_returns(o)
            collect_time = time.time() - start
            start = time.time()
            # Every run's gradient steps are launched before any is read back, each run on its own CUDA stream, so
            # that the runs' small kernels (or captured graphs) run side by side on the GPU.
            launched = []
            for runner, stream in zip(runners, streams, strict=True):
                with _on_stream(stream):
                    launched.append(runner.alg.launch_update())
            for stream in streams:
                if stream is not None:
                    torch.cuda.current_stream(stream.device).wait_stream(stream)
            results = [runner.alg.finish_update(pending) for runner, pending in zip(runners, launched, strict=True)]
            learn_time = time.time() - start  # of all the runs together
            timings.append((collect_time, learn_time))
            for runner, record, (losses, stats) in zip(runners, records, results, strict=True):
                runner.current_learning_iteration = it
                for callback in runner.iteration_callbacks:
                    callback(runner, it, losses, stats)
                record.record(it)
                runner.logger.log(
                    it=it,
                    start_it=start_it,
                    total_it=total_it,
                    collect_time=collect_time,
                    learn_time=learn_time,
                    loss_dict=losses,
                    stats_dict=stats,
                )
                if it % runner.cfg["save_interval"] == 0:
                    runner.save(os.path.join(runner.logger.log_dir, f"model_{it}.pt"))
            if time_limit_s and time.perf_counter() - start_time > time_limit_s:
                stopped_by.setdefault("reason", "time limit")
            if stopped_by and it + 1 < total_it:
                for runner in runners:
                    runner.save(os.path.join(runner.logger.log_dir, f"model_{it}.pt"))
                    runner.logger.stop_logging_writer()
                return False
        for runner in runners:
            if runner.current_learning_iteration is not None:
                runner.save(os.path.join(runner.logger.log_dir, f"model_{runner.current_learning_iteration}.pt"))
    except BaseException:
        for runner in runners:
            runner.logger.abort_logging_writer()
        raise
    for runner in runners:
        runner.logger.stop_logging_writer()
    return True
