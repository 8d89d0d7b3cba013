"""Profile of the wrist camera: BVH refit, Newton's tracer in each render order, our shading, vision statistics.

For each ``--configs`` entry ``WORLDS:WIDTHxHEIGHT`` builds that many grasp worlds with that learning view, resets them
and times, as the median of ``--reps`` device-synchronised runs after one untimed: the BVH refit; Newton's tracer with
every G-buffer output the camera uses and with depth alone, in each of its render orders (pixel priority, view
priority, tiled); ``WristCamera.update`` (the tracer in the camera's own order, plus our shading); and the vision
statistics of eq. 6. Prints a line per entry; ``--out`` also writes them, under a line of provenance
(``results/bench/h100_camera_profile.txt``).

    python scripts/analysis/profile_camera.py [--configs 1024:80x60 1024:640x480 4096:80x60] [--reps 5]
                                              [--device cuda:0] [--out FILE.txt]
"""

from __future__ import annotations

import argparse
import sys
import time

from arm_warp.cli import ArgumentParser, positive_int, provenance, quiet_warp, warp_device, write_text

CONFIGS = ("1024:80x60", "1024:640x480", "4096:80x60")
"""The worlds and views of ``results/bench/h100_camera_profile.txt``."""
ORDERS = (("pixel", "PIXEL_PRIORITY"), ("view", "VIEW_PRIORITY"), ("tiled", "TILED"))
"""Newton's render orders, by the short name of the printout."""


def config_spec(text: str) -> tuple[int, int, int]:
    """``WORLDS:WIDTHxHEIGHT`` as ``(worlds, width, height)``."""
    try:
        worlds, view = text.split(":")
        width, height = view.lower().split("x")
        spec = int(worlds), int(width), int(height)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WORLDS:WIDTHxHEIGHT (e.g. 1024:80x60), got {text!r}") from None
    if min(spec) < 1:
        raise argparse.ArgumentTypeError(f"worlds, width and height must be at least 1, got {text!r}")
    return spec


def timed(f, reps: int) -> float:
    """Median wall time of ``f()`` over ``reps`` runs after one untimed, the device synchronised [ms]."""
    import warp as wp

    f()
    wp.synchronize()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        f()
        wp.synchronize()
        times.append((time.perf_counter() - start) * 1000)
    return sorted(times)[len(times) // 2]


def profile(worlds: int, width: int, height: int, reps: int, device: str) -> dict[str, float]:
    """The timings of one configuration [ms], by name."""
    import warp as wp
    from newton.sensors import SensorCamera

    from arm_warp.sim.config import EnvConfig, SensorConfig
    from arm_warp.sim.env import ArmEnv

    sensors = SensorConfig(camera_width=width, camera_height=height)
    env = ArmEnv(EnvConfig(task="grasp", sensors=sensors), worlds, device=device)
    env.reset()
    wp.synchronize()
    state, d, sensing = env.state_0, env.disturbances, env.sensing
    camera = sensing.camera
    view = camera._view  # the learning view's rays and G-buffer, which the camera's update traces into
    camera._locate(state)
    row = {"refit": timed(lambda: env.model.bvh_refit_shapes(state), reps)}
    for name, order in ORDERS:
        config = SensorCamera.RenderConfig(render_order=getattr(SensorCamera.RenderOrder, order))

        def trace(config=config):
            camera.tracer.update(
                state,
                camera.mount_transform,
                view.rays,
                depth_image=view.ray_depth,
                forward_depth_image=view.forward_depth,
                normal_image=view.normal,
                albedo_image=view.albedo,
                shape_index_image=view.shape_index,
                render_config=config,
            )

        def trace_depth(config=config):
            camera.tracer.update(
                state, camera.mount_transform, view.rays, depth_image=view.ray_depth, render_config=config
            )

        row["tracer_" + name] = timed(trace, reps)
        row["depth_only_" + name] = timed(trace_depth, reps)
    conditions = (d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise)
    row["camera_update"] = timed(lambda: camera.update(state, *conditions), reps)
    image = sensing.groups["rgb"] if camera.rgb_enabled else sensing.groups["depth"]
    row["vision_stats"] = timed(lambda: sensing.quality.update_vision(image), reps)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="profile_camera.py", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--configs", nargs="+", type=config_spec, default=[config_spec(c) for c in CONFIGS], metavar="WORLDS:WxH"
    )
    parser.add_argument("--reps", type=positive_int, default=5, help="timed runs of each operation (default: 5)")
    parser.add_argument("--device", type=warp_device, default="cuda:0")
    parser.add_argument("--out", help="also write the printout to this file")
    quiet_warp()
    args = parser.parse_args(argv)
    lines = []
    for worlds, width, height in args.configs:
        row = profile(worlds, width, height, args.reps, args.device)
        rays = worlds * width * height / 1e6
        timings = ", ".join(f"{k} {t:.2f} ms" for k, t in row.items())
        lines.append(f"N={worlds} {width}x{height} ({rays:.1f} M rays): {timings}")
        print(lines[-1], flush=True)
    if args.out:
        p = provenance(args.device)
        header = f"# {p['command']}, git commit {p['git_commit']}, {p['date']}, {p['device_name']}\n"
        write_text(args.out, header + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
