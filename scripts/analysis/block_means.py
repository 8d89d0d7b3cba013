"""Means over blocks of iterations of the figures rsl_rl's logger printed, from a training log (plain or .gz).

Each LABEL is the text before a figure in the log (e.g. ``reward/reach``); a line where it stands before the colon,
at most one unit word between (``Pose rmse`` in ``Pose rmse mm: 276.8``, not in ``Pose rmse in view mm: 267.7``; a
label ending in a colon, none: ``Reward:`` is not ``Reward extrinsic:``), contributes the number after the colon,
once an iteration. Prints a line per label: how many iterations gave it, then the mean of each block of ``--block``
of them; ``--out`` writes the same text to a file (the ``*_blocks.txt`` files under ``results/``). A population's log
(``train_population.py``, ``run.sh sweep``) holds each run's report every iteration, in the population's order:
``--runs`` names them in that order, each report (from its ``Learning iteration`` line) goes to its run, and each
label gets a line per run.

    python scripts/analysis/block_means.py LOG [LABEL ...] [--block N] [--out FILE.txt] [--runs NAME ...]
"""

from __future__ import annotations

import gzip
import math
import re
import sys

from arm_warp.cli import ArgumentParser, fail, positive_int, write_text

LABELS = (
    "reward/reach",
    "reward/energy",
    "reward/grasped",
    "reward/lift",
    "success_rate",
    "Pose rmse",
    "Beta v",
    "Mean actor loss",
)
"""The labels read when none are given."""
NUMBER = r"-?\d+\.?\d*(?:e-?\d+)?|nan"
"""A figure of the log: a number, or ``nan`` (a figure with nothing to average in its iteration)."""


def read_figures(lines, labels, runs: int = 1) -> list[dict[str, list[float]]]:
    """The figures after each label, in the order the lines give them; with ``runs`` > 1, of each run's reports
    (the reports, each from its ``Learning iteration`` line, dealt to the runs in turn)."""
    values: list[dict[str, list[float]]] = [{label: [] for label in labels} for _ in range(runs)]
    patterns = {
        label: re.compile(
            rf"{re.escape(label[:-1])}:\s*({NUMBER})"
            if label.endswith(":")
            else rf"{re.escape(label)}(?:\s+[^\s:]+)?:\s*({NUMBER})"
        )
        for label in labels
    }
    report = -1
    for line in lines:
        if "Learning iteration" in line:
            report += 1
        for label, pattern in patterns.items():
            if found := pattern.search(line):
                values[max(report, 0) % runs][label].append(float(found[1]))
    return values


def block_means(values: list[float], block: int) -> list[float]:
    """Means of consecutive blocks of ``block`` values (the last may be shorter), of the values that are not NaN (NaN
    for a block of NaN only)."""
    blocks = [[x for x in values[i : i + block] if not math.isnan(x)] for i in range(0, len(values), block)]
    return [sum(b) / len(b) if b else math.nan for b in blocks]


def report(values: list[dict[str, list[float]]], block: int, runs: list[str] | None = None) -> str:
    """A line per label (per label and run, with ``runs``)."""
    lines = [f"means over blocks of {block} iterations (the last block may be shorter)"]
    for label in values[0]:
        for k, run in enumerate(values):
            name = f"{label} [{runs[k]}]" if runs else label
            v = run[label]
            lines.append(f"{name} ({len(v)}): " + " ".join(f"{m:.3f}" for m in block_means(v, block)))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="block_means.py", description=__doc__.splitlines()[0])
    parser.add_argument("log", help="the training log (rsl_rl's printout), plain or gzipped (.gz)")
    parser.add_argument("labels", nargs="*", default=list(LABELS), metavar="LABEL")
    parser.add_argument("--block", type=positive_int, default=50, help="iterations a block (default: 50)")
    parser.add_argument("--runs", nargs="+", metavar="NAME", help="a population's runs, in its order")
    parser.add_argument("--out", help="also write the report to this file")
    args = parser.parse_intermixed_args(argv)  # the labels may follow the options
    opener = gzip.open if args.log.endswith(".gz") else open
    try:
        with opener(args.log, "rt", errors="replace") as f:
            values = read_figures(f, args.labels, len(args.runs) if args.runs else 1)
    except OSError as exc:
        fail(parser.prog, f"cannot read {args.log}: {exc.strerror or exc}")
    text = report(values, args.block, args.runs)
    if args.out:
        write_text(args.out, text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
