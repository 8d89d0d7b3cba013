"""A population env: block r of an ``ArmEnv`` of R·N worlds with ``seeds`` behaves exactly as a solo env of N worlds
with seed ``seeds[r]``, given the same actions and vision confidences — draws, resets, sensor noise and physics."""

import numpy as np
import pytest
import warp as wp

from arm_warp.sim import randomization
from arm_warp.sim.config import EnvConfig
from arm_warp.sim.env import ArmEnv

BLOCK = 2
"""Worlds of a run."""
SEEDS = (3, 11)
STEPS = 30
CONFIG = dict(episode_length_s=0.3)
"""Episodes of 15 control steps: every world resets twice within the rollout (the reset path, final observations)."""
FLAGS = ("reward", "reward_terms", "done", "terminated", "time_out", "success", "episode", "episode_occlusion")


def _inputs(rng: np.random.Generator, env: ArmEnv) -> tuple[np.ndarray, np.ndarray]:
    """One run's actions ``(BLOCK, action_dim)`` (torques, softmax gains, gripper) and vision confidences."""
    actions = rng.uniform(-0.5, 0.5, size=(BLOCK, env.action_dim)).astype(np.float32)
    logits = rng.normal(size=(BLOCK, 3))
    actions[:, 6:9] = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    return actions, rng.uniform(0.0, 1.0, size=BLOCK).astype(np.float32)


def _rollout(env: ArmEnv, streams: list[np.random.Generator]) -> dict[str, np.ndarray]:
    """Every observation group, final observation, flag and disturbance of ``STEPS`` steps, stacked over the steps;
    the env's actions are the runs' streams side by side."""
    trace: dict[str, list[np.ndarray]] = {}
    for _ in range(STEPS):
        inputs = [_inputs(rng, env) for rng in streams]
        env.vision_confidence.assign(np.concatenate([c for _, c in inputs]))
        env.step(wp.array(np.concatenate([a for a, _ in inputs]), dtype=float, device=env.device))
        values = {f"obs/{k}": v.numpy() for k, v in env.observations().items()}
        values |= {f"final/{k}": v.numpy() for k, v in env.final_observations().items()}
        values |= {name: getattr(env, name).numpy() for name in FLAGS}
        values |= {f"draw/{k}": v for k, v in randomization.to_numpy(env.disturbances).items()}
        for name, value in values.items():
            trace.setdefault(name, []).append(value.copy())
    return {name: np.stack(v) for name, v in trace.items()}


@pytest.mark.parametrize("task", ["grasp", "place", "assembly"])
def test_each_block_of_a_population_is_the_solo_env_of_its_seed(task, device):
    config = EnvConfig(task=task, **CONFIG)
    population = _rollout(
        ArmEnv(config, BLOCK * len(SEEDS), device=device, seeds=SEEDS),
        [np.random.default_rng(100 + s) for s in SEEDS],
    )
    solo = [_rollout(ArmEnv(config, BLOCK, device=device, seeds=[s]), [np.random.default_rng(100 + s)]) for s in SEEDS]
    assert population["done"].sum() >= 2 * BLOCK * len(SEEDS), "every world resets within the rollout"
    assert population["obs/rgb"].std() > 0 and population["obs/lidar"].std() > 0, "the sensors ran"
    for r, alone in enumerate(solo):
        assert sorted(alone) == sorted(population)
        block = slice(r * BLOCK, (r + 1) * BLOCK)
        for name, value in alone.items():
            # Bit for bit: the worlds share no state, and every draw is keyed by the run's seed and index in it.
            np.testing.assert_array_equal(population[name][:, block], value, err_msg=f"{task}, run {r}: {name}")
    # The runs differ: the seeds, not the world indices, key the draws.
    assert not np.array_equal(solo[0]["draw/object_pose"], solo[1]["draw/object_pose"])
    assert not np.array_equal(solo[0]["obs/depth"], solo[1]["obs/depth"])


def test_a_solo_env_is_a_population_of_its_config_seed(device):
    config = EnvConfig(task="grasp", seed=SEEDS[1], **CONFIG)
    env = ArmEnv(config, BLOCK, device=device)
    assert env.seeds == (SEEDS[1],) and env.streams.block_world_count == BLOCK


@pytest.mark.parametrize("seeds", [(), (1, 2, 3), (1, 2, 3, 4, 5)])
def test_seeds_that_do_not_split_the_worlds_evenly_are_refused(seeds, device):
    with pytest.raises(ValueError, match=r"cannot be split into \d+ runs of equal size"):
        ArmEnv(EnvConfig(task="grasp"), 4, device=device, seeds=seeds)


def test_a_seed_beyond_32_bits_is_refused(device):
    with pytest.raises(ValueError, match="32 bits"):
        ArmEnv(EnvConfig(task="grasp"), 2, device=device, seeds=(1, 2**31))
