"""Supervised probe (with --encoder NAME from probe_encoders.py, train-step timing and the parameter
count; writes /tmp/probe/probe_NAME.json): encoder + pose MLP (arm_warp.rl.perception) on collected depth frames -> target xyz (camera frame).
usage: python train.py NAME --norm raw|fixed|median --target xyz|xyz_std|uvz --coord 0|1 --lr 1e-3 --steps 5000 --bs 128"""
import os, sys, time, json, math, argparse
os.environ["OMP_NUM_THREADS"]="1"
import numpy as np, torch
torch.set_num_threads(1)
from torch import nn
from arm_warp.rl.perception import _mlp
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from probe_encoders import ENCODERS
p = argparse.ArgumentParser(); p.add_argument("name"); p.add_argument("--norm", default="raw"); p.add_argument("--target", default="xyz")
p.add_argument("--coord", type=int, default=0); p.add_argument("--lr", type=float, default=1e-3); p.add_argument("--steps", type=int, default=5000)
p.add_argument("--bs", type=int, default=128); p.add_argument("--train_subset", default="all"); p.add_argument("--data", default="/tmp/probe/frames.npz")
p.add_argument("--encoder", default="base"); p.add_argument("--holdout_worlds", type=int, default=6); p.add_argument("--minutes", type=float, default=1e9)
a = p.parse_args()
torch.manual_seed(0); rng = np.random.default_rng(0)
f = np.load(a.data)
depth = torch.from_numpy(f["depth"].astype(np.float32))[:, None]  # (N,1,60,80)
tgt = f["target"][:, :3].astype(np.float32); occ = f["occlusion"]; inview = f["inview"]; px = f["target_px"]
test = f["world"] < a.holdout_worlds; train = ~test
TX, TY = math.tan(math.radians(57/2)), math.tan(math.radians(43/2))
def prep(x):
    if a.norm == "fixed": x = torch.where(x > 0, (x - 0.4) * 10, torch.zeros_like(x))
    elif a.norm == "median":
        flat = x.flatten(1); med = torch.stack([r[r > 0].median() if (r > 0).any() else torch.tensor(0.4) for r in flat])
        x = torch.where(x > 0, (x - med[:, None, None, None]) * 10, torch.zeros_like(x))
    if a.norm != "raw": x = torch.cat([x, (x != 0).float()], 1) if False else x
    if a.coord:
        B, _, H, W = x.shape
        yy, xx = torch.meshgrid(torch.linspace(-1, 1, H), torch.linspace(-1, 1, W), indexing="ij")
        x = torch.cat([x, xx.expand(B, 1, H, W), yy.expand(B, 1, H, W)], 1)
    return x
# label encoding
def encode(t):
    if a.target == "uvz":
        z = -t[:, 2]; return np.stack([t[:, 0] / z / TX, t[:, 1] / z / TY, (z - 0.45) * 5], 1)
    return t
def decode(y):
    if a.target == "uvz":
        z = y[:, 2] / 5 + 0.45; return np.stack([y[:, 0] * TX * z, y[:, 1] * TY * z, -z], 1)
    return y
sel = train & (inview if a.train_subset == "inview" else True)
Y = encode(tgt)
if a.target == "uvz": Y = np.clip(Y, -3, 3)
mu = Y[sel].mean(0); sd = Y[sel].std(0) if a.target in ("xyz_std", "uvz") else np.ones(3, np.float32)
Yn = torch.from_numpy(((Y - mu) / sd).astype(np.float32))
tr_idx = np.flatnonzero(sel); te_idx = np.flatnonzero(test)
cin = 1 + 2 * a.coord
enc = ENCODERS[a.encoder](cin, 60, 80, 64); head = _mlp(64, 64, 3)
model = nn.Sequential(); params = list(enc.parameters()) + list(head.parameters())
opt = torch.optim.Adam(params, lr=a.lr)
def predict(idx):
    out = []
    with torch.no_grad():
        for i in range(0, len(idx), 512):
            j = idx[i:i + 512]; out.append(head(enc(prep(depth[j]))[0]).numpy())
    return decode(np.concatenate(out) * sd + mu)
def evaluate():
    pred = predict(te_idx); t = tgt[te_idx]; res = {}
    subsets = {"all": np.ones(len(te_idx), bool), "inview": inview[te_idx], "inview_occ<0.2": inview[te_idx] & (occ[te_idx] < 0.2),
               "inview_occ>=0.2": inview[te_idx] & (occ[te_idx] >= 0.2), "inview_px>=30_occ<0.2": inview[te_idx] & (occ[te_idx] < 0.2) & (px[te_idx] >= 30)}
    trm = {"all": train, "inview": train & inview, "inview_occ<0.2": train & inview & (occ < 0.2), "inview_occ>=0.2": train & inview & (occ >= 0.2),
           "inview_px>=30_occ<0.2": train & inview & (occ < 0.2) & (px >= 30)}
    for k, m in subsets.items():
        e = pred[m] - t[m]; base = tgt[trm[k]].mean(0) - t[m]
        res[k] = dict(n=int(m.sum()), rmse_mm=float(1000 * np.sqrt((e ** 2).sum(1).mean())), axis_mm=[float(v) for v in 1000 * np.sqrt((e ** 2).mean(0))],
                      mean_mm=float(1000 * np.sqrt((base ** 2).sum(1).mean())), mean_axis_mm=[float(v) for v in 1000 * np.sqrt((base ** 2).mean(0))])
    return res
n_enc = sum(p.numel() for p in enc.parameters()); n_head = sum(p.numel() for p in head.parameters())
print(a.name, a.encoder, 'encoder params', n_enc, 'head params', n_head, flush=True)
t0 = time.time(); log = []; train_s = 0.0
for step in range(1, a.steps + 1):
    ts = time.perf_counter()
    j = rng.choice(tr_idx, a.bs)
    loss = ((head(enc(prep(depth[j]))[0]) - Yn[j]) ** 2).mean()
    opt.zero_grad(); loss.backward(); opt.step()
    train_s += time.perf_counter() - ts
    if step % 300 == 0 or step == a.steps or time.time() - t0 > a.minutes * 60:
        r = evaluate(); log.append(dict(step=step, t=time.time() - t0, train_s=train_s, s_per_step=train_s / step, loss=float(loss), res=r))
        print(f"{a.name} step {step} {time.time()-t0:.0f}s {train_s/step:.3f}s/step loss {loss.item():.4f} | " + " | ".join(f"{k}: {v['rmse_mm']:.0f} (mean {v['mean_mm']:.0f}, n={v['n']}) axis {np.round(v['axis_mm']).astype(int).tolist()}" for k, v in r.items()), flush=True)
        json.dump(dict(args=vars(a), encoder_params=n_enc, head_params=n_head, log=log), open(f"/tmp/probe/probe_{a.name}.json", "w"))
        if time.time() - t0 > a.minutes * 60: break
