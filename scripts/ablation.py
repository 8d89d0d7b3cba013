"""Run the ablation study of §2.6 — variants × tasks × seeds, each trained and evaluated — and merge the results.

Each run trains with ``train.py`` for ``--budget`` iterations and evaluates its last checkpoint with
``evaluate.py``; its result file ``<task>_<variant>_seed<seed>.json`` goes to ``--out`` (see
``arm_warp.rl.study``), checkpoints and TensorBoard logs to ``--runs-dir``. A run whose file exists is skipped, so a
grid can be filled over several sittings and machines; then every file in ``--out`` is merged into ``summary.md``,
CSV tables and ``convergence_<task>_<reward arm>.png``, per task and reward arm (``--reward``: ``paper``, eq. 3 as
written, by default; ``shaped`` with the staged shaping; ``aligned`` with that and the wrist's alignment).
``--jobs K`` runs K cells at once (on one GPU, they share it). ``--population`` trains the runs of each task
together instead, in one process over one env (``scripts/train_population.py``: each run as it would train alone),
then evaluates each; ``--population-size K`` trains them K at a time (in the order seed, then variant), as many as
the GPU holds (a run's replay of C transitions takes C × 26.7 kB: two runs of 10⁶ fit an H100, four an H200), one
group after another.
``--demo-episodes``, ``--demo-bc-weight``, ``--control-dt`` and ``--exploration-std[-min]`` give every run of the grid
the same learner recipe (``results/sweeps/grasp_paper_25hz*``: one scripted episode a world, cloning at weight 1,
25 Hz, per-world stds in [0, 0.05]); each result file records its budget.
``--time-limit-s T`` stops training T seconds after the start, each run with a checkpoint (every 10 iterations
too, against a kill); called again, the script resumes every unfinished run with the iterations it still owes.

    python scripts/ablation.py [--tasks T ...] [--variants V ...] [--seeds S ...] [--budget ITERATIONS]
                               [--num-envs N] [--episodes E] [--sweep-episodes E] [--buffer-capacity C]
                               [--episode-length-s T] [--batch-size B] [--updates-per-iteration U]
                               [--reward paper|shaped|aligned] [--demo-episodes E [--demo-bc-weight W]]
                               [--control-dt DT] [--exploration-std S] [--exploration-std-min S] [--device D]
                               [--jobs K | --population [--population-size K]]
                               [--time-limit-s T]
                               [--out DIR] [--runs-dir DIR] [--merge-only | --no-merge]
"""

import dataclasses
import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_float, positive_int, quiet_warp, warp_device


def _recipe_configs(args) -> None:
    """Validate the env and learner settings the grid's runs get (``ValueError``: one sentence)."""
    from arm_warp.rl.config import AlgorithmConfig
    from arm_warp.sim.config import EnvConfig

    env = EnvConfig() if args.control_dt is None else EnvConfig(control_dt=args.control_dt)
    env.validate()
    names = ("demo_bc_weight", "exploration_std", "exploration_std_min")
    changes = {name: getattr(args, name) for name in names if getattr(args, name) is not None}
    dataclasses.replace(AlgorithmConfig(), **changes).validate()


def main(argv: list[str] | None = None) -> int:
    from arm_warp.rl.config import VARIANT_NAMES
    from arm_warp.sim.config import REWARD_ARMS
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="ablation.py", description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", choices=TASKS, nargs="+", default=list(TASKS))
    parser.add_argument("--variants", choices=VARIANT_NAMES, nargs="+", default=list(VARIANT_NAMES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[42, 123, 456, 789, 1024])
    parser.add_argument("--budget", type=positive_int, default=300, help="training iterations per run (default 300)")
    parser.add_argument("--num-envs", type=positive_int, default=None, help="default 1024 on GPU, 16 on CPU")
    parser.add_argument("--episodes", type=positive_int, default=1024, help="evaluation episodes (default 1024)")
    parser.add_argument("--sweep-episodes", type=int, default=256, help="per disturbance level (default 256)")
    parser.add_argument("--buffer-capacity", type=positive_int, default=1_000_000)
    parser.add_argument("--episode-length-s", type=positive_float, default=None)
    parser.add_argument("--batch-size", type=positive_int, default=None, help="default: train.py's (256)")
    parser.add_argument("--updates-per-iteration", type=positive_int, default=None, help="default: train.py's (16)")
    parser.add_argument("--cuda-graph", action="store_true", help="train with train.py's --cuda-graph")
    parser.add_argument(
        "--demo-episodes", type=int, default=0, help="scripted grasp episodes a world in each run's demonstrations"
    )
    parser.add_argument(
        "--demo-bc-weight",
        type=float,
        default=None,
        help="weight of the Q-filtered cloning of the demonstrations (default: train.py's, none)",
    )
    parser.add_argument("--control-dt", type=float, default=None, help="policy step [s] (default: the env's, 50 Hz)")
    parser.add_argument(
        "--exploration-std", type=float, default=None, help="largest per-world exploration std (default: train.py's)"
    )
    parser.add_argument(
        "--exploration-std-min", type=float, default=None, help="least per-world exploration std (default: train.py's)"
    )
    parser.add_argument(
        "--reward",
        choices=REWARD_ARMS,
        default="paper",
        help="reward arm: paper (eq. 3 as written, the default), shaped (with the staged shaping) or aligned (with "
        "that and the wrist's alignment)",
    )
    parser.add_argument("--device", type=warp_device, default=None, help="default: cuda:0 if present, else cpu")
    parser.add_argument("--jobs", type=positive_int, default=1, help="runs at once (default 1)")
    parser.add_argument(
        "--population",
        action="store_true",
        help="train the runs of each task together in one process over one env (train_population.py), then evaluate",
    )
    parser.add_argument(
        "--population-size",
        type=positive_int,
        default=None,
        help="with --population: at most this many runs a population, one group after another (default: a task's all)",
    )
    parser.add_argument(
        "--time-limit-s",
        type=positive_float,
        default=None,
        help="stop training this many seconds after the start, with checkpoints; a later call resumes",
    )
    parser.add_argument("--out", default="results/ablation", help="result files and merged tables")
    parser.add_argument("--runs-dir", default="runs/ablation", help="checkpoints and TensorBoard logs")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--merge-only", action="store_true", help="merge the files in --out, run nothing")
    mode.add_argument("--no-merge", action="store_true", help="run, do not merge (e.g. where matplotlib is absent)")
    quiet_warp()
    args = parser.parse_args(argv)
    if args.population and args.jobs > 1:
        fail(parser.prog, "--population trains the runs of a task together in one process: it takes no --jobs", 2)
    if args.demo_episodes and set(args.tasks) != {"grasp"}:
        fail(parser.prog, "--demo-episodes records the scripted grasp: pass it with --tasks grasp alone", 2)
    if args.demo_episodes < 0:
        fail(parser.prog, f"--demo-episodes must be 0 or more, got {args.demo_episodes}", 2)
    if args.demo_bc_weight is not None and not args.demo_episodes:
        fail(parser.prog, "--demo-bc-weight clones the demonstrations: pass --demo-episodes too", 2)
    try:  # the learner's and the env's own checks of the recipe, before any run begins
        _recipe_configs(args)
    except ValueError as e:
        fail(parser.prog, str(e), 2)
    if args.population_size and not args.population:
        fail(parser.prog, "--population-size sizes the populations of --population: pass both", 2)

    from concurrent.futures import ThreadPoolExecutor

    from arm_warp.rl import study

    os.makedirs(args.out, exist_ok=True)
    if not args.merge_only:
        import warp as wp

        device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
        budget = study.Budget(
            iterations=args.budget,
            num_envs=args.num_envs or (1024 if device.startswith("cuda") else 16),
            episodes=args.episodes,
            sweep_episodes=args.sweep_episodes,
            buffer_capacity=args.buffer_capacity,
            episode_length_s=args.episode_length_s,
            batch_size=args.batch_size,
            updates_per_iteration=args.updates_per_iteration,
            cuda_graph=args.cuda_graph,
            reward_arm=args.reward,
            demo_episodes=args.demo_episodes,
            demo_bc_weight=args.demo_bc_weight,
            control_dt=args.control_dt,
            exploration_std=args.exploration_std,
            exploration_std_min=args.exploration_std_min,
        )
        cells = [
            (t, v, s)
            for s in args.seeds
            for t in args.tasks
            for v in args.variants
            if not os.path.exists(os.path.join(args.out, f"{study.run_name(t, v, s)}.json"))
        ]
        threads = max(1, (os.cpu_count() or 1) // args.jobs) if device == "cpu" else None
        together = f"{args.jobs} at once"
        if args.population:
            together = f"each task's {args.population_size or 'all'} at a time"
        print(f"{len(cells)} runs to make ({together}), budget {budget}")
        start = time.perf_counter()
        deadline = time.time() + args.time_limit_s if args.time_limit_s else None
        stopped = []

        def run(cell):
            t0 = time.perf_counter()
            result = study.run_one(
                *cell,
                budget,
                device=device,
                out_dir=args.out,
                runs_dir=args.runs_dir,
                torch_threads=threads,
                deadline=deadline,
            )
            if result is None:
                stopped.append(cell)
                print(f"{study.run_name(*cell)}: stopped at --time-limit-s; the next call resumes it", flush=True)
                return
            sr = result["metrics"]["table3"]["sr"]
            print(f"{study.run_name(*cell)}: SR {sr:.3f} in {time.perf_counter() - t0:.0f} s", flush=True)

        def population(task):
            runs = [(v, s) for t, v, s in cells if t == task]
            size = args.population_size or len(runs)
            for group in (runs[i : i + size] for i in range(0, len(runs), size)):
                if deadline is not None and time.time() >= deadline:
                    for variant, seed in group:
                        stopped.append((task, variant, seed))
                        name = study.run_name(task, variant, seed)
                        print(f"{name}: not begun by --time-limit-s; the next call trains it", flush=True)
                    continue
                results = study.run_population(
                    task, group, budget, device=device, out_dir=args.out, runs_dir=args.runs_dir, deadline=deadline
                )
                for (variant, seed), result in zip(group, results, strict=True):
                    name = study.run_name(task, variant, seed)
                    if result is None:
                        stopped.append((task, variant, seed))
                        print(f"{name}: stopped at --time-limit-s; the next call resumes it", flush=True)
                    else:
                        print(f"{name}: SR {result['metrics']['table3']['sr']:.3f}", flush=True)

        if args.population:
            tasks = list(dict.fromkeys(t for t, _, _ in cells))
            failures = [exc for exc in map(_capture(population), tasks) if exc is not None]
        else:
            with ThreadPoolExecutor(max_workers=args.jobs) as pool:
                failures = [exc for exc in pool.map(_capture(run), cells) if exc is not None]
        finished = len(cells) - len(failures) - len(stopped)
        print(f"{finished} runs finished, {len(stopped)} stopped to resume, in {time.perf_counter() - start:.0f} s")
        for exc in failures:
            print(f"ablation.py: {exc}", file=sys.stderr)
        if failures:
            return 1
    if not args.no_merge and not args.merge_only and not study.load_runs(args.out):
        print(f"no finished run in {args.out} yet: nothing to merge")
    elif not args.no_merge:
        try:
            tables = study.merge(args.out)
        except FileNotFoundError as exc:
            fail(parser.prog, str(exc))
        print(f"merged {sum(r['seeds'] for r in tables['sr'])} runs into {os.path.join(args.out, 'summary.md')}")
    return 0


def _capture(fn):
    """``fn`` returning the RuntimeError it raised (a failed run), so that the other runs go on."""

    def wrapped(cell):
        try:
            fn(cell)
        except RuntimeError as exc:
            return exc
        return None

    return wrapped


if __name__ == "__main__":
    sys.exit(main())
