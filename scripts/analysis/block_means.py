"""Means over blocks of iterations of the figures rsl_rl's logger printed, from a training log (plain or .gz).

    python results/train/block_means.py LOG [--block N] [LABEL ...]

Each LABEL is the text before a figure in the log (e.g. ``reward/reach``); a line where it stands before the colon,
at most one unit word between (``Pose rmse`` in ``Pose rmse mm: 276.8``, not in ``Pose rmse in view mm: 267.7``),
contributes the number after the colon, once an iteration. Wrote ``h100_grasp_1024_seed42_blocks.txt`` from the log
beside it.
"""

import argparse
import gzip
import re

LABELS = ["reward/reach", "reward/energy", "reward/grasped", "reward/lift", "success_rate", "Pose rmse", "Beta v",
          "Mean actor loss"]  # fmt: skip
NUMBER = re.compile(r"-?\d+\.?\d*(?:e-?\d+)?")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log")
    parser.add_argument("--block", type=int, default=50)
    parser.add_argument("labels", nargs="*", default=LABELS)
    args = parser.parse_args()
    values = {label: [] for label in args.labels}
    patterns = {label: re.compile(rf"{re.escape(label)}(?:\s+[^\s:]+)?:\s*({NUMBER.pattern})") for label in args.labels}
    with (gzip.open if args.log.endswith(".gz") else open)(args.log, "rt", errors="replace") as f:
        for line in f:
            for label, pattern in patterns.items():
                if found := pattern.search(line):
                    values[label].append(float(found[1]))
    print(f"means over blocks of {args.block} iterations (the last block may be shorter)")
    for label, v in values.items():
        blocks = [v[i : i + args.block] for i in range(0, len(v), args.block)]
        print(f"{label} ({len(v)}): " + " ".join(f"{sum(b) / len(b):.3f}" for b in blocks))


if __name__ == "__main__":
    main()
