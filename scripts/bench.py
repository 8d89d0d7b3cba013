"""Benchmark the simulation, every sensor stage, policy inference and training, per world count, on one device.

The stages — (a) physics, (b) env step, (b′) with the full frame, (c) policy step, (d) training, (e) populations of
runs trained at once (``--population``), and with ``--gpus K``
the scaling of training under torchrun — are described in ``arm_warp/rl/benchmark.py``. ``--json`` and
``--markdown`` write the figures with the command, git commit and device, after every world count.

    python scripts/bench.py [--task T] [--num-envs N ...] [--steps K] [--repeats R] [--full-frame-max N]
                            [--train-iterations I] [--batch-size B] [--updates-per-iteration U] [--cuda-graph]
                            [--population R ...] [--serial-updates R ...] [--device D] [--json FILE] [--markdown FILE]
    python scripts/bench.py --gpus K [--task T] [--num-envs N] [--warmup-iterations W] [--train-iterations I]
                            [--batch-size B] [--updates-per-iteration U] [--cuda-graph] [--device D] [--json FILE]
                            [--markdown FILE]
"""

import os
import sys

from arm_warp.cli import ArgumentParser, fail, positive_int, provenance, quiet_warp, warp_device, write_json, write_text


def main(argv: list[str] | None = None) -> int:
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="bench.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, default="grasp")
    parser.add_argument(
        "--num-envs",
        type=positive_int,
        nargs="+",
        default=None,
        help="world counts (default 256 1024 4096); --gpus: one, worlds per process",
    )
    parser.add_argument("--steps", type=positive_int, default=50, help="control steps per timing (default 50)")
    parser.add_argument("--repeats", type=positive_int, default=5, help="timings per figure (default 5)")
    parser.add_argument(
        "--full-frame-max",
        type=int,
        default=1024,
        help="most worlds with the full frame in (b′), 0 for none (default 1024)",
    )
    parser.add_argument(
        "--train-iterations",
        type=positive_int,
        default=5,
        help="timed training iterations of (d), after the warm-up (default 5)",
    )
    parser.add_argument(
        "--population",
        type=positive_int,
        nargs="+",
        default=[],
        help="(e): populations of this many runs of --num-envs worlds each, trained at once (e.g. 15 5 1)",
    )
    parser.add_argument(
        "--serial-updates",
        type=positive_int,
        nargs="*",
        default=[],
        help="(e): these population sizes also with the runs' updates one after another (no CUDA streams)",
    )
    parser.add_argument(
        "--batch-size", type=positive_int, default=None, help="(d), (e), --gpus: default train.py's (256)"
    )
    parser.add_argument(
        "--updates-per-iteration", type=positive_int, default=None, help="(d), (e), --gpus: default train.py's (16)"
    )
    parser.add_argument(
        "--cuda-graph", action="store_true", help="(d), (e), --gpus: each run's updates as one CUDA graph"
    )
    parser.add_argument(
        "--gpus",
        type=positive_int,
        default=None,
        help="measure training with 1 and with this many processes under torchrun instead",
    )
    parser.add_argument(
        "--warmup-iterations",
        type=positive_int,
        default=5,
        help="--gpus: untimed training iterations before the timed ones (default 5)",
    )
    parser.add_argument("--device", type=warp_device, default=None)
    parser.add_argument("--json", default=None)
    parser.add_argument("--markdown", default=None)
    quiet_warp()
    args = parser.parse_args(argv)
    if args.full_frame_max < 0:
        fail(parser.prog, f"--full-frame-max must be 0 or more, got {args.full_frame_max}", 2)
    for path in (args.json, args.markdown):
        if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            fail(parser.prog, f"the folder of {path} does not exist")

    import torch
    import warp as wp

    from arm_warp.rl import benchmark
    from arm_warp.rl.config import TrainConfig

    device = wp.get_device(args.device)
    if args.gpus:
        return _main_scaling(parser, args, device)
    args.num_envs = args.num_envs or [256, 1024, 4096]
    changes = {"batch_size": args.batch_size, "updates_per_iteration": args.updates_per_iteration}
    train = TrainConfig().with_algorithm(
        **{k: v for k, v in changes.items() if v is not None}, cuda_graph=args.cuda_graph
    )
    try:
        for runs in args.population + args.serial_updates:
            benchmark.population_cells(runs)
    except ValueError as exc:
        fail(parser.prog, f"--population: {exc}")
    results = []
    report = {
        **provenance(device),
        "torch_threads": torch.get_num_threads(),
        "task": args.task,
        "repeats": args.repeats,
        "steps": args.steps,
        "train_iterations": args.train_iterations,
        "warmup_iterations": benchmark.warmup_iterations(train, device),
        "train_config": {
            "variant": train.variant.name,
            "steps_per_iteration": train.steps_per_iteration,
            "updates_per_iteration": train.algorithm.updates_per_iteration,
            "batch_size": train.algorithm.batch_size,
            "cuda_graph": train.algorithm.cuda_graph,
            "warmup_steps": train.algorithm.warmup_steps,
            "buffer_capacity": "num_envs × steps_per_iteration × (warmup_iterations + train_iterations) "
            "transitions: d_buffer_capacity of each result",
        },
        "results": results,  # filled below, and the files rewritten after every world count
    }
    for n in args.num_envs:
        r = benchmark.bench_world_count(
            args.task, n, device, args.steps, args.repeats, min(n, args.full_frame_max), args.train_iterations, train
        )
        results.append(r)
        full_frame = ""
        if "b_full_frame_step_ms" in r:
            full_frame = f"; (b′) full frame of {r['full_frame_worlds']} worlds {r['b_full_frame_step_ms']:.2f} ms"
        print(
            f"{n} worlds: (a) physics {r['a_physics_ms']:.2f} ms, (b) step {r['b_step_ms']:.2f} ms "
            f"= {r['b_env_steps_per_s']:.0f} env steps/s, (a)/(b) {r['b_over_a']:.2f}; per update "
            + ", ".join(f"{k} {v:.2f} ms" for k, v in r["ms_per_update"].items())
            + full_frame
            + f"; (c) policy step {r['c_policy_step_ms']:.2f} ms (torch {r['c_torch_ms']:.2f} ms); (d) training "
            f"{r['d_train_env_steps_per_s']:.0f} env steps/s, {r['d_updates_per_s']:.1f} updates/s "
            f"(collect {r['d_collect_ms_per_iteration']:.0f}, update {r['d_update_ms_per_iteration']:.0f}, "
            f"log {r['d_log_ms_per_iteration']:.0f} ms an iteration)"
        )
        write(args, report)
        modes = [(runs, True) for runs in args.population] + [(runs, False) for runs in args.serial_updates]
        for runs, concurrent in modes:
            p = benchmark.bench_population(
                args.task, n, runs, device, args.train_iterations, train, concurrent=concurrent
            )
            r.setdefault("population", []).append(p)
            print(
                f"(e) {runs} runs × {n} worlds, {'streams' if concurrent else 'serial'}: "
                f"{p['e_env_steps_per_s']:.0f} env steps/s "
                f"({p['e_env_steps_per_s'] / r['d_train_env_steps_per_s']:.2f} × (d)), {p['e_updates_per_s']:.1f} "
                f"updates/s, {p['e_iteration_ms']:.0f} ms an iteration; built in {p['e_build_s']:.0f} s, warm after "
                f"{p['e_warmup_s']:.0f} s; torch {p['e_torch_memory_gb']} GB, Warp {p['e_warp_memory_gb']} GB"
            )
            write(args, report)
    return 0


def learner_options(args) -> tuple[str, ...]:
    """train.py's options for the learner settings of the command line (those it sets)."""
    options = []
    if args.batch_size is not None:
        options += ["--batch-size", str(args.batch_size)]
    if args.updates_per_iteration is not None:
        options += ["--updates-per-iteration", str(args.updates_per_iteration)]
    if args.cuda_graph:
        options.append("--cuda-graph")
    return tuple(options)


def write(args, report: dict) -> None:
    """The report so far, to ``--json`` and ``--markdown``."""
    from arm_warp.rl import benchmark

    if args.json:
        write_json(args.json, report)
    if args.markdown:
        write_text(args.markdown, benchmark.markdown(report))


def _main_scaling(parser, args, device) -> int:
    import torch

    from arm_warp.rl import benchmark

    num_envs = args.num_envs or [1024 if device.is_cuda else 2]
    if len(num_envs) != 1:
        fail(parser.prog, "--gpus takes one --num-envs: the worlds of each process")
    if args.gpus < 2:
        fail(parser.prog, "--gpus must be at least 2 (the run with one process is always made)")
    if device.is_cuda and torch.cuda.device_count() < args.gpus:
        fail(parser.prog, f"--gpus {args.gpus}: this machine has {torch.cuda.device_count()} CUDA devices")
    try:
        scaling = benchmark.bench_scaling(
            args.task,
            num_envs[0],
            args.gpus,
            args.train_iterations,
            args.warmup_iterations,
            "cuda:0" if device.is_cuda else "cpu",
            learner_options(args),
        )
    except RuntimeError as exc:
        fail(parser.prog, str(exc))
    report = {**provenance(device), "cuda_devices": torch.cuda.device_count(), "task": args.task, "scaling": scaling}
    for r in scaling["runs"]:
        print(
            f"{r['processes']} processes × {r['num_envs_per_process']} worlds: {r['env_steps_per_s']:.0f} env "
            f"steps/s, {r['updates_per_s']} updates/s, {r['iteration_ms']} ms an iteration"
        )
    print(f"scaling efficiency at {args.gpus}: {scaling['scaling_efficiency']}")
    if args.json:
        write_json(args.json, report)
    if args.markdown:
        write_text(args.markdown, benchmark.scaling_markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
