"""How many of the grasp task's objects a scripted controller can lift: the ceiling of the task's success rate.

Why: no learnt policy has yet lifted an object, so the question is how much of the task can be done at all with this
gripper, reflex and object set. The controller is the one of ``tests/test_env.py``'s scripted grasp, batched over
worlds: UR's DH model and a least-squares IK give joint goals along straight TCP waypoints (15 cm above the object's
centre of mass, down to it — the TCP no lower than 22 mm, to keep the pads off the bench — still while the reflex
closes the gripper, then up by 0.3 m), tracked by a joint PD whose torques are the action. It knows the true pose, so
it is perception-free: what it fails is the physics and geometry of the grasp. Two ways of turning the wrist:

* ``aligned`` — the fingers close along the object's yaw, folded into ±45° (across two faces of a box);
* ``home`` — the wrist keeps its home yaw: what a policy gets that never learns to turn it.

Each episode (4 s, 200 steps; the controller's waypoints take 195) counts as a success when the env's own success
flag (held and lifted 0.2 m) is set at step 195. Sensors off (the controller reads none). Per object variant: episodes
and successes; the table is written to ``scripted_grasp.md`` and the counts to ``scripted_grasp.json`` next to this.

    python results/sim/scripted_grasp.py --worlds 50 --rounds 2     # from the repository root (CPU, minutes)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import warp as wp
from scipy.spatial.transform import Rotation

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tests"))
from test_env import TCP_OFFSET, _ik, _tool_pose  # noqa: E402  (the test's controller, not a copy of it)

from arm_warp import cli  # noqa: E402
from arm_warp.sim import tasks  # noqa: E402
from arm_warp.sim.config import EnvConfig, SensorConfig  # noqa: E402
from arm_warp.sim.env import ArmEnv  # noqa: E402

KP = np.array([400.0, 400.0, 400.0, 60.0, 60.0, 60.0])
KD = np.array([60.0, 60.0, 60.0, 6.0, 6.0, 6.0])
SEGMENTS = ((0.15, 50), (0.0, 40), (0.0, 25), (0.3, 80))
"""Waypoints as (height above the grasp point [m], control steps)."""
JUDGE_STEP = sum(n for _, n in SEGMENTS)
EPISODE_S = 4.0


def _tcp(q: np.ndarray) -> np.ndarray:
    t = _tool_pose(q)
    return t[:3, 3] + TCP_OFFSET * t[:3, 2]


def run(worlds: int, rounds: int, mode: str, seed: int) -> dict:
    config = EnvConfig(task="grasp", seed=seed, episode_length_s=EPISODE_S, sensors=SensorConfig(enabled=False))
    env = ArmEnv(config, worlds, device="cpu")
    limits = env.scene.arm_torque_limit.numpy()
    body_com = env.model.body_com.numpy()
    target_body = env.scene.target_body.numpy()
    kinds = env.scene.variant_kind
    home = _tool_pose(np.array(tasks.HOME_Q))
    home_yaw = math.atan2(home[1, 0], home[0, 0])  # the direction the fingers close along (the tool's x axis)
    episodes: dict[int, list[int]] = {}
    for _ in range(rounds):
        assert (env.episode_step.numpy() == 0).all(), "rounds start together"
        variant = env.disturbances.variant.numpy().copy()
        pose = env.privileged.numpy().copy()
        com = pose[:, :3] + Rotation.from_quat(pose[:, 3:7]).apply(body_com[target_body])
        grasp = np.stack([com[:, 0], com[:, 1], np.maximum(com[:, 2], 0.022)], axis=1)
        if mode == "aligned":
            yaw = Rotation.from_quat(pose[:, 3:7]).as_euler("xyz")[:, 2]
            yaw = (yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
        else:
            yaw = np.full(worlds, home_yaw)
        q_goal = env.proprio.numpy()[:, :6].astype(float)
        spawn = env.spawn_height.numpy().copy()
        lift = np.zeros(worlds)
        closest = np.full(worlds, np.inf)
        for height, count in SEGMENTS:
            begin = np.stack([_tcp(q) for q in q_goal])
            target = grasp + np.array([0.0, 0.0, height])
            for k in range(count):
                waypoint = begin + (target - begin) * min(1.0, (k + 1) / (0.8 * count))
                q_goal = np.stack([_ik(waypoint[w], yaw[w], q_goal[w]) for w in range(worlds)])
                obs = env.proprio.numpy()
                tau = KP * (q_goal - obs[:, :6]) - KD * obs[:, 6:12]
                action = np.full((worlds, env.action_dim), 1.0 / 3.0, dtype=np.float32)
                action[:, :6] = np.clip(tau / limits, -1.0, 1.0)
                env.step(wp.array(action, dtype=float, device=env.device))
                lift = np.maximum(lift, env.privileged.numpy()[:, 2] - spawn)
                closest = np.minimum(closest, np.linalg.norm(env.proprio.numpy()[:, 12:15] - com, axis=1))
        success = env.success.numpy().copy()
        for w in range(worlds):
            episodes.setdefault(int(variant[w]), []).append((int(success[w]), float(lift[w]), float(closest[w])))
        idle = np.zeros((worlds, env.action_dim), dtype=np.float32)
        idle[:, 6:9] = 1.0 / 3.0
        while (env.episode_step.numpy() != 0).any():  # to the time limit: every world resets with a new draw
            env.step(wp.array(idle, dtype=float, device=env.device))
    variants = {
        str(v): {"kind": int(kinds[v]), "name": env.scene.variant_names[v], "episodes": len(s),
                 "successes": sum(e[0] for e in s), "max_lift_m": [round(e[1], 3) for e in s],
                 "closest_tcp_m": [round(e[2], 3) for e in s]}
        for v, s in sorted(episodes.items())
    }  # fmt: skip
    return {
        "variants": variants,
        "episodes": sum(len(s) for s in episodes.values()),
        "successes": sum(e[0] for s in episodes.values() for e in s),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--worlds", type=int, default=50)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modes", nargs="+", default=["aligned", "home"], choices=["aligned", "home"])
    args = p.parse_args()
    wp.config.quiet = True
    out = {"command": " ".join(sys.argv), "git_commit": cli.git_commit(), "device": "cpu", "modes": {}}
    for mode in args.modes:
        t0 = time.time()
        out["modes"][mode] = run(args.worlds, args.rounds, mode, args.seed)
        out["modes"][mode]["wall_s"] = round(time.time() - t0, 1)
        m = out["modes"][mode]
        print(f"{mode}: {m['successes']}/{m['episodes']} in {m['wall_s']} s", flush=True)
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "scripted_grasp.json"), "w") as f:
        json.dump(out, f, indent=1)
    lines = [
        "# Scripted grasp: what a perception-free controller lifts (`results/sim/scripted_grasp.py`)", "",
        f"`{out['command']}` at `{out['git_commit']}`, CPU. Success: the env's own flag (held, lifted 0.2 m) at step "
        f"{JUDGE_STEP} of a {EPISODE_S:g} s episode.", "",
        "| variant | kind | " + " | ".join(f"{m}: successes / episodes" for m in out["modes"]) + " |",
        "|---|---|" + "---|" * len(out["modes"]),
    ]  # fmt: skip
    variants = sorted({v for m in out["modes"].values() for v in m["variants"]}, key=int)
    for v in variants:
        cells, name, kind = [], v, ""
        for m in out["modes"].values():
            r = m["variants"].get(v)
            if r is not None:
                name, kind = r["name"], r["kind"]
            cells.append(f"{r['successes']} / {r['episodes']}" if r else "–")
        lines.append(f"| {name} | {kind} | " + " | ".join(cells) + " |")
    total = [f"**{m['successes']} / {m['episodes']}** ({m['successes'] / max(m['episodes'], 1):.0%})"
             for m in out["modes"].values()]  # fmt: skip
    lines.append("| all | | " + " | ".join(total) + " |")
    with open(os.path.join(here, "scripted_grasp.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
