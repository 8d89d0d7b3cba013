"""The learner on the CPU: zero-copy views, the action of eq. 2, the replay buffer, the soft update, and every variant
on every task training, checkpointing and resuming with a tiny budget."""

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
import warp as wp
from conftest import ROOT
from tensordict import TensorDict

from arm_warp.rl import demonstrations, replay
from arm_warp.rl.config import VARIANTS, AlgorithmConfig, TrainConfig, observation_groups, to_rsl_rl
from arm_warp.rl.dpg_ddpg import behaviour_cloning_loss
from arm_warp.rl.models import Actor, ExplorationNoise, soft_update
from arm_warp.rl.runner import CheckpointError, DpgRunner, read_run_checkpoint
from arm_warp.rl.vec_env import ArmVecEnv, split
from arm_warp.sim.actuation import GAINS, TORQUES
from arm_warp.sim.config import EnvConfig, RewardConfig
from arm_warp.sim.env import ArmEnv

TINY = AlgorithmConfig(
    batch_size=16, updates_per_iteration=2, warmup_steps=1, buffer_capacity=512, hidden_dims=(32, 32), feature_dim=16
)


@pytest.fixture(scope="module")
def envs(device):
    tasks = ("grasp", "place", "assembly")
    return {task: ArmVecEnv(ArmEnv(EnvConfig(task=task, seed=7), 2, device=device)) for task in tasks}


def test_observations_are_zero_copy_views_of_the_warp_arrays(envs):
    vec = envs["grasp"]
    arrays = vec.env.observations()
    obs = vec.get_observations()
    pointers = {name: obs[name].data_ptr() for name in obs.keys()}
    assert all(pointers[name] == arrays[name].ptr for name in arrays)
    actions = torch.zeros(vec.num_envs, vec.num_actions)
    actions[:, 6:9] = 1.0 / 3.0
    obs, rewards, dones, extras = vec.step(actions)
    assert {name: obs[name].data_ptr() for name in obs.keys()} == pointers  # the same memory after a step
    assert rewards.data_ptr() == vec.env.reward.ptr and dones.data_ptr() == vec.env.done.ptr
    torch.testing.assert_close(obs["proprio"], torch.from_numpy(vec.env.proprio.numpy()))  # and it is current
    assert set(extras) >= {"time_outs", "final_obs", "success", "log"} and "reward/reach" in extras["log"]
    torch.testing.assert_close(wp.to_torch(vec.env.actions), actions)


def test_random_episode_start_reaches_the_env_and_times_out_on_schedule(envs):
    """rsl_rl's ``init_at_random_ep_len`` assigns ``episode_length_buf``: the steps must land in the env's own array,
    and a world put one step before its limit must time out on the next step while the other goes on."""
    vec = envs["grasp"]
    vec.episode_length_buf = torch.tensor([vec.max_episode_length - 1, 5])
    assert vec.env.episode_step.numpy().tolist() == [vec.max_episode_length - 1, 5]
    _, _, dones, extras = vec.step(torch.zeros(vec.num_envs, vec.num_actions))
    assert dones.tolist() == [1, 0] and extras["time_outs"].tolist() == [1, 0]
    assert vec.env.episode_step.numpy().tolist() == [0, 6]


def test_replay_memory_of_the_default_groups(envs):
    obs = envs["grasp"].get_observations()
    sets = observation_groups(TrainConfig())
    groups = list(dict.fromkeys(sets["actor"] + sets["critic"]))
    # Depth as float16, colour as uint8; no gains (eq. 9).
    state = 25 * 4 + 2 * 4 + 4800 * 2 + 3 * 4800 + 96 * 4 + 122 * 4 + 12 * 4 + 3 * 4 + 7 * 4
    labels = 7 * 4 + 2 * 4 + 4 + 4  # the pose label, the visibility, the object and its symmetry
    # s_t, 1/16 of a final s_{t+1} (the others are the next s_t), action, reward, 3 flags, the final's serial.
    by_hand = state + labels + state / 16 + 9 * 4 + 4 + 3 + 4
    assert replay.bytes_per_transition(obs, groups + sets["perception"], groups, 9) == by_hand == 26725.75


def test_actor_gains_sum_to_one_and_no_dpg_holds_a_third():
    torch.manual_seed(0)
    state = torch.randn(64, 20) * 5
    a = Actor(20, 9)(state)
    assert a.shape == (64, 9) and (a[:, :6].abs() <= 1).all()
    torch.testing.assert_close(a[:, 6:9].sum(-1), torch.ones(64))
    assert (a[:, 6:9] > 0).all()
    fixed = Actor(20, 9, fixed_gains=True)(state)
    assert (fixed[:, 6:9] == torch.tensor(1.0 / 3.0)).all()  # exactly, whatever the state
    assert Actor(20, 10)(state).shape == (64, 10)
    # Exploration and warm-up stay in the action space: torques in [-1, 1], gains on the simplex (or 1/3).
    for actor in (Actor(20, 9), Actor(20, 10), Actor(20, 9, fixed_gains=True)):
        for action in (actor.explore(state, 0.5), actor.uniform(64, "cpu")):
            assert (action[:, :6].abs() <= 1).all() and (action[:, 9:].abs() <= 1).all()
            torch.testing.assert_close(action[:, 6:9].sum(-1), torch.ones(64))
            if actor.fixed_gains:
                assert (action[:, 6:9] == torch.tensor(1.0 / 3.0)).all()


def test_a_gain_floor_keeps_every_modality_even_where_the_softmax_saturates():
    actor = Actor(4, 9, gain_floor=0.1)
    with torch.no_grad():  # logits of 0, +50, -50: the softmax alone gives (≈0, 1, ≈0)
        actor.net[-1].weight.zero_()
        actor.net[-1].bias.copy_(torch.tensor([0.0] * 6 + [0.0, 50.0, -50.0]))
    state = torch.zeros(8, 4)
    expected = torch.tensor([0.1, 0.1 + 0.7, 0.1]).expand(8, 3)  # φ + (1 − 3φ) · (0, 1, 0), worked by hand
    torch.testing.assert_close(actor(state)[:, 6:9], expected)
    for action in (actor.explore(state, 0.5), actor.uniform(8, "cpu")):
        assert (action[:, 6:9] >= 0.1 - 1e-6).all()
        torch.testing.assert_close(action[:, 6:9].sum(-1), torch.ones(8))
    with pytest.raises(ValueError, match="gain_floor"):
        Actor(4, 9, gain_floor=1.0 / 3.0)


def test_exploration_noise_is_an_ou_process_with_a_std_per_world_drawn_at_each_episode_start():
    torch.manual_seed(0)
    noise = ExplorationNoise(4000, 9, std_min=0.1, std_max=0.3, theta=0.15, device="cpu")
    std = noise.std.clone()
    assert (std >= 0.1).all() and (std <= 0.3).all() and std.std() > 0.05  # drawn, not one value
    steps = torch.stack([noise.sample().clone() for _ in range(40)])  # (40, 4000, 9)
    unit = steps / std  # each world's noise in units of its own σ
    # Stationary from the first step: unit variance; lag-k autocorrelation (1 − θ)^k, worked by hand: 0.85, 0.7225.
    assert unit.var().item() == pytest.approx(1.0, abs=0.02)
    for lag, expected in ((1, 0.85), (2, 0.7225)):
        assert (unit[lag:] * unit[:-lag]).mean().item() == pytest.approx(expected, abs=0.02)
    before = noise.state.clone()
    mask = torch.zeros(4000, dtype=torch.bool)
    mask[:10] = True
    noise.reset(mask)  # only the masked worlds get a new σ and a new start
    assert torch.equal(noise.std[10:], std[10:]) and torch.equal(noise.state[10:], before[10:])
    assert not torch.equal(noise.std[:10], std[:10])
    white = ExplorationNoise(4000, 9, std_min=0.2, std_max=0.2, theta=1.0, device="cpu")
    a, b = white.sample().clone(), white.sample().clone()
    assert (a * b).mean().abs().item() < 0.002 and a.std().item() == pytest.approx(0.2, abs=0.005)
    with pytest.raises(ValueError, match="theta"):
        ExplorationNoise(2, 9, std_min=0.1, std_max=0.2, theta=0.0, device="cpu")


def test_soft_update_is_polyak_averaging():
    torch.manual_seed(0)
    source, target = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, source, 0.1)
    for t, s, b in zip(target.parameters(), source.parameters(), before, strict=True):
        torch.testing.assert_close(t, 0.1 * s + 0.9 * b)


def _filled_replay(envs=3, slots=8, steps=30):
    """A replay of ``envs`` worlds and ``slots`` steps filled with ``steps`` transitions of known values: the action
    holds its step t, the reward 100 t + world, every observation 10 t plus noise (finals 10 (100 + t)). World 0 never
    ends an episode; world 1 every 3rd step (terminated); world 2 at every step from the third (time-outs, whose
    finals outlive their two slots). Returns the buffer, what went in at each step and the done flags."""
    torch.manual_seed(0)
    buffer = replay.make_buffer(envs, envs * slots, "cpu", generator=torch.Generator().manual_seed(1))
    assert buffer.finals_per_env == 2

    def observation(t):
        groups = {"proprio": (4,), "depth": (1, 6, 8), "rgb": (3, 6, 8)}
        return TensorDict({g: torch.rand(envs, *shape) + 10 * t for g, shape in groups.items()}, batch_size=[envs])

    done_at = torch.tensor([[False] * steps, [t % 3 == 2 for t in range(steps)], [t >= 2 for t in range(steps)]])
    stored, obs = [], observation(0)
    for t in range(steps):
        done = done_at[:, t]
        following, final = observation(t + 1), observation(100 + t)
        next_obs = following.clone()
        next_obs[done] = final[done]
        transition = replay.ReplayBuffer.Transition()
        transition.observations = replay.encode(obs, ["proprio", "depth", "rgb"])
        transition.observations["valid"] = torch.ones(envs, dtype=torch.bool)
        transition.next_observations = replay.encode(next_obs, ["proprio", "depth"])
        transition.actions = torch.full((envs, 9), float(t))
        transition.rewards = torch.arange(envs, dtype=torch.float) + 100 * t
        transition.dones = done
        transition.terminated = done & (torch.arange(envs) == 1)
        buffer.add_transition(transition)
        stored.append((transition.observations, transition.next_observations))
        obs = following
    return buffer, stored, done_at


def _final_intact(done_at, env, t):
    """Whether the final observation of step t of world ``env`` is still held: gone once the world has finished two
    more episodes since."""
    return not (done_at[env, t] and done_at[env, t + 1 :].sum() >= 2)


def test_replay_returns_exactly_what_was_stored():
    """Each observation is stored once: a sampled s_{t+1} is the next step's s_t, or the episode's final observation,
    bit for bit what was handed in, across the ring's wrap; a transition whose final observation a later episode's
    has overwritten weighs nothing (valid false)."""
    buffer, stored, done_at = _filled_replay()
    steps, slots = done_at.shape[1], 8
    batch = buffer.sample(512)
    invalid = 0
    for i in range(512):
        t = int(batch.actions[i, 0])
        env = int(batch.rewards[i, 0] - 100 * t)
        assert steps - slots <= t < steps  # the last 8 steps
        s_t, s_next = stored[t]
        for name in ("proprio", "depth", "rgb"):
            assert torch.equal(batch.observations[name][i], s_t[name][env])
        assert bool(batch.terminated[i]) == bool(done_at[env, t] and env == 1)
        intact = _final_intact(done_at, env, t)
        assert bool(batch.observations["valid"][i]) == intact
        invalid += not intact
        if intact:
            for name in ("proprio", "depth"):
                assert torch.equal(batch.next_observations[name][i], s_next[name][env])
    assert invalid > 0 and set((batch.rewards[:, 0] % 100).long().tolist()) == {0, 1, 2}
    # The compact storage loses less than a millimetre of depth and 1/510 of an intensity.
    depth, rgb = torch.tensor([0.5, 0.512, 1.234, 2.0]), torch.rand(4, 3)
    back = replay.decode(replay.encode(TensorDict({"depth": depth, "rgb": rgb}, [4]), ["depth", "rgb"]))
    assert (back["depth"] - depth).abs().max() < 1e-3 and (back["rgb"] - rgb).abs().max() <= 0.5 / 255 + 1e-7


def test_replay_windows_stop_at_an_episode_end_and_at_the_newest_step():
    """Windows of 3 for n-step returns: a window holds the rewards of consecutive steps of its world up to the first
    that ended an episode or the newest stored one (``valid``), bootstraps from s_{t+m} after its m steps (the final
    observation where the last ended it) and terminates as its last step did; ``following`` is the first step's
    s_{t+1}."""
    buffer, stored, done_at = _filled_replay()
    steps = done_at.shape[1]
    batch = buffer.sample(512, length=3, with_following=True)
    lengths = set()
    for i in range(512):
        t = int(batch.actions[i, 0])
        env = int(batch.rewards[i, 0] - 100 * t)
        m = 1
        while m < 3 and t + m < steps and not done_at[env, t + m - 1]:
            m += 1
        lengths.add(m)
        assert batch.valid[i].tolist() == [True] * m + [False] * (3 - m)
        expected = [100 * (t + min(k, m - 1)) + env for k in range(3)]  # past the window: its last reward again
        assert batch.rewards[i].tolist() == expected
        last = t + m - 1
        assert bool(batch.terminated[i]) == bool(done_at[env, last] and env == 1)
        intact = _final_intact(done_at, env, last)
        assert bool(batch.observations["valid"][i]) == intact
        for name in ("proprio", "depth"):
            if intact:
                assert torch.equal(batch.next_observations[name][i], stored[last][1][name][env])
            if _final_intact(done_at, env, t):
                assert torch.equal(batch.following[name][i], stored[t][1][name][env])
    assert lengths == {1, 2, 3}


def test_n_step_target_parts_worked_by_hand():
    """γ = 0.5, rewards 1, 2, 3: a full window returns 1 + 1 + 0.75 and bootstraps at 0.125; a window of two that
    terminated returns 2 and does not bootstrap; a window of one returns 1 and bootstraps at 0.5. A reward term held
    over the window weighs 1.75, 1.5 and 1."""
    from arm_warp.rl.dpg_ddpg import n_step_return

    rewards = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 2.0], [1.0, 1.0, 1.0]])
    valid = torch.tensor([[True, True, True], [True, True, False], [True, False, False]])
    ret, held, discount = n_step_return(rewards, valid, torch.tensor([False, True, False]), 0.5)
    torch.testing.assert_close(ret, torch.tensor([2.75, 2.0, 1.0]))
    torch.testing.assert_close(held, torch.tensor([1.75, 1.5, 1.0]))
    torch.testing.assert_close(discount, torch.tensor([0.125, 0.0, 0.5]))


def test_twin_critic_reads_the_lower_head_and_loads_a_one_head_checkpoint():
    """Clipped double-Q: with heads whose outputs are the constants 1 and 3, ``lowest`` is 1. A critic saved with one
    head (its MLP named ``net``) loads as head 0."""
    from arm_warp.rl.models import Critic

    torch.manual_seed(0)
    twin = Critic(4, 9, hidden_dims=(8,), count=2)
    for head, value in zip(twin.heads, (1.0, 3.0), strict=True):
        torch.nn.init.zeros_(head[-1].weight)
        torch.nn.init.constant_(head[-1].bias, value)
    state, action = torch.randn(5, 4), torch.randn(5, 9)
    torch.testing.assert_close(twin(state, action), torch.tensor([[1.0] * 5, [3.0] * 5]))
    torch.testing.assert_close(twin.lowest(state, action), torch.ones(5))
    single = Critic(4, 9, hidden_dims=(8,))
    old = {k.replace("heads.0.", "net."): v for k, v in single.state_dict().items()}
    loaded = Critic(4, 9, hidden_dims=(8,))
    loaded.load_state_dict(old)
    torch.testing.assert_close(loaded.lowest(state, action), single.lowest(state, action))


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_variant_trains_checkpoints_and_resumes_on_every_task(envs, variant, tmp_path):
    config = TrainConfig(variant=VARIANTS[variant], algorithm=TINY, steps_per_iteration=2, save_interval=1)
    for task, vec in envs.items():
        log_dir = str(tmp_path / task)
        runner = DpgRunner(vec, to_rsl_rl(config), log_dir=log_dir, device="cpu")
        runner.learn(2)
        assert {"model_0.pt", "model_1.pt"} <= set(os.listdir(log_dir))
        assert any(f.startswith("events.out.tfevents") for f in os.listdir(log_dir))
        assert runner.alg.num_updates == 2 * TINY.updates_per_iteration  # warm-up is one step: both iterations update
        resumed = DpgRunner(vec, to_rsl_rl(config), log_dir=None, device="cpu")
        resumed.load(os.path.join(log_dir, "model_1.pt"))
        assert resumed.current_learning_iteration == 1 and resumed.alg.num_updates == runner.alg.num_updates
        for a, b in zip(resumed.alg.policy.parameters(), runner.alg.policy.parameters(), strict=True):
            assert torch.equal(a, b)
        gains = resumed.alg.get_policy()(vec.get_observations())[:, 6:9]
        if variant in ("no_dpg", "standard_ddpg"):
            assert (gains == torch.tensor(1.0 / 3.0)).all()
        else:
            torch.testing.assert_close(gains.sum(-1), torch.ones(vec.num_envs))


VARIANT_TABLE = {
    # variant: (confidences in the state, policy-chosen gains, attention fusion, contrastive loss, intrinsic reward)
    "dpg_ddpg": (True, True, True, True, True),
    "no_dpg": (True, False, True, True, True),
    "no_attn": (True, True, False, True, True),
    "no_im": (True, True, True, True, False),
    "standard_ddpg": (False, False, False, False, False),
}
"""docs/study.md's table of what each variant has."""


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_each_variant_lacks_its_modules_and_keeps_the_rest(envs, variant):
    """The learner each config builds has the modules of the docs' table, and in every variant the pose and c_vision
    losses train the encoders and c_vision's head."""
    state, gains, attention, contrastive, curiosity = VARIANT_TABLE[variant]
    vec = envs["grasp"]
    alg = DpgRunner(vec, to_rsl_rl(TrainConfig(variant=VARIANTS[variant], algorithm=TINY)), log_dir=None).alg
    assert ("confidence" in alg.policy.input_names) == state and alg.state_dim == 25 + 2 + 3 * state + 16
    assert alg.actor.fixed_gains == (not gains) and alg.perception.attention == attention
    assert alg.variant.contrastive == contrastive and (alg.curiosity is not None) == curiosity
    vec.env.reset()  # from the start pose, where the camera sees the target, whatever earlier tests left
    obs = vec.get_observations()
    for _ in range(3):  # past the warm-up step, so that the buffer holds transitions to sample
        obs, rewards, dones, extras = vec.step(alg.act(obs))
        alg.process_env_step(obs, rewards, dones, extras)
    encoder = [p.clone() for p in alg.perception.f_v.parameters()]
    head = alg.perception.w_v.weight.clone()
    losses = alg._update_step(update_actor=False)
    assert losses["pose"] > 0 and losses["confidence"] > 0
    assert any(not torch.equal(a, b) for a, b in zip(encoder, alg.perception.f_v.parameters(), strict=True))
    assert not torch.equal(head, alg.perception.w_v.weight)


def test_a_step_the_watchdog_cut_short_is_stored_but_weighs_nothing(envs):
    """The transition of an unstable world is kept with valid = 0; with every stored sample invalid the critic's loss
    is 0 whatever the targets."""
    vec = envs["grasp"]
    alg = DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=TINY)), log_dir=None).alg
    obs = vec.get_observations()
    for step in range(3):
        obs, rewards, dones, extras = vec.step(alg.act(obs))
        extras = {**extras, "unstable": torch.ones_like(extras["unstable"]) if step else extras["unstable"]}
        alg.process_env_step(obs, rewards, dones, extras)
    valid = alg.storage.observations["valid"]  # (slots, worlds), the first step valid, the next two not
    assert valid[:3].tolist() == [[True, True], [False, False], [False, False]]
    alg.storage.observations["valid"][:3] = False
    assert alg._update_step(update_actor=False)["critic"] == 0.0


@pytest.mark.parametrize("fresh", [True, False], ids=["fresh", "as_paid"])
def test_the_c_vision_share_of_r_perception_is_paid_when_sampled_with_the_c_vision_of_then(envs, fresh):
    """The env pays ω1 · 0.5 · c_vision of the c_vision the learner wrote (0.05 a unit under eq. 3); the replay holds
    the reward less that share, and a sampled batch pays it with the learner's c_vision when sampled — here after its
    head's bias moved by 3 — so that the extrinsic reward of the batch is the env's plus 0.05 (c_now − c_paid); with
    ``fresh_vision_reward`` off, the env's reward as paid."""
    vec = envs["grasp"]
    algorithm = dataclasses.replace(TINY, batch_size=64, fresh_vision_reward=fresh)
    alg = DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=algorithm)), log_dir=None).alg
    assert vec.vision_reward_weight == pytest.approx(0.1 * 0.5)
    obs, rewards, dones, extras = vec.step(alg.act(vec.get_observations()))
    paid, env_reward = vec.vision_confidence_torch.clone(), rewards.clone()
    alg.process_env_step(obs, rewards, dones, extras)
    torch.testing.assert_close(alg.storage.rewards[0], env_reward - 0.05 * paid if fresh else env_reward)
    with torch.no_grad():
        alg.perception.w_v.bias += 3.0
        now = alg.policy.encode(replay.decode(alg.storage.observations[0]))[1]["c_vision"]
    assert (now - paid).abs().min() > 0.05  # the learner's c_vision has moved since the step was paid
    drawn = alg.generator.get_state()
    sampled = alg.storage.sample(64).observations["proprio"]  # the draws the update will make
    alg.generator.set_state(drawn)
    world = torch.cdist(sampled, alg.storage.observations["proprio"][0]).argmin(dim=1)  # whose state each one is
    assert 0 < world.sum() < 64
    expected = env_reward[world] + (0.05 * (now - paid))[world] * fresh
    logged = alg._update_step(update_actor=False)["Policy/reward_extrinsic"]
    assert logged.item() == pytest.approx(expected.mean().item(), abs=1e-5)


def test_demonstrations_hold_the_scripted_grasp_and_its_success_and_fill_a_share_of_each_batch(device):
    """One scripted episode of 4 s in each of two grasp worlds (paper arm): the learner's demonstrations hold its
    200 steps a world with the controller's actions (equal gains; the gripper open, then shut), the grasp's +1 paid
    once in each world it lifted, no step counted as the run's own; then each gradient step draws half its batch
    from them."""
    paper = EnvConfig(task="grasp", seed=11, episode_length_s=4.0, reward=RewardConfig(arm="paper"))
    vec = ArmVecEnv(ArmEnv(paper, 2, device=device))
    algorithm = dataclasses.replace(
        TINY, demo_episodes=1, demo_share=0.5, batch_size=8, warmup_steps=0, demo_bc_weight=1.0
    )
    runner = DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=algorithm, steps_per_iteration=2)), log_dir=None)
    alg = runner.alg
    (made,) = demonstrations.record(vec, split(vec, 1), [alg], 1)
    assert made["episodes"] == 1 and made["transitions"] == 400 and made["successes"] == 2
    demos = alg.demos
    assert demos.num_steps == 200 and alg.num_env_steps == 0 and int(alg.episodes) == 0
    gains = demos.actions[:, :, TORQUES : TORQUES + GAINS]
    assert torch.equal(gains, torch.full_like(gains, 1.0 / GAINS))
    gripper = demos.actions[:, :, TORQUES + GAINS]
    assert (gripper[0] == -1.0).all() and (gripper[-1] == 1.0).all()
    paid = demos.rewards >= 0.9  # the success's +1 beside the dense terms (|r| < 0.3)
    assert paid.sum(dim=0).tolist() == [1, 1] and (demos.rewards[~paid].abs() < 0.3).all()
    # the summary's return of a demonstrated episode: the env's rewards summed over a world, the grasp's +1 in it —
    # the stored rewards and the c_vision share they leave out (0.05 of the c_vision paid, which each s_{t+1} holds)
    paid_vision = demos.observations["confidence"][1:201, :, 0]
    assert made["return"] == pytest.approx((demos.rewards[:200] + 0.05 * paid_vision).sum().item() / 2, rel=1e-5)
    assert made["return_terms"]["task"] == pytest.approx(1.0)
    assert demos.dones[-1].all() and not demos.dones[:-1].any() and not demos.terminated.any()
    assert demos.observations["valid"][:200].all()
    assert (vec.episode_length_buf == 0).all()  # the worlds start training at a new episode
    # ... whose success starts clear where rsl_rl's random episode starts move its step counter (the demonstrated
    # episode's latched success once carried into it and counted as the learner's at its time-out)
    runner.randomize_episode_starts()
    _, _, _, extras = vec.step(torch.zeros(2, vec.num_actions))
    assert not extras["success"].any()
    drawn = {"storage": [], "demos": []}

    def counted(buffer, seen):
        sample = buffer.sample

        def draw(count, *args, **kwargs):
            seen.append(count)
            return sample(count, *args, **kwargs)

        return draw

    for name, seen in drawn.items():
        getattr(alg, name).sample = counted(getattr(alg, name), seen)
    runner.learn(1, init_at_random_ep_len=False)
    assert drawn == {"storage": [4, 4], "demos": [4, 4]}
    losses, stats = alg.update()  # the actor's step clones the demonstrations it rates above its own actions
    assert losses["behaviour_cloning"] >= 0.0 and 0.0 <= stats["Policy/q_filter_share"] <= 1.0


def test_behaviour_cloning_of_the_demonstrations_worked_by_hand():
    """Three samples, the last not a demonstration: the first's demonstrated action the critic rates higher (its
    torques 0.5 and gripper 1 against the policy's 0: 6 · 0.25 + 1 = 2.5, gains ignored), the second's lower (filtered
    out); the mean over the two demonstrations is 1.25, half of them passing the filter; 2.5 without it."""
    policy = torch.zeros(3, TORQUES + GAINS + 1)
    policy[:, TORQUES : TORQUES + GAINS] = torch.tensor([0.8, 0.1, 0.1])
    demo = torch.zeros(3, TORQUES + GAINS + 1)
    demo[:, :TORQUES], demo[:, TORQUES : TORQUES + GAINS], demo[:, -1] = 0.5, 1.0 / 3.0, 1.0
    q_demo, q_policy = torch.tensor([2.0, 0.0, 5.0]), torch.tensor([1.0, 1.0, 1.0])
    loss, share = behaviour_cloning_loss(policy, demo, q_demo, q_policy, torch.tensor([1.0, 1.0, 0.0]))
    assert loss.item() == pytest.approx(1.25) and share.item() == pytest.approx(0.5)
    # without the filter both demonstrations count (2.5 each), the share still the filter's
    loss, share = behaviour_cloning_loss(policy, demo, q_demo, q_policy, torch.tensor([1.0, 1.0, 0.0]), filtered=False)
    assert loss.item() == pytest.approx(2.5) and share.item() == pytest.approx(0.5)


def test_light_noise_and_texture_reach_the_image_f_v_reads_and_move_c_vision(envs):
    """f_v reads RGB-D: at 10,000 lux the image is brighter, at σ 0.05 noisier, with another background different,
    and each moves c_vision. Every frame draws the same noise (the camera's frame counter set back), so that a
    second frame of the same conditions is the same image and any change is the disturbance's."""
    vec = envs["grasp"]
    env, alg = vec.env, DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=TINY)), log_dir=None).alg
    assert "rgb" in alg.policy.input_names
    d = env.disturbances
    saved = {k: getattr(d, k).numpy().copy() for k in ("lux", "visual_noise", "texture")}

    def frame(lux=3000.0, noise=0.01, texture=2):
        d.lux.fill_(lux)
        d.visual_noise.fill_(noise)
        d.texture.fill_(texture)
        env.sensing.camera.update_count.fill_(7)
        env.sensing.sense(env.state_0, (False, True, False))
        obs = vec.get_observations()
        image = torch.cat([obs["depth"], obs["rgb"]], dim=1).clone()
        with torch.no_grad():
            return image, alg.policy.encode(obs)[1]["c_vision"].clone()

    try:
        base, c_base = frame()
        again, c_again = frame()
        bright, c_bright = frame(lux=10000.0)
        noisy, c_noisy = frame(noise=0.05)
        metal, c_metal = frame(texture=0)
    finally:
        for k, v in saved.items():
            getattr(d, k).assign(v)
    assert torch.equal(again, base) and torch.equal(c_again, c_base)
    assert bright[:, 1:].mean() > base[:, 1:].mean() + 0.05
    assert (noisy[:, 1:] - base[:, 1:]).std() > 0.01
    assert (metal - base).abs().mean() > 0.01
    for moved in (c_bright, c_noisy, c_metal):
        assert (moved - c_base).abs().min() > 0.0


def test_asymmetric_critic_reads_the_true_target_pose_and_the_actor_only_as_the_privileged_diagnostic(envs, tmp_path):
    vec = envs["grasp"]
    obs = vec.get_observations().clone()
    asym = DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=TINY)), log_dir=None, device="cpu").alg
    assert "privileged" in asym.groups  # stored for s_t and s_{t+1}: the TD target's critic reads it too
    assert asym.critic.heads[0][0].in_features == asym.state_dim + 10 + vec.num_actions
    with torch.no_grad():
        state, _ = asym.policy.encode(obs)
        x = asym._critic_input(state, obs)
        target = torch.from_numpy(vec.env.privileged.numpy())
        tcp = torch.from_numpy(vec.env.proprio.numpy())[:, 12:15]
        torch.testing.assert_close(x[:, -10:-3], target)
        torch.testing.assert_close(x[:, -3:], target[:, :3] - tcp)
        moved = obs.clone()
        moved["privileged"][:, :3] += 0.1  # the target 10 cm away: Q changes, the action does not
        torch.testing.assert_close(asym.policy(moved), asym.policy(obs), rtol=0, atol=0)
        q, q_moved = (asym.critic(asym._critic_input(state, o), asym.policy(obs)) for o in (obs, moved))
        assert (q - q_moved).abs().min() > 0
    plain = TrainConfig(algorithm=dataclasses.replace(TINY, asymmetric_critic=False))
    sym = DpgRunner(vec, to_rsl_rl(plain), log_dir=None, device="cpu")
    assert (
        "privileged" not in sym.alg.groups
        and sym.alg.critic.heads[0][0].in_features == sym.alg.state_dim + vec.num_actions
    )
    asym_runner = DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=TINY)), log_dir=None, device="cpu")
    asym_runner.save(str(tmp_path / "asym.pt"))
    with pytest.raises(CheckpointError, match="has an asymmetric critic, this run a plain one"):
        sym.load(str(tmp_path / "asym.pt"))
    # The diagnostic privileged actor: the same pose reaches the action, and the exported policy asks for it.
    oracle = TrainConfig(algorithm=dataclasses.replace(TINY, privileged_actor=True))
    priv = DpgRunner(vec, to_rsl_rl(oracle), log_dir=None, device="cpu")
    assert priv.alg.actor.net[0].in_features == priv.alg.state_dim + 10
    assert priv.alg.policy.input_names[-1] == "privileged"
    with torch.no_grad():
        assert (priv.alg.policy(moved) - priv.alg.policy(obs))[:, :6].abs().min() > 0
    with pytest.raises(CheckpointError, match="has a plain actor, this run a privileged one"):
        priv.load(str(tmp_path / "asym.pt"))
    priv.learn(1)  # its updates read the stored pose for s_t and s_{t+1}
    assert priv.alg.num_updates == TINY.updates_per_iteration


def test_the_privileged_inputs_hold_the_fingers_turn_to_the_narrow_side_only_when_asked(envs, tmp_path):
    """``privileged_alignment``: the env's ``alignment`` group (cos kΔ, sin kΔ) is the last two privileged features of
    the critic and of a privileged actor, stored for s_t and s_{t+1}, and turning it moves the action; a checkpoint
    without it gets one clear error."""
    vec = envs["grasp"]
    obs = vec.get_observations().clone()
    aligned = TrainConfig(algorithm=dataclasses.replace(TINY, privileged_actor=True, privileged_alignment=True))
    runner = DpgRunner(vec, to_rsl_rl(aligned), log_dir=None, device="cpu")
    alg = runner.alg
    assert alg.policy.input_names[-2:] == ["privileged", "alignment"] and "alignment" in alg.groups
    assert alg.actor.net[0].in_features == alg.state_dim + 12
    assert alg.critic.heads[0][0].in_features == alg.state_dim + 12 + vec.num_actions
    with torch.no_grad():
        state, _ = alg.policy.encode(obs)
        turn = torch.from_numpy(vec.env.task.alignment.numpy())
        torch.testing.assert_close(turn.norm(dim=1), torch.ones(len(turn)))  # every target rests on the bench
        torch.testing.assert_close(alg._critic_input(state, obs)[:, -2:], turn)
        turned = obs.clone()
        turned["alignment"] = -turn
        assert (alg.policy(turned) - alg.policy(obs))[:, :6].abs().min() > 0
    pose_only = TrainConfig(algorithm=dataclasses.replace(TINY, privileged_actor=True))
    DpgRunner(vec, to_rsl_rl(pose_only), log_dir=None, device="cpu").save(str(tmp_path / "pose.pt"))
    with pytest.raises(CheckpointError, match="has a pose-only privileged input, this run a pose-and-alignment one"):
        runner.load(str(tmp_path / "pose.pt"))
    runner.learn(1)  # its updates read the stored alignment for s_t and s_{t+1}
    assert runner.alg.num_updates == TINY.updates_per_iteration


def test_the_close_turn_of_the_finished_episodes_is_averaged_per_iteration(envs):
    """``Policy/close_turn_deg``: the mean of the env's ``close_turn`` over the episodes that finished since the last
    update with a close near a target that has a narrow side (a turn of 0 or more), by hand; NaN where none did."""
    vec = envs["grasp"]
    runner = DpgRunner(vec, to_rsl_rl(TrainConfig(algorithm=TINY)), log_dir=None, device="cpu")
    alg = runner.alg
    runner.learn(1)  # past the warm-up, with transitions to sample
    assert math.isnan(alg.finish_update(alg.launch_update())[1]["Policy/close_turn_deg"])
    obs = vec.get_observations()
    for turn, done in (([30.0, -1.0], [1, 1]), ([12.0, 50.0], [0, 1])):
        obs, rewards, _, extras = vec.step(alg.act(obs))
        extras = dict(extras, close_turn=torch.tensor(turn))
        alg.process_env_step(obs, rewards, torch.tensor(done), extras)
    torch.testing.assert_close(alg.close_turns, torch.tensor([80.0, 2.0]))
    assert alg.finish_update(alg.launch_update())[1]["Policy/close_turn_deg"] == pytest.approx(40.0)
    assert (alg.close_turns == 0).all()


def test_foreign_and_truncated_checkpoints_get_one_clear_error(envs, tmp_path):
    config = TrainConfig(algorithm=TINY, steps_per_iteration=2)
    runner = DpgRunner(envs["grasp"], to_rsl_rl(config), log_dir=None, device="cpu")
    truncated = tmp_path / "model.pt"
    runner.save(str(truncated))
    truncated.write_bytes(truncated.read_bytes()[:100])
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    for path, needle in (
        (truncated, "not a readable"),
        (foreign, "not an arm_warp"),
        (tmp_path / "nope.pt", "no checkpoint"),
    ):
        with pytest.raises(CheckpointError, match=needle):
            runner.load(str(path))
    # A runner without train.py's run description saves none: evaluate.py cannot rebuild its env.
    bare = tmp_path / "bare.pt"
    runner.save(str(bare))
    with pytest.raises(CheckpointError, match="holds no run description"):
        read_run_checkpoint(str(bare), "cpu")
    assert not any(f.endswith(".partial") for f in os.listdir(tmp_path))


def test_a_checkpoints_online_or_target_policy_is_the_one_it_was_saved_with(envs, tmp_path):
    """``evaluation.load_policy`` gives the saved online policy, or with ``target`` the saved target policy: after an
    iteration's updates the two differ (τ = 0.005), and each acts as its saved original."""
    from arm_warp.rl import evaluation
    from arm_warp.rl.runner import read_checkpoint

    runner = DpgRunner(envs["grasp"], to_rsl_rl(TrainConfig(algorithm=TINY, steps_per_iteration=2)), None, "cpu")
    runner.learn(1)
    runner.save(str(tmp_path / "model.pt"))
    loaded = read_checkpoint(str(tmp_path / "model.pt"), "cpu")
    online, target = (evaluation.load_policy(loaded, envs["grasp"], target=t) for t in (False, True))
    obs = envs["grasp"].get_observations()
    runner.alg.eval_mode()
    runner.alg.target_policy.eval()
    with torch.no_grad():
        assert torch.equal(online(obs), runner.alg.policy(obs))
        assert torch.equal(target(obs), runner.alg.target_policy(obs))
        assert not torch.equal(online(obs), target(obs))
    assert not target.training and runner.alg.num_updates == TINY.updates_per_iteration


def test_a_checkpoint_with_capturable_optimisers_trains_on_the_cpu(envs, tmp_path):
    """A run with the CUDA graph saves capturable Adam states (step counts on the GPU) and a CUDA generator's state
    (16 bytes, where a CPU generator's is 5,056); loaded on the CPU the optimisers are made eager again and the
    generator keeps this run's stream, so that evaluating or resuming a GPU run here works."""
    config = TrainConfig(algorithm=TINY, steps_per_iteration=2, save_interval=1)
    runner = DpgRunner(envs["grasp"], to_rsl_rl(config), log_dir=str(tmp_path), device="cpu")
    runner.learn(2)
    path = tmp_path / "model_1.pt"
    saved = torch.load(path, weights_only=True)
    for key in ("actor", "critic", "curiosity"):
        for group in saved[f"{key}_optimizer_state_dict"]["param_groups"]:
            group["capturable"] = True
    saved["generator_state"] = torch.zeros(16, dtype=torch.uint8)  # the size of a CUDA generator's state
    torch.save(saved, path)
    resumed = DpgRunner(envs["grasp"], to_rsl_rl(config), log_dir=None, device="cpu")
    resumed.load(str(path))
    assert not any(g["capturable"] for o in resumed.alg._optimizers() for g in o.param_groups)
    before = [p.clone() for p in resumed.alg.actor.parameters()]
    resumed.learn(1)
    assert any(not torch.equal(a, b) for a, b in zip(before, resumed.alg.actor.parameters(), strict=True))


def test_a_resume_trains_at_this_runs_learning_rates_with_the_saved_moments():
    """A checkpoint's Adam states carry the rates they trained at; loaded into a run with other rates, the moments and
    step counts are the saved ones and every parameter group has this run's rate."""
    saved_from = _small_learner("dpg_ddpg")
    _collect(saved_from, 3)
    saved_from.update()
    saved = saved_from.save()
    rates = {"actor_learning_rate": 3e-5, "critic_learning_rate": 3e-4, "perception_learning_rate": 1e-4}
    resumed = _small_learner("dpg_ddpg", **rates, curiosity_learning_rate=2e-4)
    resumed.load(saved, None, strict=True)
    want = [[3e-5], [3e-4, 1e-4], [2e-4]]
    assert [[g["lr"] for g in o.param_groups] for o in resumed._optimizers()] == want
    for o, key in zip(resumed._optimizers(), ("actor", "critic", "curiosity"), strict=True):
        moments, loaded = saved[f"{key}_optimizer_state_dict"]["state"], o.state_dict()["state"]
        assert moments and all(torch.equal(loaded[i]["exp_avg"], m["exp_avg"]) for i, m in moments.items())


@pytest.mark.slow
def test_train_script_smoke_run_and_resume(tmp_path):
    log_dir = tmp_path / "smoke"
    cmd = [
        sys.executable,
        "scripts/train.py",
        "--task",
        "grasp",
        "--num-envs",
        "8",
        "--device",
        "cpu",
        "--max-iterations",
        "3",
        "--seed",
        "42",
        "--batch-size",  # a small learner: the default one's gradient steps take seconds each on this CPU
        "32",
        "--updates-per-iteration",
        "2",
        "--log-dir",
        str(log_dir),
    ]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    assert {"model_0.pt", "model_2.pt"} <= set(os.listdir(log_dir))
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    result = subprocess.run(
        [*cmd[:-2], "--log-dir", str(tmp_path / "r"), "--resume", str(bad)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    lines = [x for x in result.stderr.splitlines() if x.strip() and "CUDA driver" not in x]
    assert result.returncode != 0 and len(lines) == 1 and "not a readable" in lines[0]
    # Resumed with no end in sight, then killed by a job limit (SIGTERM): it stops after the iteration under way,
    # with a checkpoint and a summary that says why.
    resume = [*cmd[:-2], "--max-iterations", "1000", "--log-dir", str(log_dir), "--resume", str(log_dir / "model_2.pt")]
    out = tmp_path / "resume.txt"
    with open(out, "w") as stdout:
        process = subprocess.Popen(
            resume,
            cwd=ROOT,
            stdout=stdout,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        deadline = time.monotonic() + 300
        while "Learning iteration 4/" not in out.read_text() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)
        process.send_signal(signal.SIGTERM)
        returncode = process.wait(timeout=300)
    text = out.read_text()
    assert returncode == 0 and "resumed from" in text and "SIGTERM: stopping" in text, text[-2000:]
    summary = json.loads((log_dir / "summary.json").read_text())
    assert summary["complete"] is False and summary["stopped_by"] == "SIGTERM"
    assert summary["resumed_from_iteration"] == 2 and summary["last_iteration"] >= 4
    assert os.path.basename(summary["checkpoint"]) in os.listdir(log_dir)


def _c51_projection_loop(probs, rewards, discounts, support):
    """Algorithm 1 of Bellemare et al. 2017 (the categorical projection), one atom at a time."""
    bins, (low, high) = len(support), (float(support[0]), float(support[-1]))
    step = (high - low) / (bins - 1)
    out = torch.zeros_like(probs)
    for i in range(len(probs)):
        for j in range(bins):
            t = min(max(float(rewards[i]) + float(discounts[i]) * float(support[j]), low), high)
            b = (t - low) / step
            lo, up = math.floor(b), math.ceil(b)
            if lo == up:
                out[i, lo] += probs[i, j]
            else:
                out[i, lo] += probs[i, j] * (up - b)
                out[i, up] += probs[i, j] * (b - lo)
    return out


def test_categorical_projection_worked_by_hand_and_against_c51s_algorithm():
    """Support 0, 1, 2, 3: all mass at 1, shifted by 0.5, splits half and half over 1 and 2; with discount 0 and
    reward 2.25 it sits at 2.25 (0.75 on 2, 0.25 on 3); past the top it is clamped to 3. Random distributions,
    rewards and discounts project as C51's algorithm does, keep their mass, and inside the range keep the mean
    r + d E[Z]."""
    from arm_warp.rl.models import project_distribution

    support = torch.tensor([0.0, 1.0, 2.0, 3.0])
    one = torch.tensor([[0.0, 1.0, 0.0, 0.0]] * 3)
    got = project_distribution(one, torch.tensor([0.5, 2.25, 5.0]), torch.tensor([1.0, 0.0, 1.0]), support)
    torch.testing.assert_close(got, torch.tensor([[0.0, 0.5, 0.5, 0.0], [0.0, 0.0, 0.75, 0.25], [0.0, 0.0, 0.0, 1.0]]))
    torch.manual_seed(0)
    support = torch.linspace(-2.0, 5.0, 15)
    probs = torch.softmax(torch.randn(64, 15), dim=-1)
    rewards, discounts = torch.randn(64) * 2.0, torch.rand(64) * torch.tensor([0.0, 0.99]).repeat(32)
    got = project_distribution(probs, rewards, discounts, support)
    torch.testing.assert_close(got, _c51_projection_loop(probs, rewards, discounts, support))
    torch.testing.assert_close(got.sum(-1), torch.ones(64))
    inside = ((rewards + discounts * support[0] >= -2.0) & (rewards + discounts * support[-1] <= 5.0)).nonzero()
    assert len(inside) > 5
    mean = rewards + discounts * (probs * support).sum(-1)
    torch.testing.assert_close((got * support).sum(-1)[inside], mean[inside])


def test_a_categorical_critic_starts_at_the_middle_of_its_range():
    """Its output layer starts near zero, so every head's distribution starts near uniform: Q ≈ the mean of the
    support, 10 for (−10, 30)."""
    from arm_warp.rl.models import Critic

    torch.manual_seed(0)
    critic = Critic(4, 9, hidden_dims=(8,), count=2, bins=41, value_range=(-10.0, 30.0))
    assert critic.outputs(torch.randn(5, 4), torch.randn(5, 9)).shape == (2, 5, 41)
    torch.testing.assert_close(critic(torch.randn(5, 4), torch.randn(5, 9)), torch.full((2, 5), 10.0), atol=0.2, rtol=0)


def _bandit_observation(n: int) -> TensorDict:
    """Random observations of every group a depth-only learner with a plain critic reads, for ``n`` worlds."""
    return TensorDict(
        {
            "proprio": torch.randn(n, 25),
            "gripper": torch.rand(n, 2),
            "depth": 0.5 + 0.02 * torch.rand(n, 1, 15, 20),
            "wrench": torch.randn(n, 16, 6),
            "lidar": torch.rand(n, 2, 61),
            "quality": torch.rand(n, 3, 4),
            "gains": torch.full((n, 3), 1 / 3),
            "confidence": torch.rand(n, 3),
            "target_camera": torch.randn(n, 7),
            "visibility": torch.rand(n, 2),
            "object_id": torch.zeros(n, dtype=torch.int32),
            "object_symmetry": torch.zeros(n, dtype=torch.int32),
        },
        [n],
    )


def _small_learner(variant: str, n: int = 4, **algorithm):
    """A learner on ``_bandit_observation``'s groups: depth alone, a plain critic, no warm-up, tiny networks, with the
    ``AlgorithmConfig`` fields ``algorithm``."""
    from arm_warp.rl.dpg_ddpg import DpgDdpg

    torch.manual_seed(0)
    small = {"warmup_steps": 0, "feature_dim": 8, "buffer_capacity": 64, "asymmetric_critic": False, "use_rgb": False}
    config = TrainConfig(variant=VARIANTS[variant], algorithm=AlgorithmConfig(**{**small, **algorithm}))
    return DpgDdpg(_bandit_observation(n), n, 9, config, "cpu")


def _collect(alg, steps: int) -> None:
    """``steps`` env steps of random observations, rewarded by −‖τ‖², no episode ending."""
    n = alg.num_envs
    no_done = torch.zeros(n, dtype=torch.int32)
    for _ in range(steps):
        with torch.inference_mode():
            actions = alg.act(_bandit_observation(n))
            extras = {"time_outs": no_done, "final_obs": _bandit_observation(n), "success": no_done}
            alg.process_env_step(_bandit_observation(n), -actions[:, :6].pow(2).sum(-1), no_done, extras)


@pytest.mark.parametrize("every_step", [False, True])
def test_td3_options_train_and_targets_move_after_every_critic_step_only_when_asked(every_step):
    """Twin critics (categorical with ``target_every_step``, and the flat readout of f_v), 3-step returns, target
    smoothing and a perception clip of its own train; the targets follow the online networks after an iteration
    without an actor step only with ``target_every_step``."""
    alg = _small_learner(
        "dpg_ddpg",
        batch_size=16,
        updates_per_iteration=1,
        policy_delay=2,
        hidden_dims=(32,),
        critics=2,
        return_steps=3,
        target_noise=0.2,
        target_every_step=every_step,
        perception_max_grad_norm=1.0,
        critic_bins=21 if every_step else 0,
        flat_readout=every_step,
    )
    assert len(alg.critic.heads) == len(alg.target_critic.heads) == 2
    assert (alg.policy.perception.f_v.flat is not None) == every_step
    targets = []
    for _ in range(2):  # the first iteration's step is an actor step, the second's is not
        _collect(alg, 4)
        losses, stats = alg.update()
        turn = stats.pop("Policy/close_turn_deg")  # NaN until an episode closes near its target
        assert all(math.isfinite(v) for v in (*losses.values(), *stats.values())) and math.isnan(turn)
        assert stats["Policy/critic_grad_norm"] > 0 and stats["Perception/encoder_grad_norm"] > 0
        targets.append([p.clone() for p in alg.target_critic.parameters()])
    moved = any(not torch.equal(a, b) for a, b in zip(*targets, strict=True))
    assert moved == every_step


@pytest.mark.parametrize("from_td", [True, False])
def test_without_perception_from_td_the_td_error_leaves_the_encoders_alone(from_td):
    """With every perception loss weighted 0, an update moves the encoders through the TD error only: it does with
    ``perception_from_td``, and without it they stay as they were (the critic reads a detached state)."""
    alg = _small_learner(
        "no_im",
        batch_size=8,
        updates_per_iteration=2,
        hidden_dims=(16,),
        w_pose=0.0,
        w_orientation=0.0,
        w_contrastive=0.0,
        w_confidence=0.0,
        perception_from_td=from_td,
    )
    _collect(alg, 3)
    before = [p.detach().clone() for p in alg.perception.f_v.parameters()]
    critic_before = [p.detach().clone() for p in alg.critic.parameters()]
    alg.update()
    moved = any(not torch.equal(a, b) for a, b in zip(before, alg.perception.f_v.parameters(), strict=True))
    assert moved == from_td
    assert any(not torch.equal(a, b) for a, b in zip(critic_before, alg.critic.parameters(), strict=True))


@pytest.mark.slow
def test_ddpg_update_drives_the_torques_to_the_optimum_of_a_torque_cost():
    """The algorithm box on a bandit: reward -‖τ - τ*‖² for a fixed τ* inside the box, states of random
    observations. The critic must learn the cost and the actor follow its gradient from τ ≈ 0 (its initialisation)
    to τ* (a regression test: with noise before the tanh, the actor once drove itself to ±1). The depth views are a
    plane at 0.5 m with 2 cm of random relief, as a wrist camera sees the bench."""
    torch.manual_seed(0)
    n = 8

    def observation():
        return _bandit_observation(n)

    algorithm = AlgorithmConfig(
        batch_size=64,
        updates_per_iteration=2,
        warmup_steps=0,
        hidden_dims=(64, 64),
        feature_dim=16,
        buffer_capacity=10_000,
        gamma=0.9,
        asymmetric_critic=False,  # the bandit's observations have no privileged pose
        use_rgb=False,  # and depth views alone
    )
    from arm_warp.rl.dpg_ddpg import DpgDdpg

    alg = DpgDdpg(observation(), n, 9, TrainConfig(variant=VARIANTS["standard_ddpg"], algorithm=algorithm), "cpu")
    probe = observation()

    optimum = torch.tensor([0.5, -0.5, 0.3, -0.3, 0.6, -0.6])

    def cost():
        with torch.no_grad():
            return (alg.get_policy()(probe)[:, :6] - optimum).pow(2).sum(-1).mean().item()

    before = cost()
    no_done = torch.zeros(n, dtype=torch.int32)
    for _ in range(1200):  # the critic's early errors swing the actor's mean; it settles by ~1000 iterations
        with torch.inference_mode():
            actions = alg.act(observation())
            reward = -(actions[:, :6] - optimum).pow(2).sum(-1)
            alg.process_env_step(
                observation(), reward, no_done, {"time_outs": no_done, "final_obs": observation(), "success": no_done}
            )
        alg.update()
    assert cost() < 0.1 * before, (before, cost())


def test_policy_exports_to_torchscript_through_rsl_rl(envs, tmp_path):
    config = TrainConfig(algorithm=TINY, steps_per_iteration=2)
    runner = DpgRunner(envs["grasp"], to_rsl_rl(config), log_dir=None, device="cpu")
    runner.export_policy_to_jit(str(tmp_path), "policy.pt")  # rsl_rl's own export, over Policy.as_jit
    exported = torch.jit.load(str(tmp_path / "policy.pt"))
    policy = runner.alg.get_policy().eval()
    obs = envs["grasp"].get_observations()
    with torch.no_grad():
        expected = policy(obs)
        actual = exported(*[obs[g] for g in policy.input_names])  # a batch of 2, traced with a batch of 1
    torch.testing.assert_close(actual, expected)


def test_policy_exports_to_onnx_through_rsl_rl(envs, tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx.reference import ReferenceEvaluator

    config = TrainConfig(algorithm=TINY, steps_per_iteration=2)
    runner = DpgRunner(envs["grasp"], to_rsl_rl(config), log_dir=None, device="cpu")
    runner.export_policy_to_onnx(str(tmp_path), "policy.onnx")  # rsl_rl's own export, over Policy.as_onnx
    model = onnx.load(str(tmp_path / "policy.onnx"))
    onnx.checker.check_model(model)
    policy = runner.alg.get_policy().eval()
    obs = envs["grasp"].get_observations()
    with torch.no_grad():
        expected = policy(obs[:1])
    feeds = {g: obs[g][:1].numpy() for g in policy.input_names}
    (actual,) = ReferenceEvaluator(model).run(None, feeds)
    torch.testing.assert_close(torch.from_numpy(actual), expected, atol=1e-5, rtol=1e-4)
