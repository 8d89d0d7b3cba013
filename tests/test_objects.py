"""The object library on the CPU: every object spawns at rest, and the scripted grasp closes across its narrowest width
and lifts the draws a top-down grasp can hold."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
import warp as wp
from conftest import ROOT
from scipy.spatial.transform import Rotation

from arm_warp.sim import target_geometry
from arm_warp.sim.config import EnvConfig, SensorConfig
from arm_warp.sim.env import ArmEnv
from arm_warp.sim.scripted import PALM_CLEARANCE, ScriptedGrasp, home_yaw
from arm_warp.sim.tasks.base import SPAWN_HEIGHT

CONFIG = EnvConfig(task="grasp", seed=4, episode_length_s=4.0, sensors=SensorConfig(enabled=False))


def _env_drawing(monkeypatch, device, names: list[str], yaws_deg: list[float] | None = None, config=CONFIG) -> ArmEnv:
    """A grasp env of one world per name whose episodes draw that object (at the yaws given) and all else as usual."""
    env = ArmEnv(config, len(names), device=device)
    variants = np.array([env.scene.variant_names.index(name) for name in names], dtype=np.int32)
    draw = env.randomization.draw

    def drawing(done, episode):
        draw(done, episode)
        env.disturbances.variant.assign(variants)
        if yaws_deg is not None:
            pose = env.disturbances.object_pose.numpy()
            pose[:, 2] = np.radians(yaws_deg)
            env.disturbances.object_pose.assign(pose)

    monkeypatch.setattr(env.randomization, "draw", drawing)
    env.reset()
    return env


def _com(env) -> tuple[np.ndarray, Rotation]:
    pose = env.privileged.numpy().astype(float)
    rotation = Rotation.from_quat(pose[:, 3:7])
    return pose[:, :3] + rotation.apply(env.model.body_com.numpy()[env.scene.target_body.numpy()]), rotation


def test_every_object_spawns_at_rest(monkeypatch, device):
    """Each of the 25 objects, dropped at a random yaw from ``SPAWN_HEIGHT`` as a reset puts it, stays where it is for
    0.5 s: it turns by less than 1° and its centre of mass moves by less than 2 mm, settling at the height its stage
    records."""
    names = target_geometry.variant_names("objects.usda", "/objects")
    env = _env_drawing(monkeypatch, device, names)
    start, start_rotation = _com(env)
    zero = wp.zeros((env.world_count, env.action_dim), dtype=float, device=env.device)
    for _ in range(25):
        env.step(zero)
    end, end_rotation = _com(env)
    turned = np.degrees((end_rotation * start_rotation.inv()).magnitude())
    moved = np.linalg.norm(end - start, axis=1)
    assert turned.max() < 1.0, dict(zip(names, turned.round(2), strict=True))
    assert moved.max() < 0.002, dict(zip(names, (moved * 1000).round(2), strict=True))
    rest = np.array([r["comHeight"] for r in target_geometry.rest_records("objects.usda", "/objects", names)])
    np.testing.assert_allclose(start[:, 2], rest + float(SPAWN_HEIGHT), atol=1e-6)
    np.testing.assert_allclose(end[:, 2], rest, atol=1e-3)


def test_the_scripted_grasp_closes_across_the_narrowest_width(monkeypatch, device):
    """Known answers: across a cube's faces (of its two pairs, the one nearer the home yaw), along a lying cylinder's
    axis, at the home yaw for a standing cylinder (every direction is as narrow), and at a polyhedron's narrowest
    extent; the TCP midway between the faces it closes on, low enough to hold and high enough to keep the gripper's
    base off the object's top."""
    names = ["cube_80mm", "cube_61mm", "cylinder_r50_h80", "cylinder_r30_h80", "polyhedron_6", "cylinder_r20_h120"]
    yaws = [45.0 + 10.0, -170.0, 30.0, 75.0, 100.0, 0.0]
    env = _env_drawing(monkeypatch, device, names, yaws)
    controller = ScriptedGrasp(env)
    yaw = np.radians(yaws)
    home = home_yaw()  # -90°: the fingers close along y at home

    def same_line(a, b, tolerance=0.5):  # two closing directions [rad] along one line, within ``tolerance`` [deg]
        return abs((a - b + math.pi / 2) % math.pi - math.pi / 2) <= math.radians(tolerance)

    # The cube at 55°: its faces close along 55° (≡ -125°, 35° from the home yaw) or 145° (≡ -35°, 55° from it).
    assert same_line(controller.yaw[0], yaw[0]) and controller.yaw[0] == pytest.approx(yaw[0] - math.pi, abs=0.01)
    assert controller.width[0] == pytest.approx(0.080, abs=1e-4)
    assert same_line(controller.yaw[1], yaw[1]) or same_line(controller.yaw[1], yaw[1] + math.pi / 2)
    assert controller.width[1] == pytest.approx(0.06125, abs=1e-4)
    # The lying cylinder's axis is its body's y: closing along yaw + 90°, across its 80 mm length.
    assert same_line(controller.yaw[2], yaw[2] + math.pi / 2) and controller.width[2] == pytest.approx(0.08, abs=1e-4)
    # A cylinder's rims are polygons of 128 sides: their narrowest directions are 1.4° apart.
    assert same_line(controller.yaw[3], home, 1.0) and controller.width[3] == pytest.approx(0.06, abs=1e-4)
    points = target_geometry.variant_points("objects.usda", "/objects", ["polyhedron_6"])[0]
    width, _ = target_geometry.closing_widths(points)
    assert controller.width[4] == pytest.approx(width.min(), abs=1e-6)
    assert same_line(controller.yaw[4], yaw[4] + target_geometry.CLOSING_ANGLES[np.argmin(width)])
    # A box and a cylinder are symmetric about their centre of mass: the TCP is right above it, at its height unless
    # the object's top stands more than PALM_CLEARANCE above that (the lying cylinder's 100 mm, the standing one's
    # 120 mm).
    symmetric = [0, 1, 2, 3, 5]
    np.testing.assert_allclose(controller.grasp[symmetric, :2], controller.com[symmetric, :2], atol=1e-6)
    np.testing.assert_allclose(controller.grasp[[0, 1, 3], 2], controller.com[[0, 1, 3], 2], atol=1e-6)
    tops = np.array([0.1, 0.12]) + float(SPAWN_HEIGHT)
    np.testing.assert_allclose(controller.grasp[[2, 5], 2], tops - PALM_CLEARANCE, atol=1e-5)


def test_the_scripted_grasp_lifts_the_wide_objects_at_any_yaw(monkeypatch, device):
    """The 74 and 80 mm cubes with a corner towards the fingers (113 mm across at the home yaw), the lying cylinders
    at yaws that leave them 90–128 mm wide across the home yaw, the 80 mm standing cylinder: the controller turns the
    wrist and lifts them all; the env's ``close_turn`` finds its first close near each within a degree of the narrow
    side (none for the standing cylinder, which any yaw holds). Kept at the home yaw, the fingers close along the 90°
    line on a 61 mm cube at 20°, whose faces lie along 20° and 110°: 20° off."""
    names = ["cube_80mm", "cube_74mm", "cylinder_r50_h80", "cylinder_r50_h80", "cylinder_r45_h70", "cylinder_r40_h60"]
    yaws = [45.0, -30.0, 0.0, 70.0, -40.0, 10.0]
    env = _env_drawing(monkeypatch, device, names, yaws)
    controller = ScriptedGrasp(env)
    assert (controller.width <= target_geometry.HOLD_WIDTH).all()
    while not controller.finished:
        env.step(controller.act())
    assert env.success.numpy().tolist() == [1] * len(names)
    turn = env.close_turn.numpy()
    assert (0.0 <= turn[:5]).all() and (turn[:5] < 1.0).all() and turn[5] == -1.0, turn
    home = _env_drawing(monkeypatch, device, ["cube_61mm"], [20.0])
    controller = ScriptedGrasp(home, mode="home")
    while home.close_turn.numpy()[0] < 0.0 and not controller.finished:
        home.step(controller.act())
    assert home.close_turn.numpy()[0] == pytest.approx(20.0, abs=1.0)


def test_narrow_sides_of_boxes_by_hand():
    """An 80 mm square box: narrowest across its faces (0°), as narrow 90° away (fold 4); a 100 × 60 mm box: narrowest
    along y (90°), one narrow direction (fold 2); a 40 mm box fits the fingers across every direction (fold 0)."""

    def box(x, y):
        return np.array([[sx * x / 2, sy * y / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, 0.05)])

    angle, fold = target_geometry.narrow_sides(np.stack([box(0.08, 0.08), box(0.1, 0.06), box(0.04, 0.04)]))
    assert fold.tolist() == [4, 2, 0]
    assert angle[0] == pytest.approx(0.0) and angle[1] == pytest.approx(math.pi / 2)


def test_the_align_term_pays_the_fingers_turned_to_the_narrow_side(monkeypatch, device):
    """The ``aligned`` arm's term, worked by hand at the start pose (the fine length scale stretched to 10 m so
    that the distance factor is well away from 0): an 80 mm cube at 30° pays ``(1 + cos 4Δ) / 2`` of Δ between its
    faces and the fingers' closing axis, a cylinder lying at 20° ``(1 + cos 2Δ) / 2`` of Δ from its axis (its body's
    y), a 30 mm cube the whole term (any yaw holds it); 0 under the shaped and the paper arms. The ``alignment`` group
    holds cos kΔ and sin kΔ of the same Δ (and (1, 0) for the small cube) under every arm."""
    import dataclasses

    from arm_warp.sim import tasks
    from arm_warp.sim.config import RewardConfig
    from arm_warp.sim.observations import PROPRIO

    names, yaws = ["cube_80mm", "cylinder_r50_h80", "cube_30mm"], [30.0, 20.0, 10.0]
    reward = RewardConfig(arm="aligned", w_align=0.5, reach_distance_fine=10.0)
    env = _env_drawing(monkeypatch, device, names, yaws, dataclasses.replace(CONFIG, reward=reward))
    env.step(wp.zeros((env.world_count, env.action_dim), dtype=float, device=env.device))
    com, _ = _com(env)
    tcp = env.proprio.numpy()
    near = 1.0 - np.tanh(np.linalg.norm(com - tcp[:, PROPRIO["tcp_pos"]], axis=1) / 10.0)
    axis = Rotation.from_quat(tcp[:, PROPRIO["tcp_quat"]]).apply([1.0, 0.0, 0.0])
    closing = np.arctan2(axis[:, 1], axis[:, 0])
    narrow = np.radians([30.0, 20.0 + 90.0, 0.0])
    expected = (
        0.5
        * near
        * np.array(
            [(1 + math.cos(4 * (narrow[0] - closing[0]))) / 2, (1 + math.cos(2 * (narrow[1] - closing[1]))) / 2, 1.0]
        )
    )
    align = env.reward_terms.numpy()[:, tasks.REWARD_TERMS.index("align")]
    np.testing.assert_allclose(align, expected, rtol=1e-3)
    assert 0.05 < align[0] / expected[2] < 0.95  # the cube's faces are well off the fingers at the home yaw
    k_delta = np.array([4, 2]) * (narrow[:2] - closing[:2])
    turn = env.observations()["alignment"].numpy()
    np.testing.assert_allclose(turn[:2], np.stack([np.cos(k_delta), np.sin(k_delta)], axis=1), atol=2e-3)
    np.testing.assert_array_equal(turn[2], [1.0, 0.0])
    for arm in ("shaped", "paper"):
        config = dataclasses.replace(CONFIG, reward=dataclasses.replace(reward, arm=arm))
        other = _env_drawing(monkeypatch, device, names, yaws, config)
        other.step(wp.zeros((other.world_count, other.action_dim), dtype=float, device=other.device))
        assert (other.reward_terms.numpy()[:, tasks.REWARD_TERMS.index("align")] == 0.0).all()
        np.testing.assert_allclose(other.observations()["alignment"].numpy(), turn, atol=1e-6)


@pytest.mark.slow
def test_the_scripted_grasp_lifts_most_of_the_draws_a_grasp_can_hold(tmp_path):
    """``scripts/scripted_grasp.py`` over 100 random draws (the README's run): at least 85 % of those whose object fits
    the stroke at some closing direction are lifted (90 of 100 with the gripper shut on arrival at the grasp point,
    93 with the timed close before it; over 50 draws the two gave 42 and 45, a difference within the draws' noise)."""
    out = tmp_path / "scripted.json"
    args = [sys.executable, "scripts/scripted_grasp.py", "--worlds", "50", "--rounds", "2", "--modes", "aligned"]
    result = subprocess.run([*args, "--out", str(out)], cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    import json

    aligned = json.loads(out.read_text())["modes"]["aligned"]
    assert aligned["feasible_episodes"] > 0
    assert aligned["lifted_share_of_feasible"] >= 0.85, aligned


def test_the_object_page_is_what_the_stage_gives():
    script = os.path.join(ROOT, "scripts", "analysis", "object_library.py")
    result = subprocess.run([sys.executable, script, "--check"], cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
