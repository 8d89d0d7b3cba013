"""One training run: the env, the learner, rsl_rl's loop, checkpoints that survive a stop, and the run's summary.

``train`` is what ``scripts/train.py`` runs. Each iteration collects ``steps_per_iteration`` control steps of every
world into the replay buffer, then runs the gradient steps of the algorithm box (critic, actor, perception,
curiosity); rsl_rl's logger prints progress and writes TensorBoard events; checkpoints ``model_<it>.pt`` go to the log
folder atomically every ``save_interval`` iterations and at the end. A run stops early, with a checkpoint, after the
iteration that passes ``time_limit_s`` or that a SIGINT or SIGTERM arrives in (a second signal stops at once), so that a
run killed by a job limit keeps its work; resuming from that checkpoint continues it (the training curve, the
training time so far and the learner's random stream travel in the checkpoint; the replay buffer does not, and
refills, and the env starts afresh from its seed). ``RunRecord`` (the curve, the summary) and ``stop_requests`` (the
signals) serve a population of runs (``population.py``) as well.

Under ``torchrun`` each process steps its own worlds (seed + rank) on GPU ``LOCAL_RANK`` (or the CPU, over gloo), the
gradients are averaged over the processes, and rank 0 alone writes logs, checkpoints and the summary.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import random
import signal
import time

import numpy as np
import torch

from ..cli import provenance, write_json
from ..sim.config import EnvConfig
from ..sim.env import ArmEnv
from . import demonstrations
from .config import TrainConfig, to_rsl_rl
from .runner import CheckpointError, DpgRunner, read_checkpoint
from .vec_env import ArmVecEnv, split


class _Stop(Exception):
    """The time limit has passed, or a signal came: the run stops with a checkpoint to resume from."""


def distributed_rank() -> tuple[int, int]:
    """``(world_size, rank)`` of this process under ``torchrun``; ``(1, 0)`` alone."""
    return int(os.getenv("WORLD_SIZE", "1")), int(os.getenv("RANK", "0"))


def train(
    config: TrainConfig,
    env_config: EnvConfig,
    *,
    num_envs: int,
    device: str,
    max_iterations: int,
    log_dir: str,
    resume: str | None = None,
    time_limit_s: float | None = None,
) -> dict:
    """Train ``config`` on ``num_envs`` worlds of ``env_config`` for ``max_iterations`` iterations (after the resumed
    checkpoint's, if any); returns the run's summary, which rank 0 also writes to ``log_dir/summary.json``.

    Raises:
        CheckpointError: ``resume`` is not a checkpoint of this run's variant and settings.
        ValueError: A setting the run cannot go with (one sentence).
    """
    config.validate()
    demo_episodes = demonstrations.check([config], env_config)
    world_size, rank = distributed_rank()
    if world_size > 1 and device.startswith("cuda"):
        device = f"cuda:{os.getenv('LOCAL_RANK', '0')}"
    if time_limit_s and world_size > 1:
        raise ValueError("a time limit is for one process: ranks that stopped at different iterations would hang")
    if resume:
        saved = read_checkpoint(resume, "cpu")
        if saved.get("variant") != config.variant.name:
            raise CheckpointError(f"{resume} is a {saved.get('variant')} checkpoint, not a {config.variant.name} one")
    seed = config.seed + rank
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds any library that draws from the legacy global generator
    torch.manual_seed(seed)
    env = ArmEnv(dataclasses.replace(env_config, seed=seed), num_envs, device=device)
    vec_env = ArmVecEnv(env)
    runner = DpgRunner(vec_env, to_rsl_rl(config), log_dir=log_dir, device=vec_env.device)
    run = RunRecord(runner, config, env.config, num_envs=num_envs, world_size=world_size)
    if resume:
        run.resume(resume, saved)
    if demo_episodes:
        (run.demonstrations,) = demonstrations.record(vec_env, split(vec_env, 1), [runner.alg], demo_episodes)
    run.start(device)
    last_iteration = run.first_iteration + max_iterations

    def record(runner, iteration, losses, stats):
        """The training curve; past the time limit or after a signal, a checkpoint and a stop."""
        run.record(iteration)
        if time_limit_s and time.perf_counter() - run.start_time > time_limit_s:
            stopped_by.setdefault("reason", "time limit")
        if stopped_by and iteration + 1 < last_iteration:
            if rank == 0:
                runner.save(os.path.join(log_dir, f"model_{iteration}.pt"))
            raise _Stop

    runner.iteration_callbacks.append(record)
    complete = True
    with stop_requests() as stopped_by:
        try:
            runner.learn(max_iterations)  # the worlds' first episodes staggered (DpgRunner.learn)
        except _Stop:
            complete = False
    summary = run.summary(max_iterations, stopped_by=None if complete else stopped_by["reason"])
    if rank == 0:
        write_json(os.path.join(log_dir, "summary.json"), summary)
    return summary


@contextlib.contextmanager
def stop_requests():
    """SIGINT and SIGTERM, while in the block, ask for a stop at the end of the iteration: the dict yielded gets its
    ``reason`` (a second signal stops at once)."""
    stopped_by: dict[str, str] = {}

    def on_signal(signum, frame):
        if stopped_by:  # a second signal: stop now
            raise KeyboardInterrupt
        stopped_by["reason"] = signal.Signals(signum).name
        print(f"{signal.Signals(signum).name}: stopping with a checkpoint at the end of this iteration", flush=True)

    handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopped_by
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)


class RunRecord:
    """What one run (alone or in a population) carries in its checkpoints and reports: the training curve, the
    training time so far and the summary of its ``summary.json``.

    Args:
        runner: The run's runner; its ``run_info`` is set here.
        config: The run's configuration.
        env_config: The env config of the run's worlds (its seed the run's).
        num_envs: The run's worlds.
        world_size: Processes of a ``torchrun`` launch.
    """

    def __init__(
        self, runner: DpgRunner, config: TrainConfig, env_config: EnvConfig, *, num_envs: int, world_size: int
    ):
        self.runner, self.config, self.env_config = runner, config, env_config
        self.num_envs, self.world_size = num_envs, world_size
        # The curve and the training time so far travel in every checkpoint, so that a resumed run reports all of it.
        self.progress = {"curve": [], "train_wall_s": 0.0, "segments": 1}
        self.demonstrations: dict | None = None
        """What this segment's demonstrations were (``demonstrations.record``), before its training; None: none."""
        runner.run_info = {
            "task": env_config.task,
            "num_envs": num_envs,
            "seed": config.seed,
            "world_size": world_size,
            "env_config": dataclasses.asdict(env_config),
            "progress": self.progress,
        }

    def resume(self, path: str, saved: dict) -> None:
        """Load the checkpoint at ``path`` (``saved``: its contents) into the runner and the curve so far."""
        self.runner.load(path)
        previous = saved.get("run") or {}
        if "progress" in previous:
            self.progress.update(previous["progress"], segments=previous["progress"]["segments"] + 1)
        print(f"resumed from {path} at iteration {self.runner.current_learning_iteration}")

    def start(self, device: str) -> None:
        """Mark the start of this segment of training."""
        self.start_iteration = self.runner.current_learning_iteration
        self.first_iteration = self.start_iteration + 1 if self.start_iteration is not None else 0
        self.start_env_steps, self.start_updates = self.runner.alg.num_env_steps, self.runner.alg.num_updates
        self.made_by = provenance(device)  # the commit this run started from, not whatever HEAD is when it ends
        self.wall_before = self.progress["train_wall_s"]
        self.start_time = time.perf_counter()

    def record(self, iteration: int) -> None:
        """The training curve: cumulative env steps, finished and successful episodes and training seconds after
        ``iteration`` (of this process's worlds; under torchrun, rank 0's)."""
        alg = self.runner.alg
        self.progress["train_wall_s"] = round(self.wall_before + time.perf_counter() - self.start_time, 2)
        self.progress["curve"].append(
            {
                "iteration": iteration,
                "env_steps": alg.num_env_steps * self.num_envs,
                "episodes": int(alg.episodes),
                "successes": int(alg.successes),
                "wall_s": self.progress["train_wall_s"],
            }
        )

    def summary(self, iterations: int, *, stopped_by: str | None) -> dict:
        """The run's summary after ``iterations`` iterations of this segment; ``stopped_by``: why it stopped early."""
        runner, config, num_envs, world_size = self.runner, self.config, self.num_envs, self.world_size
        wall_s = time.perf_counter() - self.start_time
        env_steps = (runner.alg.num_env_steps - self.start_env_steps) * num_envs * world_size
        updates = runner.alg.num_updates - self.start_updates
        a = config.algorithm
        log_dir = runner.logger.log_dir
        return {
            **self.made_by,
            "task": self.env_config.task,
            "variant": config.variant.name,
            "num_envs": num_envs,
            "world_size": world_size,
            "seed": config.seed,
            "resumed_from_iteration": self.start_iteration,
            "iterations": iterations,
            "complete": stopped_by is None,
            "stopped_by": stopped_by,
            "last_iteration": runner.current_learning_iteration,
            "train_wall_s": self.progress["train_wall_s"],
            "segments": self.progress["segments"],
            "wall_s": round(wall_s, 2),
            "env_steps": env_steps,
            "env_steps_per_s": round(env_steps / wall_s, 2),
            "gradient_updates": updates,
            "gradient_updates_per_s": round(updates / wall_s, 2),
            "total_env_steps": runner.alg.num_env_steps * num_envs * world_size,
            "total_gradient_updates": runner.alg.num_updates,
            "buffer_capacity": a.buffer_capacity,
            "batch_size": a.batch_size,
            "updates_per_iteration": a.updates_per_iteration,
            "checkpoint": os.path.join(log_dir, f"model_{runner.current_learning_iteration}.pt"),
            "demonstrations": self.demonstrations,
            "curve": self.progress["curve"],
        }
