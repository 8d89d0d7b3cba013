"""Non-learned baseline for the perception probe: localise the grasp target in a depth view by geometry alone.

If a hand-made method does far better than the learned encoder on the same depth views (``probe.py collect``'s
frames), the images carry the information and the CNN or its training is the problem; if it does no better, the images
are. Method, per frame (camera frame: x right, y up, looking along -z, depth = -z; as ``pinhole_rays_kernel``):

1. Back-project every valid pixel; drop the gripper fingers (pixels nearer than 0.15 m in over half the frames).
2. Bench: the dominant plane, by RANSAC (3-point planes, 5 mm + noise inliers, least-squares refit); variant
   ``median`` instead takes the median depth and calls pixels 1 cm nearer candidates.
3. Candidates: pixels 1 cm to ``HMAX`` above the bench, toward the camera (objects, not the occluder panels, 7x7 cm
   at 12 and 16 cm above the bench; variant ``plane`` keeps all heights above 1 cm).
4. The largest 8-connected blob (``scipy.ndimage.label``); variant ``ransac+filter`` keeps only object-like blobs:
   3-120 cm2 at their depth, 6 px or more, not flat and high (a panel), not speckled (glass-bench dropout). Its
   centroid pixel at its median depth, back-projected, is the estimate.
5. ``+bias``: the same, plus a constant camera-frame offset (surface -> body origin) fitted on the training worlds.

The label-centroid check back-projects the stored centroid of the target's true pixels (from the shape index) at the
median depth of its 3x3 neighbourhood: the best this back-projection can do with a perfect segmentation; "at the
label's depth" puts the same ray at the label's own depth, the bound of any method that finds the visible pixels and
the depth but not the object's shape. Scores: RMSE, per-axis RMSE and median error [mm] on the frames with the target
in view, of the held-out worlds (0 … N−1) and of all, and of those with occlusion < 0.2 and in [0.6, 0.8). Writes them
to ``--out`` (JSON, with provenance) and a Markdown table beside it (~5 min on one core for 24,000 frames).

    python scripts/analysis/probe_baseline.py [--data /tmp/probe/frames.npz] [--holdout-worlds 6]
                                              [--out results/perception/probe_baseline.json] [--estimates DIR]
"""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np

from arm_warp.cli import ArgumentParser, fail, positive_int, provenance, quiet_warp, write_json, write_text

HMAX = 0.105
"""Highest candidate above the bench [m]: below the occluder panels."""
AMAX = 120.0
"""Largest object-like blob [cm²]."""
PANEL_STD, PANEL_H = 0.004, 0.09
"""A blob flatter than this [m] and higher than this above the bench [m] is an occluder panel."""
FINGER_DEPTH = 0.15
"""Pixels nearer than this [m] in over half the frames are the gripper's fingers."""
VARIANTS = ("median", "plane", "ransac", "ransac+filter")
"""The segmentations, in the order they run (the RANSAC draws follow it)."""


class Baseline:
    """The geometric localiser of the module docstring for depth views of one size.

    Args:
        depth: Every frame's depth ``(frames, height, width)`` [m], 0 where invalid: the fingers' mask comes from it.
        tan_half_fov: tan of the camera's half field of view, horizontal and vertical.
        seed: Seed of the RANSAC draws.
    """

    def __init__(self, depth: np.ndarray, tan_half_fov: tuple[float, float], seed: int = 0):
        self.height, self.width = depth.shape[1:]
        self.tx, self.ty = tan_half_fov
        self.ux = (2 * (np.arange(self.width) + 0.5) / self.width - 1) * self.tx  # x/depth per column
        self.vy = (1 - 2 * (np.arange(self.height) + 0.5) / self.height) * self.ty  # y/depth per row
        self.fingers = ((depth > 0) & (depth < FINGER_DEPTH)).mean(0) > 0.5
        self.rng = np.random.default_rng(seed)

    def backproject(self, c, r, d) -> np.ndarray:
        """Pixel (column c, row r, may be fractional) at depth d [m] -> camera-frame point."""
        u = (2 * (c + 0.5) / self.width - 1) * self.tx
        v = (1 - 2 * (r + 0.5) / self.height) * self.ty
        return np.stack([u * d, v * d, -d], -1)

    def bench_height(self, d: np.ndarray) -> np.ndarray:
        """Height of every pixel above the RANSAC bench plane, toward the camera [m] (nan where invalid)."""
        ok = (d > 0) & ~self.fingers
        points = np.stack([self.ux[None] * d, self.vy[:, None] * d, -d], -1)
        pts = points[ok]
        if len(pts) < 30:
            return np.full(d.shape, np.nan)
        rng = self.rng
        sub = pts[rng.choice(len(pts), min(len(pts), 600), replace=False)]
        tri = sub[rng.integers(0, len(sub), (128, 3))]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        off = -(n * tri[:, 0]).sum(1)
        dist = np.abs(sub @ n.T + off)  # (points, planes)
        tol = 0.005 + 0.002 * sub[:, 2:3] ** 2 * 3
        best = (dist < tol).sum(0).argmax()
        inliers = pts[np.abs(pts @ n[best] + off[best]) < 0.008]
        c = inliers.mean(0)
        normal = np.linalg.svd(inliers - c, full_matrices=False)[2][2]
        if normal @ (-c) < 0:  # orient toward the camera (at the origin)
            normal = -normal
        return np.where(ok, (points - c) @ normal, np.nan)

    def estimate(self, d: np.ndarray, variant: str) -> np.ndarray | None:
        """Camera-frame estimate of the target from one depth view, or None when no blob is found."""
        from scipy import ndimage

        if variant == "median":
            ok = (d > 0) & ~self.fingers
            candidates = ok & (d < np.median(d[ok]) - 0.01) if ok.any() else ok
        else:
            h = self.bench_height(d)
            candidates = (h > 0.01) & (h < (HMAX if variant != "plane" else np.inf))
        labels, n = ndimage.label(candidates, structure=np.ones((3, 3)))
        if n == 0:
            return None
        sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:].astype(float)
        if variant == "ransac+filter":
            idx = np.arange(1, n + 1)
            zmed = ndimage.median(d, labels, idx)
            area = sizes * (zmed * 2 * self.tx / self.width) * (zmed * 2 * self.ty / self.height) * 1e4  # [cm2]
            hmed, hstd = ndimage.median(h, labels, idx), ndimage.standard_deviation(h, labels, idx)
            # object-sized (3-120 cm2, 6 px or more), not a panel (flat and high), not speckle (glass dropout)
            fill = ndimage.mean(ndimage.uniform_filter((d > 0).astype(float), 3), labels, idx)
            panel = (hstd < PANEL_STD) & (hmed > PANEL_H)
            sizes[(area < 3) | (area > AMAX) | (sizes < 6) | panel | (fill < 0.65)] = 0
            if not sizes.any():
                return None
        r, c = np.nonzero(labels == sizes.argmax() + 1)
        return self.backproject(c.mean(), r.mean(), np.median(d[r, c]))

    def centroid_estimates(self, depth: np.ndarray, centroid: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """The label-centroid check: each frame's true-pixel centroid at the median depth of its 3x3 neighbourhood
        (nan where the target shows no pixel or the neighbourhood none valid)."""
        est = np.full((len(depth), 3), np.nan)
        for i in np.nonzero(pixels > 0)[0]:
            c, r = np.clip(np.round(centroid[i]).astype(int), 1, [self.width - 2, self.height - 2])
            window = depth[i, r - 1 : r + 2, c - 1 : c + 2]
            if (window > 0).any():
                est[i] = self.backproject(centroid[i, 0], centroid[i, 1], np.median(window[window > 0]))
        return est

    def centroid_at_label_depth(self, centroid: np.ndarray, pixels: np.ndarray, label: np.ndarray) -> np.ndarray:
        """The bound of any method that finds the target's visible pixels and the depth: the ray through the true-pixel
        centroid at the label's own depth (nan where the target shows no pixel)."""
        est = self.backproject(centroid[:, 0], centroid[:, 1], -label[:, 2].astype(np.float64))
        est[pixels == 0] = np.nan
        return est


def stats(err: np.ndarray, sel: np.ndarray) -> dict:
    """RMSE, per-axis RMSE and median of the error rows picked by sel [mm]."""
    e = err[sel & np.isfinite(err[:, 0])]
    if len(e) == 0:
        return {"n": 0, "rmse": math.nan, "xyz": [math.nan] * 3, "median": math.nan}
    return {
        "n": len(e),
        "rmse": 1e3 * float(np.sqrt((e**2).sum(1).mean())),
        "xyz": [1e3 * float(np.sqrt((e[:, k] ** 2).mean())) for k in range(3)],
        "median": 1e3 * float(np.median(np.linalg.norm(e, axis=1))),
    }


def score(est: np.ndarray, label: np.ndarray, frames: dict, holdout: int) -> dict:
    """One method's scores: held-out worlds and all frames, in view, and in view with occlusion < 0.2 and in
    [0.6, 0.8) (the bins of issue 31's pose targets)."""
    err = est - label
    found = np.isfinite(est[:, 0])
    inview, occlusion, world = frames["inview"], frames["occlusion"], frames["world"]
    out = {}
    for split, rows in (("held-out", world < holdout), ("all", np.ones(len(label), bool))):
        sel = rows & inview
        out[split] = {
            "found": float(found[sel].mean()),
            "inview": stats(err, sel),
            "occl_lt_0p2": stats(err, sel & (occlusion < 0.2)),
            "occl_0p6_0p8": stats(err, sel & (occlusion >= 0.6) & (occlusion < 0.8)),
        }
    return out


def evaluate(frames: dict, holdout: int, estimates_dir: str | None = None) -> dict:
    """Every method's scores, keyed ``"METHOD | SPLIT"`` as the table lists them."""
    from arm_warp.sensors.camera import FOV_DEG

    depth = frames["depth"].astype(np.float32)
    label = frames["target"][:, :3]
    inview, world = frames["inview"], frames["world"]
    fit_worlds = (world >= holdout) & inview
    if not fit_worlds.any() or not (inview & (world < holdout)).any():
        raise ValueError(f"--holdout-worlds {holdout} leaves no training or no held-out frame with the target in view")
    baseline = Baseline(depth, tuple(math.tan(math.radians(f / 2)) for f in FOV_DEG))
    methods = {}
    mean = np.broadcast_to(label[fit_worlds].mean(0), label.shape)
    methods[f"mean of worlds {holdout}-{int(world.max())}"] = score(mean, label, frames, holdout)
    centroid = baseline.centroid_estimates(depth, frames["centroid"], frames["target_px"])
    methods["label centroid (true mask)"] = score(centroid, label, frames, holdout)
    at_label = baseline.centroid_at_label_depth(frames["centroid"], frames["target_px"], label)
    methods["label centroid at the label's depth"] = score(at_label, label, frames, holdout)
    for variant in VARIANTS:
        est = np.full(label.shape, np.nan)
        for i in np.nonzero(inview)[0]:
            e = baseline.estimate(depth[i], variant)
            if e is not None:
                est[i] = e
        methods[variant] = score(est, label, frames, holdout)
        fit = fit_worlds & np.isfinite(est[:, 0])
        methods[variant + " +bias"] = score(est + (label[fit] - est[fit]).mean(0), label, frames, holdout)
        if estimates_dir:
            np.save(os.path.join(estimates_dir, f"probe_baseline_{variant}.npy"), est)
    return {f"{name} | {split}": s for name, splits in methods.items() for split, s in splits.items()}


def markdown(results: dict) -> str:
    """The table of ``probe_baseline.md``."""

    def axes(xyz):
        return ", ".join(f"{x:.0f}" for x in xyz)

    lines = [
        "RMSE of the target position in the camera frame [mm], frames with the target in view",
        "",
        "| method | frames | found | n | RMSE | x, y, z | median | occl. < 0.2: RMSE | x, y, z | median "
        "| occl. 0.6–0.8: n | RMSE | median |",
        "|---" * 13 + "|",
    ]
    for key, v in results.items():
        a, b, c = v["inview"], v["occl_lt_0p2"], v["occl_0p6_0p8"]
        name, split = key.split(" | ")
        lines.append(
            f"| {name} | {split} | {v['found']:.2f} | {a['n']} | {a['rmse']:.0f} | {axes(a['xyz'])} "
            f"| {a['median']:.0f} | {b['rmse']:.0f} | {axes(b['xyz'])} | {b['median']:.0f} "
            f"| {c['n']} | {c['rmse']:.0f} | {c['median']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="probe_baseline.py", description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="/tmp/probe/frames.npz", help="the frames of probe.py collect")
    parser.add_argument("--holdout-worlds", type=positive_int, default=6, help="worlds 0 … N−1 are held out")
    parser.add_argument("--out", default="results/perception/probe_baseline.json", help="the JSON written")
    parser.add_argument("--markdown", help="the table written (default: --out with .md)")
    parser.add_argument("--estimates", metavar="DIR", help="also save each variant's per-frame estimates here (.npy)")
    quiet_warp()
    args = parser.parse_args(argv)
    try:
        with np.load(args.data) as f:
            frames = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        fail(parser.prog, f"cannot read the frames {args.data}: {exc}")
    needed = {"depth", "target", "inview", "occlusion", "world", "centroid", "target_px"}
    if missing := needed - set(frames):
        fail(parser.prog, f"{args.data} lacks {', '.join(sorted(missing))}: not a probe.py collect file")
    if args.estimates:
        os.makedirs(args.estimates, exist_ok=True)
    try:
        results = evaluate(frames, args.holdout_worlds, args.estimates)
    except ValueError as exc:
        fail(parser.prog, str(exc))
    origin = json.loads(str(frames["provenance"])) if "provenance" in frames else None
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    out = {**provenance("cpu"), "frames": origin, "holdout_worlds": args.holdout_worlds, "methods": results}
    write_json(args.out, out)
    text = markdown(results)
    write_text(args.markdown or os.path.splitext(args.out)[0] + ".md", text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
