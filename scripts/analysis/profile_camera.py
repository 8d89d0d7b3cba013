"""GPU profile of the wrist camera: refit, Newton's tracer per render order, our shading, vision statistics.

The script that wrote h100_camera_profile.txt (see README.md); run from the repository root on a CUDA machine."""
import sys, time
import warp as wp
wp.config.quiet = True
from newton.sensors import SensorCamera
from arm_warp.sim.config import EnvConfig, SensorConfig
from arm_warp.sim.env import ArmEnv

def timed(f, reps=5):
    f(); wp.synchronize()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter(); f(); wp.synchronize(); ts.append((time.perf_counter() - t0) * 1000)
    return sorted(ts)[len(ts) // 2]

for n, w, h in [(1024, 80, 60), (1024, 640, 480), (4096, 80, 60)]:
    env = ArmEnv(EnvConfig(task="grasp", sensors=SensorConfig(camera_width=w, camera_height=h)), n, device="cuda:0")
    env.reset(); wp.synchronize()
    st, d, cam = env.state_0, env.disturbances, env.camera
    v = cam._view
    cam._locate(st)
    row = {"refit": timed(lambda: env.model.bvh_refit_shapes(st))}
    RC = SensorCamera.RenderConfig
    for name, order in [("pixel", 0), ("view", 1), ("tiled", 2)]:
        cfg = RC(render_order=order)
        def tr(cfg=cfg):
            cam.tracer.update(st, cam.mount_transform, v.rays, depth_image=v.ray_depth, forward_depth_image=v.forward_depth,
                normal_image=v.normal, albedo_image=v.albedo, shape_index_image=v.shape_index, render_config=cfg)
        row["tracer_" + name] = timed(tr)
        row["depth_only_" + name] = timed(lambda cfg=cfg: cam.tracer.update(st, cam.mount_transform, v.rays,
                                           depth_image=v.ray_depth, render_config=cfg))
    row["camera_update"] = timed(lambda: cam.update(st, d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise))
    img = env._groups["rgb"]
    row["vision_stats"] = timed(lambda: env.quality.update_vision(img))
    mrays = n * w * h / 1e6
    print(f"N={n} {w}x{h} ({mrays:.1f} M rays): " + ", ".join(f"{k} {t:.2f} ms" for k, t in row.items()), flush=True)
    del env, cam, v
