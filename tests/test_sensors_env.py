"""The sensors inside ArmEnv (CPU device, 4 worlds with different draws): F/T of a static load, drift,
quantisation, update rates, groups and fresh readings after a reset, the confidences under motion and degradation."""

import newton
import numpy as np
import pytest
import warp as wp
from conftest import pose_matrix

from arm_warp.sensors import force_torque, lidar
from arm_warp.sensors.frames import SensorRate
from arm_warp.sim.config import EnvConfig
from arm_warp.sim.env import ArmEnv

WORLDS = 4
GRAVITY = 9.81


@pytest.fixture(scope="module")
def env(device):
    return ArmEnv(EnvConfig(task="grasp", seed=5), WORLDS, device=device)


def _zero(env):
    return wp.zeros((env.world_count, env.action_dim), dtype=float, device=env.device)


def _gripper_bodies(env) -> np.ndarray:
    labels = list(env.model.body_label)
    world = env.model.body_world.numpy()
    names = ("/ur5e/robotiq_base", "/ur5e/left_finger", "/ur5e/right_finger")
    return (
        np.array(
            [
                [i for i, lb in enumerate(labels) if lb == name and world[i] == w]
                for name in names
                for w in range(WORLDS)
            ]
        )
        .reshape(len(names), WORLDS)
        .T
    )


def _expected_static_wrench(env, extra_mass=None):
    """The load of the still gripper (and an extra mass on its base) in each sensor frame: m·g along gravity, and
    the moment of that weight about the sensor origin."""
    bodies = _gripper_bodies(env)
    mass = env.model.body_mass.numpy()
    com = env.model.body_com.numpy()
    body_q = env.state_0.body_q.numpy()
    sensor = env.sensing.force_torque.mount_transform.numpy()
    out = np.zeros((WORLDS, 6))
    for w in range(WORLDS):
        frame = pose_matrix(sensor[w])
        force = np.zeros(3)
        torque = np.zeros(3)
        for b in bodies[w]:
            weight = np.array([0.0, 0.0, -mass[b] * GRAVITY])
            c = pose_matrix(body_q[b]) @ np.append(com[b], 1.0)
            force += weight
            torque += np.cross(c[:3] - frame[:3, 3], weight)
        out[w, :3] = frame[:3, :3].T @ force
        out[w, 3:] = frame[:3, :3].T @ torque
    return out


def _settle(env, steps=25):
    for _ in range(steps):
        env.step(_zero(env))


def test_still_gripper_reads_its_weight_and_a_held_mass_along_gravity(env):
    """The arm is still under gravity compensation with zero torques; drift is switched off for the check."""
    env.reset()
    env.disturbances.force_drift.zero_()
    _settle(env)
    assert np.abs(env.proprio.numpy()[:, 6:12]).max() < 0.01  # joints at rest
    window = env.sensing.force_torque.window.numpy().copy()
    expected = _expected_static_wrench(env)
    # Mean of the 16-reading window: the noise averages to σ/4, quantisation adds at most half a step.
    force_bound = force_torque.FORCE_RESOLUTION / 2 + 4 * force_torque.FORCE_NOISE / 4 + 0.02
    torque_bound = force_torque.TORQUE_RESOLUTION / 2 + 4 * force_torque.TORQUE_NOISE / 4 + 0.002
    np.testing.assert_array_less(np.abs(window.mean(axis=1)[:, :3] - expected[:, :3]), force_bound)
    np.testing.assert_array_less(np.abs(window.mean(axis=1)[:, 3:] - expected[:, 3:]), torque_bound)
    np.testing.assert_allclose(np.linalg.norm(window.mean(axis=1)[:, :3], axis=1), 0.925 * GRAVITY, atol=force_bound)

    # Hang 0.5 kg more on the gripper: the reading grows by 0.5 kg · g along gravity.
    bodies = _gripper_bodies(env)[:, 0]
    mass = env.model.body_mass.numpy()
    mass[bodies] += 0.5
    env.model.body_mass.assign(mass)
    inv = env.model.body_inv_mass.numpy()
    inv[bodies] = 1.0 / mass[bodies]
    env.model.body_inv_mass.assign(inv)
    env.solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)
    try:
        env.disturbances.force_drift.zero_()
        _settle(env, 10)
        loaded = env.sensing.force_torque.window.numpy().mean(axis=1)
        sensor = env.sensing.force_torque.mount_transform.numpy()
        for w in range(WORLDS):
            down = pose_matrix(sensor[w])[:3, :3].T @ np.array([0.0, 0.0, -1.0])
            gain = loaded[w, :3] - window.mean(axis=1)[w, :3]
            np.testing.assert_allclose(gain, 0.5 * GRAVITY * down, atol=2 * force_bound)
    finally:
        mass[bodies] -= 0.5
        env.model.body_mass.assign(mass)
        inv[bodies] = 1.0 / mass[bodies]
        env.model.body_inv_mass.assign(inv)
        env.solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)


def test_drift_shows_in_the_mean_reading_and_readings_are_quantised(env):
    env.reset()
    drifts = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, -0.3, 0.0], [0.2, 0.2, 0.2]], dtype=np.float32)
    env.disturbances.force_drift.assign(drifts)
    _settle(env)
    mean = env.sensing.force_torque.window.numpy().mean(axis=1)
    expected = _expected_static_wrench(env)
    np.testing.assert_allclose(mean[:, :3] - expected[:, :3], drifts, atol=0.1)
    # A drawn drift follows Table 3 (0-0.5 N) and differs between worlds.
    env.reset()
    drawn = np.linalg.norm(env.disturbances.force_drift.numpy(), axis=1)
    assert (drawn <= 0.5 + 1e-6).all() and len(np.unique(drawn)) == WORLDS
    _settle(env, 8)
    w = env.sensing.force_torque.window.numpy()
    np.testing.assert_allclose(w[..., :3] / 0.1, np.round(w[..., :3] / 0.1), atol=1e-3)
    np.testing.assert_allclose(w[..., 3:] / 0.005, np.round(w[..., 3:] / 0.005), atol=1e-3)
    assert len(np.unique(np.round(w[..., :3] / 0.1))) > 3  # noise moves readings across steps


def test_readings_change_on_their_rate_and_are_held_in_between(env):
    """Over 10 control steps of 10 substeps each, starting at physics step p0: the camera (30 Hz) and lidar
    (20 Hz) images change exactly in the control steps holding one of their update steps; the F/T window
    advances by its two 100 Hz readings every control step."""
    p0 = env._physics_step
    substeps = env.config.substeps
    depth_before = env.sensing.camera.depth.numpy().copy()
    lidar_before = env.sensing.lidar.ranges.numpy().copy()
    window_before = env.sensing.force_torque.window.numpy().copy()
    camera_changed, lidar_changed = [], []
    for _ in range(10):
        env.step(_zero(env))
        assert env.done.numpy().sum() == 0
        depth, ranges, window = (
            env.sensing.camera.depth.numpy(),
            env.sensing.lidar.ranges.numpy(),
            env.sensing.force_torque.window.numpy(),
        )
        camera_changed.append(not np.array_equal(depth, depth_before))
        lidar_changed.append(not np.array_equal(ranges, lidar_before))
        np.testing.assert_array_equal(window[:, :-2], window_before[:, 2:])
        depth_before, lidar_before, window_before = depth.copy(), ranges.copy(), window.copy()
    steps = [range(p0 + k * substeps + 1, p0 + (k + 1) * substeps + 1) for k in range(10)]
    assert camera_changed == [any(SensorRate(30, 0.002).due(s) for s in r) for r in steps]
    assert lidar_changed == [any(SensorRate(20, 0.002).due(s) for s in r) for r in steps]
    assert 0 < sum(camera_changed) < 10 and 0 < sum(lidar_changed) < sum(camera_changed)


def test_groups_and_final_observation_and_fresh_readings_after_reset(env):
    groups = env.observations()
    assert {k: v.shape for k, v in groups.items()} == {
        "proprio": (WORLDS, 25),
        "gripper": (WORLDS, 2),
        "gains": (WORLDS, 3),
        "privileged": (WORLDS, 7),
        "alignment": (WORLDS, 2),
        "depth": (WORLDS, 1, 60, 80),
        "rgb": (WORLDS, 3, 60, 80),
        "wrench": (WORLDS, 16, 6),
        "lidar": (WORLDS, 2, 61),
        "quality": (WORLDS, 3, 4),
        "confidence": (WORLDS, 3),
        "object_id": (WORLDS,),
        "object_symmetry": (WORLDS,),
        "visibility": (WORLDS, 2),
        "target_camera": (WORLDS, 7),
    }
    assert groups["depth"].ptr == env.sensing.camera.depth.ptr  # views, not copies
    # Ten steps: the camera's target pose is of its last frame (30 Hz), and the object still settles onto the bench
    # at some 9 mm/s in the first three.
    _settle(env, 10)
    for name in ("depth", "rgb", "wrench", "lidar", "quality", "target_camera"):
        assert np.isfinite(groups[name].numpy()).all(), name
    conf = env.confidence.numpy()
    assert ((conf[:, 1:] > 0.0) & (conf[:, 1:] <= 1.0)).all()
    # True target pose in the camera frame agrees with the world-frame pose and the camera's mount.
    cam = pose_matrix(env.sensing.camera.mount_transform.numpy()[0])
    target = pose_matrix(env.state_0.body_q.numpy()[env.scene.target_body.numpy()[0]])
    np.testing.assert_allclose(
        env.sensing.camera.target_pose.numpy()[0, :3], (np.linalg.inv(cam) @ target)[:3, 3], atol=1e-4
    )

    # Time world 1 out: its final observation keeps the last readings, its new episode starts with new ones.
    env.episode_step.assign(np.where(np.arange(WORLDS) == 1, env.max_episode_steps - 1, 5).astype(np.int32))
    env.step(_zero(env))
    assert env.done.numpy().tolist() == [0, 1, 0, 0]
    final = env.final_observations()
    assert np.abs(final["wrench"].numpy()[1]).sum() > 0.0
    np.testing.assert_array_equal(groups["wrench"].numpy()[1], 0.0)  # the new episode's window starts empty
    assert not np.array_equal(groups["depth"].numpy()[1], final["depth"].numpy()[1])  # re-rendered on reset
    assert not np.array_equal(groups["lidar"].numpy()[1], final["lidar"].numpy()[1])  # rescanned on reset


def _confidences_under_random_torques(env, steps=30, *, drift=0.0, ft_noise=None, lidar_noise=None):
    """c_force and c_lidar of every world and step (after the first 8, once the F/T window is full) under uniform
    random torques of half the UR5e's limits, with the sensors' noise [N] / [m, -] as given (None: nominal) and a drift
    of ``drift`` [N] in a different direction in each world."""
    ft, lid = env.sensing.force_torque, env.sensing.lidar
    ft.noise = wp.vec2(ft_noise if ft_noise is not None else force_torque.FORCE_NOISE, force_torque.TORQUE_NOISE)
    lid.noise = wp.vec2(*(lidar_noise if lidar_noise is not None else lidar.RANGE_NOISE))
    try:
        env.reset()
        directions = np.random.default_rng(8).standard_normal((env.world_count, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        env.disturbances.force_drift.assign((drift * directions).astype(np.float32))
        rng = np.random.default_rng(7)
        kept = []
        for k in range(steps):
            actions = rng.uniform(-0.5, 0.5, size=(env.world_count, env.action_dim)).astype(np.float32)
            actions[:, 6:9] = 1.0 / 3.0
            env.step(wp.array(actions, dtype=float, device=env.device))
            if k >= 8:
                kept.append(env.confidence.numpy()[:, 1:].copy())
        assert env.done.numpy().sum() == 0
        return np.array(kept)
    finally:
        ft.noise = wp.vec2(force_torque.FORCE_NOISE, force_torque.TORQUE_NOISE)
        lid.noise = wp.vec2(*lidar.RANGE_NOISE)


def test_confidences_stay_high_on_a_moving_arm_and_fall_with_noise_and_drift(env):
    """Under random torques the clean sensors keep c_force and c_lidar high; white F/T noise of 0.5 N, the largest
    drift of Table 3 (0.5 N) or five times the lidar's range noise bring that sensor's confidence low and leave the
    other's. The tared bias is the drift."""
    clean = _confidences_under_random_torques(env)
    assert np.median(clean[..., 0]) > 0.85 and np.median(clean[..., 1]) > 0.9, np.median(clean, axis=(0, 1))
    assert env.proprio.numpy()[:, 6:12].std() > 0.3  # the arm does move
    noisy = _confidences_under_random_torques(env, ft_noise=0.5)
    assert np.median(noisy[..., 0]) < 0.25, np.median(noisy[..., 0])
    drifting = _confidences_under_random_torques(env, drift=0.5)
    assert np.median(drifting[..., 0]) < 0.25, np.median(drifting[..., 0])
    np.testing.assert_allclose(env.sensing.quality.force_bias.numpy(), env.disturbances.force_drift.numpy(), atol=0.06)
    scattered = _confidences_under_random_torques(env, lidar_noise=tuple(5.0 * x for x in lidar.RANGE_NOISE))
    assert np.median(scattered[..., 1]) < 0.6, np.median(scattered[..., 1])
    for degraded in (noisy, drifting):
        np.testing.assert_allclose(np.median(degraded[..., 1]), np.median(clean[..., 1]), atol=0.05)
    np.testing.assert_allclose(np.median(scattered[..., 0]), np.median(clean[..., 0]), atol=0.05)
