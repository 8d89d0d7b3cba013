"""Side-by-side training runs of ``train.py`` (e.g. the privileged-actor diagnostic, the full method and a baseline):
a Markdown table and a success-rate plot from their ``summary.json`` files.

    python results/gpu/learnability.py NAME=SUMMARY.json [NAME=SUMMARY.json ...] --out PREFIX

Writes ``PREFIX.md`` and ``PREFIX.png``. The success rate of a span is that of the training episodes that ended in it
(``arm_warp.rl.study.curve``); "late SR" is that of the episodes of the last fifth of the run's iterations. Where the
run's log lies beside its summary (``NAME_log.txt.gz`` for ``NAME_summary.json``, as ``tools/device/run.sh`` writes
them), the plot's second panel shows the per-step reach reward that rsl_rl's logger printed each iteration. With
``--shared`` (runs that shared one GPU at once) the table adds their summed rate and says that theirs are not solo
rates; runs of different commits or cards get a column that names each one's.
"""

import argparse
import gzip
import json
import os

import numpy as np

from arm_warp.rl.study import curve, style_axes


def late_success_rate(points: list[dict], fraction: float = 0.2) -> tuple[float | None, int]:
    """Success rate, and episode count, of the episodes that ended in the last ``fraction`` of the iterations."""
    start = points[max(0, int(len(points) * (1 - fraction)) - 1)]
    episodes = points[-1]["episodes"] - start["episodes"]
    successes = points[-1]["successes"] - start["successes"]
    return (successes / episodes if episodes else None), episodes


def first_success(points: list[dict]) -> int | None:
    return next((p["env_steps"] for p in points if p["successes"] > 0), None)


def logged(summary_path: str, label: str = "reward/reach") -> list[float] | None:
    """The figure after ``label`` in each iteration's block of the run's log, or None without a log."""
    path = summary_path.replace("_summary.json", "_log.txt.gz")
    if path == summary_path or not os.path.isfile(path):
        return None
    with gzip.open(path, "rt", errors="replace") as f:
        return [float(line.split(label + ":", 1)[1].split()[0]) for line in f if label + ":" in line]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="NAME=SUMMARY.json")
    parser.add_argument("--out", required=True, help="prefix of the .md and .png written")
    parser.add_argument("--shared", action="store_true", help="the runs shared one GPU at once")
    args = parser.parse_args()
    runs, reach = {}, {}
    for spec in args.runs:
        name, sep, path = spec.partition("=")
        if not sep:
            parser.error(f"expected NAME=SUMMARY.json, got {spec!r}")
        with open(path, encoding="utf-8") as f:
            runs[name] = json.load(f)
        reach[name] = logged(path)

    # Runs of one commit on one card are named once, in the header; otherwise each row names its own.
    origins = {name: f"`{s['git_commit'][:7]}`, {s['device_name']}, {s['date']}" for name, s in runs.items()}
    mixed = len(set(origins.values())) > 1
    rows = ["| run | command flags | iterations | env steps | training s | env steps/s | episodes | successes "
            "| late SR (episodes) | first success at env step |" + (" commit, card, date |" if mixed else ""),
            "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if mixed else "")]  # fmt: skip
    for name, s in runs.items():
        points = s["curve"]
        flags = s["command"].split("--log-dir")[1].split(maxsplit=1)[1:] or ["—"]
        late, late_episodes = late_success_rate(points)
        rows.append(f"| {name} | `{flags[0]}` | {points[-1]['iteration'] + 1} | {points[-1]['env_steps']:,} "
                    f"| {s['train_wall_s']:.0f} | {s['total_env_steps'] / s['train_wall_s']:,.0f} "
                    f"| {points[-1]['episodes']:,} | {points[-1]['successes']:,} "
                    f"| {'n/a' if late is None else f'{late:.4f}'} ({late_episodes:,}) "
                    f"| {first_success(points) or 'none'} |" + (f" {origins[name]} |" if mixed else ""))  # fmt: skip
    shared = ""
    if args.shared:
        together = sum(s["total_env_steps"] / s["train_wall_s"] for s in runs.values())
        rows.append(f"\nTogether: {together:,.0f} env steps/s (the sum of the runs' rates).")
        shared = "; the runs shared the GPU at once, so their rates are not solo rates"
    first = next(iter(runs.values()))
    origin = "" if mixed else f", git commit `{first['git_commit']}`, {first['device_name']}, {first['date']}"
    header = f"Runs of `{first['command'].split(' --log-dir')[0]}` and the like (flags below){origin}{shared}.\n\n"
    with open(args.out + ".md", "w", encoding="utf-8") as f:
        f.write(header + "\n".join(rows) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 2 if any(r is not None for r in reach.values()) else 1
    fig, axes = plt.subplots(1, panels, figsize=(6.4 * panels, 4.0), dpi=120, squeeze=False)
    ax = axes[0, 0]
    for name, s in runs.items():
        x, y = curve({"train": {"curve": s["curve"]}})
        ax.plot(x, np.nan_to_num(y), label=name)
    style_axes(ax, "success rate of training episodes", f"{first['task']}, {first['num_envs']} worlds")
    if panels == 2:
        ax = axes[0, 1]
        for name, s in runs.items():
            if reach[name]:
                steps = [p["env_steps"] for p in s["curve"]][: len(reach[name])]
                ax.plot(steps, reach[name][: len(steps)], label=name)
        style_axes(ax, "reach reward per step (coarse + fine, max 0.2)", "reward/reach, each iteration")
    fig.tight_layout()
    fig.savefig(args.out + ".png")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
