"""Write what the wrist cameras see — colour and depth of a few worlds, side by side — as one PNG.

Builds ``ArmEnv``, runs ``--steps`` control steps with the arm held still (zero torques under gravity
compensation, so the occluders move through the view), then renders the full 640×480 frame of each world (or the
learning view with ``--learning-view``) and writes one row per world: colour on the left, depth on the right
(near is bright, invalid is black). A Markdown caption next to the PNG lists each world's disturbances. With
``--spread`` the visual draws (light, direction, texture, noise) of the worlds are replaced by a spread over
Table 3's ranges so that one picture shows them all; the caption says so.

    python scripts/camera_frames.py [--task T] [--num-envs 4] [--steps K] [--seed S] [--spread]
                                    [--learning-view] [--device D] --out FILE.png
"""

import os
import sys

from arm_warp.cli import ArgumentParser, fail, git_commit, positive_int, quiet_warp, warp_device


def main(argv: list[str] | None = None) -> int:
    from arm_warp.sim.tasks import TASK_NAMES as TASKS

    parser = ArgumentParser(prog="camera_frames.py", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, default="grasp")
    parser.add_argument("--num-envs", type=positive_int, default=4, help="worlds, one row each (default 4)")
    parser.add_argument("--steps", type=int, default=10, help="control steps before the picture (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--spread", action="store_true", help="spread light, texture and noise over the worlds")
    parser.add_argument("--learning-view", action="store_true", help="the learning view instead of 640x480")
    parser.add_argument("--device", type=warp_device, default=None)
    parser.add_argument("--out", required=True, help="PNG file to write")
    quiet_warp()
    args = parser.parse_args(argv)
    if args.steps < 0:
        fail(parser.prog, f"--steps must be 0 or more, got {args.steps}", 2)
    folder = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(folder):
        fail(parser.prog, f"the folder of --out, {folder}, does not exist")
    if not args.out.endswith(".png"):
        fail(parser.prog, f"--out must name a .png file, got {args.out}", 2)

    import numpy as np
    import warp as wp

    from arm_warp.sensors.camera import TEXTURES, save_frames_png
    from arm_warp.sim.config import EnvConfig
    from arm_warp.sim.env import ArmEnv

    n = args.num_envs
    env = ArmEnv(EnvConfig(task=args.task, seed=args.seed), n, device=args.device)
    d = env.disturbances
    if args.spread:
        d.lux.assign(np.linspace(300.0, 10000.0, n, dtype=np.float32))
        d.light_azimuth.assign(np.linspace(0.0, 2.0 * np.pi, n, endpoint=False, dtype=np.float32))
        d.light_elevation.assign(np.full(n, np.radians(60.0), dtype=np.float32))
        d.texture.assign((np.arange(n) % len(TEXTURES)).astype(np.int32))
        d.visual_noise.assign(np.linspace(0.01, 0.05, n, dtype=np.float32))
    actions = wp.zeros((n, env.action_dim), dtype=float, device=env.device)
    for _ in range(args.steps):
        env.step(actions)
    conditions = (d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise)
    env.model.bvh_refit_shapes(env.state_0)
    if args.learning_view:
        env.sensing.camera.update(env.state_0, *conditions)
        rgb, depth = env.sensing.camera.rgb.numpy(), env.sensing.camera.depth.numpy()
    else:
        rgb, depth = env.sensing.camera.render_full(env.state_0, *conditions)
    save_frames_png(args.out, rgb, depth)

    host = {
        k: getattr(d, k).numpy()
        for k in ("lux", "light_azimuth", "light_elevation", "texture", "visual_noise", "occlusion_ratio")
    }
    occlusion = env.occlusion.numpy()
    lines = [
        f"Wrist camera of {n} worlds ({args.task}, seed {args.seed}, after {args.steps} control steps), "
        f"{depth.shape[2]}×{depth.shape[1]} px; colour left, depth right (near bright, invalid black).",
        "",
        f"`python {' '.join([os.path.relpath(sys.argv[0]), *sys.argv[1:]])}` at commit {git_commit()} on "
        f"{env.device}." + (" The visual draws were spread over Table 3's ranges (`--spread`)." if args.spread else ""),
        "",
        "| row | light [lux] | azimuth [deg] | elevation [deg] | texture | noise σ | occlusion drawn | occlusion now |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for w in range(n):
        lines.append(
            f"| {w} | {host['lux'][w]:.0f} | {np.degrees(host['light_azimuth'][w]):.0f} | "
            f"{np.degrees(host['light_elevation'][w]):.0f} | {TEXTURES[host['texture'][w]]} | "
            f"{host['visual_noise'][w]:.3f} | {host['occlusion_ratio'][w]:.2f} | {occlusion[w]:.2f} |"
        )
    caption = os.path.splitext(args.out)[0] + ".md"
    with open(caption, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {args.out} and {caption}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
