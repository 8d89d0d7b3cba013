"""Evaluation of a trained policy: the metrics of §2.6 of the method, and the episodes they are computed from.

Metrics (each reported with the number of episodes or estimates it rests on):

* **SR** — the share of episodes that succeed (at any step: success is latched and the episode runs on);
* **SR-hard** — the same over the episodes whose drawn occlusion ratio (Table 3) exceeds 50 %, as §2.6 words it;
  beside it the SR of the episodes whose realised occlusion (the mean over the episode of the share of the camera's
  rays to the object that an occluder stops) exceeds 50 %, and the mean realised occlusion of the hard episodes;
* **perception error** — the RMSE [mm] of the learner's fused estimate of the target's position (in the camera
  frame) against the true position, over the control steps whose target the camera's rays reach (the ``visibility``
  group; behind an occluder counts), overall and binned by the realised occlusion of the target at that step:
  0–20 %, 20–40 %, 40–60 %, 60–80 % (and 80–100 %); the share of steps with the target out of view is reported
  beside it. The orientation error [deg] of the fused estimate (the smallest angle to the true orientation under the
  object's symmetry, ``perception.orientation_error_deg``) over the same steps: its mean, overall and per bin. A
  step's estimate is counted only when its observation belongs to the episode being run: not the first
  observation after a reset;
* **steps to success** — the mean number of control steps to the first success, over the successful episodes;
* **close turn** — over the episodes that command the gripper shut within ``tasks.HOLD_RADIUS`` of a target with a
  narrow side, the fingers' turn from that side at the first such close [deg] (``tasks.TaskState.close_turn``): its
  mean and median, and the share of all episodes that make such a close;
* **robustness decay coefficient** — with the disturbances held at intensity levels x_1 … x_m ∈ [0, 1] (see
  ``arm_warp.sim.randomization``: occlusion 0.7 x, occluder speed 0.3 x m/s, visual noise 0.01 + 0.04 x, force
  drift 0.5 x N), SR measured at each: ``k = -b``, with ``b`` the least-squares slope of SR on x, so that k is the
  fall in SR from no disturbance to the strongest, per unit of intensity (positive when SR falls); its standard
  error is ``sqrt(Σ r_i² / (m − 2) / Σ (x_i − x̄)²)`` with r_i the residuals of the fit (m ≥ 3).

Episode counting: each of the N worlds runs exactly ``ceil(E / N)`` episodes from a reset of all worlds (every
episode runs to its time limit unless the watchdog resets its world).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .perception import orientation_error_deg

OCCLUSION_BINS = ((0.0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 1.0))
HARD_OCCLUSION = 0.5
"""SR-hard counts the episodes whose drawn occlusion ratio exceeds this (and, beside it, whose realised one does)."""


# --- metrics ---------------------------------------------------------------------------------------------------


def rmse_mm(errors_m: np.ndarray) -> float | None:
    """Root-mean-square of position errors given in metres, in millimetres (None for no errors)."""
    errors_m = np.asarray(errors_m, dtype=np.float64)
    if errors_m.size == 0:
        return None
    return float(1000.0 * math.sqrt(np.mean(errors_m**2)))


def success_rates(success: np.ndarray, drawn: np.ndarray, realised: np.ndarray) -> dict:
    """SR and SR-hard of episodes with flags ``success``, drawn occlusion ratios ``drawn`` and realised occlusion
    ``realised`` [0, 1]: SR-hard by the drawn ratio, and beside it by the realised one."""
    success = np.asarray(success, dtype=bool)
    drawn, realised = np.asarray(drawn, dtype=np.float64), np.asarray(realised, dtype=np.float64)
    hard = drawn > HARD_OCCLUSION
    hard_realised = realised > HARD_OCCLUSION
    return {
        "sr": float(success.mean()) if success.size else None,
        "episodes": int(success.size),
        "sr_hard": float(success[hard].mean()) if hard.any() else None,
        "episodes_hard": int(hard.sum()),
        "realised_occlusion_hard": float(realised[hard].mean()) if hard.any() else None,
        "sr_hard_realised": float(success[hard_realised].mean()) if hard_realised.any() else None,
        "episodes_hard_realised": int(hard_realised.sum()),
    }


def _mean(values: np.ndarray) -> float | None:
    return float(np.mean(values)) if np.size(values) else None


def error_by_occlusion(errors_m: np.ndarray, occlusion: np.ndarray, errors_deg: np.ndarray | None = None) -> list:
    """RMSE [mm], the mean orientation error [deg] (with ``errors_deg``) and the count of the errors in each occlusion
    bin (lower bound inclusive; the last bin includes 1)."""
    errors_m, occlusion = np.asarray(errors_m), np.asarray(occlusion)
    out = []
    for lo, hi in OCCLUSION_BINS:
        inside = (occlusion >= lo) & ((occlusion < hi) | (hi == OCCLUSION_BINS[-1][1]))
        row = {"bin": f"{round(100 * lo)}-{round(100 * hi)}%", "rmse_mm": rmse_mm(errors_m[inside])}
        if errors_deg is not None:
            row["orientation_deg"] = _mean(np.asarray(errors_deg)[inside])
        out.append({**row, "count": int(inside.sum())})
    return out


def decay_coefficient(levels, success_rate) -> dict:
    """The robustness decay coefficient (module docstring): ``k = -slope`` of the least-squares line of SR over the
    disturbance level, and its standard error (None with fewer than three levels)."""
    x, y = np.asarray(levels, dtype=np.float64), np.asarray(success_rate, dtype=np.float64)
    if x.size < 2 or np.ptp(x) == 0.0:
        raise ValueError("the decay coefficient needs at least two distinct disturbance levels")
    sxx = np.sum((x - x.mean()) ** 2)
    slope = np.sum((x - x.mean()) * (y - y.mean())) / sxx
    residuals = y - (y.mean() + slope * (x - x.mean()))
    se = math.sqrt(np.sum(residuals**2) / (x.size - 2) / sxx) if x.size > 2 else None
    return {"k": float(-slope), "se": se, "levels": x.tolist(), "sr": y.tolist()}


def welch_t_test(a, b) -> dict:
    """Two-tailed Welch t-test of mean(a) against mean(b): t, the Welch–Satterthwaite degrees of freedom, p."""
    from scipy import stats

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2:
        raise ValueError("a t-test needs at least two values on each side")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    if va + vb == 0.0:
        return {"t": None, "df": None, "p": None, "note": "both samples are constant"}
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return {"t": float(t), "df": float(df), "p": float(2.0 * stats.t.sf(abs(t), df))}


def summarize(episodes: dict) -> dict:
    """The metrics of one set of episodes (the output of ``run_episodes``)."""
    success = episodes["success"]
    steps = episodes["steps"][success]
    frames = int(episodes["frames"])
    return {
        **success_rates(success, episodes["drawn_occlusion"], episodes["occlusion"]),
        "drawn_occlusion_mean": _mean(episodes["drawn_occlusion"]),
        "realised_occlusion_mean": _mean(episodes["occlusion"]),
        "pose_rmse_mm": rmse_mm(episodes["errors_m"]),
        "pose_estimates": int(episodes["errors_m"].size),
        "out_of_view_share": 1.0 - episodes["errors_m"].size / frames if frames else None,
        "orientation_error_deg": _mean(episodes["errors_deg"]),
        "pose_rmse_by_occlusion": error_by_occlusion(
            episodes["errors_m"], episodes["error_occlusion"], episodes["errors_deg"]
        ),
        "steps_to_success": float(steps.mean()) if steps.size else None,
        "successful_episodes": int(steps.size),
        **close_turns(episodes["close_turn"]),
    }


def close_turns(turns: np.ndarray) -> dict:
    """The close-turn metrics of episodes whose ``close_turn`` is ``turns`` [deg; negative: no close near a target
    with a narrow side]."""
    turns = np.asarray(turns, dtype=np.float64)
    counted = turns[turns >= 0.0]
    return {
        "close_turn_deg": float(counted.mean()) if counted.size else None,
        "close_turn_median_deg": float(np.median(counted)) if counted.size else None,
        "closes_counted": int(counted.size),
        "close_share": float(counted.size / turns.size) if turns.size else None,
    }


# --- episodes --------------------------------------------------------------------------------------------------


@torch.inference_mode()
def run_episodes(vec_env, policy, episodes: int, *, level: float | None = None) -> dict[str, np.ndarray]:
    """Run the deterministic ``policy`` (``dpg_ddpg.Policy``) for ``ceil(episodes / N)`` episodes of each world.

    Args:
        vec_env: An ``ArmVecEnv``.
        policy: Observations → actions; its perception's pose estimate is scored.
        episodes: Episodes wanted in all (rounded up to a multiple of the world count).
        level: Hold the disturbances at this intensity in [0, 1]; None draws them from Table 3.

    Returns:
        ``success`` (bool), ``drawn_occlusion`` (the ratio drawn for it), ``occlusion`` (realised, its mean) and
        ``steps`` (to the first success; the length where there was none) and ``close_turn`` (deg; -1 where no
        close came near a target with a narrow side) of each episode, ``errors_m`` (position
        error of the fused estimate [m]) and ``errors_deg`` (its orientation error [deg]) with
        ``error_occlusion`` of each counted step with the target in view, and
        ``frames``, the counted steps in all.
    """
    env = vec_env.env
    n = vec_env.num_envs
    quota = math.ceil(episodes / n)
    env.set_disturbance_level(level)
    env.reset()
    obs = vec_env.get_observations()
    device = vec_env.device
    finished = torch.zeros(n, dtype=torch.long, device=device)
    length = torch.zeros(n, dtype=torch.long, device=device)
    first = torch.zeros(n, dtype=torch.long, device=device)  # the step of the episode's first success, 0: none yet
    same_episode = torch.zeros(n, dtype=torch.bool, device=device)
    success, drawn, occlusion, steps, errors, errors_deg, error_occlusion = [], [], [], [], [], [], []
    close_turn = []
    episode_world, error_world = [], []
    worlds = torch.arange(n, device=device)
    frames = torch.zeros(n, dtype=torch.long, device=device)
    for _ in range(quota * env.max_episode_steps + 1):
        active = finished < quota
        actions, out = policy.act(obs)
        vec_env.vision_confidence_torch.copy_(out["c_vision"])
        counted = active & same_episode
        frames += counted.long()
        seen = counted & (obs["visibility"][:, 0] > 0.0)
        error_world.append(worlds[seen])
        errors.append((out["pose"] - obs["target_camera"][:, :3]).norm(dim=-1)[seen])
        degrees = orientation_error_deg(out["orientation"], obs["target_camera"][:, 3:7], obs["object_symmetry"])
        errors_deg.append(degrees[seen])
        error_occlusion.append(obs["visibility"][seen, 1].clone())
        ratio = vec_env.occlusion_ratio_torch.clone()  # the running episode's draw; the step's resets draw anew
        obs, _, dones, extras = vec_env.step(actions)
        length += 1
        succeeded = extras["success"].bool()
        first = torch.where(succeeded & (first == 0), length, first)
        ended = dones.bool() & active
        success.append(succeeded[ended])
        episode_world.append(worlds[ended])
        drawn.append(ratio[ended])
        occlusion.append(vec_env.episode_occlusion_torch[ended])  # (a mask's indexing copies)
        steps.append(torch.where(first > 0, first, length)[ended])
        close_turn.append(extras["close_turn"][ended])
        finished += ended.long()
        length = torch.where(dones.bool(), 0, length)
        first = torch.where(dones.bool(), 0, first)
        same_episode = ~dones.bool()
        if not bool((finished < quota).any()):
            break
    else:
        raise RuntimeError("the episodes did not end within their time limit")
    env.set_disturbance_level(None)
    out = {
        k: torch.cat(v).cpu().numpy()
        for k, v in {
            "success": success,
            "drawn_occlusion": drawn,
            "occlusion": occlusion,
            "steps": steps,
            "close_turn": close_turn,
            "errors_m": errors,
            "errors_deg": errors_deg,
            "error_occlusion": error_occlusion,
            "episode_world": episode_world,
            "error_world": error_world,
        }.items()
    }
    return {**out, "frames": int(frames.sum()), "frames_per_world": frames.cpu().numpy()}


EPISODE_KEYS = ("success", "drawn_occlusion", "occlusion", "steps", "close_turn", "episode_world")
STEP_KEYS = ("errors_m", "errors_deg", "error_occlusion", "error_world")


def split_blocks(episodes: dict, block_count: int) -> list[dict]:
    """The output of ``run_episodes`` over a population's env, as the outputs of each of its ``block_count`` equal
    blocks of worlds (block r: worlds ``[r·N, (r+1)·N)``, world indices made the block's own)."""
    n = episodes["frames_per_world"].size // block_count
    blocks = []
    for r in range(block_count):
        episode = episodes["episode_world"] // n == r
        step = episodes["error_world"] // n == r
        block = {k: episodes[k][episode] for k in EPISODE_KEYS} | {k: episodes[k][step] for k in STEP_KEYS}
        block["episode_world"], block["error_world"] = block["episode_world"] - r * n, block["error_world"] - r * n
        block["frames_per_world"] = episodes["frames_per_world"][r * n : (r + 1) * n]
        block["frames"] = int(block["frames_per_world"].sum())
        blocks.append(block)
    return blocks


class BlockPolicies:
    """The policies of R runs acting on their blocks of one env's worlds (block r, the worlds ``[r·N, (r+1)·N)``, by
    policy r), as one policy for ``run_episodes``: each block's actions and estimates are what its policy gives alone.
    """

    def __init__(self, policies, block_size: int):
        self.policies, self.n = list(policies), block_size

    def act(self, obs) -> tuple[torch.Tensor, dict]:
        outs = [policy.act(obs[r * self.n : (r + 1) * self.n]) for r, policy in enumerate(self.policies)]
        actions = torch.cat([a for a, _ in outs])
        return actions, {k: torch.cat([o[k] for _, o in outs]) for k in ("pose", "orientation", "c_vision")}


def load_policy(loaded: dict, vec_env, target: bool = False):
    """The deterministic policy of a checkpoint read by ``runner.read_checkpoint``, built for ``vec_env``: its online
    policy, or with ``target`` its target policy (the Polyak average, ``tau``, of the perception and the actor that
    its TD targets read)."""
    from .config import from_dict
    from .dpg_ddpg import DpgDdpg

    # No replay is needed to act: one transition per world keeps the buffer out of the way.
    config = from_dict(loaded["train_config"]).with_algorithm(buffer_capacity=vec_env.num_envs)
    alg = DpgDdpg(vec_env.get_observations(), vec_env.num_envs, vec_env.num_actions, config, vec_env.device)
    alg.load(loaded, None, True)
    alg.eval_mode()
    return alg.target_policy.eval() if target else alg.policy
