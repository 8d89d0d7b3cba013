"""A fixed-seed rollout of every task against the one recorded in ``tests/data/golden_rollout.npz``.

The recording pins the environment's behaviour: observations, rewards and done flags of 50 control steps of two worlds
per task under seeded random actions and vision confidences, with episodes short enough that every world resets
within them (so the reset path and the final observations are covered). A change that is meant to alter behaviour
regenerates it (``python tests/test_golden_rollout.py --write``) and says why in its commit message.
"""

import dataclasses
import os
import sys

import numpy as np
import pytest
import warp as wp

from arm_warp.sim.config import EnvConfig
from arm_warp.sim.env import ArmEnv

GOLDEN = os.path.join(os.path.dirname(__file__), "data", "golden_rollout.npz")
STEPS = 50
WORLDS = 2
EXACT = ("proprio", "gripper", "privileged", "confidence", "visibility", "wrench", "lidar", "quality", "target_camera")
"""Groups recorded whole; the images are recorded as per-world sums and a strided sample of their pixels."""
IMAGES = ("depth", "rgb")
FLAGS = ("reward", "reward_terms", "done", "time_out", "success", "episode")


def rollout(task: str, *, sensors: bool, device: str = "cpu") -> dict[str, np.ndarray]:
    """The recorded quantities of ``STEPS`` control steps of ``task``, one array per name, stacked over the steps."""
    config = EnvConfig(task=task, seed=17, episode_length_s=0.6)
    config = dataclasses.replace(config, sensors=dataclasses.replace(config.sensors, enabled=sensors))
    env = ArmEnv(config, WORLDS, device=device)
    rng = np.random.default_rng(5)
    trace: dict[str, list[np.ndarray]] = {}

    def keep(name: str, value: np.ndarray) -> None:
        trace.setdefault(name, []).append(np.array(value, copy=True))

    for _ in range(STEPS):
        actions = rng.uniform(-0.5, 0.5, size=(WORLDS, env.action_dim)).astype(np.float32)
        logits = rng.normal(size=(WORLDS, 3))
        actions[:, 6:9] = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
        c_vision = rng.uniform(0.0, 1.0, size=WORLDS).astype(np.float32)
        env.vision_confidence.assign(c_vision)
        env.step(wp.array(actions, dtype=float, device=env.device))
        groups = env.observations()
        for name in EXACT:
            if name in groups:
                keep(name, groups[name].numpy())
        for name in IMAGES:
            if name in groups:
                image = groups[name].numpy().reshape(WORLDS, -1).astype(np.float64)
                keep(f"{name}_sum", image.sum(axis=1))
                keep(f"{name}_sample", image[:, ::37])
        final = env.final_observations()
        keep("final_proprio", final["proprio"].numpy())
        for name in FLAGS:
            keep(name, getattr(env, name).numpy())
    return {name: np.stack(values) for name, values in trace.items()}


CASES = (("grasp", True), ("place", False), ("assembly", False))


def record() -> dict[str, np.ndarray]:
    out = {}
    for task, sensors in CASES:
        for name, value in rollout(task, sensors=sensors).items():
            out[f"{task}/{name}"] = value
    return out


@pytest.mark.parametrize(("task", "sensors"), CASES)
def test_rollout_matches_the_recording(task, sensors):
    golden = np.load(GOLDEN)
    got = rollout(task, sensors=sensors)
    expected = {k.split("/", 1)[1]: golden[k] for k in golden.files if k.startswith(f"{task}/")}
    assert sorted(got) == sorted(expected)
    assert expected["done"].any(), "the recording covers resets"
    for name, value in expected.items():
        np.testing.assert_allclose(got[name], value, rtol=1e-5, atol=1e-6, err_msg=f"{task}: {name}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_golden_rollout.py --write")
    wp.config.log_level = wp.LOG_WARNING
    os.makedirs(os.path.dirname(GOLDEN), exist_ok=True)
    np.savez_compressed(GOLDEN, **record())
    print(f"wrote {GOLDEN} ({os.path.getsize(GOLDEN)} bytes)")
