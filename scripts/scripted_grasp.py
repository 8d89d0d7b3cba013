"""How many of a task's objects a scripted, perception-free controller lifts, places or inserts: the ceiling of its SR.

Runs the task's scripted controller (``arm_warp.sim.scripted``: ``ScriptedGrasp`` on grasp, ``ScriptedTransfer`` on
place and assembly) in ``--worlds`` worlds for ``--rounds`` episodes each (the plan's length and 0.1 s, sensors off:
the controller reads none), once per wrist ``--modes`` (``aligned``: the fingers across the object's narrowest width;
``home``: the wrist at its home yaw). An episode succeeds when the env's own success flag (grasp: held, lifted 0.2 m;
place: resting in the container, let go; assembly: 20 mm into its slot) is set at the end of the plan. Writes, per
object variant, episodes and successes to ``--out``'s JSON (default ``results/sim/scripted_TASK.json``) and a Markdown
table beside it, with the command, the commit and the device; the share of the draws whose object some top-down grasp
can hold (``arm_warp.sim.target_geometry.holdable``: it fits the stroke at some closing direction) and the share of
those that succeed; and the share of the approach's steps (from the start to the gripper's closing) in which the wrist
camera's rays reach the target (the env's ``visibility``). With ``--noise-std``, each mode runs again with the
learners' exploration noise of each std on its torques and gripper command: what their training episodes can do.

    python scripts/scripted_grasp.py [--task grasp|place|assembly] [--worlds N] [--rounds R] [--seed S]
                                     [--modes aligned home] [--device D] [--control-dt S] [--noise-std STD ...]
                                     [--out FILE.json]
"""

import os
import sys
import time

from arm_warp.cli import (
    ArgumentParser,
    positive_float,
    positive_int,
    provenance,
    quiet_warp,
    warp_device,
    write_result,
)

SUCCESS = {
    "grasp": "held, lifted 0.2 m",
    "place": "resting in the container's walls below its rim, the gripper open",
    "assembly": "the peg's bottom within 4 mm of its slot's axis and 20 mm into it",
}
"""What the env's success flag of each task means (``arm_warp.sim.tasks``)."""


def episode_seconds(task: str) -> float:
    """Episode length of ``task`` [s]: the plan's and a few steps to spare."""
    from arm_warp.sim.scripted import plan_seconds

    return round(plan_seconds(task) + 0.1, 3)


def run(
    worlds: int,
    rounds: int,
    mode: str,
    seed: int,
    device: str,
    noise_std: float,
    control_dt: float,
    task: str = "grasp",
) -> dict:
    """Successes, highest lift and closest TCP approach per object variant over ``rounds`` episodes of each world;
    with ``noise_std``, the learners' exploration noise of that stationary std added to the torques and the gripper
    command (``arm_warp.rl.models.ExplorationNoise``, an Ornstein–Uhlenbeck process, then clipped to [-1, 1])."""
    import numpy as np
    import warp as wp

    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv
    from arm_warp.sim.observations import PROPRIO
    from arm_warp.sim.scripted import CLOSE_SEGMENT, scripted, segment_steps
    from arm_warp.sim.target_geometry import holdable, variant_points

    config = EnvConfig(
        task=task,
        seed=seed,
        control_dt=control_dt,
        episode_length_s=episode_seconds(task),
        sensors=SensorConfig(enabled=False),
    )
    env = ArmEnv(config, worlds, device=device)
    feasible = holdable(variant_points(*env.task.target_stage, env.scene.variant_names))
    episodes: dict[int, list[tuple[int, float, float]]] = {}
    approach = sum(segment_steps(config.control_dt)[:CLOSE_SEGMENT])
    in_view = []
    noise = exploration_noise(worlds, env.action_dim, noise_std, seed) if noise_std > 0.0 else None
    for _ in range(rounds):
        variant = env.disturbances.variant.numpy().copy()
        spawn = env.spawn_height.numpy().copy()
        controller = scripted(env, mode=mode)
        lift, closest = np.zeros(worlds), np.full(worlds, np.inf)
        while not controller.finished:
            action = controller.act()
            if noise is not None:
                action = wp.array(noised(action.numpy(), noise), dtype=float, device=env.device)
            env.step(action)
            if controller.step_count <= approach:
                in_view.append(env.observations()["visibility"].numpy()[:, 0] > 0.0)
            lift = np.maximum(lift, env.privileged.numpy()[:, 2] - spawn)
            tcp = env.proprio.numpy()[:, PROPRIO["tcp_pos"]]
            closest = np.minimum(closest, np.linalg.norm(tcp - controller.com, axis=1))
        success = env.success.numpy().copy()
        for w in range(worlds):
            episodes.setdefault(int(variant[w]), []).append((int(success[w]), float(lift[w]), float(closest[w])))
        env.reset()  # every world at once, with new draws (an episode whose object fell off has reset on its own)
        if noise is not None:
            restart(noise)
    variants = {
        str(v): {
            "kind": int(env.scene.variant_kind[v]),
            "name": env.scene.variant_names[v],
            "holdable": bool(feasible[v]),
            "episodes": len(s),
            "successes": sum(e[0] for e in s),
            "max_lift_m": [round(e[1], 3) for e in s],
            "closest_tcp_m": [round(e[2], 3) for e in s],
        }
        for v, s in sorted(episodes.items())
    }
    held = [e[0] for v, s in episodes.items() if feasible[v] for e in s]
    count = sum(len(s) for s in episodes.values())
    return {
        "variants": variants,
        "episodes": count,
        "successes": sum(e[0] for s in episodes.values() for e in s),
        "feasible_episodes": len(held),
        "feasible_successes": sum(held),
        "feasible_share": round(len(held) / count, 4),
        "lifted_share_of_feasible": round(sum(held) / max(len(held), 1), 4),
        "approach_steps": approach,
        "approach_in_view_share": round(float(np.mean(in_view)), 4),
    }


def exploration_noise(worlds: int, action_dim: int, std: float, seed: int):
    """The learners' exploration noise (their Ornstein–Uhlenbeck rate) at one stationary std in every world."""
    import torch

    from arm_warp.rl.config import AlgorithmConfig
    from arm_warp.rl.models import ExplorationNoise

    generator = torch.Generator().manual_seed(seed)
    theta = AlgorithmConfig().noise_theta
    return ExplorationNoise(
        worlds, action_dim, std_min=std, std_max=std, theta=theta, device="cpu", generator=generator
    )


def restart(noise) -> None:
    """A new episode in every world: a fresh draw of the noise's stationary start."""
    import torch

    noise.reset(torch.ones(noise.state.shape[0], dtype=torch.bool))


def noised(action, noise):
    """The scripted action with the noise's next sample on the torques and the gripper command (as a learner's
    ``explore`` adds it), clipped to [-1, 1]; the gains as the controller set them."""
    import numpy as np

    from arm_warp.sim.actuation import GAINS, TORQUES

    out = action + noise.sample().numpy()
    out[:, TORQUES : TORQUES + GAINS] = action[:, TORQUES : TORQUES + GAINS]
    return np.clip(out, -1.0, 1.0).astype(np.float32)


def markdown(out: dict) -> str:
    """The per-variant table of successes / episodes, one column per mode."""
    modes = out["modes"]
    task = out.get("task", "grasp")
    lines = [
        f"# Scripted {task}: what a perception-free controller "
        + {"grasp": "lifts", "place": "places", "assembly": "inserts"}[task],
        "",
        f"`{out['command']}` at `{out['git_commit']}`, {out['device_name']}. Success: the env's own flag "
        f"({SUCCESS[task]}) at the end of the controller's plan in a {episode_seconds(task):g} s episode, the policy "
        f"step at {1.0 / out['control_dt']:g} Hz.",
        "",
        "| variant | kind | a top-down grasp holds it | "
        + " | ".join(f"{m}: successes / episodes" for m in modes)
        + " |",
        "|---|---|---|" + "---|" * len(modes),
    ]
    for v in sorted({v for m in modes.values() for v in m["variants"]}, key=int):
        rows = [m["variants"].get(v) for m in modes.values()]
        named = next(r for r in rows if r is not None)
        cells = [f"{r['successes']} / {r['episodes']}" if r else "–" for r in rows]
        held = "yes" if named["holdable"] else "no"
        lines.append(f"| {named['name']} | {named['kind']} | {held} | " + " | ".join(cells) + " |")
    total = [
        f"**{m['successes']} / {m['episodes']}** ({m['successes'] / max(m['episodes'], 1):.0%})" for m in modes.values()
    ]
    lines.append("| all | | | " + " | ".join(total) + " |")
    feasible = [
        f"**{m['feasible_successes']} / {m['feasible_episodes']}** ({m['lifted_share_of_feasible']:.0%})"
        for m in modes.values()
    ]
    lines.append("| the draws a top-down grasp can hold | | | " + " | ".join(feasible) + " |")
    share = ", ".join(f"{mode}: {m['feasible_share']:.0%}" for mode, m in modes.items())
    lines += ["", f"Draws whose object fits the stroke at some closing direction: {share}."]
    seen = ", ".join(
        f"{m}: {r['approach_in_view_share']:.1%}" for m, r in modes.items() if "approach_in_view_share" in r
    )
    if seen:
        lines += [
            "",
            f"Target in view (the camera's rays reach it) over the approach's steps, until the gripper closes: {seen}.",
        ]
    stds = sorted({std for m in modes.values() for std in m.get("noised", {})}, key=float)
    if stds:
        lines += [
            "",
            "Under the learners' exploration noise (an Ornstein–Uhlenbeck process of this stationary std on the "
            "torques and the gripper command, in action units; the learners draw each world's std uniform in "
            "[0.05, 0.3]):",
            "",
            "| noise std | " + " | ".join(f"{m}: successes / episodes" for m in modes) + " |",
            "|---|" + "---|" * len(modes),
        ]
        for std in stds:
            noised = [m.get("noised", {}).get(std) for m in modes.values()]
            cells = [f"{n['successes']} / {n['episodes']}" if n else "–" for n in noised]
            lines.append(f"| {std} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="scripted_grasp.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=sorted(SUCCESS), default="grasp")
    parser.add_argument("--worlds", type=positive_int, default=50)
    parser.add_argument("--rounds", type=positive_int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--modes", nargs="+", default=["aligned", "home"], choices=["aligned", "home"])
    parser.add_argument("--device", type=warp_device, default="cpu")
    parser.add_argument("--control-dt", type=positive_float, default=None, help="policy step [s] (EnvConfig's)")
    parser.add_argument(
        "--noise-std",
        type=positive_float,
        nargs="+",
        default=[],
        help="also run each mode with the learners' exploration noise of each of these stationary stds [action units]",
    )
    parser.add_argument("--out", default=None, help="default results/sim/scripted_TASK.json")
    quiet_warp()
    args = parser.parse_args(argv)
    from arm_warp.sim.config import EnvConfig

    config = EnvConfig() if args.control_dt is None else EnvConfig(control_dt=args.control_dt)
    try:
        config.validate()
    except ValueError as error:
        parser.error(str(error))
    out = {**provenance(args.device), "task": args.task, "control_dt": config.control_dt, "modes": {}}
    for mode in args.modes:
        start = time.perf_counter()
        out["modes"][mode] = run(
            args.worlds, args.rounds, mode, args.seed, args.device, 0.0, config.control_dt, args.task
        )
        out["modes"][mode]["wall_s"] = round(time.perf_counter() - start, 1)
        m = out["modes"][mode]
        print(
            f"{mode}: {m['successes']}/{m['episodes']}; {m['feasible_successes']}/{m['feasible_episodes']} of the "
            f"draws a top-down grasp can hold ({m['feasible_share']:.0%} of them); target in view in "
            f"{m['approach_in_view_share']:.0%} of the approach's steps; in {m['wall_s']} s",
            flush=True,
        )
        for std in args.noise_std:
            start = time.perf_counter()
            r = run(args.worlds, args.rounds, mode, args.seed, args.device, std, config.control_dt, args.task)
            m.setdefault("noised", {})[f"{std:g}"] = {
                "episodes": r["episodes"],
                "successes": r["successes"],
                "wall_s": round(time.perf_counter() - start, 1),
            }
            print(f"{mode} with noise of std {std:g}: {r['successes']}/{r['episodes']}", flush=True)
    write_result(args.out or os.path.join("results", "sim", f"scripted_{args.task}.json"), out, markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
