"""Train DPG-DDPG (or an ablation variant) on a task: rsl_rl's runner over ArmEnv's worlds.

Each iteration collects 8 control steps of every world into the replay buffer, then runs the gradient steps of
the algorithm box (critic, actor, perception, curiosity). rsl_rl's logger prints progress (steps/s, rewards, losses,
the perception error, the means of α and β, λ_t) and writes TensorBoard events; checkpoints ``model_<it>.pt`` go
to ``--log-dir`` atomically, every ``save_interval`` iterations and at the end; ``--resume CKPT`` continues from one.
``--seed`` seeds Python, NumPy, torch and every Warp draw of the simulation.

    python scripts/train.py [--task grasp|place|assembly] [--variant dpg_ddpg|no_dpg|no_attn|no_im|standard_ddpg]
                            [--num-envs N] [--device cpu|cuda:0] [--seed S] [--max-iterations K] [--log-dir DIR]
                            [--resume CKPT] [--episode-length-s T] [--buffer-capacity C] [--batch-size B]
                            [--updates-per-iteration U] [--save-interval K] [--time-limit-s T] [--cuda-graph]
                            [--plain-critic] [--privileged-actor] [--gain-floor F]

With no arguments: the full method on the grasp task on the best device present (1024 worlds on a GPU, 16 on the
CPU), 1000 iterations, logs under ``runs/``. ``--time-limit-s T`` stops a run early, after the iteration that
passes T seconds, with a checkpoint; ``summary.json`` then says ``"complete": false``, and ``--resume`` continues it
(the curve and the training time so far travel in the checkpoint; the replay buffer does not, and refills). SIGINT or
SIGTERM during training does the same at the end of the iteration under way (``"stopped_by"`` names the signal), so
that a run killed by a job limit keeps its work; a second signal stops at once.
Under ``torchrun --nproc_per_node=K scripts/train.py ...`` each process
steps ``--num-envs`` worlds of its own (seed + rank) on GPU ``LOCAL_RANK`` (or the CPU, over gloo), the gradients are
averaged over the processes, and rank 0 alone writes logs, checkpoints and the summary.
"""

import os
import signal
import sys
import time

from arm_warp.cli import (
    ArgumentParser,
    fail,
    positive_float,
    positive_int,
    provenance,
    quiet_warp,
    warp_device,
    write_json,
)


def main(argv: list[str] | None = None) -> int:
    from arm_warp.rl.config import VARIANT_NAMES
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="train.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, default="grasp")
    parser.add_argument("--variant", choices=VARIANT_NAMES, default="dpg_ddpg")
    parser.add_argument("--num-envs", type=positive_int, default=None, help="worlds (default 1024 on GPU, 16 on CPU)")
    parser.add_argument("--device", type=warp_device, default=None, help="default: cuda:0 if present, else cpu")
    parser.add_argument("--seed", type=int, default=42)
    parser.add_argument("--max-iterations", type=positive_int, default=1000)
    parser.add_argument("--log-dir", default=None, help="default: runs/<task>_<variant>_<date-time>")
    parser.add_argument("--resume", default=None, help="checkpoint to continue from")
    parser.add_argument(
        "--episode-length-s", type=positive_float, default=None, help="time limit of an episode in seconds (default 8)"
    )
    parser.add_argument(
        "--buffer-capacity", type=positive_int, default=None, help="replay capacity in transitions (default 10^6, §2.5)"
    )
    parser.add_argument("--save-interval", type=positive_int, default=None, help="iterations between checkpoints (50)")
    parser.add_argument(
        "--time-limit-s",
        type=positive_float,
        default=None,
        help="stop after the iteration that passes this many seconds, with a checkpoint to resume",
    )
    parser.add_argument("--batch-size", type=positive_int, default=None, help="transitions per gradient step (256)")
    parser.add_argument(
        "--updates-per-iteration",
        type=positive_int,
        default=None,
        help="gradient steps after each 8 env steps of every world (default 16)",
    )
    parser.add_argument(
        "--plain-critic", action="store_true", help="the critic reads the state of eq. 1 only, not the true target pose"
    )
    parser.add_argument(
        "--cuda-graph", action="store_true", help="on a GPU, replay an iteration's gradient steps as one CUDA graph"
    )
    parser.add_argument(
        "--privileged-actor",
        action="store_true",
        help="diagnostic: the actor also reads the true target pose (perfect perception)",
    )
    parser.add_argument(
        "--gain-floor",
        type=_gain_floor,
        default=None,
        help="least policy-chosen gain of each modality, in [0, 1/3) (default 0)",
    )
    quiet_warp()
    args = parser.parse_args(argv)

    import dataclasses
    import random

    import numpy as np
    import torch
    import warp as wp

    from arm_warp.rl.config import VARIANTS, TrainConfig, to_rsl_rl
    from arm_warp.rl.runner import CheckpointError, DpgRunner, read_checkpoint
    from arm_warp.rl.vec_env import ArmVecEnv
    from arm_warp.sim import assets
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    # Under torchrun: one process per GPU (or CPU rank), each with its own worlds and seed; rank 0 alone writes.
    world_size, rank = int(os.getenv("WORLD_SIZE", "1")), int(os.getenv("RANK", "0"))
    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    if world_size > 1 and device.startswith("cuda"):
        device = f"cuda:{os.getenv('LOCAL_RANK', '0')}"
    if args.time_limit_s and world_size > 1:
        fail(parser.prog, "--time-limit-s is for one process: ranks that stopped at different iterations would hang")
    seed = args.seed + rank
    num_envs = args.num_envs or (1024 if device.startswith("cuda") else 16)
    log_dir = args.log_dir or os.path.join("runs", f"{args.task}_{args.variant}_{time.strftime('%Y%m%d-%H%M%S')}")
    if args.resume:
        try:
            resumed = read_checkpoint(args.resume, "cpu")
            variant = resumed.get("variant")
        except CheckpointError as exc:
            fail(parser.prog, f"--resume: {exc}")
        if variant != args.variant:
            fail(parser.prog, f"--resume: {args.resume} is a {variant} checkpoint; pass --variant {variant}")

    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds any library that draws from the legacy global generator
    torch.manual_seed(seed)
    try:
        env_config = EnvConfig(task=args.task, seed=seed)
        if args.episode_length_s:
            env_config = dataclasses.replace(env_config, episode_length_s=args.episode_length_s)
        env = ArmEnv(env_config, num_envs, device=device)
    except assets.AssetError as exc:
        fail(parser.prog, str(exc))
    vec_env = ArmVecEnv(env)
    changes = {
        "buffer_capacity": args.buffer_capacity,
        "batch_size": args.batch_size,
        "updates_per_iteration": args.updates_per_iteration,
        "asymmetric_critic": False if args.plain_critic else None,
        "cuda_graph": True if args.cuda_graph else None,
        "privileged_actor": True if args.privileged_actor else None,
        "gain_floor": args.gain_floor,
    }
    config = TrainConfig(variant=VARIANTS[args.variant]).with_algorithm(
        **{k: v for k, v in changes.items() if v is not None}
    )
    if args.save_interval:
        config = dataclasses.replace(config, save_interval=args.save_interval)
    runner = DpgRunner(vec_env, to_rsl_rl(config), log_dir=log_dir, device=vec_env.device)
    # The curve and the training time so far travel in every checkpoint, so that a resumed run reports all of it.
    progress = {"curve": [], "train_wall_s": 0.0, "segments": 1}
    runner.run_info = {
        "task": args.task,
        "num_envs": num_envs,
        "seed": args.seed,
        "world_size": world_size,
        "env_config": dataclasses.asdict(env.config),
        "progress": progress,
    }
    if args.resume:
        try:
            runner.load(args.resume)
        except CheckpointError as exc:
            fail(parser.prog, str(exc))
        previous = resumed.get("run") or {}
        if "progress" in previous:
            progress.update(previous["progress"], segments=previous["progress"]["segments"] + 1)
        print(f"resumed from {args.resume} at iteration {runner.current_learning_iteration}")
    start_iteration = runner.current_learning_iteration
    start_env_steps, start_updates = runner.alg.num_env_steps, runner.alg.num_updates
    made_by = provenance(device)  # the commit this run started from, not whatever HEAD is when it ends
    start = time.perf_counter()
    wall_before = progress["train_wall_s"]

    stopped_by: dict[str, str] = {}

    def on_signal(signum, frame):
        if stopped_by:  # a second signal: stop now
            raise KeyboardInterrupt
        stopped_by["reason"] = signal.Signals(signum).name
        print(f"{signal.Signals(signum).name}: stopping with a checkpoint at the end of this iteration", flush=True)

    def record(runner, iteration, losses, stats):
        """The training curve: cumulative env steps, finished and successful episodes and training seconds after each
        iteration (of this process's worlds; under torchrun, rank 0's); past ``--time-limit-s`` or after a signal
        (``on_signal``), a checkpoint and a stop."""
        alg = runner.alg
        progress["train_wall_s"] = round(wall_before + time.perf_counter() - start, 2)
        progress["curve"].append(
            {
                "iteration": iteration,
                "env_steps": alg.num_env_steps * num_envs,
                "episodes": int(alg.episodes),
                "successes": int(alg.successes),
                "wall_s": progress["train_wall_s"],
            }
        )
        if args.time_limit_s and time.perf_counter() - start > args.time_limit_s:
            stopped_by.setdefault("reason", "time limit")
        if stopped_by and iteration + 1 < last_iteration:
            if rank == 0:
                runner.save(os.path.join(log_dir, f"model_{iteration}.pt"))
            raise _Stop

    runner.iteration_callbacks.append(record)
    last_iteration = (start_iteration + 1 if start_iteration is not None else 0) + args.max_iterations
    complete = True
    handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner.learn(args.max_iterations)  # the worlds' first episodes staggered (DpgRunner.learn)
    except _Stop:
        complete = False
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)
    wall_s = time.perf_counter() - start
    env_steps = (runner.alg.num_env_steps - start_env_steps) * num_envs * world_size
    updates = runner.alg.num_updates - start_updates
    summary = {
        **made_by,
        "task": args.task,
        "variant": args.variant,
        "num_envs": num_envs,
        "world_size": world_size,
        "seed": args.seed,
        "resumed_from_iteration": start_iteration,
        "iterations": args.max_iterations,
        "complete": complete,
        "stopped_by": None if complete else stopped_by["reason"],
        "last_iteration": runner.current_learning_iteration,
        "train_wall_s": progress["train_wall_s"],
        "segments": progress["segments"],
        "wall_s": round(wall_s, 2),
        "env_steps": env_steps,
        "env_steps_per_s": round(env_steps / wall_s, 2),
        "gradient_updates": updates,
        "gradient_updates_per_s": round(updates / wall_s, 2),
        "total_env_steps": runner.alg.num_env_steps * num_envs * world_size,
        "total_gradient_updates": runner.alg.num_updates,
        "buffer_capacity": config.algorithm.buffer_capacity,
        "batch_size": config.algorithm.batch_size,
        "updates_per_iteration": config.algorithm.updates_per_iteration,
        "checkpoint": os.path.join(log_dir, f"model_{runner.current_learning_iteration}.pt"),
        "curve": progress["curve"],
    }
    if rank != 0:
        return 0
    write_json(os.path.join(log_dir, "summary.json"), summary)
    if not complete:
        why = f"--time-limit-s {args.time_limit_s:g}" if stopped_by["reason"] == "time limit" else stopped_by["reason"]
        print(
            f"stopped at iteration {runner.current_learning_iteration} after {why}; "
            f"resume with --resume {summary['checkpoint']}"
        )
    print(
        f"{env_steps} env steps and {updates} gradient updates in {wall_s:.1f} s "
        f"({summary['env_steps_per_s']} env steps/s, {summary['gradient_updates_per_s']} updates/s); "
        f"checkpoints, TensorBoard events and summary.json in {log_dir}"
    )
    return 0


def _gain_floor(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1/3), got {text!r}") from None
    if not 0.0 <= value < 1.0 / 3.0:
        raise argparse.ArgumentTypeError(f"a gain floor lies in [0, 1/3) (three gains sum to 1), got {value}")
    return value


class _Stop(Exception):
    """``--time-limit-s`` has passed, or a signal came: the run stops with a checkpoint to resume from."""


if __name__ == "__main__":
    sys.exit(main())
