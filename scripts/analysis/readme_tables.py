"""Write the README's and docs/fidelity.md's results tables from the committed result files (``--check``: say whether
they are current).

Each table sits between ``<!-- table:NAME -->`` and ``<!-- /table:NAME -->`` in the documents of ``DOCUMENTS`` and is
made only from the files named below, so that no number in them is typed by hand:

* ``speed`` — ``results/bench/h100_full_frame.json`` (``scripts/bench.py`` on an H100);
* ``training`` — the summaries of the GPU training runs (``scripts/train.py``) in ``TRAINING_RUNS``: the training
  success rate over the last fifth of each run's episodes;
* ``sweeps`` — the learner sweeps of ``SWEEPS`` (``tools/device/run.sh sweep``, tabled by
  ``scripts/analysis/sweep_table.py``): each run's env steps, training SR and evaluated SR;
* ``ceiling`` — ``results/sim/scripted_grasp.json`` and the place's and assembly's ``scripted_TASK_25hz.json``
  (``scripts/scripted_grasp.py``);
* ``occlusion`` — ``results/sim/occlusion.json`` (``scripts/occlusion.py``): the realised occlusion by decile of the
  drawn ratio.

    python scripts/analysis/readme_tables.py [--readme README.md] [--check]
"""

import json
import os
import re
import sys

from sweep_table import reward_arm  # beside this script (the script's folder is first on sys.path)

from arm_warp.cli import ArgumentParser, fail, write_text
from arm_warp.rl.study import late_success_rate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SPEED = "results/bench/h100_full_frame.json"
TRAINING_RUNS = (
    ("results/gpu/h200_oracle_fixed/oracle_summary.json", "privileged actor (diagnostic: reads the true pose)"),
    ("results/gpu/h100_dpg_ddpg_s42/dpg_ddpg_summary.json", "DPG-DDPG (the full method)"),
    ("results/gpu/h200_base_s42/base_summary.json", "DPG-DDPG (the full method)"),
)
"""The GPU training runs the README shows, with what each is; all ran after the fingers of every world moved
(``results/gpu/README.md`` has the earlier runs)."""
SWEEPS = (
    "results/sweeps/grasp_finetune_25hz/sweep.json",
    "results/sweeps/grasp_priv_25hz/sweep.json",
    "results/sweeps/grasp_aligned_resumed/sweep.json",
    "results/sweeps/grasp_flat_25hz/sweep.json",
)
"""The learner sweeps the README shows (each the rows of ``sweep_table.py``): those of the current recipe (25 Hz,
one scripted episode a world, one small exploration std); ``results/sweeps/`` holds the earlier ones."""
CEILING = "results/sim/scripted_grasp.json"
TRANSFER_CEILINGS = ("results/sim/scripted_place_25hz.json", "results/sim/scripted_assembly_25hz.json")
OCCLUSION = "results/sim/occlusion.json"
DOCUMENTS = {"README.md": ("speed", "training", "sweeps", "ceiling"), "docs/fidelity.md": ("occlusion", "ceiling")}
"""The tables of each document, by the path from the repository's root."""


def _load(path: str) -> dict:
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        return json.load(f)


def _commit(report: dict) -> str:
    """The commit a result file names, short; ``+dirty`` where the tree had uncommitted changes then."""
    commit = report["git_commit"]
    return commit[:7] + ("+dirty" if commit.endswith("+dirty") else "")


def speed_table() -> str:
    report = _load(SPEED)
    lines = [
        f"One {report['device_name']}, grasp, every sensor at its rate ([{SPEED}]({SPEED}), commit "
        f"`{_commit(report)}`); env steps/s are worlds × control steps (50 Hz) per second.",
        "",
        "| worlds | (a) physics alone | (b) env step | (b′) with the 640×480 frame for | (b′) env step "
        "| (c) with the policy | (d) training | (d) updates/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(report["results"], key=lambda r: r["num_envs"]):
        frame = f"{r['full_frame_worlds']} worlds" if "full_frame_worlds" in r else "—"
        lines.append(
            f"| {r['num_envs']} | {r['a_env_steps_per_s']:,.0f} | {r['b_env_steps_per_s']:,.0f} | {frame} | "
            f"{r.get('b_full_frame_env_steps_per_s', 0):,.0f} | {r['c_env_steps_per_s']:,.0f} | "
            f"{r['d_train_env_steps_per_s']:,.0f} | {r['d_updates_per_s']} |"
        )
    return "\n".join(lines)


def training_table() -> str:
    lines = [
        "The grasp task; SR is the share of successful training episodes (with exploration noise), not an evaluation.",
        "",
        "| run | card | commit | worlds | batch × updates an iteration | iterations | env steps | training s "
        "| successes / episodes | SR, last fifth |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for path, what in TRAINING_RUNS:
        s = _load(path)
        curve = s["curve"]
        wins, episodes = late_success_rate(curve)
        folder = os.path.dirname(path)
        lines.append(
            f"| [{what}]({folder}) | {s['device_name'].replace('NVIDIA ', '')} | `{_commit(s)}` | {s['num_envs']} | "
            f"{s['batch_size']} × {s['updates_per_iteration']} | {s['last_iteration'] + 1} | "
            f"{curve[-1]['env_steps'] / 1e6:.2f} M | {s['train_wall_s']:.0f} | "
            f"{curve[-1]['successes']:,} / {curve[-1]['episodes']:,} | {wins / max(episodes, 1):.2f} |"
        )
    return "\n".join(lines)


def _target(row: dict, key: str) -> str:
    """ ", the target policy's SR" where the sweep evaluated it, else nothing."""
    return f", {row[key]:.3f}" if row.get(key) is not None else ""


def sweeps_table() -> str:
    lines = [
        "Learner sweeps on grasp, each sweep's runs trained together in one process, under the `paper` reward arm "
        "(eq. 3 as written), the `shaped` one (with the staged shaping) or the `aligned` one (shaped, and paid for "
        "the fingers' turn to the object's narrow side); SR is the deterministic evaluation under "
        "Table 3 (1024 episodes) of the last checkpoint and, where the sweep saved others, of the saved one that "
        "ended the most successful window of training episodes (best saved), each checkpoint's online policy and, "
        "where the sweep evaluated it, its target policy (the Polyak average the TD targets read); a resumed run's "
        "training s and env steps count all its segments; earlier sweeps are in "
        "[results/sweeps](results/sweeps).",
        "",
        "| sweep | run: options | reward arm | card | commit | worlds | training s | env steps "
        "| training SR, last fifth | SR: online, target | best saved: iteration, SR online, target |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for path in SWEEPS:
        sweep = _load(path)
        folder = os.path.dirname(path)
        for r in sweep["rows"]:
            if not r["trained"]:
                continue
            best = f"{r['best_iteration']}, {r['sr_best']:.3f}{_target(r, 'sr_best_target')}" if "sr_best" in r else "—"
            words = r["options"].split()
            if "--resume" in words:  # (a path on the GPU machine: the run's cell says where it went on from)
                at = words.index("--resume")
                words = words[:at] + words[at + 2 :]
            resumed = f" (resumed at {r['resumed_from_iteration']})" if r.get("resumed_from_iteration") else ""
            lines.append(
                f"| [{os.path.basename(folder)}]({folder}) | {r['run']}{resumed}: `{' '.join(words)}` "
                f"| {reward_arm(r['options'])} "
                f"| {r['device_name'].replace('NVIDIA ', '')} | `{_commit(sweep)}` | {sweep['num_envs']} "
                f"| {r['train_wall_s']:.0f} | {r['env_steps'] / 1e6:.2f} M | {r['train_sr_last_fifth']:.3f} "
                f"| {r['sr']:.3f}{_target(r, 'sr_target')} | {best} |"
            )
    return "\n".join(lines)


def ceiling_table() -> str:
    report = _load(CEILING)
    lines = [
        f"A scripted IK controller that reads the true pose ([{CEILING}]({CEILING}), {report['device_name']}, commit "
        f"`{_commit(report)}`): the grasp task's ceiling with this gripper and object set.",
        "",
        "| wrist | lifted / episodes | lifted / the draws a top-down grasp can hold "
        "| target in the camera's view along the approach |",
        "|---|---|---|---|",
    ]
    names = {"aligned": "turned across the object's narrowest width", "home": "at its home yaw"}
    for mode, m in report["modes"].items():
        seen = f"{m['approach_in_view_share']:.1%}" if "approach_in_view_share" in m else "—"
        feasible = f"{m['feasible_successes']} / {m['feasible_episodes']}" if "feasible_episodes" in m else "—"
        lines.append(f"| {names.get(mode, mode)} | {m['successes']} / {m['episodes']} | {feasible} | {seen} |")
    reports = [(path, _load(path)) for path in TRANSFER_CEILINGS]
    links = ", ".join(f"[{os.path.basename(path)}]({path}) (commit `{_commit(r)}`)" for path, r in reports)
    lines += [
        "",
        f"The same controller carried on to the container or the slot (`ScriptedTransfer`, the wrist turned across "
        f"the narrowest width; {links}, {reports[0][1]['device_name']}, "
        f"{1.0 / reports[0][1]['control_dt']:g} Hz): the ceiling of place and assembly.",
        "",
        "| task | succeeded / episodes | by object |",
        "|---|---|---|",
    ]
    for _, r in reports:
        m = r["modes"]["aligned"]
        kinds: dict[str, list[int]] = {}
        for v in m["variants"].values():
            counts = kinds.setdefault(_object_kind(r["task"], v["name"]), [0, 0])
            counts[0] += v["successes"]
            counts[1] += v["episodes"]
        by = ", ".join(f"{k} {n} / {e}" for k, (n, e) in kinds.items())
        lines.append(f"| {r['task']} | {m['successes']} / {m['episodes']} | {by} |")
    return "\n".join(lines)


def _object_kind(task: str, name: str) -> str:
    """A variant's name as the ceiling table groups it: the peg's shape, else the object's kind (cube, cylinder…)."""
    if task == "assembly":
        return name.replace("peg_", "") + " pegs"
    kind = name.split("_")[0]
    return {"polyhedron": "polyhedra"}.get(kind, kind + "s")


def occlusion_table() -> str:
    report = _load(OCCLUSION)
    lines = [
        f"{report['episodes']} episodes of {report['task']} ([{OCCLUSION}]({OCCLUSION}), {report['device_name']}, "
        f"commit `{_commit(report)}`); the target in the camera's view in {report['in_view_share']:.1%} of the "
        "approach's steps.",
        "",
        "| drawn ratio | episodes | mean drawn | mean realised | largest gap of one episode |",
        "|---|---|---|---|---|",
    ]
    for r in report["deciles"]:
        lines.append(
            f"| {r['decile']} | {r['episodes']} | {r['drawn_mean']:.3f} | {r['realised_mean']:.3f} "
            f"| {r['largest_gap']:.3f} |"
        )
    return "\n".join(lines)


TABLES = {
    "speed": speed_table,
    "training": training_table,
    "sweeps": sweeps_table,
    "ceiling": ceiling_table,
    "occlusion": occlusion_table,
}


def render(text: str, names=tuple(TABLES), *, folder: str = "") -> str:
    """``text`` with the tables ``names`` between their markers made afresh; for a document in ``folder`` (relative to
    the repository's root) the tables' links to result files lead there from it."""
    up = "../" * len([p for p in folder.split("/") if p])
    for name in names:
        pattern = re.compile(rf"(<!-- table:{name} -->\n).*?(<!-- /table:{name} -->)", re.DOTALL)
        if not pattern.search(text):
            raise ValueError(f"no <!-- table:{name} --> … <!-- /table:{name} --> block")
        table = TABLES[name]().replace("](results/", f"]({up}results/")
        text = pattern.sub(lambda m, table=table: m.group(1) + table + "\n" + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="readme_tables.py", description=__doc__.splitlines()[0])
    parser.add_argument("--readme", default=os.path.join(ROOT, "README.md"), help="the README to write or check")
    parser.add_argument("--check", action="store_true", help="exit 1 if a document's tables are not current")
    args = parser.parse_args(argv)
    paths = {os.path.join(ROOT, doc): (names, os.path.dirname(doc)) for doc, names in DOCUMENTS.items()}
    paths[args.readme] = paths.pop(os.path.join(ROOT, "README.md"))
    for path, (names, folder) in paths.items():
        with open(path, encoding="utf-8") as f:
            text = f.read()
        try:
            fresh = render(text, names, folder=folder)
        except ValueError as exc:
            fail(parser.prog, f"{path}: {exc}")
        if args.check:
            if fresh != text:
                fail(parser.prog, f"{path}'s tables are not what the result files give; run {parser.prog}")
        else:
            write_text(path, fresh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
