"""What bounds DpgDdpg's gradient step on a GPU: its time against the batch size, and its kernels' time on the device.

For each ``--batch-sizes`` B, a learner of the grid's kind (the default ``dpg_ddpg`` configuration, batch B,
``--updates`` steps an iteration) trains on ``--num-envs`` grasp worlds until its replay holds some iterations, then:

* ``graph_ms``: one iteration's steps as one captured CUDA graph (``--cuda-graph``, as the grid runs), per step;
* ``eager_ms``: the same steps launched one op at a time, per step;
* ``kernel_ms``: the sum of the device time of every kernel and copy of one eager step, under torch's profiler, with
  their count and the ten op kinds that take the most of it.

If ``graph_ms`` stays near ``kernel_ms`` and grows with B, the step keeps the device busy (throughput-bound): runs of
a population side by side cannot overlap it, however their launches are arranged. If ``graph_ms`` stays flat as B
grows while ``kernel_ms`` is far below it, launches and dependencies bound it. On the CPU (a dry run) only
``eager_ms`` and the op count are measured. Writes ``--json`` and prints a table.

    python scripts/analysis/profile_update.py [--num-envs 1024] [--batch-sizes 256 512 1024 2048] [--updates 32]
                                              [--device cuda:0] [--json FILE.json]
"""

from __future__ import annotations

import collections
import sys
import time

from arm_warp.cli import ArgumentParser, positive_int, provenance, quiet_warp, warp_device, write_json


def _synchronize(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


def kernel_profile(step, device: str) -> dict:
    """The device time [ms] and count of the kernels and copies of ``step()``, and the ops that take the most of it
    (on a CPU: the count of top-level ops alone)."""
    from torch.profiler import ProfilerActivity, profile

    cuda = device.startswith("cuda")
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    with profile(activities=activities) as prof:
        step()
        _synchronize(device)
    events = prof.events()
    out = {"top_level_ops": sum(1 for e in events if e.cpu_parent is None)}
    if not cuda:
        return out
    kernels = [e for e in events if e.device_type.name == "CUDA"]
    out["kernels"] = len(kernels)
    out["kernel_ms"] = sum(e.time_range.elapsed_us() for e in kernels) / 1000.0
    by_op = collections.Counter()
    for e in events:
        if e.cpu_parent is None and e.device_type.name == "CPU":
            by_op[e.name] += e.device_time_total / 1000.0
    out["top_ops_ms"] = {name: round(ms, 3) for name, ms in by_op.most_common(10)}
    return out


def measure(batch: int, vec, args) -> dict:
    """The figures of the module docstring for batch ``batch`` on ``vec``'s worlds."""
    import torch

    from arm_warp.rl.config import VARIANTS, AlgorithmConfig, TrainConfig, to_rsl_rl
    from arm_warp.rl.runner import DpgRunner

    cuda = vec.device.startswith("cuda")
    torch.manual_seed(0)
    algorithm = AlgorithmConfig(
        batch_size=batch,
        updates_per_iteration=args.updates,
        warmup_steps=1,
        buffer_capacity=args.buffer_capacity,
        cuda_graph=cuda,
    )
    config = TrainConfig(variant=VARIANTS["dpg_ddpg"], algorithm=algorithm, steps_per_iteration=8)
    runner = DpgRunner(vec, to_rsl_rl(config), log_dir=None, device=vec.device)
    runner.learn(args.fill_iterations)  # fills the replay (every iteration updates: the warm-up is one step)
    alg = runner.alg
    row = {"batch_size": batch, "updates": args.updates}
    if cuda:
        # rsl_rl's graph runs eagerly num_warmup calls, then captures: enough calls for the graph of every phase of the
        # actor's delay an iteration can start at (one phase for an even --updates) to be captured before the timing
        for _ in range(4 * alg.cfg.policy_delay):
            alg.update()
        assert all(g.graph is not None for g in alg._update_graphs.values())
        _synchronize(vec.device)
        tick = time.perf_counter()
        for _ in range(args.repeats):
            alg.update()
        _synchronize(vec.device)
        row["graph_ms"] = (time.perf_counter() - tick) * 1000.0 / (args.repeats * args.updates)
    steps = [i % alg.cfg.policy_delay == 0 for i in range(args.updates)]
    for update_actor in steps[:2]:
        alg._update_step(update_actor=update_actor)  # eager warm-up
    _synchronize(vec.device)
    tick = time.perf_counter()
    for update_actor in steps:
        alg._update_step(update_actor=update_actor)
    _synchronize(vec.device)
    row["eager_ms"] = (time.perf_counter() - tick) * 1000.0 / len(steps)
    # one step with the actor's update and one without, as a mean step of policy_delay 2
    both = [kernel_profile(lambda a=a: alg._update_step(update_actor=a), vec.device) for a in (True, False)]
    row["top_level_ops"] = sum(p["top_level_ops"] for p in both) / 2
    if cuda:
        row["kernels"] = sum(p["kernels"] for p in both) / 2
        row["kernel_ms"] = sum(p["kernel_ms"] for p in both) / 2
        row["top_ops_ms"] = both[0]["top_ops_ms"]  # of the step with the actor's update
        row["torch_memory_gb"] = torch.cuda.max_memory_allocated() / 1e9
    return row


def table(rows: list[dict]) -> str:
    lines = [
        "| batch | graph ms/step | eager ms/step | kernel ms/step | kernels/step | top-level ops/step |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [f"{r[k]:.2f}" if k in r else "—" for k in ("graph_ms", "eager_ms", "kernel_ms")]
        kernels = f"{r['kernels']:.0f}" if "kernels" in r else "—"
        lines.append(f"| {r['batch_size']} | " + " | ".join(cells) + f" | {kernels} | {r['top_level_ops']:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="profile_update.py", description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=positive_int, default=1024)
    parser.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[256, 512, 1024, 2048])
    parser.add_argument("--updates", type=positive_int, default=32, help="gradient steps an iteration (default 32)")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed iterations of the graph (default 3)")
    parser.add_argument("--fill-iterations", type=positive_int, default=3, help="training iterations before timing")
    parser.add_argument("--buffer-capacity", type=positive_int, default=50_000)
    parser.add_argument("--device", type=warp_device, default="cuda:0")
    parser.add_argument("--json", help="write the rows and the provenance here")
    quiet_warp()
    args = parser.parse_args(argv)

    from arm_warp.rl.vec_env import ArmVecEnv
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    vec = ArmVecEnv(ArmEnv(EnvConfig(task="grasp", seed=7), args.num_envs, device=args.device))
    rows = []
    for batch in args.batch_sizes:
        rows.append(measure(batch, vec, args))
        print(table(rows).splitlines()[-1], flush=True)
        if args.json:
            write_json(args.json, {**provenance(args.device), "num_envs": args.num_envs, "rows": rows})
    print(table(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
