"""The committed UR5e + 2F-85 stage, loaded into Newton on the CPU, against UR's and Robotiq's published numbers."""

import math
import os
import shutil
import subprocess
import sys

import newton
import numpy as np
import pytest
import warp as wp
from conftest import ROOT, pose_matrix, shape_world_pose

from arm_warp.sim import assets, scripted

ARM_JOINT_LABELS = [f"/ur5e/joints/{name}" for name in assets.ARM_JOINTS]
ARM_LINKS = ["shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"]


@pytest.fixture(scope="module")
def robot(device):
    """One robot world without gravity, its state at the zero configuration."""
    model = assets.build_robot_worlds(1, device=device, ground=False)
    state = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    return model, state


def _dof(model, label: str) -> int:
    return int(model.joint_qd_start.numpy()[list(model.joint_label).index(label)])


def test_arm_joints_ranges_and_torque_limits(robot):
    model, _ = robot
    labels = list(model.joint_label)
    types = model.joint_type.numpy()
    dofs = [_dof(model, label) for label in ARM_JOINT_LABELS]
    assert all(types[labels.index(label)] == newton.JointType.REVOLUTE for label in ARM_JOINT_LABELS)
    np.testing.assert_allclose(model.joint_limit_lower.numpy()[dofs], -2.0 * math.pi, rtol=1e-6)
    np.testing.assert_allclose(model.joint_limit_upper.numpy()[dofs], 2.0 * math.pi, rtol=1e-6)
    np.testing.assert_allclose(model.joint_effort_limit.numpy()[dofs], [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(model.joint_velocity_limit.numpy()[dofs], math.pi, rtol=1e-6)
    # Torque control: no MuJoCo actuator and no hidden gains on the arm.
    assert (model.joint_target_mode.numpy()[dofs] == int(newton.JointTargetMode.EFFORT)).all()
    assert (model.joint_target_ke.numpy()[dofs] == 0).all() and (model.joint_target_kd.numpy()[dofs] == 0).all()


def test_link_masses_are_ur5e_official(robot):
    model, _ = robot
    labels = list(model.body_label)
    masses = model.body_mass.numpy()
    np.testing.assert_allclose(
        [masses[labels.index(f"/ur5e/{link}")] for link in ARM_LINKS], [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]
    )
    gripper = [masses[labels.index(f"/ur5e/{b}")] for b in ("robotiq_base", "left_finger", "right_finger")]
    assert sum(gripper) == pytest.approx(0.925, abs=1e-6)  # 2F-85 data sheet
    # Inertias are positive definite (a bad principal-axis conversion would break this).
    for inertia in model.body_inertia.numpy():
        assert np.all(np.linalg.eigvalsh(inertia) > 0)


def test_forward_kinematics_matches_dh(robot, device):
    """The flange where UR's DH parameters put it (``scripted.tool_pose``, in the bench frame: UR's base frame turned by
    π about z), and the TCP site where the scripted controller expects it."""
    model, _ = robot
    state = model.state()
    configs = [np.zeros(6), np.array([0.5, -1.2, 1.4, -1.8, -1.57, 0.3]), np.array([-2.9, -0.3, -2.5, 1.0, 2.2, -3.0])]
    configs += list(np.random.default_rng(42).uniform(-math.pi, math.pi, size=(3, 6)))
    for q in configs:
        joint_q = model.joint_q.numpy()
        joint_q[[_dof(model, label) for label in ARM_JOINT_LABELS]] = q
        newton.eval_fk(model, wp.array(joint_q, dtype=float, device=device), model.joint_qd, state)
        flange = shape_world_pose(model, state, "/ur5e/wrist_3_link/tool0")
        expected = scripted.tool_pose(q)
        assert np.abs(flange[:3, 3] - expected[:3, 3]).max() < 1e-3
        assert np.abs(flange[:3, :3] - expected[:3, :3]).max() < 1e-4
        tcp = shape_world_pose(model, state, "/ur5e/robotiq_base/tcp")
        assert np.abs(tcp[:3, 3] - scripted.tcp_position(q)).max() < 1e-3


def test_inverse_kinematics_finds_the_pose_of_known_joint_angles():
    """``scripted.solve_ik`` of every arm at once: from 0.1 rad off, the joint angles whose TCP position and
    top-down gripper pose forward kinematics gives (a pose made from known angles, so its root is known); an arm
    solved alone gets the same answer."""
    rng = np.random.default_rng(7)
    q_true = np.array(scripted.HOME_Q) + rng.uniform(-0.3, 0.3, size=(16, 6))
    q_true[:, 4] = -math.pi / 2  # wrist 2 at −π/2 keeps the tool's z axis straight down for these shoulders
    q_true[:, 3] = -math.pi / 2 - q_true[:, 1] - q_true[:, 2]  # wrist 1 levels the tool with the upper arm
    pose = scripted.tool_poses(q_true)
    assert np.abs(pose[:, :3, 2] - [0.0, 0.0, -1.0]).max() < 1e-9  # pointing down, as the IK's goal asks
    position = scripted.tcp_positions(q_true)
    yaw = np.arctan2(pose[:, 1, 0], pose[:, 0, 0])
    start = q_true + rng.uniform(-0.1, 0.1, size=q_true.shape)
    q = scripted.solve_ik(position, yaw, start)
    assert np.abs(q - q_true).max() < 1e-6
    # each arm's answer is its own, bit for bit, whatever arms are solved with it
    assert np.array_equal(scripted.solve_ik(position[5:6], yaw[5:6], start[5:6])[0], q[5])
    one = scripted.solve_ik(position[3], yaw[3], q_true[3] + 0.05)  # one arm alone: the same root
    assert one.shape == (6,) and np.abs(one - q_true[3]).max() < 1e-6


def _pad_gap(model, state) -> float:
    """Distance between the inner faces of the two pads [m], along the closing axis."""
    left = shape_world_pose(model, state, "/ur5e/left_finger/collisions/left_inner_finger_pad_collision_0")
    right = shape_world_pose(model, state, "/ur5e/right_finger/collisions/right_inner_finger_pad_collision_0")
    labels = list(model.shape_label)
    pad = labels.index("/ur5e/left_finger/collisions/left_inner_finger_pad_collision_0")
    thickness = 2.0 * model.shape_scale.numpy()[pad][1]
    # Each pad is thin along its own y axis, which is the closing axis.
    return float(abs((right[:3, 3] - left[:3, 3]) @ left[:3, 1]) - thickness)


def test_gripper_stroke_is_85_mm(robot, device):
    model, state = robot
    assert _pad_gap(model, state) == pytest.approx(0.085, abs=1e-4)
    closed = model.state()
    joint_q = model.joint_q.numpy()
    for name in assets.GRIPPER_JOINTS:
        dof = _dof(model, f"/ur5e/joints/{name}")
        joint_q[dof] = model.joint_limit_upper.numpy()[dof]
    newton.eval_fk(model, wp.array(joint_q, dtype=float, device=device), model.joint_qd, closed)
    assert _pad_gap(model, closed) == pytest.approx(0.0, abs=1e-4)


def _drive_gripper(model, solver, state, control, target: float, steps: int, contacts=None, pipeline=None, obs=None):
    """Move both finger targets towards ``target`` at the gripper's speed, stepping the solver at 500 Hz."""
    dt = 0.002
    dofs = [_dof(model, f"/ur5e/joints/{name}") for name in assets.GRIPPER_JOINTS]
    other = model.state()
    target_q = control.joint_target_q.numpy()
    for _ in range(steps):
        step = assets.GRIPPER_SPEED * dt
        target_q[dofs] = np.clip(target, target_q[dofs] - step, target_q[dofs] + step)
        control.joint_target_q.assign(target_q)
        if pipeline is not None:
            pipeline.collide(state, contacts)
        solver.step(state, other, control, contacts, dt, observables=obs)
        state, other = other, state
    return state


def test_gripper_closes_and_opens_its_full_stroke(robot):
    model, _ = robot
    solver = newton.solvers.SolverMuJoCo(model)
    state, control = model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    # 42.5 mm at 0.15 m/s is 142 steps; the rest is the servo settling.
    state = _drive_gripper(model, solver, state, control, 0.0425, 300)
    assert _pad_gap(model, state) == pytest.approx(0.0, abs=1e-3)
    state = _drive_gripper(model, solver, state, control, 0.0, 300)
    assert _pad_gap(model, state) == pytest.approx(0.085, abs=1e-3)
    assert np.isfinite(state.joint_q.numpy()).all()


@pytest.mark.parametrize("grip_force", [235.0, 60.0])
def test_gripper_squeezes_box_with_configured_force(device, grip_force):
    """A free 50 mm box between the open pads, no gravity: once stalled, each pad presses with the grip force."""
    builder = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    assets.add_robot(builder, grip_force=grip_force, load_visual_shapes=False)
    probe = builder.finalize(device=device)
    probe_state = probe.state()
    newton.eval_fk(probe, probe.joint_q, probe.joint_qd, probe_state)
    tcp = shape_world_pose(probe, probe_state, "/ur5e/robotiq_base/tcp")
    base = pose_matrix(probe_state.body_q.numpy()[list(probe.body_label).index("/ur5e/robotiq_base")])
    quat = wp.quat_from_matrix(wp.mat33(*base[:3, :3].ravel().tolist()))
    box_body = builder.add_body(xform=wp.transform(wp.vec3(*tcp[:3, 3]), quat), label="box")
    # The box is 50 mm along the closing axis (x of the gripper base frame).
    box = builder.add_shape_box(box_body, hx=0.025, hy=0.02, hz=0.015, cfg=newton.ModelBuilder.ShapeConfig(density=500))
    model = builder.finalize(device=device)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=False, cone="elliptic", impratio=10.0)
    pipeline = newton.CollisionPipeline(model)
    contacts = pipeline.contacts()
    obs = solver.observables({solver.ObservableKind.CONTACT_F}, contacts=contacts)
    state, control = model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    # 1.2 s: the jaws close in about 0.1 s, the rest lets the impact settle.
    state = _drive_gripper(model, solver, state, control, 0.0425, 600, contacts, pipeline, obs)

    count = int(contacts.rigid_contact_count.numpy()[0])
    shape0, shape1 = contacts.rigid_contact_shape0.numpy()[:count], contacts.rigid_contact_shape1.numpy()[:count]
    # Normal component of each contact force.
    normals = contacts.rigid_contact_normal.numpy()[:count]
    forces = np.abs((obs.contact_f.numpy()[:count, :3] * normals).sum(axis=1))
    labels = list(model.shape_label)
    per_pad = {}
    for a, b, f in zip(shape0, shape1, forces, strict=True):
        if box in (a, b):
            other = labels[b if a == box else a]
            per_pad[other.split("/")[2]] = per_pad.get(other.split("/")[2], 0.0) + float(f)
    # Only the two pads press on the box (contacts within the gap carry no force).
    assert {body for body, force in per_pad.items() if force > 1.0} == {"left_finger", "right_finger"}, per_pad
    for force in (per_pad["left_finger"], per_pad["right_finger"]):
        assert force == pytest.approx(grip_force, rel=0.02)
    # The box is held between the pads, squeezed by less than a millimetre a side; the impact of the jaws may have
    # slid it a little along the pads (free-floating, it weighs 30 g).
    assert _pad_gap(model, state) == pytest.approx(0.05, abs=2e-3)
    assert np.linalg.norm(state.body_q.numpy()[box_body][:3] - tcp[:3, 3]) < 0.015


def test_64_worlds_step_with_finite_state(device):
    model = assets.build_robot_worlds(64, device=device)
    assert model.world_count == 64
    solver = newton.solvers.SolverMuJoCo(model)
    state, other, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    for _ in range(100):
        solver.step(state, other, control, None, 0.002)
        state, other = other, state
    joint_q = state.joint_q.numpy().reshape(64, -1)
    assert np.isfinite(joint_q).all() and np.isfinite(state.body_q.numpy()).all()
    # Identical worlds stay identical: replication did not couple them.
    # (Worlds sit at different offsets, so float32 rounding differs a little between them.)
    np.testing.assert_allclose(joint_q, np.broadcast_to(joint_q[0], joint_q.shape), atol=1e-3)
    # The arm has moved (it falls under gravity with zero torque), so something was simulated.
    assert np.abs(joint_q[0, :6]).max() > 0.01


def test_missing_asset_names_file_and_script(tmp_path, monkeypatch):
    monkeypatch.setattr(assets, "ASSET_DIR", str(tmp_path))
    with pytest.raises(assets.AssetError, match=r"ur5e_2f85\.usda is missing.*scripts/build_assets\.py"):
        assets.add_robot(newton.ModelBuilder())


def test_corrupt_asset_names_file_and_script(tmp_path, monkeypatch):
    (tmp_path / assets.ROBOT_STAGE).write_text("#usda 1.0\n( defaultPrim = \n def Xform {{{ garbage")
    monkeypatch.setattr(assets, "ASSET_DIR", str(tmp_path))
    with pytest.raises(assets.AssetError, match=r"ur5e_2f85\.usda cannot be read.*scripts/build_assets\.py"):
        assets.add_robot(newton.ModelBuilder())


def test_missing_mesh_layer_names_file_and_script(tmp_path, monkeypatch):
    shutil.copy(os.path.join(assets.ASSET_DIR, assets.ROBOT_STAGE), tmp_path / assets.ROBOT_STAGE)
    monkeypatch.setattr(assets, "ASSET_DIR", str(tmp_path))
    with pytest.raises(assets.AssetError, match=r"ur5e_2f85_meshes\.usdc.*scripts/build_assets\.py"):
        assets.add_robot(newton.ModelBuilder())


def test_committed_stage_is_what_build_assets_writes(tmp_path):
    """The committed physics layer equals a fresh build: nobody edited it by hand, and the build is deterministic."""
    result = subprocess.run(
        [sys.executable, "scripts/build_assets.py", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    committed = open(os.path.join(assets.ASSET_DIR, assets.ROBOT_STAGE), encoding="utf-8").read()
    fresh = (tmp_path / assets.ROBOT_STAGE).read_text(encoding="utf-8")
    assert fresh == committed


def test_every_committed_layer_has_a_default_prim():
    from pxr import Sdf

    layers = sorted(f for f in os.listdir(assets.ASSET_DIR) if f.endswith((".usda", ".usdc")))
    assert len(layers) == 8
    for name in layers:
        layer = Sdf.Layer.FindOrOpen(os.path.join(assets.ASSET_DIR, name))
        assert layer.defaultPrim and layer.GetPrimAtPath(f"/{layer.defaultPrim}"), name


def test_sim_does_not_import_torch():
    code = "import sys, arm_warp.sim.assets, arm_warp.authoring.robot_usd; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
