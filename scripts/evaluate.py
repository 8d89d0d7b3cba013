"""Evaluate a checkpoint: SR, SR-hard, perception RMSE by occlusion, steps to success, robustness decay.

Runs the checkpoint's deterministic policy for ``--episodes`` episodes with the disturbances of Table 3, then for
``--sweep-episodes`` at each disturbance level of ``--levels`` (held, see ``arm_warp.rl.evaluation``), and writes
the metrics, each with its episode count, and the decay coefficient of SR over the levels as JSON. The env is the
checkpoint's own (its task, world count and configuration) unless ``--task`` or ``--num-envs`` say otherwise; the
seed of the evaluation's draws is the run's seed + 10000, so that no evaluation episode repeats a training one.

    python scripts/evaluate.py --checkpoint CKPT [--task T] [--num-envs N] [--episodes E] [--sweep-episodes E]
                               [--levels X ...] [--device D] [--seed S] [--out FILE.json]
"""

import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_int, provenance, quiet_warp, warp_device, write_json


def _level(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a disturbance level lies in [0, 1], got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="evaluate.py", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--task", choices=TASKS, default=None, help="default: the checkpoint's")
    parser.add_argument("--num-envs", type=positive_int, default=None, help="default: the checkpoint's")
    parser.add_argument("--episodes", type=positive_int, default=1024, help="under Table 3 (default 1024)")
    parser.add_argument("--sweep-episodes", type=int, default=256, help="per level (default 256; 0: no sweep)")
    parser.add_argument("--levels", type=_level, nargs="+", default=[0.0, 0.25, 0.5, 0.75, 1.0])
    parser.add_argument("--device", type=warp_device, default=None, help="default: cuda:0 if present, else cpu")
    parser.add_argument("--seed", type=int, default=None, help="default: the run's seed + 10000")
    parser.add_argument("--out", default=None, help="JSON file (default: print only)")
    quiet_warp()
    args = parser.parse_args(argv)
    if args.out and not os.path.isdir(os.path.dirname(os.path.abspath(args.out))):
        fail(parser.prog, f"--out: the folder of {args.out} does not exist")
    if args.sweep_episodes and len(set(args.levels)) < 2:
        fail(parser.prog, "--levels: the sweep needs at least two distinct levels (or pass --sweep-episodes 0)")

    import dataclasses

    import torch
    import warp as wp

    from arm_warp.rl import evaluation
    from arm_warp.rl.runner import CheckpointError, read_checkpoint
    from arm_warp.rl.vec_env import ArmVecEnv
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    try:
        loaded = read_checkpoint(args.checkpoint, "cpu" if device == "cpu" else device)
    except CheckpointError as exc:
        fail(parser.prog, str(exc))
    run = loaded.get("run")
    if not run or "train_config" not in loaded:
        fail(parser.prog, f"{args.checkpoint} holds no run description; it was written before evaluate.py existed")
    seed = args.seed if args.seed is not None else run["seed"] + 10000
    saved = EnvConfig.from_dict(run["env_config"])
    config = dataclasses.replace(saved, task=args.task or run["task"], seed=seed)
    num_envs = args.num_envs or run["num_envs"]
    torch.manual_seed(seed)
    vec_env = ArmVecEnv(ArmEnv(config, num_envs, device=device))
    try:
        policy = evaluation.load_policy(loaded, vec_env)
    except (KeyError, RuntimeError, ValueError) as exc:
        fail(parser.prog, f"{args.checkpoint} does not fit this env: {exc}")

    start = time.perf_counter()
    table3 = evaluation.summarize(evaluation.run_episodes(vec_env, policy, args.episodes))
    print(
        f"Table 3 disturbances: SR {table3['sr']:.3f} over {table3['episodes']} episodes, "
        f"SR-hard {_fmt(table3['sr_hard'])} over {table3['episodes_hard']}, "
        f"pose RMSE {_fmt(table3['pose_rmse_mm'])} mm"
    )
    sweep, decay = [], None
    if args.sweep_episodes:
        for level in args.levels:
            metrics = evaluation.summarize(evaluation.run_episodes(vec_env, policy, args.sweep_episodes, level=level))
            sweep.append({"level": level, **metrics})
            print(f"level {level:.2f}: SR {metrics['sr']:.3f} over {metrics['episodes']} episodes")
        decay = evaluation.decay_coefficient([s["level"] for s in sweep], [s["sr"] for s in sweep])
        print(f"robustness decay coefficient {decay['k']:.4f} ± {_fmt(decay['se'])}")
    report = {
        **provenance(device),
        "checkpoint": args.checkpoint,
        "run": {k: v for k, v in run.items() if k != "env_config"},
        "variant": loaded["variant"],
        "task": config.task,
        "num_envs": num_envs,
        "seed": seed,
        "wall_s": round(time.perf_counter() - start, 2),
        "table3": table3,
        "sweep": sweep,
        "decay": decay,
    }
    if args.out:
        write_json(args.out, report)
    return 0


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


if __name__ == "__main__":
    sys.exit(main())
