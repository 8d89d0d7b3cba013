"""Record a rollout of N worlds as a time-sampled USD stage (open it with usdview or any USD tool).

    python scripts/export_usd.py [--task grasp|place|assembly] [--num-envs N] [--steps K] [--seed S]
                                 [--device cpu|cuda:0] --out STAGE.usda

Until the learner exists the arms move under smooth random torques (an Ornstein-Uhlenbeck process); each world
is at ``/World/world_<i>``, each body at ``/World/world_<i>/<its asset path>`` (e.g. ``ur5e/wrist_3_link``).
"""

import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_int, quiet_warp, warp_device


def main(argv: list[str] | None = None) -> int:
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="export_usd.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, default="grasp")
    parser.add_argument("--num-envs", type=positive_int, default=4, help="worlds to record (default 4)")
    parser.add_argument("--steps", type=positive_int, default=100, help="control steps at 50 Hz (default 100)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", type=warp_device, default=None, help="Warp device (default: Warp's default)")
    parser.add_argument("--out", required=True, help="output stage, e.g. stage.usda")
    quiet_warp()
    args = parser.parse_args(argv)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        fail(parser.prog, f"the folder of --out, {out_dir}, does not exist")

    import numpy as np
    import warp as wp

    from arm_warp.sim import assets
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv
    from arm_warp.sim.usd_export import RolloutRecorder

    start = time.perf_counter()
    try:
        env = ArmEnv(EnvConfig(task=args.task, seed=args.seed), args.num_envs, device=args.device)
    except assets.AssetError as exc:
        fail(parser.prog, str(exc))
    recorder = RolloutRecorder(env, args.out)
    rng = np.random.default_rng(args.seed)
    noise = np.zeros((args.num_envs, env.action_dim), dtype=np.float32)
    recorder.record()
    for _ in range(args.steps):
        noise += 0.15 * (-noise) + 0.1 * rng.standard_normal(noise.shape).astype(np.float32)
        action = np.clip(noise, -1.0, 1.0)
        action[:, 6:9] = 1.0 / 3.0
        env.step(wp.array(action, dtype=float, device=env.device))
        recorder.record()
    path = recorder.close()
    print(
        f"wrote {path}: {args.num_envs} worlds x {args.steps + 1} time samples in {time.perf_counter() - start:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
