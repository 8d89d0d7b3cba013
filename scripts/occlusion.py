"""Whether the occluder realises Table 3's drawn occlusion ratio: the realised occlusion by decile of the drawn one.

Runs ``arm_warp.sim.scripted.ScriptedGrasp``'s approach — from the start pose down to the grasp, until the gripper
closes — in ``--worlds`` worlds of ``--task`` for ``--rounds`` episodes each under Table 3's draws (sensors off: the
occlusion is measured by the env's own rays, ``arm_warp.sim.occluders``). Per episode: the drawn ratio, the mean
realised occlusion over the steps with the target in view, and the share of steps in view. Writes, per decile of the
drawn ratio, the episodes, their mean drawn and realised ratio and the largest gap of one episode to ``--out``'s JSON
and a Markdown table beside it, with the command, the commit and the device.

    python scripts/occlusion.py [--worlds N] [--rounds R] [--seed S] [--task grasp] [--device D] [--out FILE.json]
"""

import os
import sys
import time

from arm_warp.cli import ArgumentParser, positive_int, provenance, quiet_warp, warp_device, write_result


def approach(env):
    """Drawn ratio, mean realised occlusion over the steps with the target in view, and the in-view share of each
    world's episode, along a scripted approach from the env's current episode until the gripper closes."""
    import numpy as np

    from arm_warp.sim.scripted import CLOSE_SEGMENT, ScriptedGrasp, segment_steps

    drawn = env.disturbances.occlusion_ratio.numpy().copy()
    controller = ScriptedGrasp(env)
    occlusion, seen = [], []
    for _ in range(sum(segment_steps(env.config.control_dt)[:CLOSE_SEGMENT])):
        env.step(controller.act())
        visibility = env.observations()["visibility"].numpy()
        occlusion.append(visibility[:, 1].copy())
        seen.append(visibility[:, 0] > 0.0)
    occlusion, seen = np.array(occlusion), np.array(seen)
    realised = (occlusion * seen).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)
    return drawn, realised, seen.mean(axis=0)


def by_decile(drawn, realised) -> list[dict]:
    """Episodes, mean drawn and realised ratio, and the largest |realised − drawn| of one episode, per decile."""
    import numpy as np

    decile = np.minimum((np.asarray(drawn) * 10).astype(int), 9)
    rows = []
    for k in range(10):
        members = decile == k
        if members.any():
            rows.append(
                {
                    "decile": f"{10 * k}-{10 * (k + 1)}%",
                    "episodes": int(members.sum()),
                    "drawn_mean": float(drawn[members].mean()),
                    "realised_mean": float(realised[members].mean()),
                    "largest_gap": float(np.abs(realised[members] - drawn[members]).max()),
                }
            )
    return rows


def markdown(out: dict) -> str:
    lines = [
        "# Realised occlusion by decile of the drawn ratio, along a scripted approach",
        "",
        f"`{out['command']}` at `{out['git_commit']}` on {out['device_name']} ({out['wall_s']:.0f} s); "
        f"{out['episodes']} episodes; the target in view in {out['in_view_share']:.1%} of the approach's steps.",
        "",
        "| drawn ratio | episodes | mean drawn | mean realised | largest gap of one episode |",
        "|---|---|---|---|---|",
    ]
    for r in out["deciles"]:
        lines.append(
            f"| {r['decile']} | {r['episodes']} | {r['drawn_mean']:.3f} | {r['realised_mean']:.3f} "
            f"| {r['largest_gap']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="occlusion.py", description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=positive_int, default=256)
    parser.add_argument("--rounds", type=positive_int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task", default="grasp", choices=["grasp", "place", "assembly"])
    parser.add_argument("--device", type=warp_device, default="cpu")
    parser.add_argument("--out", default=os.path.join("results", "sim", "occlusion.json"))
    quiet_warp()
    args = parser.parse_args(argv)

    import numpy as np

    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv

    start = time.perf_counter()
    env = ArmEnv(
        EnvConfig(task=args.task, seed=args.seed, sensors=SensorConfig(enabled=False)), args.worlds, device=args.device
    )
    drawn, realised, in_view = [], [], []
    for _ in range(args.rounds):
        d, r, v = approach(env)
        drawn.append(d), realised.append(r), in_view.append(v)
        env.reset()  # every world at once, with new draws
    drawn, realised, in_view = np.concatenate(drawn), np.concatenate(realised), np.concatenate(in_view)
    out = {
        **provenance(args.device),
        "task": args.task,
        "episodes": int(drawn.size),
        "in_view_share": float(in_view.mean()),
        "realised_mean": float(realised.mean()),
        "drawn_mean": float(drawn.mean()),
        "deciles": by_decile(drawn, realised),
        "wall_s": time.perf_counter() - start,
    }
    write_result(args.out, out, markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
