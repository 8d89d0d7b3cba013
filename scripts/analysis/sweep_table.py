"""The table of a learner sweep (``tools/device/run.sh sweep``): one row per configuration, from the files the sweep
wrote — its ``sweep.json`` (the runs' options, the command, the commit) and each run's ``summary.json`` (training)
and ``evaluation.json`` (``scripts/evaluate.py``, deterministic, under Table 3).

Columns: the run's options beyond the sweep's common ones, its iterations, env steps and gradient updates, the
training success rate over the last fifth of its iterations (with exploration noise), the training seconds until the
success rate of 256 finished training episodes first reached 0.5, and of the evaluation the SR, SR-hard, pose RMSE
with the target in view and the share of frames with it out of view; where the sweep evaluated the saved
checkpoints before the last too (``evaluation_at_N.json``), the mean, least and greatest SR of those and the last;
where it evaluated the same checkpoints' target policies (``*_target.json``), the last's SR and the late mean and
range of those; where it evaluated each run's best saved checkpoint (its ``best.json``,
``scripts/analysis/best_checkpoint.py``: the most successful training window, and ``evaluation_best.json``), that
checkpoint's iteration, window's training SR and evaluated SR (and its target policy's,
``evaluation_best_target.json``); below the table, the demonstrations each run recorded before training, if any, and
which runs went on from an earlier checkpoint.

    python scripts/analysis/sweep_table.py DIR --out results/sweeps/NAME
writes NAME/sweep.md (the table, with the card, commit and command), NAME/sweep.json (the rows) and
NAME/README.md (what made them).
"""

import glob
import json
import os
import re
import sys

from arm_warp.cli import ArgumentParser, fail, write_json, write_text
from arm_warp.rl.study import late_success_rate, seconds_to_success_rate


def _read(path: str) -> dict | None:
    if not os.path.isfile(path):
        return None
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def rows(folder: str) -> tuple[dict, list[dict]]:
    """The sweep's description and one row per run of it, in the sweep's order.

    Raises:
        ValueError: ``folder`` holds no ``sweep.json``.
    """
    sweep = _read(os.path.join(folder, "sweep.json"))
    if sweep is None:
        raise ValueError(f"{folder} holds no sweep.json: unpack a sweep's sweep.tar.gz and name its sweep folder")
    out = []
    for name, options in sweep["runs"].items():
        summary = _read(os.path.join(folder, name, "summary.json"))
        evaluation = _read(os.path.join(folder, name, "evaluation.json"))
        row = {
            "run": name,
            "options": options or "(the grid's learner)",
            "reward_arm": reward_arm(options),
            "task": task(options),
            "trained": summary is not None,
        }
        if summary is not None:
            curve = summary["curve"]
            wins, episodes = late_success_rate(curve)
            row |= {
                "device_name": summary.get("device_name"),
                "iterations": summary["last_iteration"] + 1,
                "env_steps": curve[-1]["env_steps"],
                "gradient_updates": summary["total_gradient_updates"],
                "train_wall_s": summary["train_wall_s"],
                "train_sr_last_fifth": wins / episodes if episodes else None,
                "train_s_to_sr_0_5": seconds_to_success_rate(curve, 0.5),
                "resumed_from_iteration": summary.get("resumed_from_iteration") or None,
                "demonstrations": summary.get("demonstrations"),
            }
        if evaluation is not None:
            metrics = evaluation["table3"]
            row |= {
                "sr": metrics.get("sr"),
                "sr_hard": metrics.get("sr_hard"),
                "pose_rmse_in_view_mm": metrics.get("pose_rmse_mm"),
                "out_of_view_share": metrics.get("out_of_view_share"),
                "episodes": metrics.get("episodes"),
                "close_turn_deg": metrics.get("close_turn_deg"),
                "close_share": metrics.get("close_share"),
            }
        target = _read(os.path.join(folder, name, "evaluation_target.json"))
        if target is not None:
            row["sr_target"] = target["table3"].get("sr")
            row["close_turn_deg_target"] = target["table3"].get("close_turn_deg")
            row["close_share_target"] = target["table3"].get("close_share")
        if summary is not None:  # (the online policies' late SR, then the target policies', where evaluated)
            for suffix, last in (("", evaluation), ("_target", target)):
                row |= _late(os.path.join(folder, name), suffix, summary["last_iteration"], last)
        best = _read(os.path.join(folder, name, "best.json"))
        best_evaluation = _read(os.path.join(folder, name, "evaluation_best.json"))
        best_target = _read(os.path.join(folder, name, "evaluation_best_target.json"))
        if best is not None and summary is not None and best["iteration"] == summary["last_iteration"]:
            # (the sweep evaluates a best checkpoint that is the last one once)
            best_evaluation, best_target = evaluation, target
        if best is not None and best_evaluation is not None:
            row |= {
                "best_iteration": best["iteration"],
                "best_train_sr": best["train_sr"],
                "best_window": best["window"],
                "sr_best": best_evaluation["table3"].get("sr"),
                "sr_hard_best": best_evaluation["table3"].get("sr_hard"),
            }
            if best_target is not None:
                row["sr_best_target"] = best_target["table3"].get("sr")
        out.append(row)
    return sweep, out


def _late(run_dir: str, suffix: str, last_iteration: int, last: dict | None) -> dict:
    """The row's ``late{suffix}`` fields: the SR of the saved checkpoints before the run's last
    (``evaluation_at_N{suffix}.json``; suffix ``_target``: their target policies') and of the last (``last``, its
    evaluation), by iteration, with their mean, least and greatest; none where the sweep evaluated no earlier one."""
    late = []
    for path in glob.glob(os.path.join(run_dir, f"evaluation_at_*{suffix}.json")):
        match = re.fullmatch(rf"evaluation_at_(\d+){suffix}\.json", os.path.basename(path))
        if match:
            late.append({"iteration": int(match.group(1)), "sr": _read(path)["table3"].get("sr")})
    if not late or last is None:
        return {}
    late = [*sorted(late, key=lambda e: e["iteration"]), {"iteration": last_iteration, "sr": last["table3"].get("sr")}]
    srs = [e["sr"] for e in late]
    key = f"late{suffix}"
    return {key: late, f"{key}_sr_mean": sum(srs) / len(srs), f"{key}_sr_min": min(srs), f"{key}_sr_max": max(srs)}


def _option(options: str, flag: str, default: str) -> str:
    """The value of a sweep run's last ``flag`` among its options, else ``run.sh sweep``'s ``default``."""
    words = options.split()
    values = [words[i + 1] for i, word in enumerate(words[:-1]) if word == flag]
    return values[-1] if values else default


def reward_arm(options: str) -> str:
    """The reward arm of a sweep's run: its last ``--reward.arm``, else ``run.sh sweep``'s ``paper``."""
    return _option(options, "--reward.arm", "paper")


def task(options: str) -> str:
    """The task of a sweep's run: its last ``--task``, else ``run.sh sweep``'s ``grasp``."""
    return _option(options, "--task", "grasp")


def _f(value, spec: str = ".2f") -> str:
    return "—" if value is None else format(value, spec)


def _late_cell(r: dict, suffix: str = "") -> str:
    key = f"late{suffix}"
    if key not in r:
        return " — |"
    first, last = r[key][0]["iteration"], r[key][-1]["iteration"]
    return (
        f" {_f(r[f'{key}_sr_mean'], '.3f')} ({_f(r[f'{key}_sr_min'], '.3f')}–{_f(r[f'{key}_sr_max'], '.3f')}), "
        f"{len(r[key])} from {first} to {last} |"
    )


def _target_cell(r: dict) -> str:
    return f" {_f(r.get('sr_target'))} |" + _late_cell(r, "_target")


def _best_cell(r: dict) -> str:
    if "sr_best" not in r:
        return " — |"
    return (
        f" {r['best_iteration']} ({r['best_window']} before), {_f(r['best_train_sr'])} → "
        f"{_f(r['sr_best'])} / {_f(r['sr_hard_best'])}"
        + (f", target policy {_f(r['sr_best_target'])}" if "sr_best_target" in r else "")
        + " |"
    )


def _turn(r: dict, suffix: str = "") -> str:
    if r.get(f"close_share{suffix}") is None:
        return "—"
    return f"{_f(r[f'close_turn_deg{suffix}'], '.0f')}° ({_f(r[f'close_share{suffix}'])})"


def markdown(sweep: dict, table: list[dict]) -> str:
    cards = sorted({r["device_name"] for r in table if r.get("device_name")})
    best = any("sr_best" in r for r in table)
    late = any("late" in r for r in table)
    target = any("sr_target" in r for r in table)
    tasks = "/".join(sorted({r["task"] for r in table})) or "grasp"
    lines = [
        f"Learner sweep on {tasks}, {sweep['num_envs']} worlds a run, {sweep['seconds']:.0f} s of training, all runs "
        f"in one process on one {', '.join(cards) or 'unknown card'} (commit `{sweep['git_commit'][:7]}`).",
        "",
        f"Command: `{sweep['command']}`",
        "",
        "Training SR is the share of successful training episodes (with exploration noise) over the last fifth of the "
        "iterations; s to SR 0.5 is the training time until 256 finished training episodes first held half "
        "successes; SR, SR-hard and the pose RMSE (target in view) are the deterministic evaluation under Table 3"
        + (
            " of the last checkpoint; the best checkpoint is the saved one whose last iterations (the window) held the "
            "most successful training episodes, evaluated alike (its SR / SR-hard)."
            if best
            else "."
        )
        + (
            " The late SR is the mean (min–max) of the evaluated SR of the last saved checkpoints, the last among "
            "them, on the same draws."
            if late
            else ""
        )
        + (
            " The target policy's columns evaluate the same checkpoints' target policies (the Polyak averages of "
            "perception and actor that the TD targets read; `evaluate.py --target-policy`) alike."
            if target
            else ""
        ),
        "",
        "| run | options | iterations | env steps | updates | training SR | s to SR 0.5 | SR | SR-hard "
        "| pose RMSE in view [mm] | out of view |"
        + (" late SR: mean (min–max), checkpoints |" if late else "")
        + (" target policy: SR | target policy: late SR |" if target else "")
        + (" best checkpoint: iteration, window's training SR → SR / SR-hard, target policy's SR |" if best else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|"
        + ("---|" if late else "")
        + ("---|---|" if target else "")
        + ("---|" if best else ""),
    ]
    for r in table:
        if not r["trained"]:
            lines.append(
                f"| {r['run']} | `{r['options']}` | no summary: the run did not finish |"
                + " |" * (8 + late + 2 * target + best)
            )
            continue
        lines.append(
            f"| {r['run']} | `{r['options']}` | {r['iterations']} | {r['env_steps'] / 1e6:.2f} M | "
            f"{r['gradient_updates']:,} | {_f(r['train_sr_last_fifth'])} | {_f(r['train_s_to_sr_0_5'], '.0f')} | "
            f"{_f(r.get('sr'))} | {_f(r.get('sr_hard'))} | {_f(r.get('pose_rmse_in_view_mm'), '.0f')} | "
            f"{_f(r.get('out_of_view_share'))} |"
            + (_late_cell(r) if late else "")
            + (_target_cell(r) if target else "")
            + (_best_cell(r) if best else "")
        )
    turns = [r for r in table if r.get("close_share") is not None]  # (evaluations before the close turn lack it)
    if turns:
        lines += [
            "",
            "Evaluated close turn: the fingers' mean turn from the target's narrow side at the first close within 5 cm "
            "of it, over the evaluated episodes that made one (their share of all episodes in brackets)"
            + (", the target policy's after it" if target else "")
            + ": "
            + "; ".join(f"{r['run']} {_turn(r)}" + (f", {_turn(r, '_target')}" if target else "") for r in turns)
            + ".",
        ]
    resumed = [r for r in table if r.get("resumed_from_iteration")]
    if resumed:
        which = ", ".join(
            f"{r['run']} from iteration {r['resumed_from_iteration']} ({r['train_wall_s']:,.0f} s of training in all)"
            for r in resumed
        )
        lines += [
            "",
            f"Resumed (`--resume`): {which}. Their iterations, env steps, updates and s to SR 0.5 count every segment "
            "of training, their training SR the last fifth of all iterations; a resumed run's replay starts again "
            "with only its demonstrations.",
        ]
    shown = [r for r in table if r.get("demonstrations")]
    if shown:
        lines += ["", "Demonstrations before training (`--demo-episodes`; not in the training time or the env steps):"]
    for r in shown:
        d = r["demonstrations"]
        earned = ""
        if "return" in d:  # (older summaries lack it)
            terms = ", ".join(f"{name} {value:.2f}" for name, value in d["return_terms"].items() if value)
            earned = f", a return of {d['return']:.2f} an episode ({terms})"
        lines.append(
            f"- {r['run']}: {d['episodes']} scripted episode(s) a world, {d['transitions']:,} transitions, "
            f"{d['successes']:,} successful episodes{earned}, {d['wall_s']:.0f} s"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="sweep_table.py", description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="the sweep's folder (sweep.json and a folder per run)")
    parser.add_argument("--out", required=True, help="folder for sweep.md, sweep.json and README.md")
    args = parser.parse_args(argv)
    try:
        sweep, table = rows(args.folder)
    except ValueError as exc:
        fail(parser.prog, str(exc))
    os.makedirs(args.out, exist_ok=True)
    text = markdown(sweep, table)
    write_text(os.path.join(args.out, "sweep.md"), text)
    write_json(os.path.join(args.out, "sweep.json"), {**sweep, "rows": table})
    readme = (
        f"# {os.path.basename(os.path.normpath(args.out))}\n\nMade by `{sweep['command']}` on the GPU machine, then "
        f"`python scripts/analysis/sweep_table.py <its sweep folder> --out {args.out}` here.\n\n{text}"
    )
    write_text(os.path.join(args.out, "README.md"), readme)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
