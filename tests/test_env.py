"""ArmEnv on the CPU device: every task steps, a scripted grasp succeeds, resets are exact, draws follow Table 3."""

import dataclasses
import math

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation

from arm_warp.sensors.streams import random_streams
from arm_warp.sim import randomization, tasks
from arm_warp.sim.config import EnvConfig, RewardConfig, SensorConfig
from arm_warp.sim.env import ArmEnv
from arm_warp.sim.observations import PROPRIO, PROPRIO_DIM
from arm_warp.sim.prop_spec import BASE_SIZE, CONTAINER_INNER, CONTAINER_WALL, PEGS, SLOT_CLEARANCE, SLOT_OFFSETS
from arm_warp.sim.scripted import (
    CLOSE_RADIUS,
    CLOSE_SEGMENT,
    RELEASE_SEGMENT,
    TRANSFER_SEGMENTS,
    ScriptedGrasp,
    ScriptedTransfer,
    segment_steps,
)


def _random_actions(rng, env) -> wp.array:
    a = rng.uniform(-0.3, 0.3, size=(env.world_count, env.action_dim)).astype(np.float32)
    a[:, 6:9] = 1.0 / 3.0
    return wp.array(a, dtype=float, device=env.device)


@pytest.mark.parametrize("task", ["grasp", "place", "assembly"])
def test_task_steps_200_control_steps_under_random_actions(task, device):
    env = ArmEnv(EnvConfig(task=task, seed=3), 8, device=device)
    rng = np.random.default_rng(0)
    episodes = env.episode.numpy().copy()
    for _ in range(200):
        env.step(_random_actions(rng, env))
        assert np.isfinite(env.proprio.numpy()).all()
    assert env.proprio.shape == (8, PROPRIO_DIM)
    assert np.isfinite(env.reward.numpy()).all() and np.isfinite(env.privileged.numpy()).all()
    assert env.watchdog_resets.numpy()[0] == 0
    # 200 steps of 20 ms are 4 s, half the 8 s limit: no world has timed out, none was reset behind our back.
    np.testing.assert_array_equal(env.episode.numpy(), episodes)
    assert (env.episode_step.numpy() == 200).all()
    # The occluder was seen in front of the object at some point in some world.
    assert env.occluders.occlusion_sum.numpy().max() > 0.0


@pytest.mark.parametrize("control_dt", [0.02, 0.04])
def test_scripted_grasp_lifts_the_object_and_success_fires_then(device, control_dt):
    """At 50 Hz and at 25 Hz: the plan is timed in seconds, the same motion in fewer, longer steps."""
    env = ArmEnv(EnvConfig(task="grasp", seed=21, control_dt=control_dt), 1, device=device)
    variant = int(env.disturbances.variant.numpy()[0])
    assert env.scene.variant_kind[variant] == 0, "seed 21 gives world 0 a cube: the controller's known case"
    body = int(env.scene.target_body.numpy()[0])
    spawn_z = float(env.spawn_height.numpy()[0])
    controller = ScriptedGrasp(env)
    fired_at, heights, shut_at = None, [], None
    while not controller.finished:
        before = env.privileged.numpy()[0, 2] - spawn_z
        distance = float(np.linalg.norm(env.proprio.numpy()[0, PROPRIO["tcp_pos"]] - controller.grasp[0]))
        action = controller.act()
        if shut_at is None and action.numpy()[0, -1] > 0.0:
            shut_at = (controller.step_count, distance)
        env.step(action)
        if env.success.numpy()[0]:
            fired_at = controller.step_count
            lift = env.privileged.numpy()[0, 2] - spawn_z
            break
        heights.append(env.privileged.numpy()[0, 2] - spawn_z)
    assert fired_at is not None, f"no success; highest lift {max(heights):.3f} m"
    # The gripper was first commanded shut on the way down, where the TCP came within CLOSE_RADIUS of the grasp point,
    # not on the plan's clock (the still segment at the grasp point starts after the descent's steps).
    descent_end = sum(segment_steps(env.config.control_dt)[:CLOSE_SEGMENT])
    assert shut_at is not None and shut_at[0] <= descent_end and shut_at[1] < CLOSE_RADIUS, shut_at
    # It fired on the first step that ended with the object 0.2 m up, and not before.
    assert lift >= 0.2 and before < 0.2
    assert max(heights) < 0.2
    task = tasks.REWARD_TERMS.index("task")
    assert env.reward_terms.numpy()[0, task] == pytest.approx(1.0)
    # The episode goes on: success stays latched, is paid once, and the object stays up in the closed gripper.
    assert env.terminated.numpy()[0] == 0 and env.done.numpy()[0] == 0 and env.episode.numpy()[0] == 1
    for _ in range(10):
        env.step(controller.act(advance=False))
        assert env.success.numpy()[0] == 1 and env.reward_terms.numpy()[0, task] == 0.0
    assert env.privileged.numpy()[0, 2] - spawn_z > 0.15
    # The reach term, worked by hand from the object's centre of mass and the TCP: coarse plus fine.
    pose = env.privileged.numpy()[0]
    com = pose[:3] + Rotation.from_quat(pose[3:7]).apply(env.model.body_com.numpy()[body])
    d = float(np.linalg.norm(com - env.proprio.numpy()[0, PROPRIO["tcp_pos"]]))
    r = env.config.reward
    expected = r.w_reach * (1 - math.tanh(d / r.reach_distance)) + r.w_reach_fine * (1 - math.tanh(d / 0.05))
    assert d < 0.05 and env.reward_terms.numpy()[0, tasks.REWARD_TERMS.index("reach")] == pytest.approx(expected)


@pytest.mark.parametrize("task, seed", [("place", 2), ("assembly", 1)])
def test_the_scripted_transfer_places_the_object_and_inserts_the_peg(device, task, seed):
    """At 25 Hz, two worlds: seed 2's place (a lying 100 mm cylinder and a standing 70 mm one) and seed 1's assembly
    (two square pegs at 157° and 135° on bases at -6° and -15°: the wrist must turn 17° and 29° for their faces to meet
    the slots'). Success fires in both worlds; the place's only once the gripper is commanded open, after the grasp
    stage paid on the lift; at the end the object rests inside the container's walls below its rim, the peg down in
    its slot, its faces lined up with the slot's."""
    config = EnvConfig(task=task, seed=seed, control_dt=0.04, episode_length_s=7.1, sensors=SensorConfig(enabled=False))
    env = ArmEnv(config, 2, device=device)
    controller = ScriptedTransfer(env)
    ends = np.cumsum(segment_steps(config.control_dt, TRANSFER_SEGMENTS))
    task_term = tasks.REWARD_TERMS.index("task")
    first, staged = np.full(2, -1), np.full(2, -1)
    while not controller.finished:
        action = controller.act()
        env.step(action)
        step = controller.step_count
        if step > ends[CLOSE_SEGMENT - 1]:  # shut from the still segment at the grasp point, open from the release on
            assert (action.numpy()[:, -1] < 0.0).all() == (step > ends[RELEASE_SEGMENT - 1])
        success = env.success.numpy().astype(bool)
        first[success & (first < 0)] = step
        staged[(env.reward_terms.numpy()[:, task_term] == config.reward.grasp_success) & (staged < 0)] = step
    assert (first > 0).all(), first
    pose = env.privileged.numpy().astype(float)
    prop = env.state_0.body_q.numpy()[env.scene.prop_body.numpy()].astype(float)
    local = Rotation.from_quat(prop[:, 3:7]).inv().apply(pose[:, :3] - prop[:, :3])
    if task == "place":
        assert (first > ends[RELEASE_SEGMENT - 1]).all() and ((staged > ends[2]) & (staged <= ends[3])).all()
        com = local + (Rotation.from_quat(prop[:, 3:7]).inv() * Rotation.from_quat(pose[:, 3:7])).apply(
            env.model.body_com.numpy()[env.scene.target_body.numpy()]
        )
        assert (np.abs(com[:, :2]) < CONTAINER_INNER[0] / 2).all() and (
            com[:, 2] < CONTAINER_WALL + CONTAINER_INNER[2]
        ).all()
    else:
        assert (env.disturbances.variant.numpy() == 0).all(), "seed 1 draws two square pegs"
        # Still down in the slot after the release and the retreat (success was within 4 mm of its axis; the peg
        # leans in the 2 mm clearance since), not on the rim 60 mm up.
        assert (np.abs(local[:, :2] - [SLOT_OFFSETS["square"], 0.0]) < PEGS["square"] / 2 + SLOT_CLEARANCE).all()
        assert (local[:, 2] < BASE_SIZE[2] - 0.02).all()
        relative = (Rotation.from_quat(prop[:, 3:7]).inv() * Rotation.from_quat(pose[:, 3:7])).as_euler("xyz")[:, 2]
        assert (np.abs((relative + math.pi / 4) % (math.pi / 2) - math.pi / 4) < math.radians(3.0)).all()
        turned = np.degrees(controller.turned)
        np.testing.assert_allclose(turned, [17.0, 29.4], atol=1.5)


def test_the_target_stays_in_the_cameras_view_along_a_scripted_approach(device):
    """From the start pose down to the grasp, until the gripper closes, the wrist camera's rays reach the target (or
    an occluder in front of it) in at least 90 % of the steps: the camera is mounted and aimed to see what it grasps."""
    config = EnvConfig(task="grasp", seed=11, sensors=SensorConfig(enabled=False))
    env = ArmEnv(config, 4, device=device)
    controller = ScriptedGrasp(env)
    seen = []
    for _ in range(sum(segment_steps(config.control_dt)[:CLOSE_SEGMENT])):
        env.step(controller.act())
        seen.append(env.observations()["visibility"].numpy()[:, 0] > 0.0)
    assert np.mean(seen) >= 0.9, np.mean(seen, axis=0)


def test_reset_restores_exactly_the_sampled_state(device):
    env = ArmEnv(EnvConfig(task="place", seed=5), 3, device=device)
    rng = np.random.default_rng(1)
    for _ in range(5):
        env.step(_random_actions(rng, env))
    mask = wp.array([0, 1, 0], dtype=wp.int32, device=env.device)
    before = env.state_0.joint_q.numpy().copy()
    env.reset(mask)
    d = randomization.to_numpy(env.disturbances)
    q = env.state_0.joint_q.numpy()
    qd = env.state_0.joint_qd.numpy()
    sc = env.scene
    # World 1: the object and the container sit exactly at the drawn poses, at rest.
    t0 = int(sc.target_q_start.numpy()[1])
    x, y, yaw = d["object_pose"][1]
    np.testing.assert_array_equal(q[t0 : t0 + 2], [x, y])
    np.testing.assert_allclose(Rotation.from_quat(q[t0 + 3 : t0 + 7]).as_euler("xyz")[2], yaw, atol=1e-6)
    p0 = int(sc.prop_q_start.numpy()[1])
    np.testing.assert_array_equal(q[p0 : p0 + 2], d["prop_pose"][1][:2])
    a0 = int(sc.arm_q_start.numpy()[1])
    assert np.abs(q[a0 : a0 + 6] - np.array(tasks.HOME_Q)).max() <= 0.05 + 1e-6
    qd0, qd1 = env.watchdog.world_qd_start.numpy()[1:3]
    assert (qd[qd0:qd1] == 0.0).all()  # everything at rest, the occluder too (it holds its pose through a step)
    assert env.episode_step.numpy()[1] == 0
    # Worlds 0 and 2 were not touched.
    for w in (0, 2):
        lo, hi = env.watchdog.world_q_start.numpy()[w : w + 2]
        np.testing.assert_array_equal(q[lo:hi], before[lo:hi])
    # The object's mass follows the drawn material.
    body = int(sc.target_body.numpy()[1])
    assert env.model.body_mass.numpy()[body] > 0


def test_disturbance_draws_follow_table_3(device):
    n = 20000
    ones = wp.ones(n, dtype=wp.int32, device=device)
    episodes = wp.zeros(n, dtype=wp.int32, device=device)
    authored = wp.zeros(25, dtype=wp.int32, device=device)

    def draw(level: float = -1.0):
        out = randomization.allocate(n, device)
        wp.launch(
            randomization.sample_disturbances_kernel,
            dim=n,
            inputs=[
                random_streams([42], n, device),
                25,
                authored,
                wp.array(randomization.MATERIAL_DENSITY, dtype=float, device=device),
                wp.array(randomization.MATERIAL_FRICTION, dtype=float, device=device),
                wp.full(1, level, dtype=float, device=device),
                ones,
                episodes,
            ],
            outputs=[out],
            device=device,
        )
        return randomization.to_numpy(out)

    h = draw()
    assert 0.0 <= h["lux"].min() and h["lux"].max() <= 10000.0 and abs(h["lux"].mean() - 5000.0) < 100.0
    assert abs(h["light_azimuth"].mean() - math.pi) < 0.05 and h["light_elevation"].max() <= math.pi / 2
    assert 0.0 <= h["occlusion_ratio"].min() and h["occlusion_ratio"].max() <= 0.7
    assert abs(h["occlusion_ratio"].mean() - 0.35) < 0.01
    speed = h["occluder_speed"]
    assert speed.min() >= 0.0 and speed.max() <= 0.3
    assert abs(speed.mean() - 0.1) < 0.003 and abs(speed.std() - 0.05) < 0.003
    counts = np.bincount(h["texture"], minlength=5)
    assert len(counts) == 5 and (np.abs(counts / n - 0.2) < 0.015).all()
    assert 0.01 <= h["visual_noise"].min() and h["visual_noise"].max() <= 0.05
    assert abs(h["visual_noise"].mean() - 0.03) < 0.001
    drift = np.linalg.norm(h["force_drift"], axis=1)
    assert drift.min() >= 0.0 and drift.max() <= 0.5 + 1e-6
    # A normal(0.2, 0.1) clipped at 0 and 0.5: its mean, worked out from the clipped tails, is 0.2013.
    assert abs(drift.mean() - 0.2013) < 0.004
    assert np.abs(h["force_drift"].mean(axis=0)).max() < 0.01  # directions uniform on the sphere
    assert set(np.unique(h["variant"])) == set(range(25))
    lo, hi = randomization.OBJECT_X
    assert lo <= h["object_pose"][:, 0].min() and h["object_pose"][:, 0].max() <= hi
    # The same (seed, world, episode) draws the same.
    np.testing.assert_array_equal(draw()["lux"], h["lux"])
    # Held at level 0.5: the intensities sit at half their range, the rest is drawn exactly as before.
    held = draw(0.5)
    np.testing.assert_allclose(held["occlusion_ratio"], 0.35, rtol=1e-6)
    np.testing.assert_allclose(held["occluder_speed"], 0.15, rtol=1e-6)
    np.testing.assert_allclose(held["visual_noise"], 0.03, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(held["force_drift"], axis=1), 0.25, rtol=1e-5)
    np.testing.assert_array_equal(held["lux"], h["lux"])
    np.testing.assert_array_equal(held["object_pose"], h["object_pose"])


def _rollout(seed: int, device) -> np.ndarray:
    env = ArmEnv(EnvConfig(task="grasp", seed=seed), 2, device=device)
    rng = np.random.default_rng(7)
    trace = []
    for _ in range(15):
        env.step(_random_actions(rng, env))
        trace.append(env.proprio.numpy().copy())
    return np.stack(trace)


def test_same_seed_gives_identical_trajectories(device):
    np.testing.assert_array_equal(_rollout(21, device), _rollout(21, device))


def test_an_episode_whose_object_falls_off_the_bench_terminates_as_a_failure(device):
    """World 1's object is put 0.3 m below the bench top, beyond its edge: that step is a termination (not a time-out,
    no success), the world resets; world 0's object on the bench goes on."""
    config = EnvConfig(task="grasp", seed=6, sensors=SensorConfig(enabled=False))
    env = ArmEnv(config, 2, device=device)
    q = env.state_0.joint_q.numpy()
    start = int(env.scene.target_q_start.numpy()[1])
    q[start : start + 3] = [1.2, 0.0, -0.3]
    env.state_0.joint_q.assign(q)
    env.step(_random_actions(np.random.default_rng(2), env))
    assert env.terminated.numpy().tolist() == [0, 1] and env.time_out.numpy().tolist() == [0, 0]
    assert env.done.numpy().tolist() == [0, 1] and env.success.numpy().tolist()[1] == 0
    np.testing.assert_array_equal(env.episode.numpy(), [1, 2])


def test_watchdog_resets_a_world_made_non_finite(device):
    env = ArmEnv(EnvConfig(task="grasp", seed=2), 2, device=device)
    qd = env.state_0.joint_qd.numpy()
    qd[int(env.scene.arm_qd_start.numpy()[1])] = np.nan
    env.state_0.joint_qd.assign(qd)
    rng = np.random.default_rng(3)
    env.step(_random_actions(rng, env))
    assert env.watchdog_resets.numpy()[0] == 1
    assert env.unstable.numpy().tolist() == [0, 1] and env.done.numpy().tolist() == [0, 1]
    # Cut short by the simulator: neither a termination nor a time-out, no reward, and a finite final observation
    # (the new episode's first), so that a learner can drop the step.
    assert env.terminated.numpy()[1] == 0 and env.time_out.numpy()[1] == 0
    assert env.reward.numpy()[1] == 0.0 and (env.reward_terms.numpy()[1] == 0.0).all()
    for name, final in env.final_observations().items():
        assert np.isfinite(final.numpy()).all(), name
    np.testing.assert_array_equal(env.final_observations()["proprio"].numpy()[1], env.proprio.numpy()[1])
    np.testing.assert_array_equal(env.episode.numpy(), [1, 2])
    assert np.isfinite(env.state_0.joint_q.numpy()).all() and np.isfinite(env.state_0.joint_qd.numpy()).all()
    env.step(_random_actions(rng, env))
    assert env.watchdog_resets.numpy()[0] == 1 and np.isfinite(env.proprio.numpy()).all()


def test_the_reflex_opens_a_gripper_that_closed_on_nothing(device):
    """Closed at home, 0.4 m from the object: the fingers travel to their limit (42.5 mm at 0.15 m/s, 14 control
    steps of 20 ms, worked by hand) and the reflex opens the gripper again; the scripted grasp's test covers the
    other side, a gripper closed on the object staying shut. In every one of three worlds: beyond world 0 a finger's
    ``joint_q`` (and ``joint_target_q``) index differs from its ``joint_qd`` index, and the fingers of worlds 1 … N−1
    would never move if the drive wrote their targets at the ``joint_qd`` index."""
    n = 3
    env = ArmEnv(EnvConfig(task="grasp", seed=2, gripper="true_reflex"), n, device=device)
    env.gripper_closed.fill_(1)
    still = np.zeros((n, env.action_dim), np.float32)
    still[:, 6:9] = 1.0 / 3.0
    fingers = env.scene.finger_q.numpy()
    assert (fingers != env.scene.finger_qd.numpy())[1:].all(), "the case of the old fault: the two layouts differ"
    closed, finger, observed = [], [], []
    for _ in range(40):
        env.step(wp.array(still, device=device))
        closed.append(env.gripper_closed.numpy().copy())
        finger.append(env.state_0.joint_q.numpy()[fingers])
        observed.append(env.gripper.numpy().copy())
    for w in range(n):
        shut = [int(c[w]) for c in closed]
        assert 0 in shut, f"world {w}: the fingers never reached their limit, so the reflex never opened them"
        opened = shut.index(0)
        assert 14 <= opened < 30, (w, shut)
        assert finger[opened][w].min() >= 0.085 / 2 - 0.002  # it opened once both fingers were at the closed limit
        assert shut[opened:] == [0] * (40 - opened)  # and stays open: the TCP is far from the object
        # The ``gripper`` group: the fingers' mean travel over the half stroke, and the command of the next step.
        for step in (5, opened - 1, opened):
            expected = [finger[step][w].mean() / (0.085 / 2), shut[step]]
            np.testing.assert_allclose(observed[step][w], expected, rtol=1e-5)


def _arm_speeds(device, no_load_speed: float) -> tuple[float, float]:
    """Peak |joint speed| [rad/s] of the arm under full positive torque on every joint for 1 s, then the largest
    |joint speed| after 0.5 s of zero torque; 2 worlds."""
    config = EnvConfig(task="grasp", seed=1, motor_no_load_speed=no_load_speed)
    config = dataclasses.replace(config, sensors=dataclasses.replace(config.sensors, enabled=False))
    env = ArmEnv(config, 2, device=device)
    full = np.zeros((2, env.action_dim), np.float32)
    full[:, :6], full[:, 6:9] = 1.0, 1.0 / 3.0
    zero = full.copy()
    zero[:, :6] = 0.0
    starts = env.scene.arm_qd_start.numpy()

    def speed() -> float:
        qd = env.state_0.joint_qd.numpy()
        return max(np.abs(qd[s : s + 6]).max() for s in starts)

    peak = 0.0
    for _ in range(50):
        env.step(wp.array(full, device=device))
        peak = max(peak, speed())
    for _ in range(25):
        env.step(wp.array(zero, device=device))
    return peak, speed()


def test_motor_back_emf_holds_the_rated_speed_and_brakes(device):
    # Rated 180 deg/s = 3.14 rad/s; the wrists overshoot it, pushed by the other joints, but stay within a few times.
    peak, after = _arm_speeds(device, math.radians(180.0))
    assert peak < 10.0
    assert after < 0.05  # a zero command brakes every joint to rest (time constants of tens of ms)
    peak, after = _arm_speeds(device, 0.0)
    assert peak > 20.0 and after > 1.0  # pure torque: the joints run away, and coast on without a command


def test_env_config_round_trips_and_an_older_checkpoints_config_keeps_its_reward():
    saved = dataclasses.asdict(EnvConfig(task="place", seed=3))
    assert EnvConfig.from_dict(saved) == EnvConfig(task="place", seed=3)
    for key in ("w_reach_fine", "reach_distance_fine"):  # written before the fine reach term existed
        del saved["reward"][key]
    assert EnvConfig.from_dict(saved).reward.w_reach_fine == 0.0
    del saved["reward"]["arm"]
    for dense, arm in ((True, "shaped"), (False, "paper")):  # written when the arm was a switch of the shaping
        assert EnvConfig.from_dict({**saved, "reward": {**saved["reward"], "dense": dense}}).reward.arm == arm


def test_r_perception_reads_the_confidences_of_the_state_the_action_was_chosen_in():
    """Eq. 3's ω1 R_perception of a step = 0.1 (0.5 c_vision + 0.3 c_force + 0.2 c_lidar) with c_vision as supplied
    and c_force, c_lidar as observed with s_t — not those the step's own readings give s_{t+1}."""
    env = ArmEnv(EnvConfig(task="grasp", seed=4, reward=RewardConfig(arm="paper")), 2, device="cpu")
    rng = np.random.default_rng(0)
    env.step(_random_actions(rng, env))
    moved = False
    for c_vision in (0.25, 0.75, 0.5):
        before = env.confidence.numpy().copy()
        env.vision_confidence.fill_(c_vision)
        env.step(_random_actions(rng, env))
        after = env.confidence.numpy()
        perception = env.reward_terms.numpy()[:, tasks.REWARD_TERMS.index("perception")]
        expected = 0.1 * (0.5 * c_vision + 0.3 * before[:, 1] + 0.2 * before[:, 2])
        np.testing.assert_allclose(perception, expected, rtol=1e-5)
        moved |= bool(np.abs(after[:, 1:] - before[:, 1:]).max() > 1e-3)  # else the test could not tell them apart
    assert moved


def test_the_paper_reward_arm_is_eq_3_alone_and_the_shaped_arm_adds_the_staging():
    """Under ``paper`` the reward is R_task + ω1 R_perception − ω2 ‖τ/τ_max‖², the shaping columns stay 0; ``shaped``
    pays the reach term from the first step (the TCP is 0.4 m from the object at the start)."""
    rewards = {}
    for arm in ("paper", "shaped"):
        config = EnvConfig(task="grasp", seed=4, reward=RewardConfig(arm=arm), sensors=SensorConfig(enabled=False))
        env = ArmEnv(config, 2, device="cpu")
        env.vision_confidence.fill_(0.5)
        env.step(_random_actions(np.random.default_rng(0), env))
        terms, reward = env.reward_terms.numpy(), env.reward.numpy()
        np.testing.assert_allclose(reward, terms.sum(axis=1), rtol=1e-6)
        rewards[arm] = terms
    paper, shaped = rewards["paper"], rewards["shaped"]
    reach = tasks.REWARD_TERMS.index("reach")
    assert (paper[:, reach:] == 0.0).all() and (shaped[:, reach] > 0.0).all()
    np.testing.assert_allclose(paper[:, :reach], shaped[:, :reach], rtol=1e-6)  # eq. 3's own terms alike
    with pytest.raises(ValueError, match="unknown reward arm"):
        EnvConfig(reward=RewardConfig(arm="sparse")).validate()


def test_each_block_of_a_population_env_is_rewarded_under_its_runs_arm():
    """An env of three blocks of one seed, ``shaped``, ``paper`` and ``aligned``, given one action thrice: each
    block's reward terms are those of a solo env of its arm."""
    config = EnvConfig(task="grasp", seed=4, sensors=SensorConfig(enabled=False))
    alone, actions, arms = {}, None, ("shaped", "paper", "aligned")
    for arm in arms:
        env = ArmEnv(dataclasses.replace(config, reward=RewardConfig(arm=arm)), 2, device="cpu")
        actions = _random_actions(np.random.default_rng(0), env).numpy() if actions is None else actions
        env.vision_confidence.fill_(0.5)
        env.step(wp.array(actions, dtype=float, device="cpu"))
        alone[arm] = env.reward_terms.numpy()
    blocks = ArmEnv(config, 6, device="cpu", seeds=[4, 4, 4], reward_arms=list(arms))
    blocks.vision_confidence.fill_(0.5)
    blocks.step(wp.array(np.concatenate([actions] * 3), dtype=float, device="cpu"))
    assert blocks.reward_arms == arms
    np.testing.assert_array_equal(blocks.reward_terms.numpy(), np.concatenate([alone[arm] for arm in arms]))
    assert (alone["shaped"] != alone["paper"]).any()
    align = tasks.REWARD_TERMS.index("align")
    assert (alone["aligned"][:, align] > 0.0).all() and (alone["shaped"][:, align] == 0.0).all()
    np.testing.assert_array_equal(alone["aligned"][:, :align], alone["shaped"][:, :align])
    with pytest.raises(ValueError, match="2 reward arms for 1 runs"):
        ArmEnv(config, 2, device="cpu", reward_arms=["paper", "shaped"])
    with pytest.raises(ValueError, match="unknown reward arm 'sparse'"):
        ArmEnv(config, 2, device="cpu", seeds=[4, 5], reward_arms=["paper", "sparse"])
