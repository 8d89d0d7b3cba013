"""What c_force reads along the scripted grasp with a clean F/T sensor: which phase of the grasp lowers it.

Runs ``arm_warp.sim.scripted.ScriptedGrasp`` in ``--worlds`` worlds of the grasp task for one episode, sensors on, the
F/T sensor at its nominal noise and every world's force drift set to zero after the reset, so that c_force
(``arm_warp.sensors.quality``: the noise of what the tool's own load does not explain, times the tared drift) reads
nothing but the scene. Each control step is put in a phase: ``approach`` (to above the object), ``descent`` (down to
the grasp point, the gripper open), ``closing`` (from the world's close command on, ``--closing-s`` long), ``held``
(the rest of the hold at the grasp point) and ``lift``. Writes, per phase, the steps and c_force's median, 10th
percentile and share of world-steps below 0.5 over the worlds, and per world whether it lifted its object and its
median c_force over the lift, to ``--out``'s JSON and a Markdown table beside it, with the command, the commit and the
device.

    python scripts/analysis/force_confidence.py [--worlds N] [--seed S] [--control-dt DT] [--closing-s T]
                                                [--device D] [--out FILE.json]
"""

import os
import sys

from arm_warp.cli import (
    ArgumentParser,
    fail,
    positive_float,
    positive_int,
    provenance,
    quiet_warp,
    warp_device,
    write_result,
)

PHASES = ("approach", "descent", "closing", "held", "lift")


def run(worlds: int, seed: int, control_dt: float, closing_s: float, device: str) -> dict:
    """c_force of every world and control step of one scripted grasp, by phase (see the module docstring)."""
    import numpy as np
    import warp as wp

    from arm_warp.sensors import force_torque
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv
    from arm_warp.sim.scripted import SEGMENTS, ScriptedGrasp

    env = ArmEnv(EnvConfig(task="grasp", seed=seed, control_dt=control_dt, episode_length_s=5.0), worlds, device=device)
    env.sensing.force_torque.noise = wp.vec2(force_torque.FORCE_NOISE, force_torque.TORQUE_NOISE)
    env.reset()
    env.disturbances.force_drift.zero_()
    controller = ScriptedGrasp(env)
    closing_steps = max(1, round(closing_s / control_dt))
    closed_at = np.full(worlds, -1)
    c_force, phase = [], []
    while not controller.finished:
        env.step(controller.act())
        step = controller.step_count
        closed_at = np.where((closed_at < 0) & controller.closing, step, closed_at)
        if controller.segment == 0:
            names = np.full(worlds, "approach", dtype=object)
        elif controller.segment == len(SEGMENTS) - 1:
            names = np.full(worlds, "lift", dtype=object)
        else:  # down to the grasp point and the still hold there
            since = step - closed_at
            names = np.where(closed_at < 0, "descent", np.where(since < closing_steps, "closing", "held"))
        c_force.append(env.confidence.numpy()[:, 1].copy())
        phase.append(names)
    c_force, phase = np.array(c_force), np.array(phase)
    success = env.success.numpy().astype(bool)
    phases = {}
    for name in PHASES:
        values = c_force[phase == name]
        phases[name] = {
            "world_steps": int(values.size),
            "median": round(float(np.median(values)), 3) if values.size else None,
            "p10": round(float(np.percentile(values, 10)), 3) if values.size else None,
            "below_half": round(float(np.mean(values < 0.5)), 3) if values.size else None,
        }
    lift = [round(float(np.median(c_force[phase[:, w] == "lift", w])), 3) for w in range(worlds)]
    return {
        "worlds": worlds,
        "control_dt": control_dt,
        "closing_steps": closing_steps,
        "successes": int(success.sum()),
        "phases": phases,
        "per_world": [{"lifted": bool(success[w]), "lift_median": lift[w]} for w in range(worlds)],
    }


def markdown(out: dict) -> str:
    lines = [
        "# c_force along the scripted grasp, clean F/T sensor (no drift, nominal noise)",
        "",
        f"{out['worlds']} worlds, one episode at {1 / out['control_dt']:.0f} Hz, seed {out['seed']}; "
        f"{out['successes']} lifted; closing = the {out['closing_steps']} control steps from each world's close "
        f"command on; commit `{out['git_commit'][:7]}`, {out['device']}.",
        "",
        "| phase | world-steps | c_force median | 10th percentile | share below 0.5 |",
        "|---|---|---|---|---|",
    ]
    for name, p in out["phases"].items():
        if p["world_steps"]:
            lines.append(
                f"| {name} | {p['world_steps']} | {p['median']:.3f} | {p['p10']:.3f} | {p['below_half']:.3f} |"
            )
    lines += ["", "Per world over the lift: " + ", ".join(
        f"{'lifted' if w['lifted'] else 'not lifted'} {w['lift_median']:.2f}" for w in out["per_world"]
    ) + "."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="force_confidence.py", description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=positive_int, default=16)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--control-dt", type=positive_float, default=0.04, help="policy step [s] (default 0.04)")
    parser.add_argument("--closing-s", type=positive_float, default=0.64, help="length of the closing phase [s]")
    parser.add_argument("--device", type=warp_device, default="cpu")
    parser.add_argument("--out", default=os.path.join("results", "sim", "force_confidence.json"))
    quiet_warp()
    args = parser.parse_args(argv)
    from arm_warp.sim.config import EnvConfig

    try:
        EnvConfig(control_dt=args.control_dt).validate()
    except ValueError as error:
        fail(parser.prog, str(error), 2)
    if not os.path.isdir(os.path.dirname(os.path.abspath(args.out))):
        fail(parser.prog, f"--out: the folder of {args.out} does not exist", 2)
    out = {**provenance(args.device), "seed": args.seed}
    out |= run(args.worlds, args.seed, args.control_dt, args.closing_s, args.device)
    write_result(args.out, out, markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
