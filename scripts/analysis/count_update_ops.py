"""Top-level torch ops in one gradient step of DpgDdpg (the CPU profiler): the launch count of the update.

Builds ``--num-envs`` grasp worlds, the default ``dpg_ddpg`` configuration but batch ``--batch-size`` and one update an
iteration; trains ``--iterations`` iterations to fill the replay, runs ``--warmup-updates`` more gradient steps, then
profiles one step with the actor's update and one without (the critic's alone: the actor's comes every
``policy_delay`` steps). Prints each count and the most frequent ops; ``--out`` also writes the printout, under a line
of provenance (``results/bench/update_ops_cpu.txt``).

    python scripts/analysis/count_update_ops.py [--num-envs 4] [--batch-size 32] [--iterations 3]
                                                [--steps-per-iteration 8] [--warmup-updates 3] [--device cpu]
                                                [--out FILE.txt]
"""

from __future__ import annotations

import collections
import sys

from arm_warp.cli import ArgumentParser, positive_int, provenance, quiet_warp, warp_device, write_text


def count_ops(step) -> collections.Counter:
    """The top-level ops (those without a parent op) that ``step()`` runs, by name, under the CPU profiler."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
    return collections.Counter(e.name for e in prof.events() if e.cpu_parent is None)


def measure(args) -> list[str]:
    """The printout: for the step with the actor and the critic's alone, the op count and the most frequent ops."""
    import torch

    from arm_warp.rl.config import VARIANTS, AlgorithmConfig, TrainConfig, to_rsl_rl
    from arm_warp.rl.runner import DpgRunner
    from arm_warp.rl.vec_env import ArmVecEnv
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    torch.manual_seed(0)
    vec = ArmVecEnv(ArmEnv(EnvConfig(task="grasp", seed=7), args.num_envs, device=args.device))
    algorithm = AlgorithmConfig(
        batch_size=args.batch_size, updates_per_iteration=1, warmup_steps=1, buffer_capacity=4096
    )
    config = TrainConfig(
        variant=VARIANTS["dpg_ddpg"], algorithm=algorithm, steps_per_iteration=args.steps_per_iteration
    )
    runner = DpgRunner(vec, to_rsl_rl(config), log_dir=None, device=vec.device)
    runner.learn(args.iterations)
    alg = runner.alg
    for i in range(args.warmup_updates):
        alg._update_step(update_actor=i % alg.cfg.policy_delay == 0)
    lines = []
    for what, update_actor in (("critic and actor", True), ("critic only", False)):
        ops = count_ops(lambda update_actor=update_actor: alg._update_step(update_actor=update_actor))
        lines.append(f"top-level ops in one update ({what}): {sum(ops.values())}")
        lines.append("most frequent: " + ", ".join(f"{name} {n}" for name, n in ops.most_common(8)))
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="count_update_ops.py", description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=positive_int, default=4)
    parser.add_argument("--batch-size", type=positive_int, default=32)
    parser.add_argument("--iterations", type=positive_int, default=3, help="training iterations before the count")
    parser.add_argument("--steps-per-iteration", type=positive_int, default=8)
    parser.add_argument("--warmup-updates", type=int, default=3, help="gradient steps between training and count")
    parser.add_argument("--device", type=warp_device, default="cpu")
    parser.add_argument("--out", help="also write the printout to this file")
    quiet_warp()
    args = parser.parse_args(argv)
    if args.warmup_updates < 0:
        parser.error(f"--warmup-updates must be 0 or more, got {args.warmup_updates}")
    lines = measure(args)
    text = "\n".join(lines) + "\n"
    if args.out:
        p = provenance(args.device)
        header = f"# {p['command']}, git commit {p['git_commit']}, {p['date']}, {p['device_name']}\n"
        write_text(args.out, header + text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
