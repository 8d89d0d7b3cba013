"""Benchmark the simulation and every sensor stage, per world count, on one device.

For each ``--num-envs`` N it builds ``ArmEnv`` (all sensors at their rates) and measures, after a warm-up that
compiles every kernel and captures every CUDA graph, the median over ``--repeats`` of:

* **(a) physics** — Newton alone: the collision pipeline and ``SolverMuJoCo`` substeps of one control step on
  the same worlds with the same settings (a CUDA graph on GPU): the ceiling.
* **(b) env step** — ``ArmEnv.step``: actions, physics, the camera learning view at 30 Hz, F/T at 100 Hz, lidar at
  20 Hz, signal statistics, rewards, resets, observations.
* **(b′) env step, full frame** — the same with the camera's view at 640×480 for every world (skipped above
  ``--full-frame-max`` worlds: its G-buffer alone takes ~45 bytes a pixel).
* **stages** — one update of each sensor (BVH refit included for the ray-traced ones) and of the statistics, and
  their cost per control step (per update × updates per control step, 0.6 camera, 2 F/T and 0.4 lidar at 50 Hz);
  the statistics of each modality after its sensor's update; the *reset refresh*, which every step launches to
  re-render and rescan the worlds it resets (all views disabled when none is); "rest" is the env step minus all
  of these: actions, occluders, observations, rewards, resets (negative within the timing noise).

Reports env steps/s (worlds × control steps per second), ms per control step by stage, the ratios (b)/(a) and
(b′)/(a) of step times, and the device's memory in use. ``--json`` and ``--markdown`` write the figures with the
command, git commit and device. Policy inference and training (through ``ArmVecEnv``) are not measured here yet.

    python scripts/bench.py [--task T] [--num-envs N ...] [--steps K] [--repeats R] [--full-frame-max N]
                            [--device D] [--json FILE] [--markdown FILE]
"""

import json
import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, git_commit, positive_int, quiet_warp, warp_device


class Timer:
    """Median wall time of a function of launches: replayed from a CUDA graph on GPU, called on the CPU."""

    def __init__(self, device, repeats: int):
        self.device = device
        self.repeats = repeats

    def __call__(self, fn, inner: int = 1) -> float:
        """Median ms of one call of ``fn`` over ``repeats`` timings of ``inner`` calls each."""
        import numpy as np
        import warp as wp

        fn()  # compile and load outside any capture
        graph = None
        if self.device.is_cuda:
            with wp.ScopedCapture(device=self.device) as capture:
                fn()
            graph = capture.graph
        times = []
        for _ in range(self.repeats):
            wp.synchronize_device(self.device)
            start = time.perf_counter()
            for _ in range(inner):
                wp.capture_launch(graph) if graph is not None else fn()
            wp.synchronize_device(self.device)
            times.append((time.perf_counter() - start) / inner * 1000.0)
        return float(np.median(times))


def _memory_gb(device) -> float | None:
    import warp as wp

    if not device.is_cuda:
        return None
    return round(wp.get_mempool_used_mem_current(device) / 1e9, 2)


def _bench_env(env, timer: Timer, steps: int) -> float:
    """Median ms of ``ArmEnv.step`` over blocks of ``steps`` control steps (all graphs captured first)."""
    import numpy as np
    import warp as wp

    actions = wp.zeros((env.world_count, env.action_dim), dtype=float, device=env.device)
    for _ in range(12):  # every sensor pattern of the 5-step cycle, captured
        env.step(actions)
    times = []
    for _ in range(timer.repeats):
        wp.synchronize_device(env.device)
        start = time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        wp.synchronize_device(env.device)
        times.append((time.perf_counter() - start) / steps * 1000.0)
    return float(np.median(times))


def _stages(env) -> dict:
    """The launches of each stage, on the env's current state, as functions for ``Timer``."""
    import warp as wp

    cfg, d, st = env.config, env.disturbances, env.state_0

    def physics():
        for _ in range(cfg.substeps):  # an even count: the state buffers end where they began
            env.pipeline.collide(env.state_0, env.contacts)
            env.solver.step(env.state_0, env.state_1, env.control, env.contacts, cfg.physics_dt,
                            observables=env.observables)  # fmt: skip
            env.state_0, env.state_1 = env.state_1, env.state_0

    def camera():
        env.model.bvh_refit_shapes(st)
        env.camera.update(st, d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise)

    def lidar():
        env.model.bvh_refit_shapes(st)
        env.lidar.update(st)

    def force_torque():
        env.force_torque.update(st, env.observables.body_parent_f, d.force_drift)

    q = env.quality
    nobody = wp.zeros(env.world_count, dtype=wp.int32, device=env.device)

    def reset_refresh():
        env._sense(False, True, True, world_mask=nobody)  # what every step pays to refresh the worlds it resets

    return {
        "physics": physics,
        "camera": camera,
        "lidar": lidar,
        "force_torque": force_torque,
        "vision_statistics": lambda: q.update_vision(env.camera.rgb),
        "force_statistics": lambda: q.update_force(env.force_torque.window),
        "lidar_statistics": lambda: q.update_lidar(
            env.lidar.ranges, env.lidar.valid, env.lidar.beam_directions, env.lidar.beams_per_row
        ),
        "reset_refresh": reset_refresh,
    }


def bench_world_count(task: str, n: int, device, steps: int, repeats: int, full_frame: bool) -> dict:
    import warp as wp

    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv

    timer = Timer(wp.get_device(device), repeats)
    env = ArmEnv(EnvConfig(task=task), n, device=device)
    cfg = env.config
    stage_fns = _stages(env)
    control_hz = 1.0 / cfg.control_dt
    camera_per_step = cfg.sensors.camera_rate_hz / control_hz
    lidar_per_step = cfg.sensors.lidar_rate_hz / control_hz
    per_step = {"camera": camera_per_step, "lidar": lidar_per_step, "force_torque": cfg.sensors.ft_rate_hz / control_hz,
                "vision_statistics": camera_per_step, "force_statistics": 1.0, "lidar_statistics": lidar_per_step,
                "reset_refresh": 1.0}  # fmt: skip
    per_update = {name: timer(stage_fns[name], inner=5) for name in per_step}
    physics_ms = timer(stage_fns["physics"], inner=3)
    step_ms = _bench_env(env, timer, steps)
    memory = _memory_gb(env.device)
    stages = {"physics": physics_ms, **{k: per_update[k] * per_step[k] for k in per_update}}
    stages["rest"] = step_ms - sum(stages.values())
    out = {
        "num_envs": n,
        "a_physics_ms": round(physics_ms, 3),
        "a_env_steps_per_s": round(n / physics_ms * 1000.0, 1),
        "b_step_ms": round(step_ms, 3),
        "b_env_steps_per_s": round(n / step_ms * 1000.0, 1),
        "b_over_a": round(physics_ms / step_ms, 3),
        "ms_per_update": {k: round(v, 3) for k, v in per_update.items()},
        "ms_per_control_step": {k: round(v, 3) for k, v in stages.items()},
        "memory_gb": memory,
    }
    del env
    if full_frame:
        sensors = SensorConfig(camera_width=640, camera_height=480)
        full = ArmEnv(EnvConfig(task=task, sensors=sensors), n, device=device)
        full_ms = _bench_env(full, timer, steps)
        out["b_full_frame_step_ms"] = round(full_ms, 3)
        out["b_full_frame_env_steps_per_s"] = round(n / full_ms * 1000.0, 1)
        out["b_full_frame_over_a"] = round(physics_ms / full_ms, 3)
        out["full_frame_memory_gb"] = _memory_gb(full.device)
        del full
    return out


def markdown(report: dict) -> str:
    rows = report["results"]
    lines = [
        f"# arm_warp benchmark — {report['task']} on {report['device_name']}",
        "",
        f"`{report['command']}` at commit `{report['git_commit']}`, {report['date']}. Medians of "
        f"{report['repeats']} timings; ms per control step (50 Hz, 10 physics substeps).",
        "",
        "| worlds | (a) physics ms | (b) step ms | (b) env steps/s | (a)/(b) | (b′) full-frame step ms | (a)/(b′) "
        "| memory GB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['num_envs']} | {r['a_physics_ms']:.2f} | {r['b_step_ms']:.2f} | {r['b_env_steps_per_s']:.0f} | "
            f"{r['b_over_a']:.2f} | {r.get('b_full_frame_step_ms', '—')} | {r.get('b_full_frame_over_a', '—')} | "
            f"{r['memory_gb'] if r['memory_gb'] is not None else '—'} |"
        )
    stages = list(rows[0]["ms_per_control_step"])
    for title, key in (("ms per control step, by stage", "ms_per_control_step"), ("ms per update", "ms_per_update")):
        lines += ["", f"{title}:", "", "| worlds | " + " | ".join(stages) + " |", "|---" * (len(stages) + 1) + "|"]
        for r in rows:
            cells = [f"{r[key][s]:.2f}" if s in r[key] else "—" for s in stages]
            lines.append(f"| {r['num_envs']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from arm_warp.sim.config import TASKS

    parser = ArgumentParser(prog="bench.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, default="grasp")
    parser.add_argument("--num-envs", type=positive_int, nargs="+", default=[256, 1024, 4096])
    parser.add_argument("--steps", type=positive_int, default=50, help="control steps per timing (default 50)")
    parser.add_argument("--repeats", type=positive_int, default=5, help="timings per figure (default 5)")
    parser.add_argument("--full-frame-max", type=int, default=1024, help="largest N for (b′) (default 1024)")
    parser.add_argument("--device", type=warp_device, default=None)
    parser.add_argument("--json", default=None)
    parser.add_argument("--markdown", default=None)
    quiet_warp()
    args = parser.parse_args(argv)
    for path in (args.json, args.markdown):
        if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            fail(parser.prog, f"the folder of {path} does not exist")

    import warp as wp

    device = wp.get_device(args.device)
    results = []
    for n in args.num_envs:
        r = bench_world_count(args.task, n, device, args.steps, args.repeats, n <= args.full_frame_max)
        results.append(r)
        print(
            f"{n} worlds: (a) physics {r['a_physics_ms']:.2f} ms, (b) step {r['b_step_ms']:.2f} ms "
            f"= {r['b_env_steps_per_s']:.0f} env steps/s, (a)/(b) {r['b_over_a']:.2f}; per update "
            + ", ".join(f"{k} {v:.2f} ms" for k, v in r["ms_per_update"].items())
            + (f"; (b′) full frame {r['b_full_frame_step_ms']:.2f} ms" if "b_full_frame_step_ms" in r else "")
        )
    report = {
        "command": "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]]),
        "git_commit": git_commit(),
        "date": time.strftime("%Y-%m-%d"),
        "device": str(device),
        "device_name": device.name,
        "task": args.task,
        "repeats": args.repeats,
        "steps": args.steps,
        "results": results,
    }
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
