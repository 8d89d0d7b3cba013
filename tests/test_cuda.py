"""ArmEnv and the learner on a CUDA device: the step runs as captured CUDA graphs, one per sensor pattern, with finite
state and live sensors; the learner's updates of an iteration run as one captured graph, and do what the eager steps
do. Skipped where Warp sees no GPU (CI); run on the GPU machine."""

import dataclasses

import numpy as np
import pytest
import torch
import warp as wp

from arm_warp.rl.config import AlgorithmConfig, TrainConfig, to_rsl_rl
from arm_warp.rl.runner import DpgRunner
from arm_warp.rl.vec_env import ArmVecEnv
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
        frames.append(int(env.sensing.camera.update_count.numpy()[0]))
    assert 1 <= len(env._graphs) <= 5  # one graph per distinct pattern of sensor updates
    assert np.isfinite(env.proprio.numpy()).all()
    for name, group in env.observations().items():
        assert np.isfinite(group.numpy()).all(), name
    assert env.watchdog_resets.numpy()[0] == 0
    assert (np.diff(frames) > 0).all()  # the frame counter lives on the device and advances in every replay
    depth = env.sensing.camera.depth.numpy()
    # Random torques drive many cameras to within the 7 cm minimum range of the bench; most worlds still see.
    assert (depth > 0).any(axis=(1, 2)).mean() > 0.5 and depth.max() <= 3.0
    force = np.linalg.norm(env.sensing.force_torque.window.numpy()[:, -1, :3], axis=1)
    assert np.median(force) > 5.0  # about the gripper's weight, 9.1 N


CORE_OPTIONS = {
    "critics": 2,
    "critic_bins": 51,
    "return_steps": 3,
    "target_noise": 0.2,
    "target_every_step": True,
    "perception_max_grad_norm": 10.0,
    "symlog_inputs": True,
    "flat_readout": True,
    "privileged_alignment": True,
}
"""The learner-core options of issue 31 at once (``docs/learner.md``), the critic reading the fingers' turn too."""


@pytest.mark.parametrize(
    "core",
    [
        {},
        CORE_OPTIONS,
        {"demo_share": 0.25, "demo_bc_weight": 1.0},
        {"demo_share": 0.25, "demo_bc_weight": 1.0, "demo_bc_filter": False},
    ],
    ids=["ddpg", "core_options", "demonstrations", "demonstrations_unfiltered"],
)
def test_learner_updates_replay_as_one_cuda_graph_and_match_the_eager_steps(core):
    """Two learners from the same seed on the same stored transitions, one eager, one captured: after the warm-up
    calls (eager) and the capture, the graph's replays move the parameters as the eager steps do — with DDPG's core,
    with every option of issue 31's (n-step windows, two categorical heads, target noise from the learner's
    generator, targets every step, two clips) and with a quarter of each batch from the demonstrations (here the
    same transitions stored there too) and their behaviour cloning in the actor's steps, Q-filtered or not."""
    vec = ArmVecEnv(ArmEnv(EnvConfig(task="grasp", seed=3), 16, device="cuda:0"))
    algorithm = AlgorithmConfig(batch_size=64, updates_per_iteration=4, warmup_steps=1, buffer_capacity=2048, **core)
    learners = []
    for graph in (False, True):
        config = TrainConfig(algorithm=dataclasses.replace(algorithm, cuda_graph=graph), steps_per_iteration=4)
        torch.manual_seed(0)
        learners.append(DpgRunner(vec, to_rsl_rl(config), log_dir=None, device="cuda:0").alg)
    eager, captured = learners
    assert captured.use_cuda_graph and not eager.use_cuda_graph
    obs = vec.get_observations()
    demos = "demo_share" in core
    for learner in learners if demos else ():
        learner.begin_demonstrations(8)
    with torch.inference_mode():
        for _ in range(8):  # the same transitions in both buffers (and both learners' demonstrations)
            actions = eager.act(obs)
            stored = eager.transition.observations.clone()
            obs, rewards, dones, extras = vec.step(actions)
            for learner in learners:
                learner.transition.observations, learner.transition.actions = stored.clone(), actions
                learner.process_env_step(obs, rewards, dones, extras)
                if demos:
                    learner.transition.observations, learner.transition.actions = stored.clone(), actions
                    learner.store_demonstration(obs, rewards, dones, extras, torch.ones_like(dones, dtype=torch.bool))
    before = [p.clone() for p in captured.policy.parameters()]
    for iteration in range(6):  # 3 warm-up calls, the capture (and its first replay), 2 more replays
        for learner in learners:  # the same replay samples: each learner draws them from its own generator
            learner.generator.manual_seed(100 + iteration)
        losses_eager, _ = eager.update()
        losses_graph, _ = captured.update()
        assert losses_graph.keys() == losses_eager.keys()
        for key in losses_eager:
            assert np.isfinite(losses_graph[key]), key
            assert losses_graph[key] == pytest.approx(losses_eager[key], rel=0.05, abs=1e-3), (iteration, key)
    assert len(captured._update_graphs) == 1 and captured.num_updates == eager.num_updates == 24
    assert any(not torch.equal(a, b) for a, b in zip(before, captured.policy.parameters(), strict=True))
    for a, b in zip(eager.policy.parameters(), captured.policy.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0.05, atol=1e-3)


def test_a_population_replays_its_runs_graphs_on_streams_as_one_after_another(tmp_path):
    """Two runs of a population, each update a captured graph: with each run's graph replayed on a CUDA stream of its
    own (the default) the runs train as with their graphs replayed one after another."""
    from arm_warp.rl.config import VARIANTS
    from arm_warp.rl.population import Population, PopulationRun

    algorithm = AlgorithmConfig(
        batch_size=64, updates_per_iteration=4, warmup_steps=1, buffer_capacity=2048, cuda_graph=True
    )
    configs = [
        TrainConfig(variant=VARIANTS[v], algorithm=algorithm, steps_per_iteration=4, save_interval=100, seed=s)
        for v, s in (("dpg_ddpg", 1), ("no_im", 2))
    ]
    results = {}
    for concurrent in (True, False):
        runs = [PopulationRun(config=c, log_dir=str(tmp_path / f"{concurrent}_{c.seed}")) for c in configs]
        population = Population(
            runs, EnvConfig(task="grasp"), num_envs=8, device="cuda:0", concurrent_updates=concurrent
        )
        # the warm-up is one step, so every iteration updates: 3 eager calls, the capture (and its first replay), 3 more
        summaries = population.learn(7)
        assert all(len(r.alg._update_graphs) == 1 and r.alg.num_updates == 28 for r in population.runners)
        assert [s["complete"] for s in summaries] == [True, True]
        results[concurrent] = [[p.detach().clone() for p in r.alg.policy.parameters()] for r in population.runners]
    for streams, serial in zip(results[True], results[False], strict=True):
        for a, b in zip(streams, serial, strict=True):
            torch.testing.assert_close(a, b, rtol=0.05, atol=1e-3)
    assert any(not torch.equal(a, b) for a, b in zip(results[True][0][:4], results[True][1][:4], strict=True))
