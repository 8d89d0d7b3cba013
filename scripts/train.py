"""Train DPG-DDPG (or an ablation variant) on a task: rsl_rl's runner over ArmEnv's worlds (``arm_warp.rl.training``).

Every field of the env's and the learner's configs is an option (``--help`` lists them with their units and
defaults): ``EnvConfig``'s (``--task``, ``--episode-length-s``, ``--reward.arm paper`` …), ``TrainConfig``'s
(``--variant``, ``--seed``, ``--save-interval`` …) and its ``AlgorithmConfig``'s (``--batch-size``,
``--buffer-capacity``, ``--cuda-graph``, ``--no-asymmetric-critic`` …). With no arguments: the full method on the grasp
task on the best device present (1024 worlds on a GPU, 16 on the CPU), 1000 iterations, logs under ``runs/``.

    python scripts/train.py [--task grasp|place|assembly] [--variant dpg_ddpg|no_dpg|no_attn|no_im|standard_ddpg]
                            [--num-envs N] [--device cpu|cuda:0] [--seed S] [--max-iterations K] [--log-dir DIR]
                            [--resume CKPT] [--time-limit-s T] [any config field: --batch-size B …]
    torchrun --nproc_per_node=K scripts/train.py [the same arguments]
"""

import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_float, positive_int, quiet_warp, warp_device
from arm_warp.rl.options import add_run_options, run_configs


def main(argv: list[str] | None = None) -> int:
    usage = (
        "train.py [--num-envs N] [--device D] [--max-iterations K] [--log-dir DIR] [--resume CKPT] [--CONFIG-FIELD …]"
    )
    parser = ArgumentParser(prog="train.py", usage=usage, description=__doc__.splitlines()[0])
    run = parser.add_argument_group("the run")
    run.add_argument("--num-envs", type=positive_int, default=None, help="worlds (default 1024 on GPU, 16 on CPU)")
    run.add_argument("--device", type=warp_device, default=None, help="default: cuda:0 if present, else cpu")
    run.add_argument("--max-iterations", type=positive_int, default=1000, help="(default: 1000)")
    run.add_argument(
        "--time-limit-s",
        type=positive_float,
        default=None,
        help="stop after the iteration that passes this many seconds, with a checkpoint to resume",
    )
    add_run_options(parser, run)
    quiet_warp()
    args = parser.parse_args(argv)

    import warp as wp

    from arm_warp.rl.runner import CheckpointError
    from arm_warp.rl.training import train
    from arm_warp.sim.assets import AssetError

    try:
        env_config, config = run_configs(args)
    except ValueError as exc:
        parser.error(str(exc))
    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    num_envs = args.num_envs or (1024 if device.startswith("cuda") else 16)
    name = f"{env_config.task}_{config.variant.name}_{time.strftime('%Y%m%d-%H%M%S')}"
    log_dir = args.log_dir or os.path.join("runs", name)
    try:
        summary = train(
            config,
            env_config,
            num_envs=num_envs,
            device=device,
            max_iterations=args.max_iterations,
            log_dir=log_dir,
            resume=args.resume,
            time_limit_s=args.time_limit_s,
        )
    except (AssetError, CheckpointError, ValueError) as exc:
        fail(parser.prog, str(exc))
    if summary["world_size"] > 1 and os.getenv("RANK", "0") != "0":
        return 0
    if not summary["complete"]:
        reason = summary["stopped_by"]
        why = f"--time-limit-s {args.time_limit_s:g}" if reason == "time limit" else reason
        print(
            f"stopped at iteration {summary['last_iteration']} after {why}; "
            f"resume with --resume {summary['checkpoint']}"
        )
    print(
        f"{summary['env_steps']} env steps and {summary['gradient_updates']} gradient updates in {summary['wall_s']} s "
        f"({summary['env_steps_per_s']} env steps/s, {summary['gradient_updates_per_s']} updates/s); "
        f"checkpoints, TensorBoard events and summary.json in {log_dir}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
