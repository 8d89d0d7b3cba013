"""Offline probe of the vision encoder f_v: how well it localises the grasp target from the depth view (and colour).

Four steps, one subcommand each:

* ``collect`` steps grasp worlds (5 s episodes) under smooth random torques — an Ornstein–Uhlenbeck process (σ 0.5,
  τ 20 steps) plus a weak pull towards the home pose — or, with ``--policy scripted``, under the scripted grasp of
  ``arm_warp.sim.scripted`` (approach, close, lift: the views of a policy that has learnt the task; every world starts
  its next episode when the plan ends), with ``--policy home`` under that grasp with the wrist kept at its home yaw
  (the fingers' turn from the object's narrow side stays as drawn), and keeps every camera frame: the depth view (and
  with ``--rgb`` the colour view), the target's pose in the camera frame and its symmetry, the turn about the vertical
  from the fingers' closing axis to the target's narrow direction and how it repeats (``closing_turn``,
  ``target_geometry.narrow_sides``' fold), the realised occlusion, the target's pixel count,
  pixel centroid and mask (from the camera's shape index; the mask bit-packed along each row), the world, episode
  and step, the label projected with the camera's pinhole and an in-view flag. Writes a ``.npz``
  (``/tmp/probe/frames.npz``: ~250 MB for 32 worlds and 1,250 steps, ~600 MB with ``--rgb``; not kept in git).
* ``train NAME`` trains an encoder (``--encoder``: ``base`` is ``arm_warp.rl.perception.VisionEncoder``, the others
  the candidates of ``probe_encoders.py``) and a pose MLP on the frames of worlds ``--holdout-worlds`` and up with
  the pose loss alone (``--aux-mask W`` adds a per-pixel loss of a target map against the camera's mask of the
  target), scores the held-out worlds every ``--eval-every`` steps (RMSE against predicting the training
  frames' mean, over all frames, those in view, and those in view by occlusion) and writes ``probe_NAME.json``;
  ``--shift PX`` trains on DrQ's random shifts of the views by up to PX pixels, each label moved with its view;
  ``--orientation W`` adds an orientation head and its loss (the learner's: ``1 − cos`` of the error under the
  object's symmetry, over the frames in view), scored in degrees against the best fixed rotation; ``--yaw W`` a yaw
  head and its loss (``1 − cos`` of its error in the fingers' turn to the narrow side times its fold, over the
  frames in view of targets with a narrow side), scored in degrees of turn against the best fixed turn and no turn;
  several ``--data`` files are joined (the held-out worlds of each score, also apart), ``--train-sources`` picks
  those whose frames train.
* ``table`` prints the Markdown table of such runs (``results/perception/README.md``); ``encoders`` that of the encoder
  comparison, with each encoder's parameters and multiply-adds a frame (``results/perception/probe_encoders.md``);
  ``scores`` every subset's scores of runs' last evaluations (by file, by camera-to-target distance).

    python scripts/analysis/probe.py collect [--worlds 32] [--steps 1250] [--seed 7] [--device cpu] [--rgb]
        [--policy random|scripted|home] [--out FRAMES.npz]
    python scripts/analysis/probe.py train NAME [--data FRAMES.npz ...] [--train-sources I ...] [--encoder base]
        [--norm raw|median|fixed] [--target xyz|xyz_std|uvz] [--coord 0|1] [--lr 1e-3] [--bs 128] [--steps 5000]
        [--minutes M] [--train-subset all|inview] [--aux-centroid W] [--aux-at centroid|label] [--aux-mask W]
        [--shift PX] [--orientation W] [--yaw W] [--rgb] [--holdout-worlds 6] [--eval-every 300] [--threads 1]
        [--out FILE.json]
    python scripts/analysis/probe.py table [NAME ...] [--dir results/perception] [--out FILE.md]
    python scripts/analysis/probe.py encoders NAME ... [--dir results/perception] [--out FILE.md]
    python scripts/analysis/probe.py scores NAME ... [--dir results/perception] [--out FILE.md]
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import numpy as np
import torch
from probe_encoders import ENCODERS  # beside this script (the script's folder is first on sys.path)
from torch import nn

from arm_warp.cli import (
    ArgumentParser,
    fail,
    positive_float,
    positive_int,
    provenance,
    quiet_warp,
    warp_device,
    write_json,
    write_text,
)
from arm_warp.rl.perception import _mlp, orientation_cosine, rotation_from_6d
from arm_warp.sensors.camera import FOV_DEG

TAN_HALF_FOV = tuple(math.tan(math.radians(f / 2)) for f in FOV_DEG)
"""tan of the camera's half field of view, horizontal and vertical (57°×43°)."""
FRAMES = os.path.join("/tmp", "probe", "frames.npz")
"""Where ``collect`` writes the frames and ``train`` reads them by default."""
RESULTS = os.path.join("results", "perception")
"""Where the probe runs' JSON files live."""
RUNS = {"A": "5eab458", "B": "5eab458", "C": "5eab458", "D": "5eab458", "E": "1ca2cb5", "F": "74994e7", "G": "d0d9dbf"}
"""The runs of ``results/perception/README.md``'s table and the commit whose ``VisionEncoder`` each trained (A–D
before the relief input; E with the mean, F the median; G F's encoder, 6,000 steps on frames collected again at its
commit); those files predate the provenance fields, which give the commit of later runs."""
FEATURE_DIM = 64
"""Width of the encoder's feature and of the pose MLP's hidden layers."""


# --- collect ----------------------------------------------------------------------------------------------------------


POLICIES = ("random", "scripted", "home")
"""``collect``'s policies: smooth random torques, the scripted grasp, and that grasp with the wrist at its home yaw."""


def closing_turn(object_quat: np.ndarray, narrow_angle: np.ndarray, tcp_quat: np.ndarray) -> np.ndarray:
    """The signed turn [rad] about the world's z from the fingers' closing axis (the TCP's x, ``tcp_quat`` (N, 4))
    to an object's narrow direction (``narrow_angle`` (N,) in its body frame at rest, ``target_geometry.narrow_sides``)
    at orientation ``object_quat`` (N, 4; quaternions x, y, z, w), both seen in the horizontal plane; in (−π, π]."""
    from scipy.spatial.transform import Rotation

    narrow = np.stack([np.cos(narrow_angle), np.sin(narrow_angle), np.zeros_like(narrow_angle)], axis=1)
    narrow = Rotation.from_quat(object_quat).apply(narrow)
    axis = Rotation.from_quat(tcp_quat).apply([1.0, 0.0, 0.0])
    turn = np.arctan2(narrow[:, 1], narrow[:, 0]) - np.arctan2(axis[:, 1], axis[:, 0])
    return (np.pi - (np.pi - turn) % (2.0 * np.pi)).astype(np.float32)


def collect(
    worlds: int,
    steps: int,
    seed: int,
    episode_length_s: float,
    device: str,
    rgb: bool = False,
    policy: str = "random",
) -> dict[str, np.ndarray]:
    """The camera frames of ``steps`` control steps of ``worlds`` grasp worlds under ``policy`` (see the module
    docstring), as arrays with a row per frame; with ``rgb`` the colour view too (uint8, as the replay stores it)."""
    import warp as wp

    from arm_warp.sim.actuation import GAINS, TORQUES
    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv
    from arm_warp.sim.observations import PROPRIO
    from arm_warp.sim.scripted import SEGMENTS, ScriptedGrasp
    from arm_warp.sim.tasks import HOME_Q

    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)}, not {policy!r}")
    plan_s = sum(duration for _, duration in SEGMENTS)
    if policy != "random" and episode_length_s < plan_s:
        raise ValueError(f"the scripted grasp's plan takes {plan_s:g} s: --episode-length-s must be at least that")

    config = EnvConfig(task="grasp", episode_length_s=episode_length_s, seed=seed, sensors=SensorConfig(camera_rgb=rgb))
    env = ArmEnv(config, worlds, device=device)
    sensing, substeps = env.sensing, env.config.substeps
    shape_body = env.model.shape_body.numpy()
    target_body = env.scene.target_body.numpy()
    home = np.array(HOME_Q, np.float32)
    rng = np.random.default_rng(0)
    ou = np.zeros((worlds, TORQUES), np.float32)
    action = np.zeros((worlds, env.action_dim), np.float32)
    action[:, TORQUES : TORQUES + GAINS] = 1 / 3
    kept: dict[str, list[np.ndarray]] = {
        k: [] for k in ("depth", "target", "symmetry", "occlusion", "target_px", "centroid", "mask", "turn", "fold")
    }
    if rgb:
        kept["rgb"] = []
    kept.update(world=[], episode=[], episode_step=[])
    mode = {"scripted": "aligned", "home": "home"}.get(policy)
    controller = ScriptedGrasp(env, mode=mode) if mode else None
    narrow_angle, narrow_fold = env.task.narrow_sides()
    start = time.time()
    for k in range(steps):
        pattern = sensing.pattern(k * substeps, substeps)  # the env's physics clock: k steps of a fresh env
        if controller is not None:
            if controller.finished:  # every world starts its next episode at once, as scripted_grasp.py's rounds
                env.reset()
                controller = ScriptedGrasp(env, mode=mode)
            env.step(controller.act())
        else:
            p = env.proprio.numpy()
            q, qd = p[:, PROPRIO["joint_pos"]], p[:, PROPRIO["joint_vel"]]
            # Ornstein–Uhlenbeck: τ 20 steps, stationary std 0.5.
            ou += 0.05 * (-ou) + 0.5 * math.sqrt(2 * 0.05) * rng.normal(size=(worlds, TORQUES)).astype(np.float32)
            action[:, :TORQUES] = np.clip(ou - 1.5 * (q - home) - 0.1 * qd, -1, 1)
            env.step(wp.array(action, dtype=float, device=device))
        if not any(camera_due for _, camera_due, _ in pattern):
            continue
        groups = env.observations()
        shape = sensing.camera.shape_index.numpy().astype(np.int64)  # (worlds, height, width)
        body = np.where(shape < len(shape_body), shape_body[np.clip(shape, 0, len(shape_body) - 1)], -2)
        mask = body == target_body[:, None, None]
        rows = np.arange(mask.shape[1])[None, :, None]
        cols = np.arange(mask.shape[2])[None, None, :]
        count = mask.sum((1, 2))
        centroid = np.stack([(mask * cols).sum((1, 2)), (mask * rows).sum((1, 2))], 1) / np.maximum(count, 1)[:, None]
        kept["depth"].append(groups["depth"].numpy()[:, 0].astype(np.float16))
        if rgb:
            kept["rgb"].append(np.round(groups["rgb"].numpy() * 255).astype(np.uint8))
        kept["target"].append(groups["target_camera"].numpy().copy())
        kept["symmetry"].append(env.object_symmetry.numpy().copy())
        variant = env.disturbances.variant.numpy()
        tcp_quat = env.proprio.numpy()[:, PROPRIO["tcp_quat"]]
        kept["turn"].append(closing_turn(env.privileged.numpy()[:, 3:7], narrow_angle[variant], tcp_quat))
        kept["fold"].append(narrow_fold[variant])
        kept["occlusion"].append(env.occlusion.numpy().copy())
        kept["target_px"].append(count)
        kept["centroid"].append(centroid)
        kept["mask"].append(np.packbits(mask, axis=-1))
        kept["world"].append(np.arange(worlds))
        kept["episode"].append(env.episode.numpy().copy())
        kept["episode_step"].append(env.episode_step.numpy().copy())
        if len(kept["depth"]) % 30 == 1:  # every 30 frames (the camera runs at 30 Hz: every second)
            print(
                f"step {k}, {time.time() - start:.0f} s, target visible (px > 0) {(count > 0).mean():.2f}", flush=True
            )
    if not kept["depth"]:
        raise ValueError(f"no camera frame in {steps} control steps; take more steps")
    frames = {k: np.concatenate(v) for k, v in kept.items()}
    height, width = frames["depth"].shape[1:]
    x, y, z = frames["target"][:, 0], frames["target"][:, 1], frames["target"][:, 2]
    u = x / np.maximum(-z, 1e-6) / TAN_HALF_FOV[0]
    v = y / np.maximum(-z, 1e-6) / TAN_HALF_FOV[1]
    frames["inview"] = (z < 0) & (np.abs(u) < 1) & (np.abs(v) < 1)
    frames["proj"] = np.stack([(u + 1) / 2 * width - 0.5, (1 - v) / 2 * height - 0.5], 1)
    return frames


def run_collect(args) -> int:
    frames = collect(args.worlds, args.steps, args.seed, args.episode_length_s, args.device, args.rgb, args.policy)
    frames["provenance"] = np.array(json.dumps(provenance(args.device)))
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    partial = args.out + ".partial.npz"
    np.savez(partial, **frames)
    os.replace(partial, args.out)
    n, visible = len(frames["world"]), (frames["target_px"] > 0).mean()
    print(f"saved {n} frames to {args.out}: in view {frames['inview'].mean():.2f}, visible (px > 0) {visible:.2f}")
    return 0


# --- train ------------------------------------------------------------------------------------------------------------


def load_frames(path: str) -> dict[str, np.ndarray]:
    """The arrays of a ``collect`` file (one clear error if it is missing or lacks one)."""
    with np.load(path) as f:
        frames = {k: f[k] for k in f.files}
    needed = {"depth", "target", "occlusion", "target_px", "world", "inview"}
    if missing := needed - set(frames):
        raise ValueError(f"{path} lacks {', '.join(sorted(missing))}: not a probe.py collect file")
    return frames


def frames_provenance(frames: dict[str, np.ndarray]) -> dict | None:
    """What ``collect`` recorded of its making, or None for a file written before it did."""
    return json.loads(str(frames["provenance"])) if "provenance" in frames else None


def join_frames(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The frames of several ``collect`` files as one set, each frame's file in ``source`` (0, 1, … in the order
    given); the arrays all of them have. Each file keeps its own world numbers, so ``--holdout-worlds`` holds out
    worlds 0 … N−1 of every file."""
    if len({f["depth"].shape[1:] for f in parts}) > 1:
        raise ValueError("the --data files' views differ in size: collect them with the same camera")
    keys = set.intersection(*(set(f) for f in parts)) - {"provenance"}
    frames = {k: np.concatenate([f[k] for f in parts]) for k in sorted(keys)}
    frames["source"] = np.concatenate([np.full(len(f["world"]), i) for i, f in enumerate(parts)])
    return frames


class Labels:
    """The target's encoding for the pose MLP (``--target``): ``xyz`` as is, ``xyz_std`` standardised, ``uvz`` image
    coordinates and depth; standardised with the training frames' mean and std (``xyz``: mean only)."""

    def __init__(self, kind: str, target: np.ndarray, fit: np.ndarray):
        self.kind = kind
        y = self._encode(target)
        if kind == "uvz":
            y = np.clip(y, -3, 3)
        self.mean = y[fit].mean(0)
        self.std = y[fit].std(0) if kind in ("xyz_std", "uvz") else np.ones(3, np.float32)
        self.normalised = torch.from_numpy(((y - self.mean) / self.std).astype(np.float32))

    def _encode(self, t: np.ndarray) -> np.ndarray:
        if self.kind == "uvz":
            z = -t[:, 2]
            return np.stack([t[:, 0] / z / TAN_HALF_FOV[0], t[:, 1] / z / TAN_HALF_FOV[1], (z - 0.45) * 5], 1)
        return t

    def decode(self, y: np.ndarray) -> np.ndarray:
        y = y * self.std + self.mean
        if self.kind == "uvz":
            z = y[:, 2] / 5 + 0.45
            return np.stack([y[:, 0] * TAN_HALF_FOV[0] * z, y[:, 1] * TAN_HALF_FOV[1] * z, -z], 1)
        return y


def preprocess(x: torch.Tensor, norm: str, coord: bool) -> torch.Tensor:
    """The encoder's input from depth in metres: ``raw`` as is, ``fixed`` (d − 0.4) · 10, ``median`` about each
    image's valid median, · 10 (0 where invalid); with ``coord`` two channels of pixel position added."""
    if norm == "fixed":
        x = torch.where(x > 0, (x - 0.4) * 10, torch.zeros_like(x))
    elif norm == "median":
        flat = x.flatten(1)
        level = torch.stack([r[r > 0].median() if (r > 0).any() else torch.tensor(0.4) for r in flat])
        x = torch.where(x > 0, (x - level[:, None, None, None]) * 10, torch.zeros_like(x))
    if coord:
        b, _, h, w = x.shape
        yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        x = torch.cat([x, xx.expand(b, 1, h, w), yy.expand(b, 1, h, w)], 1)
    return x


def shift_frames(
    depth: torch.Tensor, xyz: torch.Tensor, offsets: torch.Tensor, pad: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """DrQ's random shift with the label moved along: each view ``(B, C, H, W)`` (depth first) padded by ``pad`` pixels
    (edges replicated) and cropped back at ``offsets`` ``(B, 2)`` (column, row, each in [0, 2·pad]), so that its
    content moves ``pad − offset`` pixels right and down; the target's camera-frame position ``xyz`` ``(B, 3)`` [m]
    moves at its own depth so that the pinhole projects it where its pixels now lie (a view of a camera with the
    principal point moved, whose depth values are those of the frame); returns the views, the positions and the
    content's shift in normalised image coordinates ``(B, 2)`` (x right, y down)."""
    b, _, height, width = depth.shape
    padded = nn.functional.pad(depth, (pad, pad, pad, pad), mode="replicate")
    rows = offsets[:, 1, None] + torch.arange(height)
    cols = offsets[:, 0, None] + torch.arange(width)
    views = padded[torch.arange(b)[:, None, None], :, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)
    moved = 2.0 * (pad - offsets).to(xyz.dtype) / torch.tensor([width, height], dtype=xyz.dtype)
    d = -xyz[:, 2]
    delta = torch.stack([moved[:, 0] * TAN_HALF_FOV[0] * d, -moved[:, 1] * TAN_HALF_FOV[1] * d, torch.zeros_like(d)], 1)
    return views, xyz + delta, moved


DISTANCE_BINS = (0.2, 0.35)
"""Edges of the camera-to-target distance bins of the in-view scores [m]."""


def subsets(frames: dict[str, np.ndarray], rows) -> dict[str, np.ndarray]:
    """The frames ``rows`` (a mask) split as the scores are: all, in view, in view by occlusion, pixel count and
    camera-to-target distance, and in view by the fold of the target's narrow side where the frames keep it; with
    frames of several files also all, in view and in view at occlusion < 0.2 of each file (``NAME@I``, I its place
    among ``--data``)."""
    inview, occlusion, pixels = frames["inview"], frames["occlusion"], frames["target_px"]
    distance = np.linalg.norm(frames["target"][:, :3], axis=1)
    near, far = DISTANCE_BINS
    out = {
        "all": rows,
        "inview": rows & inview,
        "inview_occ<0.2": rows & inview & (occlusion < 0.2),
        "inview_occ>=0.2": rows & inview & (occlusion >= 0.2),
        "inview_px>=30_occ<0.2": rows & inview & (occlusion < 0.2) & (pixels >= 30),
        f"inview_dist<{near:g}": rows & inview & (distance < near),
        f"inview_dist{near:g}-{far:g}": rows & inview & (distance >= near) & (distance < far),
        f"inview_dist>={far:g}": rows & inview & (distance >= far),
    }
    if "fold" in frames:  # the targets with a narrow side, by how it repeats (a box's footprint, a lying cylinder)
        for k in (2, 4):
            out[f"inview_fold{k}"] = rows & inview & (frames["fold"] == k)
    source = frames.get("source")
    if source is not None and source.max() > 0:
        for i in range(int(source.max()) + 1):
            for name in ("all", "inview", "inview_occ<0.2"):
                out[f"{name}@{i}"] = out[name] & (source == i)
    return out


def _rmse(error: np.ndarray) -> tuple[float, list[float]]:
    """RMSE of the 3-d errors and per axis [mm] (NaN for no errors)."""
    if not len(error):
        return math.nan, [math.nan] * 3
    return float(1000 * np.sqrt((error**2).sum(1).mean())), [float(v) for v in 1000 * np.sqrt((error**2).mean(0))]


def score(
    prediction: np.ndarray, frames: dict[str, np.ndarray], test: np.ndarray, train: np.ndarray, prior=None
) -> dict:
    """RMSE and median error of ``prediction`` (of the ``test`` frames) and the RMSE of the training frames' mean,
    per subset [mm]; with ``prior`` (an encoder's own position estimate of the same frames) its RMSE too."""
    target = frames["target"][:, :3]
    res = {}
    held_out = subsets(frames, test)
    fitted = subsets(frames, train)
    for name, rows in held_out.items():
        pick = rows[test]
        error = prediction[pick] - target[rows]
        # the mean of the training frames of the same subset; of one file's subset, of every file's
        fit_rows = fitted[name.split("@")[0]]
        base = (target[fit_rows].mean(0) if fit_rows.any() else np.full(3, np.nan)) - target[rows]
        rmse, axes = _rmse(error)
        mean_rmse, mean_axes = _rmse(base)
        res[name] = {
            "n": int(rows.sum()),
            "rmse_mm": rmse,
            "axis_mm": axes,
            "mean_mm": mean_rmse,
            "mean_axis_mm": mean_axes,
            "median_mm": float(1000 * np.median(np.linalg.norm(error, axis=1))) if len(error) else math.nan,
        }
        if prior is not None:
            res[name]["prior_rmse_mm"] = _rmse(prior[pick] - target[rows])[0]
    return res


def fixed_orientation(quaternion: torch.Tensor, symmetry: torch.Tensor, steps: int = 300) -> torch.Tensor:
    """The one rotation (3, 3) that minimises the mean orientation loss (``1 − orientation_cosine``) over frames of
    targets at ``quaternion`` (N, 4) with ``symmetry`` (N,): the orientation score's baseline, as the training frames'
    mean is the position's. Adam from the identity's 6-D vector, on up to 4,096 of the frames."""
    pick = torch.randperm(len(quaternion), generator=torch.Generator().manual_seed(0))[:4096]
    q, sym = quaternion[pick], symmetry[pick]
    x = torch.tensor([[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]], requires_grad=True)
    optimizer = torch.optim.Adam([x], lr=0.05)
    for _ in range(steps):
        loss = (1.0 - orientation_cosine(rotation_from_6d(x).expand(len(q), 3, 3), q, sym)).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return rotation_from_6d(x.detach())[0]


def score_orientation(res: dict, degrees: np.ndarray, frames: dict, test: np.ndarray, constant: torch.Tensor) -> None:
    """Add to each in-view subset of ``res`` the mean orientation error [deg] of its held-out frames (``degrees``, of
    the ``test`` frames in order) and that of the fixed rotation ``constant`` (``fixed_orientation``)."""
    quaternion = torch.from_numpy(frames["target"][:, 3:7].astype(np.float32))
    symmetry = torch.from_numpy(frames["symmetry"].astype(np.int64))
    for name, rows in subsets(frames, test).items():
        if not name.startswith("inview") or not rows.any():
            continue
        cosine = orientation_cosine(constant.expand(int(rows.sum()), 3, 3), quaternion[rows], symmetry[rows])
        res[name]["orientation_deg"] = float(degrees[rows[test]].mean())
        res[name]["orientation_fixed_deg"] = float(torch.rad2deg(torch.acos(cosine)).mean())


def fold_angle(turn: np.ndarray, fold: np.ndarray) -> np.ndarray:
    """The fingers' turn ``turn`` [rad] (``closing_turn``) as the angle the yaw head estimates, ``fold · turn`` (the
    fold of ``target_geometry.narrow_sides``: a box's footprint repeats every 90°, a lying cylinder's every 180°)."""
    return np.asarray(fold, dtype=np.float64) * np.asarray(turn, dtype=np.float64)


def yaw_error_deg(estimate: np.ndarray, turn: np.ndarray, fold: np.ndarray) -> np.ndarray:
    """The error [deg] of estimates ``estimate`` of ``fold_angle`` [rad], as a turn of the fingers: the wrapped
    difference over the fold, at most 180° / fold."""
    difference = np.asarray(estimate, dtype=np.float64) - fold_angle(turn, fold)
    return np.degrees(np.abs(np.angle(np.exp(1j * difference))) / fold)


def fixed_yaw(turn: np.ndarray, fold: np.ndarray) -> dict[int, float]:
    """For each fold, the one estimate of ``fold_angle`` that the frames ``turn``, ``fold`` best agree with in
    cosine (their circular mean): the yaw score's baseline, as the training frames' mean is the position's."""
    angle = fold_angle(turn, fold)
    return {int(k): float(np.angle(np.exp(1j * angle[fold == k]).mean())) for k in np.unique(fold)}


def score_yaw(res: dict, degrees: np.ndarray, frames: dict, test: np.ndarray, constant: dict[int, float]) -> None:
    """Add to each in-view subset of ``res`` the mean turn error [deg] of its held-out frames with a narrow side
    (``degrees``, of those ``test`` frames in order), that of the fixed estimates ``constant`` (``fixed_yaw``) and
    that of no turn (the fingers as they are), and how many frames those are."""
    turn, fold = frames["turn"], frames["fold"]
    scored = test & frames["inview"] & (fold > 0)
    for name, rows in subsets(frames, test).items():
        rows = rows & (fold > 0)
        if not name.startswith("inview") or not rows.any():
            continue
        fixed = np.array([constant.get(int(k), 0.0) for k in fold[rows]])
        res[name]["yaw_n"] = int(rows.sum())
        res[name]["yaw_deg"] = float(degrees[rows[scored]].mean())
        res[name]["yaw_fixed_deg"] = float(yaw_error_deg(fixed, turn[rows], fold[rows]).mean())
        res[name]["yaw_zero_deg"] = float(yaw_error_deg(np.zeros(int(rows.sum())), turn[rows], fold[rows]).mean())


def train(args, frames: dict[str, np.ndarray], sources: list) -> dict:
    """Train the probe (module docstring) on ``frames`` (of ``sources``: what ``collect`` recorded of each
    ``--data`` file); write ``args.out`` at every evaluation; return what it wrote."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    depth = torch.from_numpy(frames["depth"].astype(np.float32))[:, None]  # (N, 1, H, W)
    height, width = depth.shape[2:]
    if args.rgb and "rgb" not in frames:
        raise ValueError(f"--rgb needs frames collected with --rgb; {' '.join(args.data)} has the depth alone")
    if args.rgb and args.norm != "raw":
        raise ValueError("--rgb gives the encoder the depth in metres, as the learner does: use --norm raw")
    colour = torch.from_numpy(frames["rgb"]) if args.rgb else None  # (N, 3, H, W) uint8
    if args.aux_mask > 0.0 and "mask" in frames:  # (N, 1, H, W) uint8, 1 where a pixel shows the target
        target_mask = torch.from_numpy(np.unpackbits(frames["mask"], axis=-1, count=width)[:, None])

    def views_of(j):
        """The encoder's views of frames ``j``: the depth [m], then with ``--rgb`` the colour in [0, 1]."""
        return depth[j] if colour is None else torch.cat([depth[j], colour[j].float() / 255.0], dim=1)

    test = frames["world"] < args.holdout_worlds
    train_rows = ~test
    if args.train_sources is not None:
        if min(args.train_sources) < 0 or max(args.train_sources) >= len(args.data):
            raise ValueError(f"--train-sources counts from 0 among the {len(args.data)} --data files")
        train_rows &= np.isin(frames.get("source", np.zeros(len(train_rows), int)), args.train_sources)
    fit = train_rows & (frames["inview"] if args.train_subset == "inview" else True)
    if not fit.any() or not test.any():
        raise ValueError(f"--holdout-worlds {args.holdout_worlds} leaves no training or no held-out frames")
    maps = [name for name, encoder in ENCODERS.items() if hasattr(encoder, "mask_loss")]  # those with a target map
    if args.encoder in maps and args.target == "uvz":
        raise ValueError(f"--encoder {args.encoder} gives a position prior in metres: use --target xyz or xyz_std")
    if args.aux_centroid < 0.0:
        raise ValueError(f"--aux-centroid is a loss weight, 0 or more, not {args.aux_centroid}")
    if args.aux_centroid > 0.0 and args.encoder not in maps:
        raise ValueError(f"--aux-centroid trains a target map: --encoder {' or '.join(maps)}")
    if args.aux_mask < 0.0:
        raise ValueError(f"--aux-mask is a loss weight, 0 or more, not {args.aux_mask}")
    if args.aux_mask > 0.0 and args.encoder not in maps:
        raise ValueError(f"--aux-mask trains a target map: --encoder {' or '.join(maps)}")
    if args.aux_mask > 0.0 and "mask" not in frames:
        raise ValueError(f"--aux-mask needs the frames' 'mask', which {' '.join(args.data)} lacks: collect them again")
    if args.shift < 0:
        raise ValueError(f"--shift is a number of pixels, 0 or more, not {args.shift}")
    if args.shift > 0 and args.target == "uvz":
        raise ValueError("--shift moves the labels in metres: use --target xyz or xyz_std")
    # where the target map is pulled, in normalised image coordinates (x right, y down, in [-1, 1]): the visible
    # pixels' centroid, or the label's own projection
    key = {"centroid": "centroid", "label": "proj"}[args.aux_at]
    if key not in frames:
        raise ValueError(f"--aux-at {args.aux_at} needs the frames' {key!r}, which {' '.join(args.data)} lacks")
    at = frames[key]
    map_target = torch.from_numpy((2 * (at + 0.5) / [width, height] - 1).astype(np.float32))
    # frames whose map is pulled: the target visible, and at the label its projection inside the view
    pulled = torch.from_numpy((frames["target_px"] > 0) & (frames["inview"] if args.aux_at == "label" else True))
    if args.orientation < 0.0:
        raise ValueError(f"--orientation is a loss weight, 0 or more, not {args.orientation}")
    if args.orientation > 0.0 and "symmetry" not in frames:
        raise ValueError(
            f"--orientation needs the frames' 'symmetry', which {' '.join(args.data)} lacks: collect again"
        )
    if args.yaw < 0.0:
        raise ValueError(f"--yaw is a loss weight, 0 or more, not {args.yaw}")
    if args.yaw > 0.0 and "turn" not in frames:
        raise ValueError(f"--yaw needs the frames' 'turn' and 'fold', which {' '.join(args.data)} lacks: collect again")
    labels = Labels(args.target, frames["target"][:, :3], fit)
    fit_idx, test_idx = np.flatnonzero(fit), np.flatnonzero(test)
    encoder = ENCODERS[args.encoder](1 + 3 * args.rgb + 2 * args.coord, height, width, FEATURE_DIM)
    head = _mlp(FEATURE_DIM, FEATURE_DIM, 3)
    orient = _mlp(FEATURE_DIM, FEATURE_DIM, 6)
    """The orientation head (``--orientation``): a rotation from the 6-D representation, as the learner's."""
    turner = _mlp(FEATURE_DIM, FEATURE_DIM, 2)
    """The yaw head (``--yaw``): (cos, sin) of ``fold_angle``, the fingers' turn to the narrow side times its fold."""
    parameters = [*encoder.parameters(), *head.parameters()]
    parameters += [*(orient.parameters() if args.orientation else []), *(turner.parameters() if args.yaw else [])]
    optimizer = torch.optim.Adam(parameters, lr=args.lr)
    if args.orientation:
        quaternion = torch.from_numpy(frames["target"][:, 3:7].astype(np.float32))
        symmetry = torch.from_numpy(frames["symmetry"].astype(np.int64))
        inview = torch.from_numpy(frames["inview"])
        constant = fixed_orientation(quaternion[fit & frames["inview"]], symmetry[fit & frames["inview"]])
    if args.yaw:
        folded = fold_angle(frames["turn"], frames["fold"])
        yaw_goal = torch.from_numpy(np.stack([np.cos(folded), np.sin(folded)], 1).astype(np.float32))
        yaw_rows = torch.from_numpy(frames["inview"] & (frames["fold"] > 0))
        yaw_fit = fit & frames["inview"] & (frames["fold"] > 0)
        yaw_constant = fixed_yaw(frames["turn"][yaw_fit], frames["fold"][yaw_fit])
    mean, std = torch.from_numpy(labels.mean.astype(np.float32)), torch.from_numpy(labels.std.astype(np.float32))
    xyz = torch.from_numpy(frames["target"][:, :3].astype(np.float32))
    shifts = np.random.default_rng(1)  # apart from the batches' stream: --shift 0 draws the batches it always drew

    def model(x, with_feature: bool = False):
        """The normalised estimate: the pose MLP on the feature, plus an encoder's own position prior (``geo``); with
        ``with_feature`` the feature too."""
        feature, _ = encoder(preprocess(x, args.norm, args.coord))
        y = head(feature)
        prior = getattr(encoder, "xyz", None)
        y = y if prior is None else y + (prior - mean) / std
        return (y, feature) if with_feature else y

    def predict(idx):
        """The decoded estimates of frames ``idx``, and the encoder's own prior of them (None without one)."""
        out, priors, degrees, yaws = [], [], [], []
        with torch.no_grad():
            for i in range(0, len(idx), 512):
                j = idx[i : i + 512]
                y, feature = model(views_of(j), with_feature=True)
                out.append(y.numpy())
                if args.orientation:
                    cosine = orientation_cosine(rotation_from_6d(orient(feature)), quaternion[j], symmetry[j])
                    degrees.append(torch.rad2deg(torch.acos(cosine)).numpy())
                if args.yaw:
                    keep = yaw_rows[j].numpy()
                    u = turner(feature[keep]).numpy()
                    estimate = np.arctan2(u[:, 1], u[:, 0])
                    yaws.append(yaw_error_deg(estimate, frames["turn"][j[keep]], frames["fold"][j[keep]]))
                if getattr(encoder, "xyz", None) is not None:
                    priors.append(encoder.xyz.numpy())
        self_prior = np.concatenate(priors) if priors else None
        decoded = labels.decode(np.concatenate(out))
        return decoded, self_prior, np.concatenate(degrees) if degrees else None, np.concatenate(yaws) if yaws else None

    n_encoder = sum(p.numel() for p in encoder.parameters())
    n_head = sum(p.numel() for p in head.parameters())
    print(args.name, args.encoder, "encoder params", n_encoder, "head params", n_head, flush=True)
    settings = {k: v for k, v in vars(args).items() if k not in ("func", "command")}
    out = {
        **provenance("cpu"),
        "frames": sources[0] if len(sources) == 1 else sources,
        "args": settings,
        "encoder_params": n_encoder,
        "head_params": n_head,
        "log": [],
    }
    start, train_s = time.time(), 0.0
    for step in range(1, args.steps + 1):
        tick = time.perf_counter()
        j = rng.choice(fit_idx, args.bs)
        views, goal, where = views_of(j), labels.normalised[j], map_target[j]
        if args.aux_mask > 0.0:  # the mask rides behind the views' channels, shifted with them
            views = torch.cat([views, target_mask[j].float()], dim=1)
        if args.shift > 0:
            offsets = torch.from_numpy(shifts.integers(0, 2 * args.shift + 1, size=(args.bs, 2)))
            views, moved_xyz, moved = shift_frames(views, xyz[j], offsets, args.shift)
            goal, where = goal + (moved_xyz - xyz[j]) / std, where + moved
        if args.aux_mask > 0.0:
            views, seen_mask = views[:, :-1], views[:, -1:]
        y, feature = model(views, with_feature=True)
        loss = ((y - goal) ** 2).mean()
        if args.orientation:  # over the batch's frames in view, as the learner's orientation loss
            cosine = orientation_cosine(rotation_from_6d(orient(feature)), quaternion[j], symmetry[j])
            weight = inview[j].float()
            loss = loss + args.orientation * ((1.0 - cosine) * weight).sum() / weight.sum().clamp(min=1.0)
        if args.yaw:  # over the batch's frames in view of targets with a narrow side
            u = nn.functional.normalize(turner(feature), dim=1)
            cosine, weight = (u * yaw_goal[j]).sum(1), yaw_rows[j].float()
            loss = loss + args.yaw * ((1.0 - cosine) * weight).sum() / weight.sum().clamp(min=1.0)
        if args.aux_centroid > 0.0:  # the target map on the target's visible pixels' centroid or its projection
            loss = loss + args.aux_centroid * encoder.heatmap_loss(where, pulled[j])
        if args.aux_mask > 0.0:
            loss = loss + args.aux_mask * encoder.mask_loss(seen_mask)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        train_s += time.perf_counter() - tick
        out_of_time = time.time() - start > args.minutes * 60
        if step % args.eval_every == 0 or step == args.steps or out_of_time:
            prediction, prior, degrees, yaws = predict(test_idx)
            res = score(prediction, frames, test, train_rows, prior=prior)
            if degrees is not None:
                score_orientation(res, degrees, frames, test, constant)
            if yaws is not None:
                score_yaw(res, yaws, frames, test, yaw_constant)
            entry = {"step": step, "t": time.time() - start, "train_s": train_s, "s_per_step": train_s / step}
            out["log"].append({**entry, "loss": loss.item(), "res": res})
            scores = " | ".join(
                f"{k}: {v['rmse_mm']:.0f} (mean {v['mean_mm']:.0f}, n={v['n']}) axis "
                f"{np.round(v['axis_mm']).astype(int).tolist()}"
                + (
                    f" {v['orientation_deg']:.1f}° (fixed {v['orientation_fixed_deg']:.1f}°)"
                    if "orientation_deg" in v
                    else ""
                )
                + (f" turn {v['yaw_deg']:.1f}° (fixed {v['yaw_fixed_deg']:.1f}°)" if "yaw_deg" in v else "")
                for k, v in res.items()
                if v["n"]
            )
            timing = f"{entry['t']:.0f}s {entry['s_per_step']:.3f}s/step"
            print(f"{args.name} step {step} {timing} loss {loss.item():.4f} | {scores}", flush=True)
            write_json(args.out, out)
            if out_of_time:
                break
    return out


def run_train(args) -> int:
    if args.out is None:
        args.out = os.path.join(RESULTS, f"probe_{args.name}.json")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    parts = [load_frames(path) for path in args.data]
    sources = [frames_provenance(f) for f in parts]
    frames = parts[0] if len(parts) == 1 else join_frames(parts)
    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        train(args, frames, sources)
    finally:
        torch.set_num_threads(threads)
    return 0


# --- tables -----------------------------------------------------------------------------------------------------------


def _load_run(directory: str, name: str) -> dict:
    with open(os.path.join(directory, f"probe_{name}.json"), encoding="utf-8") as f:
        return json.load(f)


def runs_table(directory: str, names: list[str]) -> str:
    """The Markdown table of the probe runs ``names`` (``probe_NAME.json`` in ``directory``), a row per evaluation."""
    lines = [
        "| run | encoder at | input | target | coords added | steps | all | in view | in view, mean "
        "| in view, occl. < 0.2 | in view x, y, z |",
        "|---" * 11 + "|",
    ]
    for name in names:
        run = _load_run(directory, name)
        commit = run["git_commit"][:7] if "git_commit" in run else RUNS.get(name, "unknown")
        a = run["args"]
        for e in run["log"]:
            r = e["res"]
            axes = ", ".join(f"{v:.0f}" for v in r["inview"]["axis_mm"])
            lines.append(
                f"| {name} | `{commit}` | {a['norm']} | {a['target']} | {a['coord']} | {e['step']} | "
                f"{r['all']['rmse_mm']:.0f} | {r['inview']['rmse_mm']:.0f} | {r['inview']['mean_mm']:.0f} | "
                f"{r['inview_occ<0.2']['rmse_mm']:.0f} | {axes} |"
            )
    return "\n".join(lines) + "\n"


def multiply_adds(encoder: nn.Module, channels: int, height: int, width: int) -> int:
    """Multiply-adds of the convolutions and linears of one forward pass of one frame (forward hooks)."""
    total = 0

    def hook(m, inputs, output):
        nonlocal total
        if isinstance(m, nn.Conv2d):
            total += output.numel() * m.in_channels // m.groups * m.kernel_size[0] * m.kernel_size[1]
        else:
            total += output.numel() * m.in_features

    hooks = [m.register_forward_hook(hook) for m in encoder.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    with torch.no_grad():
        encoder(torch.rand(1, channels, height, width) * 0.3 + 0.3)
    for h in hooks:
        h.remove()
    return total


def encoders_table(directory: str, names: list[str], height: int, width: int) -> str:
    """The Markdown table of the encoder comparison: each run's encoder, its size and cost, and its scores; where
    every run scored them, also the frames it trained on, the median error in view, its training subset and
    auxiliary weight (and its ``--shift`` where a run shifted its views), and the RMSE of an encoder's own position
    prior (``geo``)."""
    runs = {name: _load_run(directory, name) for name in names}
    detailed = all("median_mm" in run["log"][-1]["res"]["inview"] for run in runs.values())
    shifted = detailed and any(run["args"].get("shift", 0) for run in runs.values())
    header = (
        "| run | encoder | params (enc + head) | MMAC/frame | s/step (bs 128, 1 CPU thread) | step | all | in view "
        "| in view, occl. < 0.2 | in view x, y, z |"
    )
    if detailed:
        shift = " shift [px] |" if shifted else ""
        header += f" frames | trained on | aux. |{shift} in view, median | prior, in view |"
    lines = [header, "|---" * (10 + 5 * detailed + shifted) + "|"]
    for name, run in runs.items():
        a = run["args"]
        kind, channels = a.get("encoder", "base"), 1 + 3 * a.get("rgb", False) + 2 * a.get("coord", 0)
        shown = kind + (" (RGB-D)" if a.get("rgb") else "")
        macs = multiply_adds(ENCODERS[kind](channels, height, width, FEATURE_DIM), channels, height, width) / 1e6
        per_step = run["log"][-1]["s_per_step"]
        for e in run["log"]:
            r = e["res"]
            ax = r["inview"]["axis_mm"]
            line = (
                f"| {name} | {shown} | {run['encoder_params']} + {run['head_params']} | {macs:.1f} | {per_step:.3f} | "
                f"{e['step']} | {r['all']['rmse_mm']:.0f} | {r['inview']['rmse_mm']:.0f} | "
                f"{r['inview_occ<0.2']['rmse_mm']:.0f} | {ax[0]:.0f}, {ax[1]:.0f}, {ax[2]:.0f} |"
            )
            if detailed:
                prior = r["inview"].get("prior_rmse_mm")
                line += (
                    f" {_data(a)} | {a['train_subset']} | {_aux(a)} | "
                    + (f"{a.get('shift', 0)} | " if shifted else "")
                    + f"{r['inview']['median_mm']:.0f} | {'–' if prior is None else f'{prior:.0f}'} |"
                )
            lines.append(line)
    return "\n".join(lines) + "\n"


def _aux(args: dict) -> str:
    """The aux. column: the target map's loss weight, and where it pulls when not the visible pixels' centroid; the
    mask loss's weight where a run had one."""
    weight = f"{args.get('aux_centroid', 0.0):g}"
    shown = weight if args.get("aux_at", "centroid") == "centroid" else f"{weight} at the label"
    return shown + (f"; mask {args['aux_mask']:g}" if args.get("aux_mask", 0.0) else "")


def _data(args: dict) -> str:
    """The frames a run read, by file name (of several, those that trained marked ``*``)."""
    files = [args["data"]] if isinstance(args["data"], str) else args["data"]  # (one path, before several were taken)
    if len(files) == 1:
        return os.path.basename(files[0])
    trained = args.get("train_sources") or range(len(files))
    return " + ".join(os.path.basename(f) + "*" * (i in trained) for i, f in enumerate(files))


def _emit(text: str, out: str | None) -> int:
    if out:
        write_text(out, text)
    print(text, end="")
    return 0


def scores_table(directory: str, names: list[str]) -> str:
    """The Markdown table of each run's last evaluation, a row per scored subset: its frames, the RMSE and median
    error of the estimate and the RMSE of the training frames' mean [mm]; where a run trained an orientation head,
    its mean error and the best fixed rotation's [deg]; where one trained a yaw head, the frames it scores (those with
    a narrow side) and its mean turn error, the best fixed turn's and no turn's [deg]."""
    lasts = {name: _load_run(directory, name)["log"][-1] for name in names}
    oriented = any("orientation_deg" in r for last in lasts.values() for r in last["res"].values())
    yawed = any("yaw_deg" in r for last in lasts.values() for r in last["res"].values())
    head = "| run | step | frames | n | RMSE | median | mean's RMSE |"
    head += " orientation [deg] | fixed rotation's [deg] |" if oriented else ""
    head += " frames with a narrow side | turn [deg] | fixed turn's [deg] | no turn's [deg] |" if yawed else ""
    lines = [head, "|---" * (7 + 2 * oriented + 4 * yawed) + "|"]
    for name, last in lasts.items():
        for subset, r in last["res"].items():
            cells = [f"{r[k]:.0f}" if math.isfinite(r[k]) else "–" for k in ("rmse_mm", "median_mm", "mean_mm")]
            if oriented:
                cells += [f"{r[k]:.1f}" if k in r else "–" for k in ("orientation_deg", "orientation_fixed_deg")]
            if yawed:
                cells += [str(r.get("yaw_n", "–"))]
                cells += [f"{r[k]:.1f}" if k in r else "–" for k in ("yaw_deg", "yaw_fixed_deg", "yaw_zero_deg")]
            lines.append(f"| {name} | {last['step']} | {subset} | {r['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run_scores(args) -> int:
    return _emit(scores_table(args.dir, args.names), args.out)


def run_table(args) -> int:
    return _emit(runs_table(args.dir, args.names or list(RUNS)), args.out)


def run_encoders(args) -> int:
    return _emit(encoders_table(args.dir, args.names, args.height, args.width), args.out)


# --- command line -----------------------------------------------------------------------------------------------------


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="probe.py", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)

    c = commands.add_parser("collect", help="camera frames and labels from grasp worlds under random torques")
    c.add_argument("--worlds", type=positive_int, default=32)
    c.add_argument("--steps", type=positive_int, default=1250, help="control steps (default: 1250)")
    c.add_argument("--seed", type=int, default=7)
    c.add_argument("--episode-length-s", type=positive_float, default=5.0)
    c.add_argument("--device", type=warp_device, default="cpu")
    c.add_argument("--out", default=FRAMES, help=f"the .npz written (default: {FRAMES})")
    c.add_argument("--rgb", action="store_true", help="keep the colour view too (~3x the file)")
    c.add_argument(
        "--policy",
        choices=POLICIES,
        default="random",
        help="random torques, the scripted grasp's approach, closing and lift, or that with the wrist at its home "
        "yaw (default: random)",
    )
    c.set_defaults(func=run_collect)

    t = commands.add_parser("train", help="train an encoder and a pose MLP on collected frames, score held-out worlds")
    t.add_argument("name", help="the run's name (probe_NAME.json)")
    t.add_argument(
        "--data",
        nargs="+",
        default=[FRAMES],
        help=f"the frames: one collect file or several, joined (default: {FRAMES})",
    )
    t.add_argument(
        "--train-sources",
        type=int,
        nargs="+",
        help="the --data files (counted from 0) whose frames train; every file's held-out worlds score (default: all)",
    )
    t.add_argument("--rgb", action="store_true", help="the colour view after the depth, as the learner's f_v reads it")
    t.add_argument("--encoder", choices=tuple(ENCODERS), default="base")
    t.add_argument("--norm", choices=("raw", "median", "fixed"), default="raw")
    t.add_argument("--target", choices=("xyz", "xyz_std", "uvz"), default="xyz")
    t.add_argument("--coord", type=int, choices=(0, 1), default=0, help="add pixel-position channels (default: 0)")
    t.add_argument("--lr", type=positive_float, default=1e-3)
    t.add_argument("--bs", type=positive_int, default=128, help="batch size (default: 128)")
    t.add_argument("--steps", type=positive_int, default=5000)
    t.add_argument("--minutes", type=positive_float, default=1e9, help="stop after the evaluation past this time")
    t.add_argument("--train-subset", choices=("all", "inview"), default="all", help="the training frames")
    t.add_argument(
        "--aux-centroid",
        type=float,
        default=0.0,
        help="weight of the cross-entropy of geo's target map about the target's visible pixel centroid (default: 0)",
    )
    t.add_argument(
        "--aux-at",
        choices=("centroid", "label"),
        default="centroid",
        help="where --aux-centroid pulls the map: the visible pixels' centroid, or the label's own projection "
        "(over frames with the target visible, and at the label with its projection in view)",
    )
    t.add_argument(
        "--aux-mask",
        type=float,
        default=0.0,
        help="weight of the per-pixel cross-entropy of the target map against the camera's mask of the target "
        "(default: 0)",
    )
    t.add_argument(
        "--shift",
        type=int,
        default=0,
        help="random shift of the training views by up to this many pixels, the labels moved along (default: 0)",
    )
    t.add_argument(
        "--orientation",
        type=float,
        default=0.0,
        help="weight of an orientation head's loss (1 − cos of its error under the object's symmetry, over the frames "
        "in view), scored in degrees against the best fixed rotation (default: 0)",
    )
    t.add_argument(
        "--yaw",
        type=float,
        default=0.0,
        help="weight of a yaw head's loss (1 − cos of its error in the fingers' turn to the target's narrow side times "
        "its fold, over the frames in view of targets with one), scored in degrees against the best fixed turn and "
        "against none (default: 0)",
    )
    t.add_argument("--holdout-worlds", type=positive_int, default=6, help="worlds 0 … N−1 are held out (default: 6)")
    t.add_argument("--eval-every", type=positive_int, default=300, help="steps between evaluations (default: 300)")
    t.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    t.add_argument("--out", help=f"the JSON written (default: {RESULTS}/probe_NAME.json)")
    t.set_defaults(func=run_train)

    r = commands.add_parser("table", help="the Markdown table of probe runs")
    r.add_argument("names", nargs="*", metavar="NAME", help=f"runs (default: {' '.join(RUNS)})")
    r.add_argument("--dir", default=RESULTS, help=f"where probe_NAME.json lie (default: {RESULTS})")
    r.add_argument("--out", help="also write the table to this file")
    r.set_defaults(func=run_table)

    e = commands.add_parser("encoders", help="the Markdown table of an encoder comparison")
    e.add_argument("names", nargs="+", metavar="NAME")
    e.add_argument("--dir", default=RESULTS, help=f"where probe_NAME.json lie (default: {RESULTS})")
    e.add_argument("--height", type=positive_int, default=60, help="the frames' height for the MACs (default: 60)")
    e.add_argument("--width", type=positive_int, default=80, help="the frames' width for the MACs (default: 80)")
    e.add_argument("--out", help="also write the table to this file")
    e.set_defaults(func=run_encoders)

    s = commands.add_parser("scores", help="the Markdown table of runs' last evaluations, a row per scored subset")
    s.add_argument("names", nargs="+", metavar="NAME")
    s.add_argument("--dir", default=RESULTS, help=f"where probe_NAME.json lie (default: {RESULTS})")
    s.add_argument("--out", help="also write the table to this file")
    s.set_defaults(func=run_scores)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    quiet_warp()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (OSError, ValueError) as exc:
        fail(parser.prog, f"{args.command}: {exc}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
