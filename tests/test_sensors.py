"""The sensor kernels against known answers, on a small synthetic scene of 4 worlds (CPU device).

Each world holds a floor slab, a wall and an occluder plate (free bodies whose poses the tests write), a camera
site 0.5 m above the floor looking down, and a lidar site 10 m up looking along +x.
"""

import math

import newton
import numpy as np
import pytest
import warp as wp

from arm_warp.sensors import camera, force_torque, lidar, quality
from arm_warp.sensors.frames import SensorRate

WORLDS = 4
FLOOR_TOP = 0.0
CAMERA_HEIGHT = 0.5
LIDAR_HEIGHT = 10.0
PARK = (50.0, 50.0, 50.0)


class Scene:
    def __init__(self, device):
        template = newton.ModelBuilder()
        template.add_site(-1, xform=wp.transform((0.0, 0.0, CAMERA_HEIGHT), wp.quat_identity()), label="camera")
        look_x = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), -0.5 * math.pi)  # its -Z turned onto +x
        template.add_site(-1, xform=wp.transform((0.0, 0.0, LIDAR_HEIGHT), look_x), label="lidar")
        self.bodies = {}
        for name, half in (("floor", (2.0, 2.0, 0.01)), ("wall", (0.1, 3.0, 3.0)), ("plate", (0.05, 0.3, 0.005))):
            body = template.add_body(label=name)
            template.add_shape_box(body, hx=half[0], hy=half[1], hz=half[2])
            self.bodies[name] = body
        builder = newton.ModelBuilder()
        builder.replicate(template, WORLDS)
        self.per_world = template.body_count
        self.model = builder.finalize(device=device)
        self.state = self.model.state()
        labels = list(self.model.shape_label)
        self.sites = {
            name: wp.array([i for i, lb in enumerate(labels) if lb == name], dtype=wp.int32, device=device)
            for name in ("camera", "lidar")
        }
        surface = np.zeros(self.model.shape_count, dtype=np.int32)
        floor_bodies = {self.bodies["floor"] + self.per_world * w for w in range(WORLDS)}
        floor_shapes = [i for i, b in enumerate(self.model.shape_body.numpy()) if b in floor_bodies]
        surface[floor_shapes] = camera.SURFACE_BACKGROUND
        self.surface = wp.array(surface, dtype=wp.int32, device=device)
        self.device = device
        self.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS)

    def place(self, **poses):
        """Body positions per world, e.g. ``floor=[(x, y, z)] * 4``; bodies not named are parked far away."""
        q = self.state.body_q.numpy()
        for name, body in self.bodies.items():
            for w in range(WORLDS):
                p = poses.get(name, [PARK] * WORLDS)[w]
                q[body + self.per_world * w] = (*p, 0.0, 0.0, 0.0, 1.0)
        self.state.body_q.assign(q)
        self.model.bvh_refit_shapes(self.state)

    def conditions(self, lux=5000.0, texture=camera.TEXTURE_WOOD, noise=0.01, azimuth=0.0, elevation=0.5 * math.pi):
        def arr(x, dtype=float):
            return wp.array(np.broadcast_to(np.asarray(x), (WORLDS,)).copy(), dtype=dtype, device=self.device)

        return arr(lux), arr(azimuth), arr(elevation), arr(texture, wp.int32), arr(noise)


@pytest.fixture(scope="module")
def scene(device):
    return Scene(device)


def _camera(scene, **kw):
    return camera.WristCamera(scene.model, scene.sites["camera"], physics_dt=0.002, shape_surface=scene.surface, **kw)


def test_depth_of_a_plane_at_half_a_metre_reads_half_a_metre_over_the_whole_image(scene):
    scene.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS)
    cam = _camera(scene)
    lux = 1000.0  # below the light that starts dropping depth out
    cam.update(scene.state, *scene.conditions(lux=lux))
    depth = cam.depth.numpy()
    sigma = (camera.DEPTH_NOISE[0] + camera.DEPTH_NOISE[1] * CAMERA_HEIGHT**2) * (1 + lux / camera.SUNLIGHT_NOISE_LUX)
    assert depth.shape == (WORLDS, 60, 80)
    assert np.abs(depth - CAMERA_HEIGHT).max() <= 6.0 * sigma + camera.DEPTH_UNIT
    assert abs(depth.mean() - CAMERA_HEIGHT) < 2e-4
    assert depth.std() > 0.5 * sigma  # the noise is there
    # Quantised to whole millimetres.
    np.testing.assert_allclose(depth * 1000.0, np.round(depth * 1000.0), atol=1e-3)
    # A second frame draws new noise; glass drops out most depth pixels.
    before = depth.copy()
    cam.update(scene.state, *scene.conditions(lux=lux, texture=camera.TEXTURE_GLASS))
    assert not np.array_equal(cam.depth.numpy(), before)
    dropped = (cam.depth.numpy() == 0.0).mean()
    assert abs(dropped - camera.GLASS_DROPOUT) < 0.03


def test_strong_light_and_glossy_surfaces_degrade_the_depth_of_an_active_sensor(scene):
    """On a matte plane at 0.5 m: no dropout up to 2,000 lux, then a share rising to 0.3 at 10,000 lux, and noise that
    grows as σ (1 + lux / 5,000); a metal background seen head-on loses half its pixels."""
    scene.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS)
    cam = _camera(scene)
    lux = np.array([0.0, 2000.0, 6000.0, 10000.0])
    cam.update(scene.state, *scene.conditions(lux=lux, texture=camera.TEXTURE_WOOD))
    depth = cam.depth.numpy().reshape(WORLDS, -1)
    dropped = (depth == 0.0).mean(axis=1)
    np.testing.assert_allclose(dropped, [0.0, 0.0, 0.15, 0.3], atol=0.03)
    sigma = (camera.DEPTH_NOISE[0] + camera.DEPTH_NOISE[1] * CAMERA_HEIGHT**2) * (1 + lux / camera.SUNLIGHT_NOISE_LUX)
    spread = np.array([row[row > 0].std() for row in depth])
    np.testing.assert_allclose(spread, sigma, rtol=0.15)  # 1 mm steps on a σ of 1.5–4.5 mm
    cam.update(scene.state, *scene.conditions(lux=0.0, texture=camera.TEXTURE_METAL))
    # Head-on: the pixels whose ray is within 20° of the plane's normal, by the pinhole of the 80×60 view.
    tx, ty = (math.tan(math.radians(f / 2)) for f in camera.FOV_DEG)
    x = (2 * (np.arange(80) + 0.5) / 80 - 1) * tx
    y = (2 * (np.arange(60) + 0.5) / 60 - 1) * ty
    cos = 1 / np.sqrt(1 + x[None, :] ** 2 + y[:, None] ** 2)
    head_on = (cos > camera.SPECULAR_DROPOUT[0]).mean()
    assert abs((cam.depth.numpy() == 0.0).mean() - camera.SPECULAR_DROPOUT[1] * head_on) < 0.03


def test_full_frame_has_the_table_2_resolution_and_the_same_intrinsics(scene):
    scene.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS)
    cam = _camera(scene)
    rgb, depth = cam.render_full(scene.state, *scene.conditions(noise=0.0))
    assert rgb.shape == (WORLDS, 480, 640, 3) and depth.shape == (WORLDS, 480, 640)
    # A plate 0.1 m wide at 0.25 m below the camera spans 0.1 / (2·0.25·tan(28.5°)) of the image width.
    scene.place(floor=[(0.0, 0.0, -0.01)] * WORLDS, plate=[(0.0, 0.0, CAMERA_HEIGHT - 0.25 - 0.005)] * WORLDS)
    rgb, depth = cam.render_full(scene.state, *scene.conditions(lux=1000.0, noise=0.0))
    row = depth[0, 240]
    covered = np.mean(np.abs(row - 0.25) < 0.01)
    assert abs(covered - 0.1 / (0.5 * math.tan(math.radians(28.5)))) < 0.01


def test_full_frame_stream_renders_the_first_worlds_each_its_own_and_keeps_masked_ones(scene):
    # Plates 0.25 m and 0.3 m below the camera in worlds 0 and 1: each frame shows its own world's plate.
    heights = [0.25, 0.3, 0.25, 0.25]
    scene.place(floor=[(0.0, 0.0, -0.01)] * WORLDS, plate=[(0.0, 0.0, CAMERA_HEIGHT - h - 0.005) for h in heights])
    cam = _camera(scene, full_frame_views=2)
    cam.update(scene.state, *scene.conditions(lux=1000.0))  # below the light that drops depth out
    depth = cam.frame_depth.numpy()
    assert depth.shape == (2, 480, 640) and cam.frame_rgb.shape == (2, 3, 480, 640)
    for w in range(2):
        covered = np.mean(np.abs(depth[w, 240] - heights[w]) < 0.01)
        assert abs(covered - 0.1 / (2 * heights[w] * math.tan(math.radians(28.5)))) < 0.01, (w, covered)
    # Its frames agree with the learning view of the same worlds: the plate's depth at the image centre.
    np.testing.assert_allclose(depth[:, 240, 320], cam.depth.numpy()[:2, 30, 40], atol=0.01)
    # An update restricted to world 0 leaves world 1's frame as it was.
    scene.place(floor=[(0.0, 0.0, -0.01)] * WORLDS)
    mask = wp.array([1, 0, 0, 0], dtype=wp.int32, device=scene.device)
    cam.update(scene.state, *scene.conditions(lux=1000.0), world_mask=mask)
    after = cam.frame_depth.numpy()
    assert np.abs(after[0] - CAMERA_HEIGHT).max() < 0.01
    np.testing.assert_array_equal(after[1], depth[1])
    with pytest.raises(ValueError, match="full_frame_views"):
        _camera(scene, full_frame_views=WORLDS + 1)


def test_brighter_light_raises_mean_intensity_and_strong_light_saturates(scene):
    scene.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS)
    cam = _camera(scene)
    cam.update(scene.state, *scene.conditions(lux=[0.0, 500.0, 2500.0, 10000.0], texture=camera.TEXTURE_CHECKER))
    rgb = cam.rgb.numpy()
    means = rgb.mean(axis=(1, 2, 3))
    assert np.all(np.diff(means) > 0.02), means
    assert means[0] < 0.02  # 0 lux: only noise, clipped at black
    assert (rgb[3] >= 1.0).mean() > 0.3  # the checker's white squares saturate at 10,000 lux
    assert (rgb[1] >= 1.0).mean() < 0.01


def test_clarity_falls_under_heavier_occlusion_and_noise(scene):
    # Worlds 0-2: no plate, a plate over part of the view, a plate over all of it; world 3: no plate, more noise.
    plates = [PARK, (0.0, 0.0, 0.3), (0.0, 0.0, 0.45), PARK]
    scene.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS, plate=plates)
    cam = _camera(scene)
    cam.update(
        scene.state, *scene.conditions(texture=camera.TEXTURE_CHECKER, noise=[0.01, 0.01, 0.01, 0.05], lux=1500.0)
    )
    confidence = wp.zeros((WORLDS, 3), dtype=float, device=scene.device)
    q = quality.SignalQuality(WORLDS, confidence, device=scene.device)
    q.update_vision(cam.rgb)
    clarity = q.stats.numpy()[:, quality.VISION, 3]
    assert clarity[0] > clarity[1] > clarity[2], clarity
    assert clarity[3] < clarity[0], clarity
    # Mean and variance are those of the image's luminance; the entropy of a two-tone checker is about 1 bit.
    rgb = cam.rgb.numpy()
    lum = 0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2]
    np.testing.assert_allclose(q.stats.numpy()[:, quality.VISION, 0], lum.mean(axis=(1, 2)), rtol=1e-4)
    np.testing.assert_allclose(q.stats.numpy()[:, quality.VISION, 1], lum.var(axis=(1, 2)), rtol=1e-3, atol=1e-6)


def test_clarity_of_hand_made_images():
    """Smooth structure scores near 1, white noise on a flat image near 0 (the fine band dominates)."""
    h, w = 60, 80
    x = np.mgrid[0:h, 0:w][1]
    stripes = 0.5 + 0.4 * np.sin(2 * np.pi * x / 16.0)
    noise = 0.5 + 0.05 * np.random.default_rng(0).standard_normal((h, w))
    images = np.stack([stripes, noise, np.full((h, w), 0.5), stripes])[:, None].astype(np.float32)
    confidence = wp.zeros((4, 3), dtype=float, device="cpu")
    q = quality.SignalQuality(4, confidence, device="cpu")
    q.update_vision(wp.array(images, dtype=float, device="cpu"))
    stats = q.stats.numpy()[:, quality.VISION]
    assert stats[0, 3] > 0.9 and stats[1, 3] < 0.2 and stats[2, 3] < 1e-3
    np.testing.assert_allclose(stats[1, 1], images[1].var(), rtol=1e-3)
    np.testing.assert_allclose(stats[0], stats[3])  # batched worlds do not interfere
    assert stats[2, 2] == 0.0  # a constant image has zero entropy


def test_lidar_reads_a_box_at_1_2_m_and_flags_one_beyond_2_m(scene):
    # The wall's near face at 1.2 m in world 0, at 2.5 m in world 1; nothing in front of worlds 2 and 3.
    walls = [(1.3, 0.0, LIDAR_HEIGHT), (2.6, 0.0, LIDAR_HEIGHT), PARK, PARK]
    scene.place(floor=[(0.0, 0.0, FLOOR_TOP - 0.01)] * WORLDS, wall=walls)
    sensor = lidar.EndEffectorLidar(scene.model, scene.sites["lidar"], physics_dt=0.002)
    assert sensor.beam_count == 61
    sensor.update(scene.state)
    ranges, valid = sensor.ranges.numpy(), sensor.valid.numpy()
    centre = sensor.beam_count // 2
    sigma = lidar.RANGE_NOISE[0] + lidar.RANGE_NOISE[1] * 1.2
    assert abs(ranges[0, centre] - 1.2) < 5 * sigma and valid[0, centre] == 1.0
    # Off-centre beams hit the flat face at 1.2 / cos(angle).
    angles = np.radians(np.arange(61) - 30.0)
    np.testing.assert_array_less(np.abs(ranges[0] - 1.2 / np.cos(angles)), 5 * (sigma + 0.005 * 0.2))
    assert valid[1].sum() == 0 and (ranges[1] == 0.0).all()
    assert valid[2:].sum() == 0
    confidence = wp.zeros((WORLDS, 3), dtype=float, device=scene.device)
    q = quality.SignalQuality(WORLDS, confidence, device=scene.device)
    q.update_lidar(sensor.ranges, sensor.valid, sensor.beam_directions, sensor.beams_per_row)
    np.testing.assert_allclose(confidence.numpy()[:, 2], [1.0, 0.0, 0.0, 0.0], atol=0.04)  # a 3σ test on 59 triples
    stats = q.stats.numpy()[:, quality.LIDAR]
    np.testing.assert_allclose(stats[0, 0], ranges[0].mean(), rtol=1e-5)
    assert 0.5 < stats[0, 3] <= 1.0  # points spread evenly along a flat wall


def test_lidar_sees_a_body_moved_in_front_of_it(scene):
    sensor = lidar.EndEffectorLidar(scene.model, scene.sites["lidar"], physics_dt=0.002, horizontal_fov_deg=0.0)
    scene.place(floor=[(0.0, 0.0, -0.01)] * WORLDS)
    sensor.update(scene.state)
    assert sensor.valid.numpy().sum() == 0
    scene.place(floor=[(0.0, 0.0, -0.01)] * WORLDS, wall=[(0.6, 0.0, LIDAR_HEIGHT)] * WORLDS)
    sensor.update(scene.state)
    np.testing.assert_allclose(sensor.ranges.numpy()[:, 0], 0.5, atol=0.02)


def test_force_statistics_of_hand_made_windows():
    taps = 16
    t = np.arange(taps)
    windows = np.zeros((4, taps, 6), dtype=np.float32)
    windows[0, :, 2] = -9.0  # steady
    windows[1, :, 2] = -9.0 + 2.0 * np.sin(2 * np.pi * 6 * t / taps)  # chatter at 6/16 of the sample rate
    windows[2, :, 2] = -9.0 + 2.0 * np.sin(2 * np.pi * 1 * t / taps)  # a slow swing
    windows[3, :, 0] = np.where(t % 2 == 0, 1.0, -1.0)  # alternating at the Nyquist rate
    q, _ = _force_quality(windows, np.zeros((4, taps, 3)), taps)
    stats = q.stats.numpy()[:, quality.FORCE]
    np.testing.assert_allclose(stats[:, 0], [9.0, 9.0, 9.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(stats[:, 1], [0.0, 2.0, 2.0, 1.0], atol=1e-5)  # variance of A sin is A²/2
    np.testing.assert_allclose(stats[:, 3], [1.0, 0.0, 1.0, 0.0], atol=1e-5)


def _force_quality(windows, loads, counts, q=None):
    """``SignalQuality`` after one force update of hand-made windows ``(n, T, 6)``, tool loads ``(n, T, 3)`` and
    reading counts; returns it and c_force."""
    n = windows.shape[0]
    if q is None:
        q = quality.SignalQuality(n, wp.zeros((n, 3), dtype=float, device="cpu"), device="cpu")
    counts = np.broadcast_to(np.asarray(counts, dtype=np.int32), (n,)).copy()
    q.update_force(
        wp.array(windows.astype(np.float32), dtype=float, device="cpu"),
        wp.array(loads.astype(np.float32), dtype=float, device="cpu"),
        wp.array(counts, dtype=wp.int32, device="cpu"),
    )
    return q, q.confidence.numpy()[:, 1].copy()


def _sensor_reading(load, rng, noise):
    """A window of F/T readings of a tool load ``(n, T, 3)``: white noise of σ ``noise`` [N], the 0.1 N steps."""
    window = np.zeros((*load.shape[:2], 6))
    window[..., :3] = load + noise * rng.standard_normal(load.shape)
    return np.round(window / force_torque.FORCE_RESOLUTION) * force_torque.FORCE_RESOLUTION


def test_force_confidence_has_known_answers_for_noise_and_drift():
    """At rest (a constant tool load): a reading alternating by ±a about it has second differences of ±4a, each of
    squared norm 16a², so a per-channel noise variance of 16a² / (6 · median χ²₃) and no bias; a constant offset b is a
    bias of b and no noise. Before the episode's first reading c_force is 1."""
    taps = 16
    t = np.arange(taps)
    load = np.zeros((4, taps, 3))
    load[..., 2] = -9.0
    windows = np.zeros((4, taps, 6))
    windows[..., :3] = load
    windows[1, :, 0] += np.where(t % 2 == 0, 0.1, -0.1)
    windows[2, :, 0] += 0.3
    windows[3] = 0.0  # an empty window at the start of an episode
    q, c_force = _force_quality(windows, load, [taps, taps, taps, 0])
    noise_ref2, bias_ref2 = quality.FORCE_NOISE_REF**2, quality.FORCE_BIAS_REF**2
    noise = 16.0 * 0.1**2 / (6.0 * 2.365973884)
    expected = [1.0, 1.0 / (1.0 + noise / noise_ref2), 1.0 / (1.0 + 0.3**2 / bias_ref2), 1.0]
    np.testing.assert_allclose(c_force, expected, rtol=1e-4)
    np.testing.assert_allclose(q.force_bias.numpy(), [[0, 0, 0], [0, 0, 0], [0.3, 0, 0], [0, 0, 0]], atol=1e-5)


def test_force_confidence_reads_white_noise_not_a_contact_made_or_broken():
    """White noise of σ per channel: the median estimate of σ² over many windows is σ² (the median of 14 second
    differences' χ²₃ norms, scaled by χ²₃'s median). A tare window in which a contact is made (a 5 N step) or struck
    (a 5 N impulse of one reading) scores as the clean window does; a sum of squares would read the step as 0.45 N of
    noise (c_force 0.17)."""
    taps, n = 16, 256
    rng = np.random.default_rng(5)
    load = np.zeros((n, taps, 3))
    sigma = 0.3
    windows = np.zeros((n, taps, 6))
    windows[..., :3] = sigma * rng.standard_normal((n, taps, 3))
    q, c_white = _force_quality(windows, load, taps)
    c_drift = 1.0 / (1.0 + (q.force_bias.numpy() ** 2).sum(axis=1) / quality.FORCE_BIAS_REF**2)  # the noise's mean
    estimate = quality.FORCE_NOISE_REF**2 * (c_drift / c_white - 1.0)
    assert abs(np.median(estimate) / sigma**2 - 1.0) < 0.1, np.median(estimate)
    np.testing.assert_allclose(q.force_noise.numpy(), estimate, rtol=1e-3, atol=1e-6)
    # Clean tare windows: one as it is, one with a contact made at its reading 8, one struck for one reading. The
    # bias the step leaves (its mean over the window) is the drift factor's; the noise factor is as clean.
    zero = np.zeros((3, taps, 3))
    tare = _sensor_reading(zero, rng, force_torque.FORCE_NOISE)
    tare[1, 8:, 2] += 5.0
    tare[2, 8, 0] += 5.0
    q, _ = _force_quality(tare, zero, taps)
    c_noise = 1.0 / (1.0 + q.force_noise.numpy() / quality.FORCE_NOISE_REF**2)
    np.testing.assert_allclose(c_noise[1:], c_noise[0], atol=0.05)
    assert c_noise.min() > 0.85, c_noise


def test_force_confidence_is_held_after_the_tare():
    """Tared on a clean window at the episode's start, c_force holds through what the scene does to the force later:
    the fingers squeezing an object (a 20 N grip that chatters by 1 N per channel) or an object struck (a 5 N impulse)
    leave it as tared; a new episode tares again (a drift of 0.5 N scores low)."""
    taps = 16
    rng = np.random.default_rng(6)
    zero = np.zeros((3, taps, 3))
    q, c_tared = _force_quality(_sensor_reading(zero, rng, force_torque.FORCE_NOISE), zero, taps)
    assert c_tared.min() > 0.85, c_tared
    later = _sensor_reading(zero, rng, force_torque.FORCE_NOISE)
    later[0, :, 1] += 20.0 + rng.standard_normal(taps)
    later[1] += rng.standard_normal((taps, 6))
    later[2, 8, 0] += 5.0
    _, c_later = _force_quality(later, zero, 40, q)
    np.testing.assert_allclose(c_later, c_tared, rtol=1e-6)
    drifting = _sensor_reading(zero + np.array([0.5, 0.0, 0.0]), rng, force_torque.FORCE_NOISE)
    _, c_new = _force_quality(drifting, zero, taps, q)
    assert c_new.max() < 0.2, c_new


def test_force_confidence_reads_noise_and_drift_not_the_arm_moving():
    """Hand-made windows of a moving arm: the tool load swings by 20 N (the tool's weight turning and its inertia). The
    clean sensor scores high; white noise of 0.5 N (Table 3's largest force disturbance) or a drift of 0.5 N scores
    low. After the tare, a held object (a payload riding with the tool) leaves the confidence as it was."""
    taps, n = 16, 8
    rng = np.random.default_rng(3)
    t = np.arange(taps)[None, :, None]
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(n, 1, 3))
    load = 10.0 * np.sin(2 * np.pi * 2.0 * t / force_torque.RATE_HZ + phase) + np.array([0.0, 0.0, -9.0])
    clean = _sensor_reading(load, rng, force_torque.FORCE_NOISE)
    noisy = _sensor_reading(load, rng, 0.5)
    direction = rng.standard_normal((n, 1, 3))
    drift = 0.5 * direction / np.linalg.norm(direction, axis=2, keepdims=True)
    drifting = _sensor_reading(load + drift, rng, force_torque.FORCE_NOISE)
    windows = np.concatenate([clean, noisy, drifting])
    _, c_force = _force_quality(windows, np.concatenate([load] * 3), taps)
    c_clean, c_noisy, c_drifting = c_force.reshape(3, n)
    assert np.median(c_clean) > 0.85 and c_clean.min() > 0.75, c_clean
    assert np.median(c_noisy) < 0.2 and c_noisy.max() < 0.35, c_noisy
    assert np.median(c_drifting) < 0.25 and c_drifting.max() < 0.35, c_drifting
    # The arm's motion alone: the same clean readings of a still arm score alike.
    still = np.broadcast_to(load[:, :1], load.shape)
    _, c_still = _force_quality(_sensor_reading(still, rng, force_torque.FORCE_NOISE), still, taps)
    assert abs(np.median(c_still) - np.median(c_clean)) < 0.05, (c_still, c_clean)
    # Tared clean, then holding an object of 0.3 the tool's mass: the load it adds rides with the tool's own.
    q, _ = _force_quality(clean, load, taps)
    _, c_holding = _force_quality(_sensor_reading(1.3 * load, rng, force_torque.FORCE_NOISE), load, 40, q)
    assert np.median(c_holding) > 0.85 and c_holding.min() > 0.75, c_holding


def test_lidar_confidence_falls_with_dropout_and_range_noise_not_with_the_scene():
    """Hand-made scans of the 61-beam fan: the clean nominal noise on a wall, on a tilted wall with a box in front of
    it (two edges) scores high; five times the nominal noise, or 30 % of the beams dropped, scores low; c_lidar is
    the valid share times the share of consistent triples."""
    directions = lidar.fan_directions(lidar.HORIZONTAL_FOV_DEG, 0.0, lidar.RESOLUTION_DEG).reshape(-1, 3)
    angles = np.arcsin(directions[:, 0])
    rng = np.random.default_rng(4)
    wall = 0.4 / np.cos(angles)
    tilted = 0.6 / np.cos(angles - 0.4) * np.cos(0.4)
    boxed = np.where(np.abs(angles) < np.radians(8.0), 0.3 / np.cos(angles), tilted)
    a, b = lidar.RANGE_NOISE
    truth = np.stack([wall, boxed, wall, wall])
    ranges = truth + np.array([1.0, 1.0, 5.0, 1.0])[:, None] * (a + b * truth) * rng.standard_normal(truth.shape)
    valid = np.ones_like(ranges)
    valid[3, rng.permutation(61)[:18]] = 0.0
    ranges = ranges * valid
    confidence = wp.zeros((4, 3), dtype=float, device="cpu")
    q = quality.SignalQuality(4, confidence, device="cpu")
    q.update_lidar(
        wp.array(ranges.astype(np.float32), dtype=float, device="cpu"),
        wp.array(valid.astype(np.float32), dtype=float, device="cpu"),
        wp.array(directions.astype(np.float32), dtype=wp.vec3, device="cpu"),
        61,
    )
    c_lidar = confidence.numpy()[:, 2]
    assert c_lidar[0] > 0.95 and c_lidar[1] > 0.9, c_lidar
    assert c_lidar[2] < 0.6 and c_lidar[3] < 0.75, c_lidar
    # World 3: 43 of 61 valid, and the triples left whole are consistent.
    triples = [i for i in range(1, 60) if valid[3, i - 1 : i + 2].all()]
    bend = [abs(ranges[3, i - 1] - 2 * ranges[3, i] + ranges[3, i + 1]) for i in triples]
    tolerance = [quality.LIDAR_CONSISTENCY * np.sqrt(6) * (a + b * ranges[3, i]) for i in triples]
    consistent = sum(x <= tol for x, tol in zip(bend, tolerance, strict=True))
    np.testing.assert_allclose(c_lidar[3], 43 / 61 * consistent / len(triples), rtol=1e-5)


def test_sensor_rates_update_on_the_right_physics_steps():
    steps = np.arange(1, 501)  # one second at 500 Hz
    for rate, first in ((30, [17, 34, 50, 67]), (100, [5, 10, 15, 20]), (20, [25, 50, 75, 100])):
        due = [k for k in steps if SensorRate(rate, 0.002).due(int(k))]
        assert len(due) == rate
        assert due[:4] == first
    with pytest.raises(ValueError):
        SensorRate(33.3, 0.002)
