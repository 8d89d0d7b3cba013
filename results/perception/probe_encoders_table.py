"""Table of the encoder comparison (probe_train.py runs): held-out RMSE [mm] per checkpoint, s/step, parameters,
multiply-adds per frame (convolutions and linears of the encoder, by forward hooks).
usage: python results/perception/probe_encoders_table.py NAME... (reads results/perception/probe_NAME.json)"""
import json, os, sys
import torch
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from probe_encoders import ENCODERS

def macs(enc):
    total = [0]
    def hook(m, i, o):
        if isinstance(m, torch.nn.Conv2d):
            total[0] += o.numel() * m.in_channels // m.groups * m.kernel_size[0] * m.kernel_size[1]
        elif isinstance(m, torch.nn.Linear):
            total[0] += o.numel() * m.in_features
    hs = [m.register_forward_hook(hook) for m in enc.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    with torch.no_grad():
        enc(torch.rand(1, 1, 60, 80) * 0.3 + 0.3)
    for h in hs: h.remove()
    return total[0]

print("| run | encoder | params (enc + head) | MMAC/frame | s/step (bs 128, 1 CPU thread) | step | all | in view | in view, occl. < 0.2 | in view x, y, z |")
print("|---|---|---|---|---|---|---|---|---|---|")
for name in sys.argv[1:]:
    d = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), f"probe_{name}.json")))
    e = d["args"]["encoder"]; m = macs(ENCODERS[e](1, 60, 80, 64)) / 1e6
    sps = d["log"][-1]["s_per_step"]
    for r in d["log"]:
        res = r["res"]; ax = res["inview"]["axis_mm"]
        print(f"| {name} | {e} | {d['encoder_params']} + {d['head_params']} | {m:.1f} | {sps:.3f} | {r['step']} | {res['all']['rmse_mm']:.0f} | "
              f"{res['inview']['rmse_mm']:.0f} | {res['inview_occ<0.2']['rmse_mm']:.0f} | {ax[0]:.0f}, {ax[1]:.0f}, {ax[2]:.0f} |")
