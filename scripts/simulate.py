"""Run N worlds of a task under random actions and report the simulation rate, rewards and disturbances.

The environment without a learner (the main job is ``scripts/train.py``): it builds ``ArmEnv`` — the UR5e +
2F-85 on the bench with the task's objects, every Table 3 disturbance drawn per world — steps it with smooth
random torques (an Ornstein-Uhlenbeck process; the gripper reflex closes on anything that comes between the
pads), and prints control steps per second, episodes, successes, the realised occlusion and the mean of every
reward term. The wrist camera, F/T sensor and lidar run at their rates unless ``--no-sensors``. ``--json FILE``
also writes these figures with the command, git commit and device.

    python scripts/simulate.py [--task grasp|place|assembly] [--num-envs N] [--steps K] [--seed S]
                               [--no-sensors] [--device cpu|cuda:0] [--json FILE]
"""

import os
import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_int, provenance, quiet_warp, warp_device, write_json


def main(argv: list[str] | None = None) -> int:
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="simulate.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, default="grasp")
    parser.add_argument("--num-envs", type=positive_int, default=16, help="worlds (default 16)")
    parser.add_argument("--steps", type=positive_int, default=100, help="control steps at 50 Hz (default 100)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-sensors", action="store_true", help="physics, rewards and resets only")
    parser.add_argument("--device", type=warp_device, default=None, help="Warp device (default: Warp's default)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    quiet_warp()
    args = parser.parse_args(argv)
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        fail(parser.prog, f"the folder of --json, {os.path.dirname(os.path.abspath(args.json))}, does not exist")

    import numpy as np
    import warp as wp

    from arm_warp.sim import assets, tasks
    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv

    start = time.perf_counter()
    try:
        config = EnvConfig(task=args.task, seed=args.seed, sensors=SensorConfig(enabled=not args.no_sensors))
        env = ArmEnv(config, args.num_envs, device=args.device)
    except assets.AssetError as exc:
        fail(parser.prog, str(exc))
    build_s = time.perf_counter() - start
    rng = np.random.default_rng(args.seed)
    noise = np.zeros((args.num_envs, env.action_dim), dtype=np.float32)
    actions = []
    for _ in range(args.steps):
        noise += 0.15 * (-noise) + 0.05 * rng.standard_normal(noise.shape).astype(np.float32)
        a = np.clip(noise, -1.0, 1.0)
        a[:, 6:9] = 1.0 / 3.0
        actions.append(wp.array(a, dtype=float, device=env.device))
    env.step(actions[0])  # the first step compiles and (on CUDA) captures the graph: not timed
    terms = np.zeros(len(tasks.REWARD_TERMS))
    episodes = successes = 0
    occlusions = []
    wp.synchronize_device(env.device)
    elapsed = 0.0
    for a in actions[1:]:
        tick = time.perf_counter()
        env.step(a)
        wp.synchronize_device(env.device)
        elapsed += time.perf_counter() - tick
        done = env.done.numpy().astype(bool)
        episodes += int(done.sum())
        successes += int(env.success.numpy().sum())
        occlusions += env.episode_occlusion.numpy()[done].tolist()
        terms += env.reward_terms.numpy().mean(axis=0)
    steps = args.steps - 1
    figures = {
        **provenance(env.device),
        "task": args.task,
        "num_envs": args.num_envs,
        "sensors": not args.no_sensors,
        "timed_control_steps": steps,
        "build_s": round(build_s, 2),
        "control_steps_per_s": round(steps / elapsed, 2) if steps else None,
        "env_steps_per_s": round(steps * args.num_envs / elapsed, 1) if steps else None,
        "episodes_finished": episodes,
        "successes": successes,
        "watchdog_resets": int(env.watchdog_resets.numpy()[0]),
        "mean_realised_occlusion": round(float(np.mean(occlusions)), 3) if occlusions else None,
        "mean_reward_terms": {
            name: round(float(v / max(steps, 1)), 5) for name, v in zip(tasks.REWARD_TERMS, terms, strict=True)
        },
    }
    print(
        f"{args.task}: {args.num_envs} worlds on {env.device} ({'with' if figures['sensors'] else 'without'} "
        f"sensors), {steps} timed control steps: "
        f"{figures['control_steps_per_s']} control steps/s ({figures['env_steps_per_s']} world-steps/s); "
        f"{episodes} episodes finished, {successes} successes, {figures['watchdog_resets']} watchdog resets"
    )
    if args.json:
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
