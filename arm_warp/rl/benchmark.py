"""The benchmark of ``scripts/bench.py``: the simulation, every sensor stage, policy inference and training, per
world count, on one device.

For each ``--num-envs`` N it builds ``ArmEnv`` (all sensors at their rates) and measures, after a warm-up that
compiles every kernel and captures every CUDA graph, the median over ``--repeats`` of:

* **(a) physics** — Newton alone: the collision pipeline and ``SolverMuJoCo`` substeps of one control step on
  the same worlds with the same settings (a CUDA graph on GPU): the ceiling.
* **(b) env step** — ``ArmEnv.step``: actions, physics, the camera learning view at 30 Hz, F/T at 100 Hz, lidar at
  20 Hz, signal statistics, rewards, resets, observations.
* **(b′) env step, full frame** — the same with the full 640×480 camera frame also rendered at 30 Hz
  (``SensorConfig.full_frame_worlds``) for every world, or for the first ``--full-frame-max`` of them above that
  (44 bytes a pixel, 13.5 MB a world); 0 skips it. If the frames do not fit the device, ``full_frame_error`` says
  so and the run goes on.
* **(c) policy step** — a control step driven by the learner's deterministic policy through ``ArmVecEnv``, under
  ``torch.inference_mode()``: ``DpgDdpg.policy(obs)`` (perception encoders, the state of eq. 1, the actor; eager
  torch, as in training) then ``ArmVecEnv.step``. (c) − (b) is the torch side of a step.
* **stages** — one update of each sensor (BVH refit included for the ray-traced ones) and of the statistics, and
  their cost per control step (per update × updates per control step, 0.6 camera, 2 F/T and 0.4 lidar at 50 Hz);
  the statistics of each modality after its sensor's update; the *reset refresh*, which every step launches to
  re-render and rescan the worlds it resets (all views disabled when none is); "rest" is the env step minus all
  of these: actions, occluders, observations, rewards, resets (negative within the timing noise).

and **(d) training** — ``DpgRunner.learn``, the loop of ``train.py`` (8 steps of every world collected with
exploration, then 16 gradient updates, then rsl_rl's logging, its printing discarded and its TensorBoard events and
checkpoints written to a temporary folder that is removed afterwards): after warm-up iterations that run the
learner's ``warmup_steps`` of uniform actions and at least one update, the median over ``--train-iterations``
iterations of the iteration's time, split into collection (act, step, replay, rsl_rl's non-finite checks),
update and logging; the replay holds exactly the transitions of the run (not the default 10^6).

Reports env steps/s (worlds × control steps per second; for (d) including the updates), gradient updates/s, ms per
control step by stage, the ratios (b)/(a) and (b′)/(a) of step times, and the device's memory in use (Warp's
memory pool, and torch's peak allocation during (c) and during (d)). ``--json`` and ``--markdown`` write the figures
with the command, git commit and device, after every world count (a run cut short keeps what it measured).

**Scaling** (``--gpus K``, instead of the stages): the training throughput of ``train.py`` under ``torchrun``
with 1 and with K processes — one GPU each (one CPU rank each on the CPU, over gloo), the same ``--num-envs``
worlds per process, rank 0 alone writing — and the scaling efficiency, throughput(K) / (K × throughput(1)). Each
run trains ``--warmup-iterations`` iterations (compilation, the learner's uniform warm-up, its first updates) and
then ``--train-iterations`` more; throughput is over those last ones, from the seconds after each iteration that
``train.py`` records in its ``summary.json``: env steps/s of all ranks, gradient updates/s (every rank takes each
update together, on its own batch, gradients averaged) and sampled transitions/s (updates × batch × ranks).
NVLink multicast stays off (``NCCL_NVLS_ENABLE=0``); each process gets ``os.cpu_count() // K`` torch threads in
both runs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
"""The repository's root, where ``scripts/train.py`` is."""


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


def _synchronize(device) -> None:
    """Wait for the work Warp and torch queued on ``device`` (both run in order on the CPU)."""
    import torch
    import warp as wp

    if device.is_cuda:
        torch.cuda.synchronize(str(device))
        wp.synchronize_device(device)


def _median_step_ms(step, device, repeats: int, steps: int) -> float:
    """Median ms of one ``step()`` over ``repeats`` blocks of ``steps`` calls, after 12 untimed calls that capture
    the env's graph of every sensor pattern of its 5-step cycle."""
    import numpy as np

    for _ in range(12):
        step()
    times = []
    for _ in range(repeats):
        _synchronize(device)
        start = time.perf_counter()
        for _ in range(steps):
            step()
        _synchronize(device)
        times.append((time.perf_counter() - start) / steps * 1000.0)
    return float(np.median(times))


def _bench_env(env, timer: Timer, steps: int) -> float:
    """Median ms of ``ArmEnv.step`` over blocks of ``steps`` control steps (all graphs captured first)."""
    import warp as wp

    actions = wp.zeros((env.world_count, env.action_dim), dtype=float, device=env.device)
    return _median_step_ms(lambda: env.step(actions), env.device, timer.repeats, steps)


def _torch_memory_gb(device) -> float | None:
    """Torch's peak allocation on ``device`` since the last reset of its statistics."""
    import torch

    if not device.is_cuda:
        return None
    return round(torch.cuda.max_memory_allocated(str(device)) / 1e9, 2)


def _bench_policy(vec_env, alg, timer: Timer, steps: int) -> float:
    """(c): median ms of a control step driven by the deterministic policy through ``ArmVecEnv``."""
    import torch

    obs = vec_env.get_observations()  # views of the env's arrays: every step refreshes them in place
    alg.eval_mode()
    with torch.inference_mode():
        return _median_step_ms(lambda: vec_env.step(alg.policy(obs)), vec_env.env.device, timer.repeats, steps)


def warmup_iterations(config, device) -> int:
    """Iterations of ``config`` that take the learner past its ``warmup_steps`` of uniform actions and run its first
    exploring steps and its first update (the last of them has both); on a GPU with ``cuda_graph``, also the eager
    calls and the capture of each graph (one per phase of the actor's delay at an iteration's first step)."""
    import math

    a = config.algorithm
    iterations = a.warmup_steps // config.steps_per_iteration + 1
    if a.cuda_graph and device.is_cuda:
        phases = a.policy_delay // math.gcd(a.policy_delay, a.updates_per_iteration)
        iterations += phases * (GRAPH_WARMUP_CALLS + 1)
    return iterations


GRAPH_WARMUP_CALLS = 3
"""Eager calls of rsl_rl's ``CudaGraphCallable`` before it captures."""


def _bench_training(runner, device, iterations: int) -> dict:
    """(d): ``runner.learn`` over the warm-up and ``iterations`` timed iterations; medians of the timed ones.

    ``alg.update`` and ``logger.log`` are wrapped to mark when the update starts and ends and when the iteration's
    logging ends, each after a device synchronisation (the loop reads back at these points anyway: the non-finite
    check before the update, the losses after it, the logged values), so collection is the time from the end of the
    previous iteration's logging to the start of the update.
    """
    import contextlib

    import numpy as np

    alg, logger = runner.alg, runner.logger
    warmup = warmup_iterations(alg.config, device)
    marks: list[list[float]] = []  # per iteration: update start, update end, logging end [s]
    updates: list[int] = []
    update, log = alg.update, logger.log

    def timed_update():
        _synchronize(device)
        before, start = alg.num_updates, time.perf_counter()
        result = update()
        _synchronize(device)
        marks.append([start, time.perf_counter()])
        updates.append(alg.num_updates - before)
        return result

    def timed_log(*args, **kwargs):
        log(*args, **kwargs)
        _synchronize(device)
        marks[-1].append(time.perf_counter())

    alg.update, logger.log = timed_update, timed_log
    with open(os.devnull, "w", encoding="utf-8") as devnull, contextlib.redirect_stdout(devnull):
        runner.learn(warmup + iterations)
    if logger.writer is not None:
        logger.writer.close()
    t = np.array(marks) * 1000.0
    assert t.shape == (warmup + iterations, 3) and all(updates[warmup:]), "every timed iteration updates"
    collect = np.median(t[warmup:, 0] - t[warmup - 1 : -1, 2])
    update_ms = np.median(t[warmup:, 1] - t[warmup:, 0])
    log_ms = np.median(t[warmup:, 2] - t[warmup:, 1])
    iteration_ms = float(np.median(t[warmup:, 2] - t[warmup - 1 : -1, 2]))
    steps = alg.num_envs * alg.config.steps_per_iteration
    return {
        "d_iteration_ms": round(iteration_ms, 3),
        "d_collect_ms_per_iteration": round(float(collect), 3),
        "d_update_ms_per_iteration": round(float(update_ms), 3),
        "d_log_ms_per_iteration": round(float(log_ms), 3),
        "d_train_env_steps_per_s": round(steps / iteration_ms * 1000.0, 1),
        "d_updates_per_s": round(float(np.mean(updates[warmup:])) / iteration_ms * 1000.0, 2),
    }


def _bench_learner(env, config, timer: Timer, steps: int, iterations: int, step_ms: float) -> dict:
    """(c) and (d) on ``env`` with one ``DpgRunner`` of ``config``, its replay sized to the run; ``step_ms`` is (b),
    whose difference from (c) is the torch side of a step."""
    import tempfile

    import torch

    from arm_warp.rl.config import to_rsl_rl
    from arm_warp.rl.runner import DpgRunner
    from arm_warp.rl.vec_env import ArmVecEnv

    capacity = env.world_count * config.steps_per_iteration * (warmup_iterations(config, env.device) + iterations)
    config = config.with_algorithm(buffer_capacity=capacity)
    vec_env = ArmVecEnv(env)
    with tempfile.TemporaryDirectory(prefix="arm_warp_bench_") as log_dir:
        runner = DpgRunner(vec_env, to_rsl_rl(config), log_dir=log_dir, device=vec_env.device)
        if env.device.is_cuda:
            torch.cuda.reset_peak_memory_stats(str(env.device))
        policy_ms = _bench_policy(vec_env, runner.alg, timer, steps)
        policy_memory = _torch_memory_gb(env.device)
        if env.device.is_cuda:
            torch.cuda.reset_peak_memory_stats(str(env.device))
        out = {
            "c_policy_step_ms": round(policy_ms, 3),
            "c_torch_ms": round(policy_ms - step_ms, 3),
            "c_env_steps_per_s": round(env.world_count / policy_ms * 1000.0, 1),
            "c_torch_memory_gb": policy_memory,
            **_bench_training(runner, env.device, iterations),
            "d_torch_memory_gb": _torch_memory_gb(env.device),
            "d_buffer_capacity": capacity,
        }
    return out


def _stages(env) -> dict:
    """The launches of each stage, on the env's current state, as functions for ``Timer``."""
    import warp as wp

    cfg, d, st = env.config, env.disturbances, env.state_0

    def physics():
        for _ in range(cfg.substeps):  # an even count: the state buffers end where they began
            env.pipeline.collide(env.state_0, env.contacts)
            env.solver.step(
                env.state_0, env.state_1, env.control, env.contacts, cfg.physics_dt, observables=env.observables
            )
            env.state_0, env.state_1 = env.state_1, env.state_0

    sensing = env.sensing
    cam, lid, ft, q = sensing.camera, sensing.lidar, sensing.force_torque, sensing.quality

    def camera():
        env.model.bvh_refit_shapes(st)
        cam.update(st, d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise)

    def lidar():
        env.model.bvh_refit_shapes(st)
        lid.update(st)

    def force_torque():
        ft.update(st, env.observables.body_parent_f, d.force_drift)

    nobody = wp.zeros(env.world_count, dtype=wp.int32, device=env.device)

    def reset_refresh():
        sensing.sense(
            st, (False, True, True), world_mask=nobody
        )  # what every step pays to refresh the worlds it resets

    return {
        "physics": physics,
        "camera": camera,
        "lidar": lidar,
        "force_torque": force_torque,
        "vision_statistics": lambda: q.update_vision(cam.rgb),
        "force_statistics": lambda: q.update_force(ft.window, ft.load_window, ft.reading_count),
        "lidar_statistics": lambda: q.update_lidar(lid.ranges, lid.valid, lid.beam_directions, lid.beams_per_row),
        "reset_refresh": reset_refresh,
    }


def bench_world_count(
    task: str, n: int, device, steps: int, repeats: int, full_frame_worlds: int, train_iterations: int, config
) -> dict:
    """(a)–(d) and (b′) at ``n`` worlds; (c) and (d) with the learner of ``config`` (a ``TrainConfig``)."""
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
    per_step = {
        "camera": camera_per_step,
        "lidar": lidar_per_step,
        "force_torque": cfg.sensors.ft_rate_hz / control_hz,
        "vision_statistics": camera_per_step,
        "force_statistics": 1.0,
        "lidar_statistics": lidar_per_step,
        "reset_refresh": 1.0,
    }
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
    out.update(_bench_learner(env, config, timer, steps, train_iterations, step_ms))
    del env
    if full_frame_worlds:
        out["full_frame_worlds"] = full_frame_worlds
        sensors = SensorConfig(full_frame_worlds=full_frame_worlds)
        try:
            full = ArmEnv(EnvConfig(task=task, sensors=sensors), n, device=device)
        except RuntimeError as exc:  # Warp's "Failed to allocate …": the frames do not fit; say so and go on
            if "allocate" not in str(exc):
                raise
            out["full_frame_error"] = str(exc).splitlines()[0]
            return out
        full_ms = _bench_env(full, timer, steps)
        out["b_full_frame_step_ms"] = round(full_ms, 3)
        out["b_full_frame_env_steps_per_s"] = round(n / full_ms * 1000.0, 1)
        out["b_full_frame_over_a"] = round(physics_ms / full_ms, 3)
        out["full_frame_memory_gb"] = _memory_gb(full.device)
        del full
    return out


POPULATION_SEEDS = (42, 123, 456, 789, 1024)
"""The seeds of the paper's grid: (e)'s runs are its cells, the variants of one seed after another."""


def population_cells(runs: int) -> list[tuple[str, int]]:
    """The first ``runs`` (variant, seed) cells of the grid: 5 runs are the five variants of seed 42, 15 the grasp grid
    of seeds 42, 123, 456."""
    from arm_warp.rl.config import VARIANT_NAMES

    cells = [(v, s) for s in POPULATION_SEEDS for v in VARIANT_NAMES]
    if not 1 <= runs <= len(cells):
        raise ValueError(f"a population of the grid has 1 to {len(cells)} runs, not {runs}")
    return cells[:runs]


def bench_population(task: str, n: int, runs: int, device, iterations: int, config, *, concurrent: bool = True) -> dict:
    """(e): ``runs`` runs of ``n`` worlds each trained at once (``population.Population``), the cells of
    ``population_cells`` with the algorithm of ``config``, each replay sized to its run; after the warm-up, the
    median iteration over ``iterations`` (from the runs' training curve), the summed and per-run throughput, the
    seconds to build the env and the learners and to finish the warm-up, and the memory. ``concurrent``: each run's
    updates on a CUDA stream of its own (``Population``'s default), or one run's after another."""
    import contextlib
    import dataclasses

    import numpy as np
    import torch

    from arm_warp.rl.config import VARIANTS
    from arm_warp.rl.population import Population, PopulationRun
    from arm_warp.sim.config import EnvConfig

    warmup = warmup_iterations(config, device)
    capacity = n * config.steps_per_iteration * (warmup + iterations)
    base = dataclasses.replace(config.with_algorithm(buffer_capacity=capacity), save_interval=10**9)
    if device.is_cuda:
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(str(device))
    with tempfile.TemporaryDirectory(prefix="arm_warp_bench_") as root:
        members = [
            PopulationRun(
                config=dataclasses.replace(base, variant=VARIANTS[variant], seed=seed),
                log_dir=os.path.join(root, f"{variant}_seed{seed}"),
            )
            for variant, seed in population_cells(runs)
        ]
        start = time.perf_counter()
        population = Population(
            members, EnvConfig(task=task), num_envs=n, device=str(device), concurrent_updates=concurrent
        )
        build_s = time.perf_counter() - start
        replay_gb = sum(population.replay_bytes) / 1e9
        bytes_per_transition = population.replay_bytes[0] / capacity
        with open(os.devnull, "w", encoding="utf-8") as devnull, contextlib.redirect_stdout(devnull):
            summaries = population.learn(warmup + iterations)
        warp_memory = _memory_gb(device)
        collect_ms, update_ms = np.median(np.array(population.timings[warmup:]), axis=0) * 1000.0
        del population
    wall = np.array([point["wall_s"] for point in summaries[0]["curve"]])
    assert len(wall) == warmup + iterations
    iteration_ms = float(np.median(np.diff(wall[warmup - 1 :]))) * 1000.0
    per_run = n * config.steps_per_iteration / iteration_ms * 1000.0
    return {
        "runs": runs,
        "num_envs_per_run": n,
        "concurrent_updates": concurrent,
        "cells": [f"{v}_seed{s}" for v, s in population_cells(runs)],
        "e_build_s": round(build_s, 2),
        "e_warmup_s": round(float(wall[warmup - 1]), 2),
        "e_iteration_ms": round(iteration_ms, 1),
        "e_collect_ms_per_iteration": round(float(collect_ms), 1),
        "e_update_ms_per_iteration": round(float(update_ms), 1),
        "e_env_steps_per_s": round(runs * per_run, 1),
        "e_env_steps_per_s_per_run": round(per_run, 1),
        "e_updates_per_s": round(runs * config.algorithm.updates_per_iteration / iteration_ms * 1000.0, 2),
        "e_buffer_capacity_per_run": capacity,
        "e_replay_bytes_per_transition": round(bytes_per_transition, 2),
        "e_replay_gb": round(replay_gb, 2),
        "e_torch_memory_gb": _torch_memory_gb(device),
        "e_warp_memory_gb": warp_memory,
    }


def population_markdown(rows: list[dict], solo: dict) -> list[str]:
    """(e)'s table, each population against (d), the solo run of the same learner measured in the same call."""
    lines = [
        "",
        f"(e) populations of runs trained at once, against (d) at {solo['num_envs']} worlds "
        f"({solo['d_train_env_steps_per_s']:.0f} env steps/s, {solo['d_updates_per_s']:.1f} updates/s):",
        "",
        "| runs × worlds | updates | iteration ms | collect ms | update ms | env steps/s | × (d) | per run | updates/s "
        "| build s | warm-up s | replay GB | torch GB | Warp GB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r["e_env_steps_per_s"] / solo["d_train_env_steps_per_s"]
        lines.append(
            f"| {r['runs']} × {r['num_envs_per_run']} | {'streams' if r['concurrent_updates'] else 'serial'} "
            f"| {r['e_iteration_ms']:.1f} | {r['e_collect_ms_per_iteration']:.1f} "
            f"| {r['e_update_ms_per_iteration']:.1f} | {r['e_env_steps_per_s']:.0f} "
            f"| {ratio:.2f} | {r['e_env_steps_per_s_per_run']:.0f} | {r['e_updates_per_s']:.1f} | {r['e_build_s']:.1f} "
            f"| {r['e_warmup_s']:.1f} | {r['e_replay_gb']} | {r['e_torch_memory_gb'] or '—'} "
            f"| {r['e_warp_memory_gb'] or '—'} |"
        )
    return lines


FULL_FRAME_KEYS = (
    "full_frame_worlds",
    "b_full_frame_step_ms",
    "b_full_frame_env_steps_per_s",
    "b_full_frame_over_a",
    "full_frame_memory_gb",
)
"""The (b′) figures of a result, in the order of the Markdown table's columns."""


def _title(report: dict, what: str) -> list[str]:
    """A Markdown report's heading and the start of its first sentence: command, commit, date."""
    return [
        f"# arm_warp {what} — {report['task']} on {report['device_name']}",
        "",
        f"`{report['command']}` at commit `{report['git_commit']}`, {report['date']}. ",
    ]


def markdown(report: dict) -> str:
    rows = report["results"]
    *lines, opening = _title(report, "benchmark")
    lines += [
        opening + "Medians of "
        f"{report['repeats']} timings; ms per control step (50 Hz, 10 physics substeps); (d) medians of "
        f"{report['train_iterations']} training iterations after {report['warmup_iterations']} of warm-up; torch on "
        f"{report['torch_threads']} CPU threads.",
        "",
        "| worlds | (a) physics ms | (b) step ms | (b) env steps/s | (a)/(b) | (b′) full-frame worlds "
        "| (b′) step ms | (b′) env steps/s | (a)/(b′) | (b′) memory GB | (c) env steps/s | (d) env steps/s "
        "| memory GB |",
        "|---" * 13 + "|",
    ]
    for r in rows:
        lines.append(
            f"| {r['num_envs']} | {r['a_physics_ms']:.2f} | {r['b_step_ms']:.2f} | {r['b_env_steps_per_s']:.0f} | "
            f"{r['b_over_a']:.2f} | " + " | ".join(str(r.get(k, "—")) for k in FULL_FRAME_KEYS) + " | "
            f"{r['c_env_steps_per_s']:.0f} | {r['d_train_env_steps_per_s']:.0f} | "
            f"{r['memory_gb'] if r['memory_gb'] is not None else '—'} |"
        )
    for r in rows:
        if "full_frame_error" in r:
            lines += [
                "",
                f"(b′) at {r['num_envs']} worlds: the full frames of {r['full_frame_worlds']} worlds do not "
                f"fit the device ({r['full_frame_error']}).",
            ]
    lines += [
        "",
        "policy step (c) and training (d), ms:",
        "",
        "| worlds | (c) step | (c) − (b) torch | (d) iteration | (d) collect | (d) update | (d) log | (d) updates/s "
        "| torch GB (c) | torch GB (d) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        memory = [r[k] if r[k] is not None else "—" for k in ("c_torch_memory_gb", "d_torch_memory_gb")]
        lines.append(
            f"| {r['num_envs']} | {r['c_policy_step_ms']:.2f} | {r['c_torch_ms']:.2f} | {r['d_iteration_ms']:.1f} | "
            f"{r['d_collect_ms_per_iteration']:.1f} | {r['d_update_ms_per_iteration']:.1f} | "
            f"{r['d_log_ms_per_iteration']:.1f} | {r['d_updates_per_s']:.1f} | {memory[0]} | {memory[1]} |"
        )
    for r in rows:
        if r.get("population"):
            lines += population_markdown(r["population"], r)
    stages = list(rows[0]["ms_per_control_step"])
    for title, key in (("ms per control step, by stage", "ms_per_control_step"), ("ms per update", "ms_per_update")):
        lines += ["", f"{title}:", "", "| worlds | " + " | ".join(stages) + " |", "|---" * (len(stages) + 1) + "|"]
        for r in rows:
            cells = [f"{r[key][s]:.2f}" if s in r[key] else "—" for s in stages]
            lines.append(f"| {r['num_envs']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _scaling_run(
    task: str,
    processes: int,
    num_envs: int,
    iterations: int,
    warmup: int,
    device: str,
    threads: int,
    log_dir: str,
    learner: tuple[str, ...] = (),
) -> dict:
    """One ``train.py`` run under torchrun with ``processes`` ranks and the train.py options ``learner``; its
    steady-state throughput."""
    train = os.path.join(ROOT, "scripts", "train.py")
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        f"--nproc_per_node={processes}",
        "--tee=3",  # each rank's lines prefixed [defaultK]:, so that a failure can show the ranks' own last words
        train,
        "--task",
        task,
        "--num-envs",
        str(num_envs),
        "--max-iterations",
        str(warmup + iterations),
        "--device",
        device,
        "--log-dir",
        log_dir,
        "--seed",
        "1",
        *learner,
    ]
    environment = {**os.environ, "OMP_NUM_THREADS": str(threads), "NCCL_NVLS_ENABLE": "0"}
    result = subprocess.run(command, capture_output=True, text=True, env=environment, check=False)
    summary_path = os.path.join(log_dir, "summary.json")
    if result.returncode != 0 or not os.path.exists(summary_path):
        lines = (result.stdout + result.stderr).splitlines()
        ranks = [line for line in lines if line.startswith("[default")][-12:]
        exits = [line.strip() for line in lines if line.strip().startswith(("rank ", "exitcode "))]
        raise RuntimeError(f"train.py under torchrun with {processes} processes failed:\n" + "\n".join(ranks + exits))
    with open(summary_path) as f:
        summary = json.load(f)
    first, last = summary["curve"][warmup - 1], summary["curve"][-1]
    seconds = last["wall_s"] - first["wall_s"]
    env_steps = (last["env_steps"] - first["env_steps"]) * processes
    updates = iterations * summary["updates_per_iteration"]
    return {
        "processes": processes,
        "world_size": summary["world_size"],
        "num_envs_per_process": num_envs,
        "timed_iterations": iterations,
        "timed_s": round(seconds, 3),
        "timed_env_steps": env_steps,
        "timed_updates": updates,
        "iteration_ms": round(seconds / iterations * 1000.0, 1),
        "env_steps_per_s": round(env_steps / seconds, 1),
        "updates_per_s": round(updates / seconds, 2),
        "sampled_transitions_per_s": round(updates * summary["batch_size"] * processes / seconds, 1),
        "train_wall_s": summary["train_wall_s"],
        "git_commit": summary.get("git_commit"),
    }


def bench_scaling(
    task: str, num_envs: int, gpus: int, iterations: int, warmup: int, device, learner: tuple[str, ...] = ()
) -> dict:
    """Training throughput with 1 and with ``gpus`` processes of ``num_envs`` worlds each (module docstring), each
    run with the train.py options ``learner`` (e.g. ``--batch-size 1024``)."""
    threads = max(1, (os.cpu_count() or 1) // gpus)
    runs = []
    with tempfile.TemporaryDirectory(prefix="arm_warp_scaling_") as scratch:
        for processes in (1, gpus):
            log_dir = os.path.join(scratch, f"p{processes}")
            runs.append(
                _scaling_run(task, processes, num_envs, iterations, warmup, str(device), threads, log_dir, learner)
            )
    one, many = runs
    return {
        "gpus": gpus,
        "num_envs_per_process": num_envs,
        "torch_threads_per_process": threads,
        "warmup_iterations": warmup,
        "runs": runs,
        "scaling_efficiency": round(many["env_steps_per_s"] / (gpus * one["env_steps_per_s"]), 3),
    }


def scaling_markdown(report: dict) -> str:
    s = report["scaling"]
    *lines, opening = _title(report, "training scaling")
    lines += [
        opening + "`train.py` under torchrun, "
        f"{s['num_envs_per_process']} worlds per process, {s['torch_threads_per_process']} torch threads per "
        f"process; throughput over the iterations after {s['warmup_iterations']} of warm-up.",
        "",
        "| processes | timed iterations | ms per iteration | env steps/s | updates/s | sampled transitions/s |",
        "|---|---|---|---|---|---|",
    ]
    for r in s["runs"]:
        lines.append(
            f"| {r['processes']} | {r['timed_iterations']} | {r['iteration_ms']} | {r['env_steps_per_s']:.0f} "
            f"| {r['updates_per_s']} | {r['sampled_transitions_per_s']:.0f} |"
        )
    lines += [
        "",
        f"Scaling efficiency at {s['gpus']} processes (env steps/s over {s['gpus']} × one process's): "
        f"**{s['scaling_efficiency']}**.",
    ]
    return "\n".join(lines) + "\n"
