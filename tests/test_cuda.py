"""ArmEnv on a CUDA device: the step runs as captured CUDA graphs, one per sensor pattern, with finite state and live
sensors. Skipped where Warp sees no GPU (CI); run on the GPU machine."""

import numpy as np
import pytest
import warp as wp

from arm_warp.sim.config import EnvConfig
from arm_warp.sim.env import ArmEnv

pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")


@pytest.mark.parametrize("task", ["grasp", "place", "assembly"])
def test_step_is_graph_captured_and_sensors_update(task):
    env = ArmEnv(EnvConfig(task=task, seed=1), 64, device="cuda:0")
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(30):
        a = rng.uniform(-0.3, 0.3, size=(64, env.action_dim)).astype(np.float32)
        a[:, 6:9] = 1.0 / 3.0
        env.step(wp.array(a, dtype=float, device=env.device))
        frames.append(int(env.camera.update_count.numpy()[0]))
    assert 1 <= len(env._graphs) <= 5  # one graph per distinct pattern of sensor updates
    assert np.isfinite(env.proprio.numpy()).all()
    for name, group in env.observations().items():
        assert np.isfinite(group.numpy()).all(), name
    assert env.watchdog_resets.numpy()[0] == 0
    assert (np.diff(frames) > 0).all()  # the frame counter lives on the device and advances in every replay
    depth = env.camera.depth.numpy()
    # Random torques drive many cameras to within the 7 cm minimum range of the bench; most worlds still see.
    assert (depth > 0).any(axis=(1, 2)).mean() > 0.5 and depth.max() <= 3.0
    force = np.linalg.norm(env.force_torque.window.numpy()[:, -1, :3], axis=1)
    assert np.median(force) > 5.0  # about the gripper's weight, 9.1 N
