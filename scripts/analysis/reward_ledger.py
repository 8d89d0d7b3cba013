"""What a trained learner's reward pays for a grasp: its policy's episodes and the scripted grasp's, scored alike.

A checkpoint's critic learns the discounted sum of the reward its learner pays: eq. 3's terms as the env pays them
(R_task, ω1·R_perception with the learner's own c_vision, −ω2·C_energy, and the ``shaped`` arm's terms where it
trains under that arm) plus eq. 5's term ``w_modality Σ_i α_i c_i R_modality,i`` that the learner adds when a batch
is sampled. This script runs, in ``--worlds`` worlds of the checkpoint's env under Table 3 (the same draws for
each), one episode of each of ``BEHAVIOURS`` — the checkpoint's deterministic policy, the scripted grasp
(``arm_warp.sim.scripted``, equal gains: the demonstrations' controller), the scripted grasp with the gains the
policy chooses, and the policy with its training's exploration noise — the checkpoint's perception supplying
c_vision and the pose heads in all, and sums what each step pays: per term, undiscounted and discounted from the
first step at the learner's γ (what Q(s_0, ·) estimates), with the successes, the first success's step and the mean
of the per-step perception pay (eq. 3's perception term plus eq. 5's) before the first success and from it on. If
the scripted grasp's discounted return is not above the policy's, the learner's reward does not prefer the grasp its
demonstrations show. The curiosity bonus (eqs. 10–13, which decays over training) is left out.

Writes ``--out`` (JSON) and a Markdown table beside it.

    python scripts/analysis/reward_ledger.py --checkpoint CKPT [--worlds N] [--seed S] [--out FILE.json]
"""

from __future__ import annotations

import itertools
import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_int, provenance, quiet_warp, write_result

DISTANCE_BINS = (0.0, 0.1, 0.15, 0.2, 0.3, 0.5, 10.0)
"""Edges of the camera-to-target distance [m] by which the per-step pay is broken down."""
BEHAVIOURS = ("policy", "scripted", "scripted, policy's gains", "policy, exploring")
"""The checkpoint's deterministic policy; the scripted grasp with its equal gains (as demonstrated); the scripted
grasp's torques and gripper command with the gains the policy chooses at each step (the trajectory alone compared);
the policy with its run's exploration noise (``ExplorationNoise`` at the run's std range and θ, added as in training:
what its training episodes do)."""


def run_episode(vec_env, policy, behaviour: str, gamma: float, w_modality: float, noise=None) -> dict:
    """One episode of every world from a reset of all: each world's reward per term (undiscounted and discounted
    from the first step), eq. 5's term, success, the first success's step and the per-step perception pay before
    and from it (numpy, one row a world); and ``steps``, the episodes' steps (one row a step of a world): the
    camera-to-target distance of s_t, eq. 3's perception term and eq. 5's, the confidences and the modalities'
    R_modality. ``noise`` (an ``ExplorationNoise``) is the exploring behaviour's."""
    import numpy as np
    import torch

    from arm_warp.rl.perception import Perception
    from arm_warp.sim.actuation import GAINS, TORQUES
    from arm_warp.sim.tasks import REWARD_TERMS

    env, n = vec_env.env, vec_env.num_envs
    env.reset()
    obs = vec_env.get_observations()
    act = vec_env.scripted() if behaviour.startswith("scripted") else None
    perception_column = REWARD_TERMS.index("perception")
    terms = torch.zeros(n, vec_env.reward_terms_torch.shape[1])
    discounted = torch.zeros_like(terms)
    modality_sum, modality_discounted = torch.zeros(n), torch.zeros(n)
    pay_before, pay_after = torch.zeros(n), torch.zeros(n)
    steps_before, steps_after = torch.zeros(n), torch.zeros(n)
    first = torch.zeros(n, dtype=torch.long)
    running = torch.ones(n, dtype=torch.bool)
    in_view = torch.zeros(n)
    steps = []
    with torch.no_grad():
        for t in range(env.max_episode_steps):
            if behaviour == "policy, exploring":
                state, out = policy.encode(obs)
                actions = policy.actor.explore(policy.actor_input(state, obs), noise.sample())
            else:
                actions, out = policy.act(obs)
            if act is not None:
                chosen, actions = actions, act().clone()
                if behaviour == BEHAVIOURS[2]:
                    actions[:, TORQUES : TORQUES + GAINS] = chosen[:, TORQUES : TORQUES + GAINS]
            vec_env.vision_confidence_torch.copy_(out["c_vision"])
            c = torch.cat([out["c_vision"].unsqueeze(-1), obs["confidence"][:, 1:]], dim=-1)
            gains = actions[:, TORQUES : TORQUES + GAINS]
            accuracy = Perception.modality_rewards(out, obs["target_camera"][:, :3])
            modality = w_modality * (gains * c * accuracy).sum(-1)
            in_view += (obs["visibility"][:, 0] > 0.0).float() * running
            distance = obs["target_camera"][:, :3].norm(dim=-1)
            obs, _, dones, extras = vec_env.step(actions)
            live = running.float()
            r = vec_env.reward_terms_torch.cpu() * live.unsqueeze(1)
            m = modality.cpu() * live
            terms += r
            discounted += gamma**t * r
            modality_sum += m
            modality_discounted += gamma**t * m
            pay = r[:, perception_column] + m
            eq3 = r[:, perception_column : perception_column + 1]
            step = [distance.cpu().unsqueeze(1), eq3, m.unsqueeze(1), c.cpu(), accuracy.cpu()]
            steps.append(torch.cat(step, dim=1)[running])
            succeeded = extras["success"].cpu().bool() & running
            first = torch.where(succeeded & (first == 0), torch.tensor(t + 1), first)
            after = (first > 0).float() * live
            pay_before += pay * (1.0 - after) * live
            pay_after += pay * after
            steps_before += (1.0 - after) * live
            steps_after += after
            running &= ~dones.cpu().bool()
    return {
        "terms": terms.numpy(),
        "discounted": discounted.numpy(),
        "modality": modality_sum.numpy(),
        "modality_discounted": modality_discounted.numpy(),
        "success": (first > 0).numpy(),
        "first_success": first.numpy(),
        "pay_before": (pay_before / steps_before.clamp(min=1)).numpy(),
        "pay_after": np.where(steps_after.numpy() > 0, (pay_after / steps_after.clamp(min=1)).numpy(), np.nan),
        "in_view": (in_view / env.max_episode_steps).numpy(),
        "steps": torch.cat(steps).numpy(),
    }


STEP_COLUMNS = ("distance", "eq3", "eq5", "c_vision", "c_force", "c_lidar", "r_vision", "r_force", "r_lidar")
"""The columns of ``run_episode``'s ``steps``."""


def by_distance(steps) -> list[dict]:
    """The steps' means of every column but the distance, in each bin of ``DISTANCE_BINS``, with the steps counted."""
    import numpy as np

    rows = []
    for low, high in itertools.pairwise(DISTANCE_BINS):
        inside = steps[(steps[:, 0] >= low) & (steps[:, 0] < high)]
        row = {"range_m": [low, high], "steps": int(len(inside))}
        for i, name in enumerate(STEP_COLUMNS[1:], start=1):
            row[name] = round(float(np.mean(inside[:, i])), 4) if len(inside) else None
        rows.append(row)
    return rows


def mean_se(x) -> list:
    """[mean, standard error of the mean] of the finite values of ``x`` (rounded; None where undefined)."""
    import numpy as np

    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return [None, None]
    return [round(float(x.mean()), 4), round(float(x.std(ddof=1) / np.sqrt(x.size)), 4) if x.size > 1 else None]


def discounted_return(episode: dict):
    """Each world's discounted return: eq. 3's terms and eq. 5's."""
    return episode["discounted"].sum(1) + episode["modality_discounted"]


def summarize(episode: dict, names: tuple[str, ...]) -> dict:
    """Means over the worlds (the mean's standard error beside them), and over the successful and failed ones."""
    total = episode["terms"].sum(1) + episode["modality"]
    total_discounted = discounted_return(episode)
    won = episode["success"]
    return {
        "episodes": int(won.size),
        "successes": int(won.sum()),
        "return": mean_se(total),
        "return_discounted": mean_se(total_discounted),
        "return_discounted_successful": mean_se(total_discounted[won]),
        "return_discounted_failed": mean_se(total_discounted[~won]),
        "terms": {name: mean_se(episode["terms"][:, i]) for i, name in enumerate(names)}
        | {"eq5": mean_se(episode["modality"])},
        "terms_discounted": {name: mean_se(episode["discounted"][:, i]) for i, name in enumerate(names)}
        | {"eq5": mean_se(episode["modality_discounted"])},
        "first_success_step": mean_se(episode["first_success"][won]),
        "perception_pay_before_success": mean_se(episode["pay_before"]),
        "perception_pay_after_success": mean_se(episode["pay_after"][won]),
        "target_in_view": mean_se(episode["in_view"]),
        "by_distance": by_distance(episode["steps"]),
    }


def markdown(out: dict) -> str:
    def f(v) -> str:
        return "—" if v is None or v[0] is None else (f"{v[0]:.3f}" if v[1] is None else f"{v[0]:.3f} ± {v[1]:.3f}")

    lines = [
        "# What the learner's own reward pays: its policy against the scripted grasp",
        "",
        f"Checkpoint `{out['checkpoint']}` (variant {out['variant']}, reward arm {out['reward_arm']}, "
        f"γ {out['gamma']}, w_modality {out['w_modality']}), {out['worlds']} worlds of its env under Table 3, "
        f"one episode each of {out['episode_steps']} control steps at {1.0 / out['control_dt']:g} Hz, "
        f"seed {out['seed']}; "
        f"the exploring policy's noise std in [{out['exploration_std'][0]:g}, {out['exploration_std'][1]:g}]; "
        f"commit `{out['git_commit'][:7]}`, {out['device']}.",
        "",
        "Per episode (mean ± standard error over the worlds): the return the learner pays (eq. 3's terms as the env "
        "pays them with the learner's c_vision, plus eq. 5's term), undiscounted and discounted from the first step; "
        "the perception pay is eq. 3's perception term plus eq. 5's per control step. Each behaviour meets the same "
        "draws; beside its discounted return, the mean of its difference from the policy's, world by world.",
        "",
        "| behaviour | successes | return | discounted return | minus the policy's | of it: R_task | "
        "of it: perception + eq. 5 | "
        "discounted, successful episodes | discounted, failed | perception pay a step before success | "
        "after | first success step | target in view |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in BEHAVIOURS:
        s = out["behaviours"][name]
        d = s["terms_discounted"]
        perception = [round(d["perception"][0] + d["eq5"][0], 4), None]
        lines.append(
            f"| {name} | {s['successes']}/{s['episodes']} | {f(s['return'])} | {f(s['return_discounted'])} | "
            f"{f(s.get('return_discounted_minus_policy'))} | {f(d['task'])} | {f(perception)} | "
            f"{f(s['return_discounted_successful'])} | "
            f"{f(s['return_discounted_failed'])} | {f(s['perception_pay_before_success'])} | "
            f"{f(s['perception_pay_after_success'])} | {f(s['first_success_step'])} | {f(s['target_in_view'])} |"
        )
    lines += [
        "",
        "The pay a step by the camera-to-target distance of s_t (all the steps of the behaviour's episodes): eq. 3's "
        "perception term and eq. 5's, the confidences c and each modality's R_modality (its pose head's accuracy, "
        "exp(−e/0.05)).",
        "",
        "| behaviour | distance [m] | steps | eq. 3 perception | eq. 5 | c_vision | c_force | c_lidar | "
        "R_vision | R_force | R_lidar |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in BEHAVIOURS:
        for row in out["behaviours"][name]["by_distance"]:
            if not row["steps"]:
                continue
            low, high = row["range_m"]
            values = " | ".join(f"{row[k]:.3f}" for k in STEP_COLUMNS[1:])
            lines.append(f"| {name} | {low:g}–{high:g} | {row['steps']} | {values} |")
    return "\n".join(lines) + "\n"


def grasp_parser(prog: str, doc: str, worlds: int) -> ArgumentParser:
    """The options of an analysis of a grasp checkpoint on the CPU: ``--checkpoint``, ``--worlds`` (default
    ``worlds``), ``--seed`` and ``--out`` (default ``results/train/<prog's name>.json``)."""
    parser = ArgumentParser(prog=prog, description=doc.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--worlds", type=positive_int, default=worlds)
    parser.add_argument("--seed", type=int, default=None, help="default: the run's seed + 20000")
    parser.add_argument("--out", default=os.path.join("results", "train", os.path.splitext(prog)[0] + ".json"))
    return parser


def parse(parser: ArgumentParser, argv: list[str] | None):
    """``parser``'s arguments, with one sentence and exit 2 where ``--out``'s folder does not exist."""
    quiet_warp()
    args = parser.parse_args(argv)
    if not os.path.isdir(os.path.dirname(os.path.abspath(args.out))):
        fail(parser.prog, f"--out: the folder of {args.out} does not exist")
    return args


def grasp_run(prog: str, checkpoint: str, worlds: int, seed: int | None):
    """A grasp run's checkpoint read for an analysis on the CPU: the checkpoint, its env config, the analysis's seed
    (``seed``, else the run's + 20000) and a maker of its env of ``worlds`` worlds at that seed, so that every env it
    makes meets the same Table 3 draws. A checkpoint that does not read, or is not a grasp run's, gets one sentence
    and exit 2 (``cli.fail``)."""
    import dataclasses

    import torch

    from arm_warp.rl.runner import CheckpointError, read_run_checkpoint
    from arm_warp.rl.vec_env import ArmVecEnv
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    try:
        loaded = read_run_checkpoint(checkpoint, "cpu")
    except CheckpointError as exc:
        fail(prog, str(exc))
    run = loaded["run"]
    config = EnvConfig.from_dict(run["env_config"])
    if config.task != "grasp":
        fail(prog, f"the scripted controller grasps: {checkpoint} was trained on {config.task}")
    seed = seed if seed is not None else run["seed"] + 20000
    torch.set_num_threads(max(1, os.cpu_count() or 1))

    def make_env() -> ArmVecEnv:
        return ArmVecEnv(ArmEnv(dataclasses.replace(config, seed=seed), worlds, device="cpu"))

    return loaded, config, seed, make_env


def load_policy(prog: str, checkpoint: str, loaded: dict, vec_env, target: bool = False):
    """``evaluation.load_policy``, or one sentence and exit 2 where the checkpoint does not fit ``vec_env``."""
    from arm_warp.rl import evaluation

    try:
        return evaluation.load_policy(loaded, vec_env, target=target)
    except (KeyError, RuntimeError, ValueError) as exc:
        fail(prog, f"{checkpoint} does not fit this env: {exc}")


def main(argv: list[str] | None = None) -> int:
    parser = grasp_parser("reward_ledger.py", __doc__, worlds=64)
    args = parse(parser, argv)

    import torch

    from arm_warp.rl.config import from_dict
    from arm_warp.rl.models import ExplorationNoise
    from arm_warp.sim.tasks import REWARD_TERMS

    loaded, config, seed, make_env = grasp_run(parser.prog, args.checkpoint, args.worlds, args.seed)
    torch.manual_seed(seed)
    vec_env = make_env()
    policy = load_policy(parser.prog, args.checkpoint, loaded, vec_env)
    algorithm = from_dict(loaded["train_config"]).algorithm
    start = time.perf_counter()
    out = {
        **provenance("cpu"),
        "checkpoint": os.path.basename(args.checkpoint),
        "variant": loaded["variant"],
        "reward_arm": config.reward.arm,
        "gamma": algorithm.gamma,
        "w_modality": algorithm.w_modality,
        "worlds": args.worlds,
        "episode_steps": vec_env.env.max_episode_steps,
        "control_dt": config.control_dt,
        "exploration_std": [algorithm.exploration_std_min, algorithm.exploration_std],
        "seed": seed,
        "behaviours": {},
    }
    generator = torch.Generator().manual_seed(seed)
    noise = ExplorationNoise(
        args.worlds,
        vec_env.num_actions,
        std_min=algorithm.exploration_std_min,
        std_max=algorithm.exploration_std,
        theta=algorithm.noise_theta,
        device="cpu",
        generator=generator,
    )
    for i, name in enumerate(BEHAVIOURS):
        env = vec_env if i == 0 else make_env()
        episode = run_episode(env, policy, name, algorithm.gamma, algorithm.w_modality, noise)
        summary = summarize(episode, REWARD_TERMS)
        if i == 0:
            reference = discounted_return(episode)
        else:  # the same draws: world by world against the policy's episode
            summary["return_discounted_minus_policy"] = mean_se(discounted_return(episode) - reference)
        out["behaviours"][name] = summary
        print(name, summary, flush=True)
    out["wall_s"] = round(time.perf_counter() - start, 1)
    write_result(args.out, out, markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
