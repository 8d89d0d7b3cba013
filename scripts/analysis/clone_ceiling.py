"""What a policy cloned from the scripted grasp lifts when it acts on the true state: the ceiling of behaviour cloning.

The learners' cloning (``--demo-bc-weight``) regresses the scripted grasp's actions (``arm_warp.sim.scripted``) from
the learner's state. This script asks whether that regression can grasp at all, with perception out of the way: it
records ``--rounds`` scripted episodes in each of ``--worlds`` sensorless grasp worlds, fits an MLP by supervised
learning alone (no critic, no exploration) to the controller's torques and gripper command from each ``--inputs`` set,
and runs every fitted policy deterministically for ``--eval-rounds`` episodes of new draws, as long as the plan (195
control steps in 4 s episodes, as ``scripts/scripted_grasp.py`` runs the controller). Input sets (comma-joined
names): ``proprio`` (joints, TCP pose and velocities), ``gripper`` (the fingers' closure and the gripper command in
force, as the learners see them), ``closure`` (the closure alone), ``pose`` (the target's true
position and quaternion: the privileged actor's addition), ``shape`` (the object variant, one-hot: which the
controller's grasp point and wrist yaw depend on, and which the learners' state holds only through the camera),
``phase`` (the episode's step over the plan's length: the controller is timed, the learners' state has no clock).

Writes ``--out`` (JSON) and a Markdown table beside it: per input set, the fit's mean squared error on the training
episodes and on held-out ones (the last recorded round), the evaluated successes (the env's own flag at the plan's
end), in how many episodes the gripper was commanded shut and how far the TCP was from the object's centre of mass
when it first was, the closest TCP approach to it and the highest lift; the scripted controller's own successes on
the recorded rounds as the reference.

    python scripts/analysis/clone_ceiling.py [--worlds N] [--rounds R] [--eval-rounds E] [--steps K] [--seed S]
                                             [--inputs proprio,gripper,pose ...] [--out FILE.json]
"""

from __future__ import annotations

import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_int, provenance, quiet_warp, write_result

EPISODE_S = 4.0
"""Episode length [s]: the plan's 195 control steps and a few to spare (as ``scripts/scripted_grasp.py``)."""
INPUTS = ("proprio", "gripper", "closure", "pose", "shape", "phase")
"""The names an input set may join."""
DEFAULT_INPUTS = ("proprio,gripper,pose", "proprio,gripper,pose,shape", "proprio,gripper,pose,shape,phase")
HIDDEN = (256, 256, 256)
"""The fitted MLP's hidden widths (the actor's)."""


def input_set(text: str) -> tuple[str, ...]:
    names = tuple(text.split(","))
    unknown = [n for n in names if n not in INPUTS]
    if unknown or not names:
        raise ValueError(f"an input set joins {', '.join(INPUTS)} with commas, not {text!r}")
    return names


class Features:
    """The inputs of every world now, as one float32 array per name (numpy)."""

    def __init__(self, env, plan_steps: int):
        self.env = env
        self.variants = len(env.scene.variant_names)
        self.plan_steps = plan_steps

    def __call__(self, step: int) -> dict:
        import numpy as np

        env, n = self.env, self.env.world_count
        gripper = env.observations()["gripper"].numpy().astype(np.float32)
        return {
            "proprio": env.proprio.numpy().astype(np.float32),
            "gripper": gripper,
            "closure": gripper[:, :1],
            "pose": env.privileged.numpy().astype(np.float32),
            "shape": np.eye(self.variants, dtype=np.float32)[env.disturbances.variant.numpy()],
            "phase": np.full((n, 1), step / self.plan_steps, dtype=np.float32),
        }


def record(env, rounds: int):
    """The scripted episodes' features, actions (torques and gripper command), round index and successes."""
    import numpy as np

    from arm_warp.sim.actuation import TORQUES
    from arm_warp.sim.scripted import ScriptedGrasp

    features, actions, rounds_of, successes = [], [], [], []
    for r in range(rounds):
        controller = ScriptedGrasp(env)
        observe = Features(env, controller.steps)
        while not controller.finished:
            f = observe(controller.step_count)
            a = controller.act().numpy()
            features.append(f)
            actions.append(np.concatenate([a[:, :TORQUES], a[:, -1:]], axis=1))
            rounds_of.append(np.full(env.world_count, r))
            env.step(wp_array(a, env))
        successes.append(env.success.numpy().copy())
        env.reset()
    stacked = {k: np.concatenate([f[k] for f in features]) for k in features[0]}
    return stacked, np.concatenate(actions), np.concatenate(rounds_of), np.concatenate(successes)


def wp_array(a, env):
    import warp as wp

    return wp.array(a, dtype=float, device=env.device)


def fit(x_train, y_train, x_test, y_test, steps: int, seed: int):
    """An MLP with tanh outputs fitted to ``y`` by Adam on normalised inputs; the model and both mean squared errors."""
    import torch

    torch.manual_seed(seed)
    mean, std = x_train.mean(0), x_train.std(0).clamp(min=1e-3)
    layers, width = [], x_train.shape[1]
    for h in HIDDEN:
        layers += [torch.nn.Linear(width, h), torch.nn.ELU()]
        width = h
    net = torch.nn.Sequential(*layers, torch.nn.Linear(width, y_train.shape[1]), torch.nn.Tanh())
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps)
    xn = (x_train - mean) / std
    for _ in range(steps):
        batch = torch.randint(0, len(xn), (1024,))
        loss = ((net(xn[batch]) - y_train[batch]) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    with torch.no_grad():
        train = float(((net(xn) - y_train) ** 2).mean())
        test = float(((net((x_test - mean) / std) - y_test) ** 2).mean())
    return lambda x: net((x - mean) / std), train, test


def evaluate(env, policy, names: tuple[str, ...], rounds: int) -> dict:
    """The fitted policy's successes, gripper-shut share, closest TCP approach and highest lift over new episodes."""
    import numpy as np
    import torch

    from arm_warp.sim.actuation import GAINS, TORQUES
    from arm_warp.sim.observations import PROPRIO
    from arm_warp.sim.scripted import ScriptedGrasp

    successes, shut, closest, lift = [], [], [], []
    for _ in range(rounds):
        reference = ScriptedGrasp(env)  # for the episode's plan length and the object's centre of mass only
        observe = Features(env, reference.steps)
        spawn = env.spawn_height.numpy().copy()
        near, high = np.full(env.world_count, np.inf), np.zeros(env.world_count)
        closed, at_close = np.zeros(env.world_count, dtype=bool), np.full(env.world_count, np.nan)
        for step in range(reference.steps):
            f = observe(step)
            with torch.no_grad():
                y = policy(torch.from_numpy(np.concatenate([f[n] for n in names], axis=1))).numpy()
            a = np.zeros((env.world_count, env.action_dim), dtype=np.float32)
            a[:, :TORQUES] = y[:, :TORQUES]
            a[:, TORQUES : TORQUES + GAINS] = 1.0 / GAINS
            a[:, -1] = y[:, -1]
            tcp = env.proprio.numpy()[:, PROPRIO["tcp_pos"]]
            first = ~closed & (y[:, -1] > 0.0)
            at_close[first] = np.linalg.norm(tcp - reference.com, axis=1)[first]
            closed |= first
            env.step(wp_array(a, env))
            tcp = env.proprio.numpy()[:, PROPRIO["tcp_pos"]]
            near = np.minimum(near, np.linalg.norm(tcp - reference.com, axis=1))
            high = np.maximum(high, env.privileged.numpy()[:, 2] - spawn)
        successes.append(env.success.numpy().copy())
        shut.append(at_close)
        closest.append(near)
        lift.append(high)
        env.reset()
    successes, closest, lift = np.concatenate(successes), np.concatenate(closest), np.concatenate(lift)
    shut = np.concatenate(shut)
    return {
        "episodes": int(successes.size),
        "successes": int(successes.sum()),
        "gripper_shut_share": round(float(np.isfinite(shut).mean()), 4),
        "tcp_at_shut_m_median": round(float(np.nanmedian(shut)), 4) if np.isfinite(shut).any() else None,
        "closest_tcp_m_median": round(float(np.median(closest)), 4),
        "max_lift_m_median": round(float(np.median(lift)), 4),
    }


def markdown(out: dict) -> str:
    lines = [
        "# Behaviour cloning's ceiling: the scripted grasp cloned from the true state",
        "",
        f"`{out['command']}` at `{out['git_commit']}`, {out['device_name']}. {out['worlds']} sensorless grasp worlds; "
        f"{out['demonstrations']['episodes']} scripted episodes recorded ({out['demonstrations']['successes']} "
        f"lifted), {out['demonstrations']['transitions']:,} transitions, the last round held out; an MLP "
        f"{'×'.join(map(str, HIDDEN))} fitted for {out['fit_steps']:,} Adam steps of 1024; each fitted policy run "
        f"deterministically for {out['eval_episodes']} new episodes of the plan's length. Success: the env's own "
        "flag (held, lifted 0.2 m) at the plan's end.",
        "",
        "| inputs | fit MSE (train) | fit MSE (held out) | successes | episodes the gripper was commanded shut | "
        "median TCP to the object when first commanded shut [mm] | median closest TCP to the object [mm] | "
        "median highest lift [mm] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in out["runs"]:
        e = r["evaluation"]
        shut = "–" if e["tcp_at_shut_m_median"] is None else f"{1000 * e['tcp_at_shut_m_median']:.0f}"
        lines.append(
            f"| `{r['inputs']}` | {r['fit_mse_train']:.4f} | {r['fit_mse_held_out']:.4f} | "
            f"{e['successes']} / {e['episodes']} | {e['gripper_shut_share']:.0%} | {shut} | "
            f"{1000 * e['closest_tcp_m_median']:.0f} | {1000 * e['max_lift_m_median']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="clone_ceiling.py", description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=positive_int, default=64)
    parser.add_argument("--rounds", type=positive_int, default=4, help="recorded episodes a world (the last held out)")
    parser.add_argument("--eval-rounds", type=positive_int, default=2)
    parser.add_argument("--steps", type=positive_int, default=4000, help="Adam steps of each fit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--inputs", nargs="+", default=list(DEFAULT_INPUTS))
    parser.add_argument("--out", default=os.path.join("results", "train", "clone_ceiling.json"))
    quiet_warp()
    args = parser.parse_args(argv)
    try:
        sets = [input_set(text) for text in args.inputs]
    except ValueError as e:
        fail("clone_ceiling.py", str(e), code=2)
    if args.rounds < 2:
        fail("clone_ceiling.py", "--rounds must be at least 2: the last recorded round is held out", code=2)

    import numpy as np
    import torch

    from arm_warp.sim.actuation import GAINS, TORQUES
    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv

    torch.set_num_threads(max(1, os.cpu_count() or 1))
    config = EnvConfig(task="grasp", seed=args.seed, episode_length_s=EPISODE_S, sensors=SensorConfig(enabled=False))
    env = ArmEnv(config, args.worlds, device="cpu")
    assert env.action_dim == TORQUES + GAINS + 1, "the policy's gripper command is the last action"
    start = time.perf_counter()
    features, actions, rounds_of, successes = record(env, args.rounds)
    out = {
        **provenance("cpu"),
        "worlds": args.worlds,
        "fit_steps": args.steps,
        "eval_episodes": args.worlds * args.eval_rounds,
        "demonstrations": {
            "episodes": int(successes.size),
            "successes": int(successes.sum()),
            "transitions": len(actions),
            "wall_s": round(time.perf_counter() - start, 1),
        },
        "runs": [],
    }
    print(f"recorded {out['demonstrations']}", flush=True)
    held = rounds_of == args.rounds - 1
    y = torch.from_numpy(actions)
    for names in sets:
        start = time.perf_counter()
        x = torch.from_numpy(np.concatenate([features[n] for n in names], axis=1))
        policy, train, test = fit(x[~held], y[~held], x[held], y[held], args.steps, args.seed)
        run = {
            "inputs": ",".join(names),
            "fit_mse_train": round(train, 5),
            "fit_mse_held_out": round(test, 5),
            "evaluation": evaluate(env, policy, names, args.eval_rounds),
            "wall_s": round(time.perf_counter() - start, 1),
        }
        out["runs"].append(run)
        print(run, flush=True)
    write_result(args.out, out, markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
