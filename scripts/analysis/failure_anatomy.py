"""Where a grasp policy fails under Table 3, and whether the scripted grasp, which reads the true pose, fails there too.

In ``--worlds`` worlds of the checkpoint's env under Table 3 (the same draws for each behaviour: one env seed), one
episode each of every behaviour of ``--behaviours``: ``target`` (the checkpoint's target policy, deterministic),
``online`` (its online policy), ``scripted`` (``arm_warp.sim.scripted``: the demonstrations' controller, planned
from the true object pose, equal gains, the fingers closing across the object's narrowest width) and ``home`` (the
same controller with the wrist kept at its home yaw: what a policy gets that never turns it). For each episode: its
draws (the object and what yaw holds it, its material, mass, friction and pose; light, occlusion, texture, visual
noise, force drift), its success (the env's flag) and where a failure stopped:

* ``never near``: the TCP never came within 5 cm (the hold radius) of the object's centre of mass;
* ``near, never shut``: it did, but the gripper was never commanded shut there;
* ``shut, not lifted``: shut there, the object never rose 2 cm;
* ``lifted, dropped``: the object's frame rose 2 cm or more and its centre was not within 5 cm of the TCP at the end;
* ``lifted, still held``: it rose and stayed in hand, short of 0.2 m at the time limit.

Tables the success rate of each behaviour by each draw (the categorical ones by value, the continuous ones by thirds
of their draws, light by lux and occlusion by Table 3's ranges); world by world, where the policies fail that the
script does not; and, when the gripper was first commanded shut near the object, the grasp's centring (the TCP's
horizontal distance from the object's centre of mass) and its yaw: the object's width across the fingers there (its
extent along the TCP's closing axis, at its pose of that step), how far the closing axis is turned from the nearest
of the object's narrowest directions, and the share of the closes whose width exceeds what the fingers can hold
(``target_geometry.HOLD_WIDTH``), each by what yaw holds the object and by object. Writes ``--out`` (JSON) and a
Markdown table beside it.

    python scripts/analysis/failure_anatomy.py --checkpoint CKPT [--worlds N] [--behaviours target scripted] [--out F]
"""

from __future__ import annotations

import collections
import itertools
import os
import sys
import time

from reward_ledger import grasp_parser, grasp_run, load_policy, parse  # beside this script (first on sys.path)

from arm_warp.cli import fail, provenance, write_result

BEHAVIOURS = ("target", "online", "scripted", "home")
SCRIPTED = {"scripted": "aligned", "home": "home"}
"""The scripted behaviours and their ``ScriptedGrasp`` mode."""
NEAR_M = 0.05
"""The hold radius of the grasp's success (``tasks.base.HOLD_RADIUS``): the TCP this close to the object's centre of
mass."""
LIFTED_M = 0.02
"""A rise of the object's frame [m] that counts as lifted off the bench."""
PHASES = ("success", "never near", "near, never shut", "shut, not lifted", "lifted, dropped", "lifted, still held")
LUX_EDGES = (0.0, 500.0, 2000.0, 5000.0, 10000.0)
OCCLUSION_EDGES = (0.0, 0.1, 0.3, 0.5, 0.7)
CONTINUOUS = ("mass_scale", "friction", "visual_noise", "force_drift_n", "light_elevation", "object_x", "object_y")
"""Draws binned by thirds of their values over the worlds."""
NARROW_SIDES = {0: "any yaw holds", 2: "one narrow direction", 4: "square footprint"}
"""The ``narrow_side`` draw: the object's fold (``target_geometry.narrow_sides``), what yaw of the fingers holds it:
any (within ``HOLD_WIDTH`` every way), one direction (and its opposite), or four 90° apart."""
AT_SHUT = {
    "offset_at_shut_mm": "the TCP's horizontal distance from the object's centre of mass [mm]",
    "turn_at_shut_deg": "the closing axis's turn from the nearest of the object's narrowest directions [deg]",
    "width_at_shut_mm": "the object's width across the fingers [mm]",
}
"""The figures of the first close near the object, tabled as medians by object."""


def draws(env) -> dict:
    """The per-world draws of the episodes that ``env.reset()`` just began (numpy, one entry a world)."""
    import numpy as np

    from arm_warp.sensors.camera import TEXTURES
    from arm_warp.sim.randomization import MATERIAL_NAMES

    d = env.disturbances
    pose = d.object_pose.numpy()
    names = env.scene.variant_names
    _, fold = env.task.narrow_sides()
    return {
        "object": np.array([names[i] for i in d.variant.numpy()]),
        "narrow_side": np.array([NARROW_SIDES[k] for k in fold[d.variant.numpy()]]),
        "material": np.array([MATERIAL_NAMES[i] for i in d.material.numpy()]),
        "texture": np.array([TEXTURES[i] for i in d.texture.numpy()]),
        "lux": d.lux.numpy().copy(),
        "occlusion": d.occlusion_ratio.numpy().copy(),
        "mass_scale": d.mass_scale.numpy().copy(),
        "friction": d.friction.numpy().copy(),
        "visual_noise": d.visual_noise.numpy().copy(),
        "force_drift_n": np.linalg.norm(d.force_drift.numpy(), axis=1),
        "light_elevation": d.light_elevation.numpy().copy(),
        "object_x": pose[:, 0].copy(),
        "object_y": pose[:, 1].copy(),
    }


def rotate(q, v):
    """Vectors ``v`` (…, 3) rotated by unit quaternions ``q`` (…, 4; x, y, z, w)."""
    import torch

    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * torch.linalg.cross(u, v)
    return v + w * t + torch.linalg.cross(u, t)


def grasp_yaw(points, pose, tcp_quat) -> dict:
    """Where the fingers close across an object: its width along the TCP's closing axis (the tool's x axis, as
    ``scripted.solve_ik`` turns it) [m], its narrowest width [m], and the closing axis's turn from the nearest of the
    directions within ``target_geometry.WIDTH_TOLERANCE`` of the narrowest [deg], for objects of collider ``points``
    (k, P, 3) in their body frames at world ``pose`` (k, 7; position, quaternion x, y, z, w) and TCPs at ``tcp_quat``
    (k, 4)."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from arm_warp.sim.scripted import turn
    from arm_warp.sim.target_geometry import CLOSING_ANGLES, WIDTH_TOLERANCE, closing_widths

    pose, tcp_quat = np.asarray(pose, dtype=float), np.asarray(tcp_quat, dtype=float)
    world = np.einsum("kij,kpj->kpi", Rotation.from_quat(pose[:, 3:7]).as_matrix(), points) + pose[:, None, :3]
    width, _ = closing_widths(world)  # (k, len(CLOSING_ANGLES))
    axis = Rotation.from_quat(tcp_quat).apply([1.0, 0.0, 0.0])
    yaw = np.arctan2(axis[:, 1], axis[:, 0]) % np.pi
    step = CLOSING_ANGLES[1] - CLOSING_ANGLES[0]
    across = width[np.arange(len(width)), np.rint(yaw / step).astype(int) % len(CLOSING_ANGLES)]
    narrowest = width.min(axis=1)
    turned = np.abs(turn(CLOSING_ANGLES[None], yaw[:, None]))
    narrow = width <= narrowest[:, None] + WIDTH_TOLERANCE
    return {
        "width_m": across,
        "narrowest_m": narrowest,
        "turn_deg": np.degrees(np.where(narrow, turned, np.inf).min(axis=1)),
    }


def run_episode(vec_env, act) -> dict:
    """One episode of every world from a reset of all under ``act`` (observations → actions): the draws, each world's
    success, its phase (``PHASES``), closest TCP distance, highest rise, the step of its first success, and at the
    first close near the object the TCP's offset from its centre and ``grasp_yaw``'s figures (NaN where none)."""
    import numpy as np
    import torch

    from arm_warp.sim.observations import PROPRIO
    from arm_warp.sim.target_geometry import variant_points

    env, n = vec_env.env, vec_env.num_envs
    env.reset()
    drawn = draws(env)
    shapes = variant_points(*env.task.target_stage, env.scene.variant_names)[env.disturbances.variant.numpy()]
    at_shut = {k: np.full(n, np.nan) for k in ("width_m", "narrowest_m", "turn_deg")}
    obs = vec_env.get_observations()
    start_z = obs["privileged"][:, 2].clone()
    # the object's centre of mass in its body frame: the grasp's hold radius counts from it
    com = torch.as_tensor(env.model.body_com.numpy()[env.scene.target_body.numpy()])
    closest = torch.full((n,), float("inf"))
    highest = torch.zeros(n)
    shut_near = torch.zeros(n, dtype=torch.bool)
    offset_at_shut = torch.full((n,), float("nan"))  # the TCP's horizontal distance from the centre when first shut
    first = torch.zeros(n, dtype=torch.long)
    end_near = torch.zeros(n, dtype=torch.bool)
    running = torch.ones(n, dtype=torch.bool)
    with torch.no_grad():
        for t in range(env.max_episode_steps):
            target = obs["privileged"].cpu()
            centre = target[:, :3] + rotate(target[:, 3:7], com)
            gap = centre - obs["proprio"][:, PROPRIO["tcp_pos"]].cpu()
            near = gap.norm(dim=-1)
            rise = (obs["privileged"][:, 2] - start_z).cpu()
            closest = torch.where(running, torch.minimum(closest, near), closest)
            highest = torch.where(running, torch.maximum(highest, rise), highest)
            end_near = torch.where(running, near < NEAR_M, end_near)
            actions = act(obs)
            shut_now = running & (near < NEAR_M) & (obs["gripper"][:, 1].cpu() > 0.5)
            first_shut = shut_now & ~shut_near
            offset_at_shut = torch.where(first_shut, gap[:, :2].norm(dim=-1), offset_at_shut)
            if bool(first_shut.any()):
                k = first_shut.nonzero().squeeze(1).numpy()
                tcp_quat = obs["proprio"][:, PROPRIO["tcp_quat"]].cpu().numpy()[k]
                for key, value in grasp_yaw(shapes[k], target.numpy()[k], tcp_quat).items():
                    at_shut[key][k] = value
            shut_near |= shut_now
            obs, _, dones, extras = vec_env.step(actions)
            succeeded = extras["success"].cpu().bool() & running
            first = torch.where(succeeded & (first == 0), torch.tensor(t + 1), first)
            running &= ~dones.cpu().bool()
            if not bool(running.any()):
                break
    success = (first > 0).numpy()
    phase = np.select(
        [
            success,
            closest.numpy() >= NEAR_M,
            ~shut_near.numpy(),
            highest.numpy() < LIFTED_M,
            ~end_near.numpy(),
        ],
        PHASES[:5],
        PHASES[5],
    )
    return {
        "draws": drawn,
        "success": success,
        "phase": phase,
        "closest_m": closest.numpy(),
        "highest_m": highest.numpy(),
        "first_success": first.numpy(),
        "offset_at_shut_mm": 1000.0 * offset_at_shut.numpy(),
        "width_at_shut_mm": 1000.0 * at_shut["width_m"],
        "narrowest_mm": 1000.0 * at_shut["narrowest_m"],
        "turn_at_shut_deg": at_shut["turn_deg"],
    }


def actor(vec_env, policy, scripted: str | None):
    """Observations → actions: ``policy``'s deterministic ones, or with ``scripted`` (a ``ScriptedGrasp`` mode) the
    scripted grasp's, planned at the first call (after the episode's reset). The policy's perception feeds the env's
    c_vision either way, as in training."""
    plan = None

    def act(obs):
        nonlocal plan
        actions, out = policy.act(obs)
        vec_env.vision_confidence_torch.copy_(out["c_vision"])
        if not scripted:
            return actions
        plan = plan or vec_env.scripted(scripted)
        return plan().clone()

    return act


def bins(name: str, values) -> tuple[list[str], object]:
    """The bin labels of draw ``name`` and each world's label."""
    import numpy as np

    if values.dtype.kind in "US":
        labels = sorted(set(values.tolist()))
        return labels, values
    edges = {"lux": LUX_EDGES, "occlusion": OCCLUSION_EDGES}.get(name)
    if edges is None:
        edges = tuple(np.quantile(values, [0.0, 1 / 3, 2 / 3, 1.0]))
    labels = [f"{lo:.3g}–{hi:.3g}" for lo, hi in itertools.pairwise(edges)]
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(labels) - 1)
    return labels, np.array(labels)[index]


def rate(flags) -> list:
    """[successes, episodes, rate]"""
    return [int(flags.sum()), int(flags.size), round(float(flags.mean()), 3) if flags.size else None]


def _median(values) -> float | None:
    """The median of the finite ``values`` (rounded to 0.1), None where there are none."""
    import numpy as np

    values = values[np.isfinite(values)]
    return round(float(np.median(values)), 1) if values.size else None


def _too_wide(width_mm) -> list:
    """[closes wider than the fingers hold, closes] of the finite widths ``width_mm``."""
    import numpy as np

    from arm_warp.sim.target_geometry import HOLD_WIDTH

    width_mm = width_mm[np.isfinite(width_mm)]
    return [int((width_mm > 1000.0 * HOLD_WIDTH).sum()), int(width_mm.size)]


def tabulate(episodes: dict[str, dict]) -> dict:
    """Each behaviour's phases, success by draw, and where the policies fail that the script does not."""

    names = list(episodes)
    drawn = episodes[names[0]]["draws"]
    out = {
        "phases": {b: {p: int((e["phase"] == p).sum()) for p in PHASES} for b, e in episodes.items()},
        "first_success_step": {
            b: round(float(e["first_success"][e["success"]].mean()), 1) if e["success"].any() else None
            for b, e in episodes.items()
        },
        "by_draw": {},
    }
    for name, values in drawn.items():
        labels, label_of = bins(name, values)
        out["by_draw"][name] = {
            label: {b: rate(e["success"][label_of == label]) for b, e in episodes.items()} for label in labels
        }
    sides = [label for label in NARROW_SIDES.values() if label in set(drawn["narrow_side"].tolist())]
    objects = ["all", *sides, *sorted(set(drawn["object"].tolist()))]
    of = {label: (drawn["object"] == label) | (drawn["narrow_side"] == label) | (label == "all") for label in objects}
    out["at_shut"] = {
        figure: {b: {label: _median(e[figure][of[label]]) for label in objects} for b, e in episodes.items()}
        for figure in AT_SHUT
        if all(figure in e for e in episodes.values())
    }
    if all("width_at_shut_mm" in e for e in episodes.values()):
        out["at_shut"]["too wide"] = {
            b: {label: _too_wide(e["width_at_shut_mm"][of[label]]) for label in objects} for b, e in episodes.items()
        }
    if "scripted" in episodes:
        script = episodes["scripted"]["success"]
        out["against_script"] = {}
        for b in names:
            if b == "scripted":
                continue
            won = episodes[b]["success"]
            lost_alone = ~won & script
            out["against_script"][b] = {
                "both": int((won & script).sum()),
                "policy only": int((won & ~script).sum()),
                "script only": int(lost_alone.sum()),
                "neither": int((~won & ~script).sum()),
                "phases where only the script succeeds": {
                    p: int((episodes[b]["phase"][lost_alone] == p).sum()) for p in PHASES[1:]
                },
                "objects where only the script succeeds": dict(
                    collections.Counter(drawn["object"][lost_alone].tolist()).most_common()
                ),
            }
    return out


def _cell(value) -> str:
    if value is None:
        return "—"
    return f"{value[0]}/{value[1]}" if isinstance(value, list) else str(value)


def markdown(out: dict) -> str:
    names = out["behaviours"]
    t = out["tables"]
    lines = [
        "# Where the grasp fails under Table 3",
        "",
        f"Checkpoint `{out['checkpoint']}` (variant {out['variant']}, reward arm {out['reward_arm']}), {out['worlds']} "
        f"worlds of its env under Table 3, one episode each of {out['episode_steps']} control steps, seed "
        f"{out['seed']}, the same draws for every behaviour ({', '.join(names)}); commit `{out['git_commit'][:7]}`, "
        f"{out['device']}, {out['wall_s']:.0f} s.",
        "",
        "| behaviour | " + " | ".join(PHASES) + " | first success step |",
        "|---" * (len(PHASES) + 2) + "|",
    ]
    for b in names:
        lines.append(
            f"| {b} | " + " | ".join(str(t["phases"][b][p]) for p in PHASES) + f" | {t['first_success_step'][b]} |"
        )
    for b, row in t.get("against_script", {}).items():
        lines += [
            "",
            f"World by world, {b} against the script: both succeed {row['both']}, {b} alone {row['policy only']}, "
            f"the script alone {row['script only']}, neither {row['neither']}. Where the script alone succeeds, "
            f"{b} stopped at: "
            + ", ".join(f"{p} {c}" for p, c in row["phases where only the script succeeds"].items() if c)
            + "; on the objects: "
            + ", ".join(f"{k} {v}" for k, v in row["objects where only the script succeeds"].items())
            + ".",
        ]
    for figure, table in t.get("at_shut", {}).items():
        shown = list(table)
        what = AT_SHUT.get(figure, "closes wider than the fingers hold / closes")
        lines += [
            "",
            f"When the gripper was first commanded shut within 5 cm of the object, {what}"
            + (" (median over the episodes that did)" if figure in AT_SHUT else "")
            + ":",
            "",
            "| object | " + " | ".join(shown) + " |",
            "|---|" + "---|" * len(shown),
        ]
        for label in table[shown[0]]:
            cells = (_cell(table[b][label]) for b in shown)
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Success by draw (successes / episodes, rate):", ""]
    lines += ["| draw | value | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for name, table in t["by_draw"].items():
        for label, row in table.items():
            cells = " | ".join(f"{s}/{e} ({r:.2f})" if e else "—" for s, e, r in (row[b] for b in names))
            lines.append(f"| {name} | {label} | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = grasp_parser("failure_anatomy.py", __doc__, worlds=256)
    parser.add_argument("--behaviours", nargs="+", choices=BEHAVIOURS, default=["target", "scripted"])
    args = parse(parser, argv)

    import numpy as np

    loaded, config, seed, make_env = grasp_run(parser.prog, args.checkpoint, args.worlds, args.seed)
    vec_env = make_env()
    policies = {b: load_policy(parser.prog, args.checkpoint, loaded, vec_env, b == "target") for b in BEHAVIOURS[:2]}
    start = time.perf_counter()
    episodes = {}
    for b in args.behaviours:
        env = vec_env if not episodes else make_env()
        act = actor(env, policies.get(b, policies["online"]), scripted=SCRIPTED.get(b))
        episodes[b] = run_episode(env, act)
        print(b, "successes", int(episodes[b]["success"].sum()), "of", args.worlds, flush=True)
    first = episodes[args.behaviours[0]]["draws"]
    for b, e in episodes.items():  # the same seed must have drawn the same episodes
        if not all(np.array_equal(first[k], e["draws"][k]) for k in first):
            fail(parser.prog, f"the {b} episodes met other draws than the {args.behaviours[0]} ones")
    out = {
        **provenance("cpu"),
        "checkpoint": os.path.basename(args.checkpoint),
        "variant": loaded["variant"],
        "reward_arm": config.reward.arm,
        "worlds": args.worlds,
        "episode_steps": vec_env.env.max_episode_steps,
        "seed": seed,
        "behaviours": list(episodes),
        "tables": tabulate(episodes),
        "wall_s": round(time.perf_counter() - start, 1),
    }
    write_result(args.out, out, markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
