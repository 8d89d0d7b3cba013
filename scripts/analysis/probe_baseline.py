"""Non-learned baseline for the perception probe: localise the grasp target in a depth view by geometry alone.

Why: the learned encoder (README.md, run G) stops at ~105 mm RMSE on the held-out frames with the target in view,
against 232 mm for the mean. If a hand-made method does far better on the same 80x60 depth views, the images carry
the information and the CNN or its training is the problem; if it does no better, the images are.

Method, per frame (camera frame: x right, y up, looking along -z, depth = -z; as ``pinhole_rays_kernel``):
1. Back-project every valid pixel; drop the gripper fingers (pixels nearer than 0.15 m in over half the frames).
2. Bench: the dominant plane, by RANSAC (3-point planes, 5 mm + noise inliers, least-squares refit); variant
   ``median`` instead takes the median depth and calls pixels 1 cm nearer candidates.
3. Candidates: pixels 1 cm to ``HMAX`` above the bench, toward the camera (objects, not the occluder panels, 7x7 cm
   at 12 and 16 cm above the bench; variant ``plane`` keeps all heights above 1 cm).
4. The largest 8-connected blob (``scipy.ndimage.label``); variant ``ransac+filter`` keeps only object-like blobs:
   3-120 cm2 at their depth, 6 px or more, not flat and high (a panel), not speckled (glass-bench dropout). Its
   centroid pixel at its median depth, back-projected, is the estimate.
5. ``+bias``: the same, plus a constant camera-frame offset (surface -> body origin) fitted on worlds 6-31.
The label-centroid check back-projects the stored centroid of the target's true pixels (from the shape index) at
the median depth of its 3x3 neighbourhood: the best this back-projection can do with a perfect segmentation.

    python results/perception/probe_baseline.py        # from the repository root; reads /tmp/probe/frames.npz
writes /tmp/probe/probe_baseline.json and prints a Markdown table (~5 min on one core).
"""
import json, math, os
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np
from scipy import ndimage

TX, TY = math.tan(math.radians(57 / 2)), math.tan(math.radians(43 / 2))
H, W = 60, 80
HMAX = 0.105
AMAX = 120.0
PANEL_STD, PANEL_H = 0.004, 0.09
f = np.load("/tmp/probe/frames.npz")
D = f["depth"].astype(np.float32)
lab, iv, occ, world = f["target"][:, :3], f["inview"], f["occlusion"], f["world"]
UX = (2 * (np.arange(W) + 0.5) / W - 1) * TX  # x/depth per column
VY = (1 - 2 * (np.arange(H) + 0.5) / H) * TY  # y/depth per row
fingers = ((D > 0) & (D < 0.15)).mean(0) > 0.5
rng = np.random.default_rng(0)


def backproject(c, r, d):
    """Pixel (column c, row r, may be fractional) at depth d [m] -> camera-frame point."""
    u = (2 * (c + 0.5) / W - 1) * TX
    v = (1 - 2 * (r + 0.5) / H) * TY
    return np.stack([u * d, v * d, -d], -1)


def bench_height(d):
    """Height of every pixel above the RANSAC bench plane, toward the camera [m] (nan where invalid)."""
    ok = (d > 0) & ~fingers
    P = np.stack([UX[None] * d, VY[:, None] * d, -d], -1)
    pts = P[ok]
    if len(pts) < 30:
        return np.full(d.shape, np.nan)
    sub = pts[rng.choice(len(pts), min(len(pts), 600), replace=False)]
    tri = sub[rng.integers(0, len(sub), (128, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.maximum(nn, 1e-12)
    off = -(n * tri[:, 0]).sum(1)
    dist = np.abs(sub @ n.T + off)  # (points, planes)
    tol = 0.005 + 0.002 * sub[:, 2:3] ** 2 * 3
    best = (dist < tol).sum(0).argmax()
    inl = pts[np.abs(pts @ n[best] + off[best]) < 0.008]
    c = inl.mean(0)
    nrm = np.linalg.svd(inl - c, full_matrices=False)[2][2]
    if nrm @ (-c) < 0:  # orient toward the camera (at the origin)
        nrm = -nrm
    h = (P - c) @ nrm
    return np.where(ok, h, np.nan)


def estimate(d, variant):
    """Camera-frame estimate of the target from one depth view, or None when no blob is found."""
    if variant == "median":
        ok = (d > 0) & ~fingers
        cand = ok & (d < np.median(d[ok]) - 0.01) if ok.any() else ok
    else:
        h = bench_height(d)
        cand = (h > 0.01) & (h < (HMAX if variant != "plane" else np.inf))
    labels, n = ndimage.label(cand, structure=np.ones((3, 3)))
    if n == 0:
        return None
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:].astype(float)
    if variant == "ransac+filter":
        idx = np.arange(1, n + 1)
        zmed = ndimage.median(d, labels, idx)
        area = sizes * (zmed * 2 * TX / W) * (zmed * 2 * TY / H) * 1e4  # [cm2] at the blob's depth
        hmed, hstd = ndimage.median(h, labels, idx), ndimage.standard_deviation(h, labels, idx)
        # object-sized (3-120 cm2, 6 px or more), not a panel (flat and high), not speckle (glass dropout)
        fill = ndimage.mean(ndimage.uniform_filter((d > 0).astype(float), 3), labels, idx)
        sizes[(area < 3) | (area > AMAX) | (sizes < 6) | ((hstd < PANEL_STD) & (hmed > PANEL_H)) | (fill < 0.65)] = 0
        if not sizes.any():
            return None
    r, c = np.nonzero(labels == sizes.argmax() + 1)
    return backproject(c.mean(), r.mean(), np.median(d[r, c]))


def stats(err, sel):
    """RMSE, per-axis RMSE and median of the error rows picked by sel [mm]."""
    e = err[sel & np.isfinite(err[:, 0])]
    return dict(n=int(len(e)), rmse=1e3 * float(np.sqrt((e ** 2).sum(1).mean())),
                xyz=[1e3 * float(np.sqrt((e[:, k] ** 2).mean())) for k in range(3)],
                median=1e3 * float(np.median(np.linalg.norm(e, axis=1))))


def report(name, est, out):
    """Add one method's scores (held-out worlds 0-5 and all frames, in view; and occlusion < 0.2) to out."""
    err = est - lab
    found = np.isfinite(est[:, 0])
    for split, s in (("held-out", world < 6), ("all", np.ones(len(lab), bool))):
        sel = s & iv
        out[f"{name} | {split}"] = dict(found=float(found[sel].mean()), inview=stats(err, sel),
                                         occl_lt_0p2=stats(err, sel & (occ < 0.2)))


results = {}
mean_est = np.broadcast_to(lab[(world >= 6) & iv].mean(0), lab.shape)
report("mean of worlds 6-31", mean_est, results)
cen, px = f["centroid"], f["target_px"]
cen_est = np.full(lab.shape, np.nan)
for i in np.nonzero(px > 0)[0]:
    c, r = np.clip(np.round(cen[i]).astype(int), 1, [W - 2, H - 2])
    win = D[i, r - 1:r + 2, c - 1:c + 2]
    if (win > 0).any():
        cen_est[i] = backproject(cen[i, 0], cen[i, 1], np.median(win[win > 0]))
report("label centroid (true mask)", cen_est, results)
for variant in ("median", "plane", "ransac", "ransac+filter"):
    est = np.full(lab.shape, np.nan)
    for i in np.nonzero(iv)[0]:
        e = estimate(D[i], variant)
        if e is not None:
            est[i] = e
    report(variant, est, results)
    fit = (world >= 6) & iv & np.isfinite(est[:, 0])
    report(variant + " +bias", est + (lab[fit] - est[fit]).mean(0), results)
    np.save(f"/tmp/probe/probe_baseline_{variant}.npy", est)

json.dump(results, open("/tmp/probe/probe_baseline.json", "w"), indent=1)
print("RMSE of the target position in the camera frame [mm], frames with the target in view\n")
print("| method | frames | found | n | RMSE | x, y, z | median | occl. < 0.2: RMSE | x, y, z | median |")
print("|---|---|---|---|---|---|---|---|---|---|")
for k, v in results.items():
    a, b = v["inview"], v["occl_lt_0p2"]
    name, split = k.split(" | ")
    print(f"| {name} | {split} | {v['found']:.2f} | {a['n']} | {a['rmse']:.0f} | {', '.join(f'{x:.0f}' for x in a['xyz'])}"
          f" | {a['median']:.0f} | {b['rmse']:.0f} | {', '.join(f'{x:.0f}' for x in b['xyz'])} | {b['median']:.0f} |")
