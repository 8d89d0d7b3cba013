"""A population of runs over one env trains each run as it would alone: the same losses at every gradient step, the
same parameters, optimiser states and summary, each run with its own checkpoints; and a population resumed from its
checkpoints goes on as each run resumed alone. The two runs here differ in variant, seed and reward arm (the second
is ``shaped``), so that a block rewarded under the other run's arm would show."""

import dataclasses
import os

import pytest
import torch

from arm_warp.rl import demonstrations
from arm_warp.rl.config import VARIANTS, AlgorithmConfig, TrainConfig, to_rsl_rl
from arm_warp.rl.dpg_ddpg import DpgDdpg
from arm_warp.rl.population import PopulationRun, train_population
from arm_warp.rl.runner import DpgRunner, read_checkpoint
from arm_warp.rl.training import train
from arm_warp.rl.vec_env import ArmVecEnv, split
from arm_warp.sim.config import EnvConfig, RewardConfig
from arm_warp.sim.env import ArmEnv

TINY = AlgorithmConfig(
    batch_size=16, updates_per_iteration=2, warmup_steps=1, buffer_capacity=512, hidden_dims=(32, 32), feature_dim=16
)
ENV = EnvConfig(task="grasp")
WORLDS = 2
"""Worlds of each run."""
ITERATIONS = 3
CONFIGS = [
    TrainConfig(variant=VARIANTS["dpg_ddpg"], algorithm=TINY, steps_per_iteration=2, save_interval=1, seed=1),
    TrainConfig(variant=VARIANTS["no_im"], algorithm=TINY, steps_per_iteration=2, save_interval=1, seed=2),
]
ARMS = ("paper", "shaped")
"""The reward arm of each of ``CONFIGS``."""
TIMING = {"wall_s", "env_steps_per_s", "gradient_updates_per_s", "train_wall_s", "checkpoint", "command", "date"}
"""Summary keys that differ between two runs of the same numbers: seconds, rates, the file's own path."""


@pytest.fixture
def losses(monkeypatch):
    """Every gradient step's losses and statistics, a list per run (variant, seed), in order."""
    recorded: dict[tuple[str, int], list[dict[str, float]]] = {}
    step = DpgDdpg._update_step

    def recording(self, update_actor):
        out = step(self, update_actor)
        recorded.setdefault((self.variant.name, self.seed), []).append({k: v.item() for k, v in out.items()})
        return out

    monkeypatch.setattr(DpgDdpg, "_update_step", recording)
    return recorded


def own_env(config, env=ENV):
    """``env`` under the reward arm of ``config`` (one of ``CONFIGS``)."""
    return dataclasses.replace(env, reward=RewardConfig(arm=ARMS[CONFIGS.index(config)]))


def solo(config, log_dir, iterations, resume=None):
    return train(
        config,
        own_env(config),
        num_envs=WORLDS,
        device="cpu",
        max_iterations=iterations,
        log_dir=str(log_dir),
        resume=resume,
    )


def population(tmp_path, name, iterations, resume_iteration=None, time_limit_s=None):
    runs = [
        PopulationRun(
            config=c,
            log_dir=str(tmp_path / name / c.variant.name),
            resume=None
            if resume_iteration is None
            else str(tmp_path / f"{name}_first" / c.variant.name / f"model_{resume_iteration}.pt"),
            reward_arm=arm,
        )
        for c, arm in zip(CONFIGS, ARMS, strict=True)
    ]
    return train_population(
        runs, ENV, num_envs=WORLDS, device="cpu", max_iterations=iterations, time_limit_s=time_limit_s
    )


def assert_same_state(path_a, path_b):
    """Every tensor and number of two checkpoints equal, bit for bit: parameters, targets, optimiser states,
    counters and the random stream."""
    a, b = read_checkpoint(path_a, "cpu"), read_checkpoint(path_b, "cpu")
    for key in a:
        if key.endswith("state_dict") or key == "generator_state":
            flat_a, flat_b = _flatten(a[key]), _flatten(b[key])
            assert flat_a.keys() == flat_b.keys(), key
            for name, value in flat_a.items():
                if torch.is_tensor(value):
                    assert torch.equal(value, flat_b[name]), f"{key}.{name}"
                else:
                    assert value == flat_b[name], f"{key}.{name}"
    for key in ("num_env_steps", "num_updates", "episodes", "successes", "iter", "variant"):
        assert a[key] == b[key], key


def _flatten(value, prefix=""):
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in _flatten(item, f"{prefix}{key}.").items()}
    if isinstance(value, list):
        return {k: v for i, item in enumerate(value) for k, v in _flatten(item, f"{prefix}{i}.").items()}
    return {prefix: value}


def assert_same_summary(a, b):
    """The summaries' numbers equal, seconds and paths aside."""
    assert {k: v for k, v in a.items() if k not in TIMING and k != "curve"} == {
        k: v for k, v in b.items() if k not in TIMING and k != "curve"
    }
    assert [{k: v for k, v in p.items() if k != "wall_s"} for p in a["curve"]] == [
        {k: v for k, v in p.items() if k != "wall_s"} for p in b["curve"]
    ]


def test_blocks_are_views_of_their_rows_and_the_env_steps_once_all_have_acted():
    population = ArmVecEnv(ArmEnv(ENV, 2 * WORLDS, device="cpu", seeds=[1, 2]))
    blocks = split(population, 2)
    for r, block in enumerate(blocks):
        rows = slice(r * WORLDS, (r + 1) * WORLDS)
        for name in population.obs_torch.keys():
            assert block.obs_torch[name].data_ptr() == population.obs_torch[name][rows].data_ptr()
            assert block.final_obs_torch[name].data_ptr() == population.final_obs_torch[name][rows].data_ptr()
        for name in ("actions", "reward", "done", "vision_confidence", "_episode_step"):
            view = getattr(block, f"{name}_torch")
            assert view.data_ptr() == getattr(population, f"{name}_torch")[rows].data_ptr(), name
        assert block.cfg["seed"] == [1, 2][r]
    steps = population.episode_length_buf.clone()
    actions = [torch.full((WORLDS, population.num_actions), v) for v in (0.25, -0.5)]
    blocks[0].step(actions[0])
    assert torch.equal(population.episode_length_buf, steps)  # the env waits for the second block
    blocks[1].step(actions[1])
    assert torch.equal(population.episode_length_buf, steps + 1)
    torch.testing.assert_close(population.actions_torch, torch.cat(actions), rtol=0, atol=0)
    _, rewards, dones, extras = blocks[1].results()
    assert rewards.shape == dones.shape == (WORLDS,) and extras["final_obs"].batch_size == torch.Size([WORLDS])


def test_a_population_trains_each_run_as_it_would_alone(tmp_path, losses):
    alone = [solo(c, tmp_path / "solo" / c.variant.name, ITERATIONS) for c in CONFIGS]
    solo_losses = dict(losses)
    losses.clear()
    together = population(tmp_path, "population", ITERATIONS)
    assert losses.keys() == solo_losses.keys() == {("dpg_ddpg", 1), ("no_im", 2)}
    for run in losses:
        assert len(losses[run]) == ITERATIONS * TINY.updates_per_iteration
        assert losses[run] == solo_losses[run], run  # bit for bit on the CPU
    assert losses[("dpg_ddpg", 1)] != losses[("no_im", 2)]
    last = f"model_{ITERATIONS - 1}.pt"
    for c, a, b in zip(CONFIGS, alone, together, strict=True):
        log_dir = tmp_path / "population" / c.variant.name
        assert {f"model_{i}.pt" for i in range(ITERATIONS)} | {"summary.json"} <= set(os.listdir(log_dir))
        assert_same_state(tmp_path / "solo" / c.variant.name / last, log_dir / last)
        assert_same_summary(a, b)
        assert b["checkpoint"] == str(log_dir / last) and b["env_steps"] == ITERATIONS * 2 * WORLDS
        saved = read_checkpoint(str(log_dir / last), "cpu")["run"]["env_config"]
        assert (saved["seed"], saved["reward"]["arm"]) == (c.seed, ARMS[CONFIGS.index(c)])


def test_a_resumed_population_goes_on_as_each_run_resumed_alone(tmp_path, losses):
    first, rest = 1, ITERATIONS - 1
    for c in CONFIGS:
        solo(c, tmp_path / "solo_first" / c.variant.name, first)
    # The population stops at its time limit after its first iteration, every run with its checkpoint.
    stopped = population(tmp_path, "population_first", ITERATIONS, time_limit_s=1e-9)
    assert [(s["complete"], s["stopped_by"], s["last_iteration"]) for s in stopped] == [(False, "time limit", 0)] * 2
    for c in CONFIGS:  # the checkpoints the two resume from are one and the same state
        name = f"{c.variant.name}/model_{first - 1}.pt"
        assert_same_state(tmp_path / "solo_first" / name, tmp_path / "population_first" / name)
    losses.clear()
    alone = [
        solo(
            c,
            tmp_path / "solo" / c.variant.name,
            rest,
            resume=str(tmp_path / "solo_first" / c.variant.name / f"model_{first - 1}.pt"),
        )
        for c in CONFIGS
    ]
    solo_losses = dict(losses)
    losses.clear()
    together = population(tmp_path, "population", rest, resume_iteration=first - 1)
    for run in losses:
        assert len(losses[run]) == rest * TINY.updates_per_iteration
        assert losses[run] == solo_losses[run], run
    last = f"model_{ITERATIONS - 1}.pt"
    for c, a, b in zip(CONFIGS, alone, together, strict=True):
        assert_same_state(tmp_path / "solo" / c.variant.name / last, tmp_path / "population" / c.variant.name / last)
        assert_same_summary(a, b)
        assert b["segments"] == 2 and b["resumed_from_iteration"] == first - 1
        assert [p["iteration"] for p in b["curve"]] == list(range(ITERATIONS))


def test_checkpoints_evaluated_at_once_get_the_metrics_each_gets_alone(tmp_path):
    """``evaluate.py`` with two checkpoints runs them over one env, each on its own block of worlds drawing as its
    solo evaluation: each report's metrics equal those of the checkpoint evaluated alone."""
    import dataclasses
    import json
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts"))
    import evaluate

    short = dataclasses.replace(ENV, episode_length_s=0.2)
    runs = [
        PopulationRun(config=c, log_dir=str(tmp_path / c.variant.name), reward_arm=arm)
        for c, arm in zip(CONFIGS, ARMS, strict=True)
    ]
    summaries = train_population(runs, short, num_envs=WORLDS, device="cpu", max_iterations=1)
    checkpoints = [s["checkpoint"] for s in summaries]
    common = ["--episodes", "3", "--sweep-episodes", "2", "--levels", "0", "1", "--device", "cpu"]
    alone = [tmp_path / f"alone_{i}.json" for i in range(2)]
    together = [tmp_path / f"together_{i}.json" for i in range(2)]
    for checkpoint, out in zip(checkpoints, alone, strict=True):
        assert evaluate.main([*common, "--checkpoint", checkpoint, "--out", str(out)]) == 0
    assert evaluate.main([*common, "--checkpoint", *checkpoints, "--out", *map(str, together)]) == 0
    for a, b in zip(alone, together, strict=True):
        a, b = json.loads(a.read_text()), json.loads(b.read_text())
        assert a["table3"]["episodes"] == 4 and len(a["sweep"]) == 2  # 2 episodes of each of the 2 worlds
        assert {k: a[k] for k in ("table3", "sweep", "decay", "seed")} == {
            k: b[k] for k in ("table3", "sweep", "decay", "seed")
        }
        assert b["evaluated_with"] == checkpoints and b["policy"] == "online"
    target = tmp_path / "target.json"
    assert evaluate.main([*common, "--checkpoint", checkpoints[0], "--out", str(target), "--target-policy"]) == 0
    assert json.loads(target.read_text())["policy"] == "target"


def test_a_populations_demonstrations_are_each_runs_own():
    """Two runs' blocks of one env record the scripted grasp (0.5 s episodes) as each run records it alone: the same
    stored observations, actions, rewards and flags, bit for bit."""
    env = dataclasses.replace(ENV, episode_length_s=0.5)
    configs = [dataclasses.replace(c, algorithm=dataclasses.replace(TINY, demo_episodes=1)) for c in CONFIGS]
    shared = ArmVecEnv(ArmEnv(env, 2 * WORLDS, device="cpu", seeds=[c.seed for c in configs], reward_arms=ARMS))
    blocks = split(shared, 2)
    pairs = zip(blocks, configs, strict=True)
    learners = [DpgRunner(b, to_rsl_rl(c), log_dir=None, device="cpu").alg for b, c in pairs]
    demonstrations.record(shared, blocks, learners, 1)
    for config, learner, arm in zip(configs, learners, ARMS, strict=True):
        own = dataclasses.replace(env, seed=config.seed, reward=RewardConfig(arm=arm))
        vec = ArmVecEnv(ArmEnv(own, WORLDS, device="cpu"))
        alone = DpgRunner(vec, to_rsl_rl(config), log_dir=None, device="cpu").alg
        demonstrations.record(vec, split(vec, 1), [alone], 1)
        ours, theirs = learner.demos, alone.demos
        assert ours.num_steps == theirs.num_steps == 25
        for name in ("actions", "rewards", "dones", "terminated"):
            assert torch.equal(getattr(ours, name), getattr(theirs, name)), name
        for key in theirs.observations.keys():  # every stored s_t (the ring's spare slot holds no label groups)
            assert torch.equal(ours.observations[key][:25], theirs.observations[key][:25]), key
