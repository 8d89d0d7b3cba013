"""The ablation study of §2.6: runs of the grid variants × tasks × seeds, one result file each, and their merge.

A run is ``scripts/train.py`` with a stated budget, then ``scripts/evaluate.py`` on its last checkpoint (and on its
selected checkpoint, below); its result file ``<task>_<variant>_seed<seed>.json`` holds both commands, the git
commit, the device, the budget, the wall times, the training curve and the evaluation's metrics, and the reward arm
it trained under (``paper``: eq. 3 as written; ``shaped``: with the staged shaping). Files made on several machines
merge into tables per task and reward arm:

* ``sr.csv`` and the Markdown table — SR and SR-hard per task and variant, mean ± sample std over the seeds, of each
  run's last checkpoint, and beside them the SR of each run's selected checkpoint: the saved one that ends its most
  successful ``SAVE_INTERVAL`` iterations of training episodes (``selected_checkpoint``; the last where none did
  better), evaluated alike and kept in the result file as ``selected`` (None: the last);
* ``contributions.csv`` — each module's contribution, SR(DPG-DDPG) − SR(the variant that lacks it), and SR-hard's,
  with their Welch p; beside them, labelled ``chain``, the differences of adjacent variants along No-IM → No-Attn →
  No-DPG → DPG-DDPG (the method's ordering of §2.6, whose steps but the last change more than one module);
* ``rmse_by_occlusion.csv`` — perception RMSE [mm] by occlusion bin for Standard-DDPG, No-DPG and DPG-DDPG,
  pooled over seeds by their estimate counts (the root of the count-weighted mean square);
* ``t_tests.csv`` — two-tailed Welch t-tests of DPG-DDPG against each variant on the per-seed SR and SR-hard;
* ``convergence_<task>_<reward arm>.png`` — training success rate over environment steps, mean and min–max band over
  the seeds, one line per variant: the share of successful episodes among those that ended in each of ``CURVE_POINTS``
  equal spans of the run.
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import itertools
import json
import math
import os
import re
import shlex
import subprocess
import sys
import time
import warnings

import numpy as np

from ..cli import write_json
from . import evaluation
from .config import VARIANT_NAMES

ORDER = ("no_im", "no_attn", "no_dpg", "dpg_ddpg")
"""The method's chain of variants (§2.6), reported beside the modules' contributions."""
LACKS = {
    "no_dpg": "dynamic perception gains",
    "no_attn": "SNR attention fusion",
    "no_im": "intrinsic motivation",
    "standard_ddpg": "all of them (and the confidences in the state, the contrastive loss)",
}
"""What each variant lacks of the full method: SR(DPG-DDPG) − SR(variant) is that module's contribution."""
RMSE_VARIANTS = ("standard_ddpg", "no_dpg", "dpg_ddpg")
CURVE_POINTS = 20
SPAN_EPISODES = 256
"""Finished training episodes over which ``seconds_to_success_rate`` measures the success rate."""
SAVE_INTERVAL = 10
"""Iterations between a grid run's checkpoints: what a kill can cost it."""
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@dataclasses.dataclass(frozen=True, kw_only=True)
class Budget:
    """What one run of the grid may spend."""

    iterations: int
    """Training iterations (each: 8 env steps of every world, then the gradient steps)."""
    num_envs: int
    """Worlds, for training and evaluation."""
    episodes: int
    """Evaluation episodes under the disturbances of Table 3."""
    sweep_episodes: int
    """Evaluation episodes at each held disturbance level (0: no sweep, no decay coefficient)."""
    buffer_capacity: int
    """Replay capacity [transitions]."""
    episode_length_s: float | None = None
    """Episode time limit [s]; None: the env's default (8 s)."""
    batch_size: int | None = None
    """Transitions per gradient step; None: the learner's default (256)."""
    updates_per_iteration: int | None = None
    """Gradient steps per iteration; None: the learner's default (16)."""
    cuda_graph: bool = False
    """Train with the update as one CUDA graph (``train.py --cuda-graph``; GPU only)."""
    reward_arm: str = "paper"
    """``paper`` (eq. 3 as written) or ``shaped`` (with the staged shaping; ``RewardConfig.arm``)."""
    demo_episodes: int = 0
    """Scripted grasp episodes a world in each run's demonstrations (``AlgorithmConfig.demo_episodes``; grasp only)."""
    demo_bc_weight: float | None = None
    """Weight of the Q-filtered cloning of the demonstrations (``AlgorithmConfig.demo_bc_weight``); None: train.py's."""
    control_dt: float | None = None
    """Policy step [s] (``EnvConfig.control_dt``); None: the env's default (50 Hz)."""
    exploration_std: float | None = None
    """Largest per-world exploration std (``AlgorithmConfig.exploration_std``); None: train.py's."""
    exploration_std_min: float | None = None
    """Least per-world exploration std (``AlgorithmConfig.exploration_std_min``); None: train.py's."""


def run_name(task: str, variant: str, seed: int) -> str:
    return f"{task}_{variant}_seed{seed}"


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Cell:
    """One cell of the grid and where its training stands."""

    task: str
    variant: str
    seed: int
    name: str
    log_dir: str
    options: list[str]
    """Its run's options of ``train.py``: the configs' fields and the log folder (not the worlds or the device)."""
    train: list[str]
    """The ``train.py`` command that trains it alone, but for ``--max-iterations``."""
    done_iterations: int
    resume: str | None


def _cell(task: str, variant: str, seed: int, budget: Budget, *, device: str, runs_dir: str) -> _Cell:
    name = run_name(task, variant, seed)
    log_dir = os.path.join(runs_dir, name)
    run = ["--task", task, "--variant", variant, "--seed", str(seed)]
    rest = ["--buffer-capacity", str(budget.buffer_capacity), "--log-dir", log_dir]
    rest += ["--save-interval", str(SAVE_INTERVAL), "--reward.arm", budget.reward_arm]
    for flag, value in (
        ("--episode-length-s", budget.episode_length_s),
        ("--batch-size", budget.batch_size),
        ("--updates-per-iteration", budget.updates_per_iteration),
        ("--demo-episodes", budget.demo_episodes),
    ):
        if value:
            rest += [flag, str(value)]
    for flag, value in (  # where 0 is a setting, not the default
        ("--demo-bc-weight", budget.demo_bc_weight),
        ("--control-dt", budget.control_dt),
        ("--exploration-std", budget.exploration_std),
        ("--exploration-std-min", budget.exploration_std_min),
    ):
        if value is not None:
            rest += [flag, str(value)]
    if budget.cuda_graph:
        rest.append("--cuda-graph")
    options = [*run, *rest]
    train = [sys.executable, os.path.join(ROOT, "scripts", "train.py"), *run]
    train += ["--num-envs", str(budget.num_envs), "--device", device, *rest]
    done_iterations, resume = _progress(log_dir)
    return _Cell(
        task=task,
        variant=variant,
        seed=seed,
        name=name,
        log_dir=log_dir,
        options=options,
        train=train,
        done_iterations=done_iterations,
        resume=resume,
    )


def run_one(
    task: str,
    variant: str,
    seed: int,
    budget: Budget,
    *,
    device: str,
    out_dir: str,
    runs_dir: str,
    torch_threads: int | None = None,
    deadline: float | None = None,
) -> dict | None:
    """Train and evaluate one cell of the grid; write and return its result file's contents.

    A cell whose training stopped early (``deadline``, or a kill) resumes from its last checkpoint with the
    iterations it still owes, so that a grid too long for one sitting is filled over several: ``deadline`` (a
    ``time.time()``) stops training after the iteration that passes it, with a checkpoint, and returns None.
    ``torch_threads`` caps each process's intra-op threads (``OMP_NUM_THREADS``): runs side by side on the CPU,
    each with as many threads as cores, slow torch's small ops down a hundredfold.
    """
    cell = _cell(task, variant, seed, budget, device=device, runs_dir=runs_dir)
    command = [*cell.train, "--max-iterations", str(budget.iterations - cell.done_iterations)]
    if cell.resume:
        command += ["--resume", cell.resume]
    if deadline is not None:
        command += ["--time-limit-s", f"{max(0.001, deadline - time.time()):.3f}"]
    environment = {**os.environ, **({"OMP_NUM_THREADS": str(torch_threads)} if torch_threads else {})}
    if cell.done_iterations < budget.iterations:
        _call(out_dir, cell.name, "train", command, environment)
    return _finish(cell, budget, device=device, out_dir=out_dir, environment=environment)


def run_population(
    task: str,
    cells: list[tuple[str, int]],
    budget: Budget,
    *,
    device: str,
    out_dir: str,
    runs_dir: str,
    deadline: float | None = None,
) -> list[dict | None]:
    """Train the (variant, seed) ``cells`` of ``task`` together — one ``scripts/train_population.py`` process over
    one env of ``len(cells) × budget.num_envs`` worlds, each run as it would train alone — then evaluate each; write
    and return each cell's result file's contents (None for a cell that stopped at ``deadline``), as ``run_one``.
    Cells whose checkpoints are of different iterations train as one population per iteration, one after another.
    The complete cells are evaluated at once (``evaluate.py`` with every checkpoint, each on its own block of worlds,
    as alone). The result file names the cell's solo ``train.py`` command (which trains it to the same numbers) and
    the population it was trained in."""
    grid = [_cell(task, v, s, budget, device=device, runs_dir=runs_dir) for v, s in cells]
    os.makedirs(os.path.join(out_dir, "logs"), exist_ok=True)
    pending = [c for c in grid if c.done_iterations < budget.iterations]
    population = {"runs": [c.name for c in grid], "commands": []}
    for done in sorted({c.done_iterations for c in pending}):
        group = [c for c in pending if c.done_iterations == done]
        command = [sys.executable, os.path.join(ROOT, "scripts", "train_population.py")]
        command += ["--num-envs", str(budget.num_envs), "--device", device]
        command += ["--max-iterations", str(budget.iterations - done)]
        if deadline is not None:
            command += ["--time-limit-s", f"{max(0.001, deadline - time.time()):.3f}"]
        command += [shlex.join([*c.options, *(["--resume", c.resume] if c.resume else [])]) for c in group]
        population["commands"].append(_command(command))
        log = f"{task}_population_from_iteration_{done}"
        for c in group:
            with open(os.path.join(out_dir, "logs", f"{c.name}.log"), "a", encoding="utf-8") as f:
                f.write(f"trained in a population of {len(group)} runs: logs/{log}.log\n")
        _call(out_dir, log, "train", command, dict(os.environ))
    return _finish_together(
        grid, budget, device=device, out_dir=out_dir, environment=dict(os.environ), population=population
    )


def _call(out_dir: str, name: str, stage: str, argv: list[str], environment: dict) -> float:
    """Run ``argv`` with its output appended to ``out_dir/logs/<name>.log``; its seconds.

    Raises:
        RuntimeError: It exited with an error (one sentence naming the log).
    """
    os.makedirs(os.path.join(out_dir, "logs"), exist_ok=True)
    with open(os.path.join(out_dir, "logs", f"{name}.log"), "a", encoding="utf-8") as log:
        start = time.perf_counter()
        log.write(f"$ {_command(argv)}\n")
        log.flush()
        done = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=environment, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{name}: {stage} exited with {done.returncode}; see {log.name}")
    return round(time.perf_counter() - start, 2)


def _finish(cell: _Cell, budget: Budget, *, device: str, out_dir: str, environment: dict) -> dict | None:
    """Evaluate a cell whose training is complete and write its result file; None if its training stopped early."""
    return _finish_together([cell], budget, device=device, out_dir=out_dir, environment=environment)[0]


def _finish_together(
    cells: list[_Cell], budget: Budget, *, device: str, out_dir: str, environment: dict, population: dict | None = None
) -> list[dict | None]:
    """``_finish`` for several cells, the complete ones evaluated at once (one ``evaluate.py`` over one env, each
    checkpoint on its own block of worlds, as it is evaluated alone)."""
    summaries = []
    for cell in cells:
        summary_json = os.path.join(cell.log_dir, "summary.json")
        if not os.path.isfile(summary_json):
            raise RuntimeError(f"{cell.name}: training left no {summary_json}; delete {cell.log_dir} to start it again")
        with open(summary_json, encoding="utf-8") as f:
            summaries.append(json.load(f))
    complete = [(c, s) for c, s in zip(cells, summaries, strict=True) if s["complete"]]
    results: dict[str, dict] = {}
    if complete:
        outs = [os.path.join(c.log_dir, "evaluation.json") for c, _ in complete]
        checkpoints = [s["checkpoint"] for _, s in complete]
        # Beside the last checkpoint, the saved one that ends the most successful window of training episodes, where
        # that is another (training data alone chooses it: off-policy learners' success can fall late).
        selected = {}
        for cell, summary in complete:
            choice = selected_checkpoint(cell.log_dir, summary, SAVE_INTERVAL)
            best_json = os.path.join(cell.log_dir, "evaluation_selected.json")
            if os.path.exists(best_json):
                os.remove(best_json)
            if os.path.realpath(choice["checkpoint"]) != os.path.realpath(summary["checkpoint"]):
                selected[cell.name] = choice
                outs.append(best_json)
                checkpoints.append(choice["checkpoint"])
        evaluate = [sys.executable, os.path.join(ROOT, "scripts", "evaluate.py")]
        evaluate += ["--episodes", str(budget.episodes), "--sweep-episodes", str(budget.sweep_episodes)]
        evaluate += ["--device", device, "--out", *outs, "--checkpoint", *checkpoints]
        log = complete[0][0].name
        if len(complete) > 1:
            log = f"{complete[0][0].task}_evaluation_of_{len(complete)}"
            for cell, _ in complete:
                with open(os.path.join(out_dir, "logs", f"{cell.name}.log"), "a", encoding="utf-8") as f:
                    f.write(f"evaluated with {len(complete) - 1} other runs at once: logs/{log}.log\n")
        evaluate_s = _call(out_dir, log, "evaluate", evaluate, environment)
        for cell, summary in complete:
            results[cell.name] = _write_result(
                cell, summary, budget, evaluate, evaluate_s, device, out_dir, population, selected.get(cell.name)
            )
    return [results.get(cell.name) for cell in cells]


def _write_result(cell, summary, budget, evaluate, evaluate_s, device, out_dir, population, selected) -> dict:
    """A cell's result file (see the module docstring) from its training summary and its evaluation (and that of its
    ``selected`` checkpoint, where one other than the last was)."""
    from ..cli import git_commit

    with open(os.path.join(cell.log_dir, "evaluation.json"), encoding="utf-8") as f:
        metrics = json.load(f)
    if selected is not None:
        with open(os.path.join(cell.log_dir, "evaluation_selected.json"), encoding="utf-8") as f:
            selected = {**selected, "table3": json.load(f)["table3"]}
    result = {
        "task": cell.task,
        "variant": cell.variant,
        "seed": cell.seed,
        "reward_arm": budget.reward_arm,
        "commands": [_command([*cell.train, "--max-iterations", str(budget.iterations)]), _command(evaluate)],
        "git_commit": git_commit(),
        "device": device,
        "device_name": metrics["device_name"],
        "budget": dataclasses.asdict(budget),
        "wall_s": {"train": summary["train_wall_s"], "evaluate": evaluate_s},
        "train": {
            "env_steps": summary["total_env_steps"],
            "gradient_updates": summary["total_gradient_updates"],
            **{k: summary[k] for k in ("env_steps_per_s", "segments", "curve")},
        },
        "metrics": {k: metrics[k] for k in ("table3", "sweep", "decay")},
        "selected": selected,
    }
    if population is not None:
        result["population"] = population
    write_json(os.path.join(out_dir, f"{cell.name}.json"), result)
    return result


def saved_checkpoints(log_dir: str) -> dict[int, str]:
    """The checkpoints a run's folder holds (``model_N.pt``), by iteration."""
    saved = {}
    for path in glob.glob(os.path.join(log_dir, "model_*.pt")):
        match = re.fullmatch(r"model_(\d+)\.pt", os.path.basename(path))
        if match:
            saved[int(match.group(1))] = path
    return saved


def selected_checkpoint(log_dir: str, summary: dict, window: int) -> dict:
    """The saved checkpoint of a run (its folder and ``summary.json``) that ends its most successful ``window`` of
    training iterations (``best_saved_iteration``), as ``{checkpoint, iteration, train_sr, window}``; the last
    checkpoint, with ``train_sr`` None, where no saved window holds a success. Of the checkpoints the folder holds: a
    run resumed on another machine (``run.sh gridload``) holds those saved there since and the one it resumed from."""
    saved = saved_checkpoints(log_dir)
    best = best_saved_iteration(summary["curve"], list(saved), window)
    if best is None:
        return {
            "checkpoint": summary["checkpoint"],
            "iteration": summary["last_iteration"],
            "train_sr": None,
            "window": window,
        }
    return {"checkpoint": saved[best[0]], "iteration": best[0], "train_sr": round(best[1], 4), "window": window}


def _progress(log_dir: str) -> tuple[int, str | None]:
    """Iterations a cell's training has done, and the checkpoint to resume from (None: start afresh)."""
    saved = saved_checkpoints(log_dir)
    if not saved:
        return 0, None
    last = max(saved)
    return last + 1, saved[last]


def _command(argv: list[str]) -> str:
    return "python " + " ".join(os.path.relpath(a, ROOT) if a.startswith(ROOT) else a for a in argv[1:])


# --- merge -------------------------------------------------------------------------------------------------------


def load_runs(out_dir: str) -> list[dict]:
    runs = []
    for path in sorted(glob.glob(os.path.join(out_dir, "*_seed*.json"))):
        with open(path, encoding="utf-8") as f:
            runs.append(json.load(f))
    return runs


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    values = [v for v in values if v is not None]
    if not values:
        return None, None
    return float(np.mean(values)), (float(np.std(values, ddof=1)) if len(values) > 1 else None)


def _p(p) -> str:
    return "n/a" if p is None else f"{p:.4f}"


def _pm(mean, std) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:.3f}" + (f" ± {std:.3f}" if std is not None else "")


def curve(run: dict, points: int = CURVE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Env steps at the end of each span, and the success rate of the episodes that ended within it (NaN: none)."""
    c = run["train"]["curve"]
    steps = np.array([p["env_steps"] for p in c], dtype=np.float64)
    episodes = np.array([0] + [p["episodes"] for p in c], dtype=np.float64)
    successes = np.array([0] + [p["successes"] for p in c], dtype=np.float64)
    edges = np.unique(np.linspace(0, len(c), min(points, len(c)) + 1).round().astype(int))
    d_episodes = np.diff(episodes[edges])
    d_successes = np.diff(successes[edges])
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(d_episodes > 0, d_successes / d_episodes, np.nan)
    return steps[edges[1:] - 1], rate


def late_success_rate(curve: list[dict]) -> tuple[int, int]:
    """Successes and finished episodes of the last fifth of a training curve's iterations."""
    start = curve[len(curve) - len(curve) // 5 - 1]
    end = curve[-1]
    return end["successes"] - start["successes"], end["episodes"] - start["episodes"]


def best_saved_iteration(curve: list[dict], saved: list[int], window: int) -> tuple[int, float] | None:
    """Of the ``saved`` iterations (those with a checkpoint), the one whose last ``window`` iterations of a training
    curve held the largest share of successful training episodes, and that share; the earliest of equal ones; None if
    no saved iteration's window in the curve holds a success. Training data alone chooses it: a sweep evaluates it
    beside the last checkpoint, since an off-policy learner's success can fall in its last iterations."""
    index = {point["iteration"]: i for i, point in enumerate(curve)}
    best = None
    for iteration in sorted(saved):
        if iteration not in index:
            continue
        end = curve[index[iteration]]
        start = curve[index[iteration] - window] if index[iteration] >= window else {"episodes": 0, "successes": 0}
        episodes = end["episodes"] - start["episodes"]
        wins = end["successes"] - start["successes"]
        if wins > 0 and (best is None or wins > best[1] * episodes):
            best = (iteration, wins / episodes)
    return best


def seconds_to_success_rate(curve: list[dict], rate: float, episodes: int = SPAN_EPISODES) -> float | None:
    """Training seconds at the first iteration of a training curve where the success rate of the last ``episodes``
    finished episodes (or more: the span back to the latest iteration that leaves at least so many) reaches ``rate``;
    None if it never does."""
    start = 0  # the latest iteration that leaves at least ``episodes`` before the current one
    for point in curve:
        while start + 1 < len(curve) and point["episodes"] - curve[start + 1]["episodes"] >= episodes:
            start += 1
        finished = point["episodes"] - curve[start]["episodes"]
        if finished >= episodes and point["successes"] - curve[start]["successes"] >= rate * finished:
            return point["wall_s"]
    return None


def merge(out_dir: str) -> dict:
    """Write the merged tables, CSVs and convergence plots of every result file in ``out_dir``; return the tables."""
    runs = load_runs(out_dir)
    if not runs:
        raise FileNotFoundError(f"there are no run files (*_seed*.json) in {out_dir}")
    for r in runs:  # the tables are per task and reward arm: runs of different arms answer different questions
        r["setting"] = f"{r['task']}, {reward_arm(r)} reward"
    tasks = sorted({r["setting"] for r in runs})
    variants = [v for v in VARIANT_NAMES if any(r["variant"] == v for r in runs)]

    def cell(task, variant, key):
        return [r["metrics"]["table3"].get(key) for r in runs if r["setting"] == task and r["variant"] == variant]

    def selected(task, variant, key):
        """The metric at each run's selected checkpoint; none at all where a file is from before the selection."""
        rows = [r for r in runs if r["setting"] == task and r["variant"] == variant]
        if any("selected" not in r for r in rows):
            return []
        return [(r["selected"] or r["metrics"])["table3"].get(key) for r in rows]

    sr_rows = []
    for task in tasks:
        for variant in variants:
            sr, hard = cell(task, variant, "sr"), cell(task, variant, "sr_hard")
            sr_selected = _mean_std(selected(task, variant, "sr"))
            if not sr:
                continue
            decay = [
                r["metrics"]["decay"]["k"]
                for r in runs
                if r["setting"] == task and r["variant"] == variant and r["metrics"]["decay"]
            ]
            sr_rows.append(
                {
                    "task": task,
                    "variant": variant,
                    "seeds": len(sr),
                    "sr_mean": _mean_std(sr)[0],
                    "sr_std": _mean_std(sr)[1],
                    "sr_hard_mean": _mean_std(hard)[0],
                    "sr_hard_std": _mean_std(hard)[1],
                    "sr_selected_mean": sr_selected[0],
                    "sr_selected_std": sr_selected[1],
                    "episodes": sum(cell(task, variant, "episodes")),
                    "episodes_hard": sum(cell(task, variant, "episodes_hard")),
                    "decay_mean": _mean_std(decay)[0],
                    "decay_std": _mean_std(decay)[1],
                    "pose_rmse_mm_mean": _mean_std(cell(task, variant, "pose_rmse_mm"))[0],
                    "orientation_deg_mean": _mean_std(cell(task, variant, "orientation_error_deg"))[0],
                    "out_of_view_share_mean": _mean_std(cell(task, variant, "out_of_view_share"))[0],
                    "drawn_occlusion_mean": _mean_std(cell(task, variant, "drawn_occlusion_mean"))[0],
                    "realised_occlusion_mean": _mean_std(cell(task, variant, "realised_occlusion_mean"))[0],
                }
            )
    by = {(r["task"], r["variant"]): r for r in sr_rows}

    rmse_rows = []
    for task in tasks:
        for variant in RMSE_VARIANTS:
            cells = [
                r["metrics"]["table3"]["pose_rmse_by_occlusion"]
                for r in runs
                if r["setting"] == task and r["variant"] == variant
            ]
            if not cells:
                continue
            row = {"task": task, "variant": variant}
            for i, b in enumerate(cells[0]):
                counts = [c[i]["count"] for c in cells if c[i]["rmse_mm"] is not None]
                squares = [c[i]["count"] * c[i]["rmse_mm"] ** 2 for c in cells if c[i]["rmse_mm"] is not None]
                row[b["bin"]] = math.sqrt(sum(squares) / sum(counts)) if counts else None
                row[f"n {b['bin']}"] = sum(counts)
            rmse_rows.append(row)

    tests = []
    for task in tasks:
        for variant in variants:
            if variant == "dpg_ddpg":
                continue
            for key in ("sr", "sr_hard"):
                full, other = cell(task, "dpg_ddpg", key), cell(task, variant, key)
                full, other = [v for v in full if v is not None], [v for v in other if v is not None]
                if len(full) < 2 or len(other) < 2:
                    continue
                t = evaluation.welch_t_test(full, other)
                tests.append(
                    {
                        "task": task,
                        "metric": key,
                        "against": variant,
                        "n_full": len(full),
                        "n_other": len(other),
                        **{k: t.get(k) for k in ("t", "df", "p")},
                    }
                )

    contributions = _contributions(tasks, by, tests)

    for name, rows in (
        ("sr", sr_rows),
        ("contributions", contributions),
        ("rmse_by_occlusion", rmse_rows),
        ("t_tests", tests),
    ):
        _write_csv(os.path.join(out_dir, f"{name}.csv"), rows)
    plots = [_plot_convergence(out_dir, task, [r for r in runs if r["setting"] == task]) for task in tasks]
    tables = {"sr": sr_rows, "contributions": contributions, "rmse_by_occlusion": rmse_rows, "t_tests": tests}
    with open(os.path.join(out_dir, "summary.md"), "w", encoding="utf-8") as f:
        f.write(markdown(runs, tables, [os.path.basename(p) for p in plots]))
    return tables


def _contributions(tasks: list[str], by: dict, tests: list[dict]) -> list[dict]:
    """Each module's contribution as SR(DPG-DDPG) − SR(variant), with the Welch test of the two (``kind`` module:
    each variant lacks the module(s) of ``LACKS``), and beside it the method's chain of adjacent variants (``kind``
    chain: consecutive variants along ``ORDER`` lack different modules, so only its last step is one module's
    effect)."""
    p = {(t["task"], t["against"], t["metric"]): t["p"] for t in tests}
    rows = []
    for task in tasks:
        if (task, "dpg_ddpg") not in by:
            continue
        full = by[task, "dpg_ddpg"]
        for variant, lacks in LACKS.items():
            if (task, variant) in by:
                other = by[task, variant]
                rows.append(
                    {
                        "task": task,
                        "kind": "module",
                        "step": f"dpg_ddpg - {variant}",
                        "lacks": lacks,
                        "delta_sr": _diff(full["sr_mean"], other["sr_mean"]),
                        "delta_sr_hard": _diff(full["sr_hard_mean"], other["sr_hard_mean"]),
                        "p_sr": p.get((task, variant, "sr")),
                        "p_sr_hard": p.get((task, variant, "sr_hard")),
                    }
                )
        for before, after in itertools.pairwise(ORDER):
            if (task, before) in by and (task, after) in by:
                b, a = by[task, before], by[task, after]
                rows.append(
                    {
                        "task": task,
                        "kind": "chain",
                        "step": f"{before} -> {after}",
                        "lacks": "",
                        "delta_sr": _diff(a["sr_mean"], b["sr_mean"]),
                        "delta_sr_hard": _diff(a["sr_hard_mean"], b["sr_hard_mean"]),
                        "p_sr": None,
                        "p_sr_hard": None,
                    }
                )
    return rows


def _diff(a, b):
    return None if a is None or b is None else a - b


def _write_csv(path: str, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def style_axes(ax, ylabel: str, title: str) -> None:
    """The look of a curve over environment steps: labels, a floor at 0, a legend and a light grid."""
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def reward_arm(run: dict) -> str:
    """The reward arm a result file was trained under (files written before the setting existed: ``shaped``)."""
    return run.get("reward_arm", run["budget"].get("reward_arm", "shaped"))


def _plot_convergence(out_dir: str, task: str, runs: list[dict]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for variant in VARIANT_NAMES:
        curves = [curve(r) for r in runs if r["variant"] == variant]
        if not curves:
            continue
        length = min(len(c[0]) for c in curves)
        x = curves[0][0][:length]
        y = np.stack([c[1][:length] for c in curves])
        with warnings.catch_warnings():  # a span in which no seed's episode ended is NaN for all of them
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, lo, hi = np.nanmean(y, 0), np.nanmin(y, 0), np.nanmax(y, 0)
        (line,) = ax.plot(x, mean, label=f"{variant} ({len(curves)} seeds)")
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
    style_axes(ax, "success rate of training episodes", f"{task}: mean and min–max over seeds")
    path = os.path.join(out_dir, f"convergence_{task.split(',')[0]}_{reward_arm(runs[0])}.png")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def markdown(runs: list[dict], tables: dict, plots: list[str]) -> str:
    """The merged study as Markdown: provenance, then one table per CSV, then the plots."""
    devices = sorted({r["device_name"] for r in runs})
    commits = sorted({r["git_commit"] for r in runs})
    budgets = sorted({json.dumps(r["budget"], sort_keys=True) for r in runs})
    lines = [
        "# Ablation study (generated by `scripts/ablation.py`; do not edit)",
        "",
        f"{len(runs)} runs on {', '.join(devices)}; commits {', '.join(commits)}.",
        "",
        "Budget per run: " + "; ".join(f"`{b}`" for b in budgets) + ".",
        "",
        f"Example command: `{runs[0]['commands'][0]}` then `{runs[0]['commands'][1]}`.",
        "",
        "## Success rate under the disturbances of Table 3 (mean ± std over seeds)",
        "",
        "| task | variant | seeds | SR | SR-hard (occlusion > 50 %) | episodes (hard) | decay k | pose RMSE [mm] "
        "| SR, selected checkpoint |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in tables["sr"]:
        rmse = "n/a" if r["pose_rmse_mm_mean"] is None else f"{r['pose_rmse_mm_mean']:.1f}"
        lines.append(
            f"| {r['task']} | {r['variant']} | {r['seeds']} | {_pm(r['sr_mean'], r['sr_std'])} | "
            f"{_pm(r['sr_hard_mean'], r['sr_hard_std'])} | {r['episodes']} ({r['episodes_hard']}) | "
            f"{_pm(r['decay_mean'], r['decay_std'])} | {rmse} | {_pm(r['sr_selected_mean'], r['sr_selected_std'])} |"
        )
    lines += [
        "",
        f"SR is that of each run's last checkpoint; the selected checkpoint is the saved one (every {SAVE_INTERVAL} "
        f"iterations) that ends the run's most successful {SAVE_INTERVAL} iterations of training episodes, the last "
        "where none did better (training data alone chooses it); n/a where a run's file is from before the choice.",
    ]
    lines += [
        "",
        "## Contribution of each module: SR(DPG-DDPG) − SR(variant), Welch p",
        "",
        "| task | variant | lacks | ΔSR | p | ΔSR-hard | p |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in (r for r in tables["contributions"] if r["kind"] == "module"):
        cells = [_pm(r["delta_sr"], None), _p(r["p_sr"]), _pm(r["delta_sr_hard"], None), _p(r["p_sr_hard"])]
        lines.append(f"| {r['task']} | {r['step'].split(' - ')[1]} | {r['lacks']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "The method's chain of adjacent variants (§2.6; each step changes more than one module but the last):",
        "",
        "| task | step | ΔSR | ΔSR-hard |",
        "|---|---|---|---|",
    ]
    for r in (r for r in tables["contributions"] if r["kind"] == "chain"):
        lines.append(f"| {r['task']} | {r['step']} | {_pm(r['delta_sr'], None)} | {_pm(r['delta_sr_hard'], None)} |")
    if tables["rmse_by_occlusion"]:
        bins = [b for b in tables["rmse_by_occlusion"][0] if b.endswith("%") and not b.startswith("n ")]
        lines += [
            "",
            "## Perception RMSE [mm] by realised occlusion (estimates in brackets)",
            "",
            "| task | variant | " + " | ".join(bins) + " |",
            "|---|---|" + "---|" * len(bins),
        ]
        for r in tables["rmse_by_occlusion"]:
            cells = [("n/a" if r[b] is None else f"{r[b]:.1f}") + f" ({r['n ' + b]})" for b in bins]
            lines.append(f"| {r['task']} | {r['variant']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Welch t-tests, DPG-DDPG against each variant (two-tailed)",
        "",
        "| task | metric | against | n | t | df | p |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in tables["t_tests"]:
        t = "n/a" if r["t"] is None else f"{r['t']:.3f}"
        df = "n/a" if r["df"] is None else f"{r['df']:.2f}"
        p = "n/a (both constant)" if r["p"] is None else f"{r['p']:.4f}"
        lines.append(
            f"| {r['task']} | {r['metric']} | {r['against']} | {r['n_full']} vs {r['n_other']} | {t} | {df} | {p} |"
        )
    lines += ["", "## Convergence", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(lines)
