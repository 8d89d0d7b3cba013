"""One rank of the distributed test (``tests/test_distributed.py``), launched by ``torchrun`` on the CPU: trains a
tiny DPG-DDPG over gloo and, after every iteration, checks that every rank holds the same parameters, writing the
verdicts to ``<checks_dir>/rank<r>.txt`` (apart from the run's own files, which rank 0 alone writes)."""

import os
import sys

import torch

from arm_warp.rl.config import AlgorithmConfig, TrainConfig, to_rsl_rl
from arm_warp.rl.runner import DpgRunner
from arm_warp.rl.vec_env import ArmVecEnv
from arm_warp.sim.config import EnvConfig
from arm_warp.sim.env import ArmEnv

TINY = AlgorithmConfig(
    batch_size=16, updates_per_iteration=2, warmup_steps=1, buffer_capacity=512, hidden_dims=(32, 32), feature_dim=16
)


def flat_parameters(alg) -> torch.Tensor:
    return torch.cat([t.detach().flatten().float() for _, m in alg._named_modules() for t in m.state_dict().values()])


def main(log_dir: str, checks_dir: str) -> int:
    rank = int(os.environ["RANK"])
    torch.manual_seed(rank)  # the ranks start apart: the broadcast and the reduced gradients must join them
    env = ArmVecEnv(ArmEnv(EnvConfig(task="grasp", seed=7 + rank), 2, device="cpu"))
    config = TrainConfig(algorithm=TINY, steps_per_iteration=2, save_interval=1)
    runner = DpgRunner(env, to_rsl_rl(config), log_dir=log_dir, device="cpu")

    def check(runner, iteration, losses, stats):
        mine = flat_parameters(runner.alg)
        everyone = [torch.empty_like(mine) for _ in range(runner.gpu_world_size)]
        torch.distributed.all_gather(everyone, mine)
        same = all(torch.equal(everyone[0], other) for other in everyone[1:])
        with open(os.path.join(checks_dir, f"rank{rank}.txt"), "a", encoding="utf-8") as f:
            f.write(f"iteration {iteration} updates {runner.alg.num_updates} {'identical' if same else 'DIFFERENT'}\n")

    runner.iteration_callbacks.append(check)
    runner.learn(3)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
