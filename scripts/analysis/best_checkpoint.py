"""The checkpoint of a training run whose last ``--window`` iterations held the most successful training episodes.

Reads the run's ``summary.json`` (its training curve: episodes and successes by iteration) and the ``model_N.pt``
files in its folder, and prints the path of the saved checkpoint that ``arm_warp.rl.study.selected_checkpoint``
chooses — training data alone, with exploration noise — then its iteration and that success share. A learner sweep
(``tools/device/run.sh sweep``) evaluates it beside the run's last checkpoint, since an off-policy learner's training
success can fall in its last iterations. With no saved checkpoint in the curve it prints the last one the summary
names. ``--json`` also writes the choice (checkpoint, iteration, training SR of its window, the window) to a file.

    python scripts/analysis/best_checkpoint.py RUN_DIR [--window W] [--json FILE]
"""

import json
import os
import sys

from arm_warp.cli import ArgumentParser, fail, positive_int, write_json
from arm_warp.rl.study import selected_checkpoint


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="best_checkpoint.py", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a training run's folder (its summary.json, model_N.pt)")
    parser.add_argument("--window", type=positive_int, default=25, help="iterations before a checkpoint (default 25)")
    parser.add_argument("--json", default=None, help="also write the choice to this file")
    args = parser.parse_args(argv)
    path = os.path.join(args.run_dir, "summary.json")
    if not os.path.isfile(path):
        fail(parser.prog, f"{args.run_dir} holds no summary.json: name a training run's folder")
    with open(path, encoding="utf-8") as f:
        summary = json.load(f)
    choice = selected_checkpoint(args.run_dir, summary, args.window)
    if args.json:
        write_json(args.json, choice)
    print(f"{choice['checkpoint']} {choice['iteration']} {'-' if choice['train_sr'] is None else choice['train_sr']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
