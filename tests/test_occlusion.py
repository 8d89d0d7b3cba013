"""The occluder and the realised occlusion: visibility by rays, the drawn ratio realised along a scripted approach."""

import numpy as np
import pytest
from conftest import load_script, shape_world_pose
from scipy.spatial.transform import Rotation

from arm_warp.sim.config import EnvConfig, SensorConfig
from arm_warp.sim.env import ArmEnv
from arm_warp.sim.occluders import OCCLUDER_GAP, OCCLUDER_NEAREST

occlusion_script = load_script("scripts/occlusion.py")


def test_visibility_counts_the_rays_that_reach_the_target_and_the_share_an_occluder_stops(device):
    """The target 0.3 m along the wrist camera's axis, the panel away: in view, not occluded; the panel face-on halfway
    between them: in view, all of it occluded; the target under the bench top: out of view."""
    env = ArmEnv(EnvConfig(task="grasp", seed=8, sensors=SensorConfig(enabled=False)), 1, device=device)
    camera = shape_world_pose(env.model, env.state_0, "/ur5e/robotiq_base/wrist_camera")
    axis = -camera[:3, 2]  # cameras look along their −z
    body_q = env.state_0.body_q.numpy()
    target = int(env.scene.target_body.numpy()[0])
    occluder = int(env.scene.occluder_body.numpy()[0])
    face_on = Rotation.from_matrix(camera[:3, :3]).as_quat()  # the panel's thin axis along the camera's

    def measure(target_at, occluder_at) -> np.ndarray:
        q = body_q.copy()
        q[target, :3] = target_at
        q[occluder, :3] = occluder_at
        q[occluder, 3:] = face_on
        env.state_0.body_q.assign(q)
        env.occluders.measure(env.state_0, env.disturbances, env.episode, env.episode_step)
        return env.observations()["visibility"].numpy()[0].copy()

    far = [0.0, 3.0, -5.0]
    share, occlusion = measure(camera[:3, 3] + 0.3 * axis, far)
    assert share > 0.0 and occlusion == 0.0
    share_hidden, occlusion = measure(camera[:3, 3] + 0.3 * axis, camera[:3, 3] + 0.15 * axis)
    assert share_hidden == share and occlusion == 1.0  # behind an occluder is still in view
    below = camera[:3, 3] + 0.3 * axis
    below[2] = -0.2  # under the bench top, straight below
    assert measure(below, far)[0] == 0.0


def test_the_occluder_realises_the_held_ratio(device):
    """With the disturbances held at their maximum (70 % occlusion) and at none, the panel hides 70 % of the target's
    visible rays at every step of the approach, or nothing."""
    env = ArmEnv(EnvConfig(task="grasp", seed=4, sensors=SensorConfig(enabled=False)), 4, device=device)
    for level, expected in ((1.0, 0.7), (0.0, 0.0)):
        env.set_disturbance_level(level)
        env.reset()
        drawn, realised, in_view = occlusion_script.approach(env)
        np.testing.assert_allclose(drawn, expected, atol=1e-6)
        np.testing.assert_allclose(realised, expected, atol=0.05)
        assert in_view.min() >= 0.9


def test_the_panel_stands_at_a_drawn_share_of_the_room_in_front_of_the_target(device):
    """Along the line of sight the panel stands between OCCLUDER_NEAREST from the camera and the target, at a share of
    that room drawn per episode (uniform: its range does not give the target's away), also where the ratio is 0
    (held level 0: in the scene, hiding none of the target, not parked)."""
    worlds = 16
    env = ArmEnv(EnvConfig(task="grasp", seed=4, sensors=SensorConfig(enabled=False)), worlds, device=device)
    scene = env.scene
    occluders, targets = scene.occluder_body.numpy(), scene.target_body.numpy()
    centers, radii = scene.variant_center.numpy(), scene.variant_radius.numpy()
    for level in (None, 0.0):
        env.set_disturbance_level(level)
        env.reset()
        env.step()
        body_q, variants = env.state_0.body_q.numpy(), env.disturbances.variant.numpy()
        shares = []
        for w in range(worlds):
            eye = shape_world_pose(env.model, env.state_0, "/ur5e/robotiq_base/wrist_camera", w)[:3, 3]
            pose = body_q[targets[w]]
            center = pose[:3] + Rotation.from_quat(pose[3:]).apply(centers[variants[w]])
            distance = np.linalg.norm(center - eye)
            plane = np.dot(body_q[occluders[w], :3] - eye, (center - eye) / distance)  # the panel's depth
            far = distance - radii[variants[w]] - OCCLUDER_GAP  # (or nearer: the target's nearest visible point)
            assert OCCLUDER_NEAREST - 1e-4 <= plane <= far + 1e-4, (level, w, plane, far)
            shares.append((plane - OCCLUDER_NEAREST) / (far - OCCLUDER_NEAREST))
        assert np.ptp(shares) > 0.5 and 0.2 < np.std(shares) < 0.4, shares  # a uniform share's deviation: 0.29
    np.testing.assert_allclose(env.observations()["visibility"].numpy()[:, 1], 0.0, atol=0.05)


def test_the_panel_keeps_up_with_a_camera_under_random_torques(device):
    """Under random torques (a camera moving fast, the panel anywhere between it and the target) the realised occlusion
    stays near the drawn ratio: the panel is posed anew after every substep a sensor reads (posed once a control step,
    a panel near the camera lagged its motion by 0.21 on the mean against 0.04)."""
    worlds = 32
    env = ArmEnv(EnvConfig(task="grasp", seed=3, sensors=SensorConfig(enabled=False)), worlds, device=device)
    env.reset()
    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(60):
        actions = rng.uniform(-1.0, 1.0, size=(worlds, env.actions.shape[1])).astype(np.float32)
        env.actions.assign(actions)
        env.step()
        visibility = env.observations()["visibility"].numpy()
        seen = visibility[:, 0] > 0.0
        gaps.append(np.abs(visibility[seen, 1] - env.disturbances.occlusion_ratio.numpy()[seen]))
    gaps = np.concatenate(gaps)
    assert gaps.size > 500 and gaps.mean() < 0.08, (gaps.size, gaps.mean())


@pytest.mark.slow
def test_the_realised_occlusion_follows_the_drawn_ratio_decile_by_decile(device):
    """Over 128 episodes of a scripted approach under Table 3's draws, the mean realised occlusion of the episodes in
    each decile of the drawn ratio is within ±0.02 of their mean drawn ratio (at this seed every decile's gap is
    below 0.005, over 128 episodes as over 256; one episode's realised ratio strays up to ~0.02 from its draw)."""
    env = ArmEnv(EnvConfig(task="grasp", seed=17, sensors=SensorConfig(enabled=False)), 128, device=device)
    drawn, realised, _ = occlusion_script.approach(env)
    deciles = occlusion_script.by_decile(drawn, realised)
    assert len(deciles) == 7 and min(d["episodes"] for d in deciles) >= 10, deciles
    for d in deciles:
        assert abs(d["realised_mean"] - d["drawn_mean"]) <= 0.02, d
