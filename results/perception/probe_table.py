"""The Markdown table of the probe runs (probe_<NAME>.json beside this file), as README.md shows it.

    python results/perception/probe_table.py
"""

import json
import pathlib

COMMITS = {"A": "5eab458", "B": "5eab458", "C": "5eab458", "D": "5eab458", "E": "1ca2cb5", "F": "74994e7", "G": "d0d9dbf"}
"""The commit whose ``VisionEncoder`` each run trained (A–D before the relief input; E with the mean, F the median; G
F's encoder, 6,000 steps on frames collected again at its commit)."""

here = pathlib.Path(__file__).parent
print("| run | encoder at | input | target | coords added | steps | all | in view | in view, mean | in view, occl. < 0.2 "
      "| in view x, y, z |")
print("|---" * 11 + "|")
for name, commit in COMMITS.items():
    run = json.loads((here / f"probe_{name}.json").read_text())
    a = run["args"]
    for e in run["log"]:
        r = e["res"]
        axes = ", ".join(f"{v:.0f}" for v in r["inview"]["axis_mm"])
        print(f"| {name} | `{commit}` | {a['norm']} | {a['target']} | {a['coord']} | {e['step']} | "
              f"{r['all']['rmse_mm']:.0f} | {r['inview']['rmse_mm']:.0f} | {r['inview']['mean_mm']:.0f} | "
              f"{r['inview_occ<0.2']['rmse_mm']:.0f} | {axes} |")
