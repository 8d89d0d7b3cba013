"""Top-level torch ops in one gradient step of DpgDdpg (the CPU profiler), for the launch count of the update.

    python results/bench/count_update_ops.py          # from the root of the tree to count (PYTHONPATH=. for another)

4 grasp worlds on the CPU, the default dpg_ddpg configuration but batch 32; three warm-up steps, then one profiled.
"""

import collections

import torch
from torch.profiler import ProfilerActivity, profile

from arm_warp.rl.config import VARIANTS, AlgorithmConfig, TrainConfig, to_rsl_rl
from arm_warp.rl.runner import DpgRunner
from arm_warp.rl.vec_env import ArmVecEnv
from arm_warp.sim.config import EnvConfig
from arm_warp.sim.env import ArmEnv

torch.manual_seed(0)
vec = ArmVecEnv(ArmEnv(EnvConfig(task="grasp", seed=7), 4, device="cpu"))
algorithm = AlgorithmConfig(batch_size=32, updates_per_iteration=1, warmup_steps=1, buffer_capacity=4096)
runner = DpgRunner(vec, to_rsl_rl(TrainConfig(variant=VARIANTS["dpg_ddpg"], algorithm=algorithm)), log_dir=None,
                   device="cpu")  # fmt: skip
runner.learn(3)
for _ in range(3):
    runner.alg._update_step()
with profile(activities=[ProfilerActivity.CPU]) as prof:
    runner.alg._update_step()
top = [e.name for e in prof.events() if e.cpu_parent is None]
print(f"top-level ops in one update: {len(top)}")
print("most frequent:", ", ".join(f"{name} {n}" for name, n in collections.Counter(top).most_common(8)))
