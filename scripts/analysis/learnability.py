"""Side-by-side training runs of ``train.py`` (e.g. the privileged-actor diagnostic, the full method and a baseline):
a Markdown table and a success-rate plot from their ``summary.json`` files.

    python scripts/analysis/learnability.py NAME=SUMMARY.json [NAME=SUMMARY.json ...] --out PREFIX [--shared]

Writes ``PREFIX.md`` and ``PREFIX.png``. The success rate of a span is that of the training episodes that ended in it
(``arm_warp.rl.study.curve``); "late SR" is that of the episodes of the last fifth of the run's iterations. Where the
run's log lies beside its summary (``NAME_log.txt.gz`` for ``NAME_summary.json``, as ``tools/device/run.sh`` writes
them), the plot's second panel shows the per-step reach reward that rsl_rl's logger printed each iteration. With
``--shared`` (runs that shared one GPU at once) the table adds their summed rate and says that theirs are not solo
rates; runs of different commits or cards get a column that names each one's.
"""

from __future__ import annotations

import gzip
import json
import os
import sys

from arm_warp.cli import ArgumentParser, fail, write_text

LATE_FRACTION = 0.2
"""The last fraction of a run's iterations whose episodes give its "late SR"."""
HEADER = (
    "| run | command flags | iterations | env steps | training s | env steps/s | episodes | successes "
    "| late SR (episodes) | first success at env step |"
)


def late_success_rate(points: list[dict], fraction: float = LATE_FRACTION) -> tuple[float | None, int]:
    """Success rate, and episode count, of the episodes that ended in the last ``fraction`` of the iterations."""
    start = points[max(0, int(len(points) * (1 - fraction)) - 1)]
    episodes = points[-1]["episodes"] - start["episodes"]
    successes = points[-1]["successes"] - start["successes"]
    return (successes / episodes if episodes else None), episodes


def first_success(points: list[dict]) -> int | None:
    """Env steps at the end of the first iteration with a success, or None."""
    return next((p["env_steps"] for p in points if p["successes"] > 0), None)


def logged(summary_path: str, label: str = "reward/reach") -> list[float] | None:
    """The figure after ``label`` in each iteration's block of the run's log, or None without a log."""
    path = summary_path.replace("_summary.json", "_log.txt.gz")
    if path == summary_path or not os.path.isfile(path):
        return None
    with gzip.open(path, "rt", errors="replace") as f:
        return [float(line.split(label + ":", 1)[1].split()[0]) for line in f if label + ":" in line]


def table(runs: dict[str, dict], shared: bool) -> str:
    """The Markdown of the runs: a header sentence and a row per run."""
    # Runs of one commit on one card are named once, in the header; otherwise each row names its own.
    origins = {name: f"`{s['git_commit'][:7]}`, {s['device_name']}, {s['date']}" for name, s in runs.items()}
    mixed = len(set(origins.values())) > 1
    rows = [HEADER + (" commit, card, date |" if mixed else ""), "|---" * (10 + mixed) + "|"]
    for name, s in runs.items():
        points = s["curve"]
        flags = s["command"].split("--log-dir")[1].split(maxsplit=1)[1:] or ["—"]
        late, late_episodes = late_success_rate(points)
        cells = [
            name,
            f"`{flags[0]}`",
            f"{points[-1]['iteration'] + 1}",
            f"{points[-1]['env_steps']:,}",
            f"{s['train_wall_s']:.0f}",
            f"{s['total_env_steps'] / s['train_wall_s']:,.0f}",
            f"{points[-1]['episodes']:,}",
            f"{points[-1]['successes']:,}",
            f"{'n/a' if late is None else f'{late:.4f}'} ({late_episodes:,})",
            f"{first_success(points) or 'none'}",
            *([origins[name]] if mixed else []),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    note = ""
    if shared:
        together = sum(s["total_env_steps"] / s["train_wall_s"] for s in runs.values())
        rows.append(f"\nTogether: {together:,.0f} env steps/s (the sum of the runs' rates).")
        note = "; the runs shared the GPU at once, so their rates are not solo rates"
    first = next(iter(runs.values()))
    origin = "" if mixed else f", git commit `{first['git_commit']}`, {first['device_name']}, {first['date']}"
    header = f"Runs of `{first['command'].split(' --log-dir')[0]}` and the like (flags below){origin}{note}.\n\n"
    return header + "\n".join(rows) + "\n"


def plot(runs: dict[str, dict], reach: dict[str, list[float] | None], path: str) -> None:
    """The success rate over env steps, and beside it the logged reach reward where a run has a log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from arm_warp.rl.study import curve, style_axes

    panels = 2 if any(r is not None for r in reach.values()) else 1
    fig, axes = plt.subplots(1, panels, figsize=(6.4 * panels, 4.0), dpi=120, squeeze=False)
    ax = axes[0, 0]
    for name, s in runs.items():
        x, y = curve({"train": {"curve": s["curve"]}})
        ax.plot(x, np.nan_to_num(y), label=name)
    first = next(iter(runs.values()))
    style_axes(ax, "success rate of training episodes", f"{first['task']}, {first['num_envs']} worlds")
    if panels == 2:
        ax = axes[0, 1]
        for name, s in runs.items():
            if reach[name]:
                steps = [p["env_steps"] for p in s["curve"]][: len(reach[name])]
                ax.plot(steps, reach[name][: len(steps)], label=name)
        style_axes(ax, "reach reward per step (coarse + fine, max 0.2)", "reward/reach, each iteration")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="learnability.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="NAME=SUMMARY.json")
    parser.add_argument("--out", required=True, help="prefix of the .md and .png written")
    parser.add_argument("--shared", action="store_true", help="the runs shared one GPU at once")
    args = parser.parse_args(argv)
    runs, reach = {}, {}
    for spec in args.runs:
        name, sep, path = spec.partition("=")
        if not sep or not name:
            parser.error(f"expected NAME=SUMMARY.json, got {spec!r}")
        try:
            with open(path, encoding="utf-8") as f:
                runs[name] = json.load(f)
        except (OSError, ValueError) as exc:
            fail(parser.prog, f"cannot read the summary {path}: {exc}")
        if not runs[name].get("curve"):
            fail(parser.prog, f"{path} has no training curve (is it a train.py summary?)")
        reach[name] = logged(path)
    text = table(runs, args.shared)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    write_text(args.out + ".md", text)
    plot(runs, reach, args.out + ".png")
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
