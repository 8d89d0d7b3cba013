"""Train several runs at once, in one process over one env (``arm_warp.rl.population``): each RUN a quoted list of
train.py's run options (its config fields, ``--log-dir``, ``--resume``), each trained on its own ``--num-envs``
worlds as train.py would train it alone with its seed and reward arm, with its own checkpoints and ``summary.json``.
The runs share the env (every env option but the seed and ``--reward.arm`` must agree), the device, the iterations
and the stop: a time limit or a signal stops them all with their checkpoints, and they resume together
(``--resume`` in every RUN, or in none).
``scripts/ablation.py --population`` runs the cells of a grid this way.

    python scripts/train_population.py [--num-envs N] [--device D] [--max-iterations K] [--time-limit-s T]
                                       "RUN OPTIONS" "RUN OPTIONS" ...
e.g.  python scripts/train_population.py --num-envs 16 --max-iterations 20 \\
          "--variant dpg_ddpg --seed 42 --log-dir runs/p/a" "--variant no_im --seed 123 --log-dir runs/p/b"
"""

import dataclasses
import shlex
import sys

from arm_warp.cli import ArgumentParser, fail, positive_float, positive_int, quiet_warp, warp_device
from arm_warp.rl.options import add_run_options, run_configs


def _differences(a, b, prefix: str = "") -> list[tuple[str, object, object]]:
    """The fields (dotted names) in which the dataclasses ``a`` and ``b`` of one type differ, with both values."""
    out = []
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if x == y:
            continue
        if dataclasses.is_dataclass(x) and type(x) is type(y):
            out += _differences(x, y, f"{prefix}{field.name}.")
        else:
            out.append((prefix + field.name, x, y))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="train_population.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="RUN", help="one run's train.py options, quoted")
    parser.add_argument(
        "--num-envs", type=positive_int, default=None, help="worlds a run (default 1024 on GPU, 16 on CPU)"
    )
    parser.add_argument("--device", type=warp_device, default=None, help="default: cuda:0 if present, else cpu")
    parser.add_argument("--max-iterations", type=positive_int, default=1000, help="(default: 1000)")
    parser.add_argument(
        "--time-limit-s",
        type=positive_float,
        default=None,
        help="stop after the iteration that passes this many seconds, with every run's checkpoint",
    )
    quiet_warp()
    args = parser.parse_args(argv)
    run_parser = ArgumentParser(prog="train_population.py RUN", add_help=False)
    add_run_options(run_parser)
    members, env_configs = [], []
    for text in args.runs:
        try:
            options = run_parser.parse_args(shlex.split(text))
        except SystemExit:
            return 2  # the run parser said what was wrong in one line
        if options.log_dir is None:
            fail(parser.prog, f"each RUN needs its --log-dir: {text!r} has none", 2)
        try:
            env_config, config = run_configs(options)
        except ValueError as exc:
            fail(parser.prog, f"{text!r}: {exc}", 2)
        members.append((config, options))
        env_configs.append(env_config)
    first = env_configs[0].shared()
    for i, env_config in enumerate(env_configs[1:], start=2):
        if env_config.shared() != first:
            differing = ", ".join(
                f"{name} {b!r} against run 1's {a!r}" for name, a, b in _differences(first, env_config.shared())
            )
            fail(
                parser.prog,
                "the runs of a population share one env: their env options (all but --seed and --reward.arm) must "
                f"agree; run {i} has {differing}",
                2,
            )

    import warp as wp

    from arm_warp.rl.population import PopulationRun, train_population
    from arm_warp.rl.runner import CheckpointError
    from arm_warp.sim.assets import AssetError

    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    num_envs = args.num_envs or (1024 if device.startswith("cuda") else 16)
    runs = [
        PopulationRun(config=c, log_dir=o.log_dir, resume=o.resume, reward_arm=e.reward.arm)
        for (c, o), e in zip(members, env_configs, strict=True)
    ]
    try:
        summaries = train_population(
            runs,
            env_configs[0],
            num_envs=num_envs,
            device=device,
            max_iterations=args.max_iterations,
            time_limit_s=args.time_limit_s,
        )
    except (AssetError, CheckpointError, ValueError) as exc:
        fail(parser.prog, str(exc))
    for run, summary in zip(runs, summaries, strict=True):
        state = (
            "complete"
            if summary["complete"]
            else f"stopped ({summary['stopped_by']}): resume with {summary['checkpoint']}"
        )
        print(
            f"{run.log_dir}: iteration {summary['last_iteration']}, {summary['env_steps']} env steps, "
            f"{summary['gradient_updates']} updates, {state}"
        )
    total = sum(s["env_steps"] for s in summaries)
    wall = max(s["wall_s"] for s in summaries)
    print(f"{len(runs)} runs: {total} env steps in {wall} s ({total / wall:.0f} env steps/s together)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
