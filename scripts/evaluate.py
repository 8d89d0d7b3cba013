"""Evaluate a checkpoint: SR, SR-hard, perception RMSE by occlusion, steps to success, robustness decay.

Runs the checkpoint's deterministic policy for ``--episodes`` episodes with the disturbances of Table 3, then for
``--sweep-episodes`` at each disturbance level of ``--levels`` (held, see ``arm_warp.rl.evaluation``), and writes
the metrics, each with its episode count, and the decay coefficient of SR over the levels as JSON. The env is the
checkpoint's own (its task, world count and configuration) unless ``--task`` or ``--num-envs`` say otherwise; the
seed of the evaluation's draws is the run's seed + 10000, so that no evaluation episode repeats a training one.

``--target-policy`` evaluates each checkpoint's target policy (the Polyak average, ``tau``, of its perception and
actor that its TD targets read) in place of its online one.

Several checkpoints (``--checkpoint C1 C2 …``, ``--out F1 F2 …``) are evaluated at once over one env, each on its
own block of worlds drawing and rewarded as its solo evaluation would (their task, worlds and env config must agree,
but for the seed and the reward arm): each gets the metrics it gets alone.

    python scripts/evaluate.py --checkpoint CKPT [CKPT ...] [--task T] [--num-envs N] [--episodes E]
                               [--sweep-episodes E] [--levels X ...] [--device D] [--seed S] [--out FILE.json ...]
                               [--target-policy]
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
    parser.add_argument("--checkpoint", required=True, nargs="+", help="one, or several to evaluate at once")
    parser.add_argument("--task", choices=TASKS, default=None, help="default: the checkpoint's")
    parser.add_argument("--num-envs", type=positive_int, default=None, help="default: the checkpoint's")
    parser.add_argument("--episodes", type=positive_int, default=1024, help="under Table 3 (default 1024)")
    parser.add_argument("--sweep-episodes", type=int, default=256, help="per level (default 256; 0: no sweep)")
    parser.add_argument("--levels", type=_level, nargs="+", default=[0.0, 0.25, 0.5, 0.75, 1.0])
    parser.add_argument("--device", type=warp_device, default=None, help="default: cuda:0 if present, else cpu")
    parser.add_argument("--seed", type=int, default=None, help="default: the run's seed + 10000")
    parser.add_argument("--out", default=None, nargs="+", help="JSON file, one a checkpoint (default: print only)")
    parser.add_argument(
        "--target-policy",
        action="store_true",
        help="evaluate each checkpoint's target policy (the Polyak average of its perception and actor that its TD "
        "targets read) instead of its online one",
    )
    quiet_warp()
    args = parser.parse_args(argv)
    outs = args.out or [None] * len(args.checkpoint)
    if len(outs) != len(args.checkpoint):
        fail(parser.prog, f"--out: one file a checkpoint ({len(args.checkpoint)}), got {len(outs)}", 2)
    if args.seed is not None and len(args.checkpoint) > 1:
        fail(parser.prog, "--seed: several checkpoints are each evaluated with their own run's seed + 10000", 2)
    for out in outs:
        if out and not os.path.isdir(os.path.dirname(os.path.abspath(out))):
            fail(parser.prog, f"--out: the folder of {out} does not exist")
    if args.sweep_episodes and len(set(args.levels)) < 2:
        fail(parser.prog, "--levels: the sweep needs at least two distinct levels (or pass --sweep-episodes 0)")

    import dataclasses

    import torch
    import warp as wp

    from arm_warp.rl import evaluation
    from arm_warp.rl.runner import CheckpointError, read_run_checkpoint
    from arm_warp.rl.vec_env import ArmVecEnv, split
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    checkpoints = []
    for path in args.checkpoint:
        try:
            loaded = read_run_checkpoint(path, "cpu" if device == "cpu" else device)
        except CheckpointError as exc:
            fail(parser.prog, str(exc))
        checkpoints.append(loaded)
    runs = [loaded["run"] for loaded in checkpoints]
    seeds = [args.seed if args.seed is not None else run["seed"] + 10000 for run in runs]
    configs = [
        dataclasses.replace(EnvConfig.from_dict(run["env_config"]), task=args.task or run["task"], seed=0)
        for run in runs
    ]
    sizes = [args.num_envs or run["num_envs"] for run in runs]
    if any(c.shared() != configs[0].shared() for c in configs) or len(set(sizes)) > 1:
        fail(
            parser.prog,
            "checkpoints evaluated at once share one env: their task, worlds and env config (but for the seed and "
            "the reward arm) must agree",
        )
    config, num_envs = dataclasses.replace(configs[0], seed=seeds[0]), sizes[0]
    torch.manual_seed(seeds[0])
    together = len(checkpoints) > 1
    arms = [c.reward.arm for c in configs] if together else None
    env = ArmEnv(
        config, num_envs * len(checkpoints), device=device, seeds=seeds if together else None, reward_arms=arms
    )
    vec_env = ArmVecEnv(env)
    blocks = split(vec_env, len(checkpoints)) if together else [vec_env]
    policies = []
    for path, loaded, block in zip(args.checkpoint, checkpoints, blocks, strict=True):
        try:
            policies.append(evaluation.load_policy(loaded, block, target=args.target_policy))
        except (KeyError, RuntimeError, ValueError) as exc:
            fail(parser.prog, f"{path} does not fit this env: {exc}")
    policy = evaluation.BlockPolicies(policies, num_envs) if together else policies[0]

    def metrics(episodes: int, level: float | None = None) -> list[dict]:
        """Each checkpoint's metrics of ``episodes`` episodes (of its own worlds)."""
        out = evaluation.run_episodes(vec_env, policy, episodes * len(checkpoints), level=level)
        return [evaluation.summarize(block) for block in evaluation.split_blocks(out, len(checkpoints))]

    start = time.perf_counter()
    table3 = metrics(args.episodes)
    sweeps: list[list[dict]] = [[] for _ in checkpoints]
    if args.sweep_episodes:
        for level in args.levels:
            for sweep, m in zip(sweeps, metrics(args.sweep_episodes, level), strict=True):
                sweep.append({"level": level, **m})
    wall_s = round(time.perf_counter() - start, 2)
    for path, loaded, seed, out, t3, sweep in zip(
        args.checkpoint, checkpoints, seeds, outs, table3, sweeps, strict=True
    ):
        name = f"{path}: " if together else ""
        print(
            f"{name}Table 3 disturbances: SR {t3['sr']:.3f} over {t3['episodes']} episodes, "
            f"SR-hard {_fmt(t3['sr_hard'])} over {t3['episodes_hard']}, pose RMSE {_fmt(t3['pose_rmse_mm'])} mm, "
            f"close turn {_fmt(t3['close_turn_deg'])} deg over {t3['closes_counted']} closes"
        )
        for level in sweep:
            print(f"{name}level {level['level']:.2f}: SR {level['sr']:.3f} over {level['episodes']} episodes")
        decay = None
        if sweep:
            decay = evaluation.decay_coefficient([s["level"] for s in sweep], [s["sr"] for s in sweep])
            print(f"{name}robustness decay coefficient {decay['k']:.4f} ± {_fmt(decay['se'])}")
        report = {
            **provenance(device),
            "checkpoint": path,
            "policy": "target" if args.target_policy else "online",
            "run": {k: v for k, v in loaded["run"].items() if k != "env_config"},
            "variant": loaded["variant"],
            "task": config.task,
            "num_envs": num_envs,
            "seed": seed,
            "wall_s": wall_s,
            "table3": t3,
            "sweep": sweep,
            "decay": decay,
        }
        if together:
            report["evaluated_with"] = list(args.checkpoint)
        if out:
            write_json(out, report)
    return 0


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


if __name__ == "__main__":
    sys.exit(main())
