"""Means over blocks of iterations of the figures rsl_rl's logger printed, from a training log (plain or .gz).

Each LABEL is the text before a figure in the log (e.g. ``reward/reach``); a line where it stands before the colon,
at most one unit word between (``Pose rmse`` in ``Pose rmse mm: 276.8``, not in ``Pose rmse in view mm: 267.7``),
contributes the number after the colon, once an iteration. Prints a line per label: how many iterations gave it, then
the mean of each block of ``--block`` of them; ``--out`` writes the same text to a file (the ``*_blocks.txt`` files
under ``results/``).

    python scripts/analysis/block_means.py LOG [--block N] [--out FILE.txt] [LABEL ...]
"""

from __future__ import annotations

import gzip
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
NUMBER = r"-?\d+\.?\d*(?:e-?\d+)?"


def read_figures(lines, labels) -> dict[str, list[float]]:
    """The figures after each label, in the order the lines give them."""
    values: dict[str, list[float]] = {label: [] for label in labels}
    patterns = {label: re.compile(rf"{re.escape(label)}(?:\s+[^\s:]+)?:\s*({NUMBER})") for label in labels}
    for line in lines:
        for label, pattern in patterns.items():
            if found := pattern.search(line):
                values[label].append(float(found[1]))
    return values


def block_means(values: list[float], block: int) -> list[float]:
    """Means of consecutive blocks of ``block`` values (the last may be shorter)."""
    blocks = [values[i : i + block] for i in range(0, len(values), block)]
    return [sum(b) / len(b) for b in blocks]


def report(values: dict[str, list[float]], block: int) -> str:
    lines = [f"means over blocks of {block} iterations (the last block may be shorter)"]
    for label, v in values.items():
        lines.append(f"{label} ({len(v)}): " + " ".join(f"{m:.3f}" for m in block_means(v, block)))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="block_means.py", description=__doc__.splitlines()[0])
    parser.add_argument("log", help="the training log (rsl_rl's printout), plain or gzipped (.gz)")
    parser.add_argument("labels", nargs="*", default=list(LABELS), metavar="LABEL")
    parser.add_argument("--block", type=positive_int, default=50, help="iterations a block (default: 50)")
    parser.add_argument("--out", help="also write the report to this file")
    args = parser.parse_intermixed_args(argv)  # the labels may follow the options
    opener = gzip.open if args.log.endswith(".gz") else open
    try:
        with opener(args.log, "rt", errors="replace") as f:
            values = read_figures(f, args.labels)
    except OSError as exc:
        fail(parser.prog, f"cannot read {args.log}: {exc.strerror or exc}")
    text = report(values, args.block)
    if args.out:
        write_text(args.out, text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
