"""The distributed path on the CPU: two ranks over gloo, launched by torchrun, stay identical and only rank 0 writes."""

import json
import os
import socket
import subprocess
import sys

import pytest
from conftest import ROOT


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_gloo_ranks_hold_identical_parameters_after_every_update_and_only_rank_0_writes(tmp_path):
    log_dir, checks = tmp_path / "run", tmp_path / "checks"
    checks.mkdir()
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node=2",
        f"--master_port={_free_port()}",
        "tests/distributed_worker.py",
        str(log_dir),
        str(checks),
    ]
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, env=environment, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for rank in (0, 1):
        mine = (checks / f"rank{rank}.txt").read_text().splitlines()
        assert [line.split()[1] for line in mine] == ["0", "1", "2"], mine
        assert all(line.endswith("identical") for line in mine), mine
        assert mine[-1].split()[3] == "6"  # both ranks ran every update (warm-up of one step, 2 updates a step)
    files = sorted(os.listdir(log_dir))
    assert {"model_0.pt", "model_1.pt", "model_2.pt"} <= set(files)
    assert len([f for f in files if f.startswith("events.out.tfevents")]) == 1, files  # rank 0's logger alone


@pytest.mark.slow
def test_bench_scaling_times_training_with_one_and_two_ranks(tmp_path):
    """``bench.py --gpus 2`` on the CPU: train.py under torchrun with 1 and 2 gloo ranks, throughput over the timed
    iterations and the efficiency computed from them."""
    out = tmp_path / "scaling.json"
    command = [
        sys.executable,
        "scripts/bench.py",
        "--gpus",
        "2",
        "--num-envs",
        "2",
        "--warmup-iterations",
        "2",
        "--train-iterations",
        "1",
        "--batch-size",  # a small learner: the default one's gradient steps take seconds each on this CPU
        "16",
        "--updates-per-iteration",
        "2",
        "--device",
        "cpu",
        "--json",
        str(out),
        "--markdown",
        str(tmp_path / "scaling.md"),
    ]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    scaling = json.loads(out.read_text())["scaling"]
    one, two = scaling["runs"]
    assert (one["processes"], one["world_size"], two["processes"], two["world_size"]) == (1, 1, 2, 2)
    for run in (one, two):
        # 2 worlds × 8 steps an iteration on every rank and 2 updates, over the one timed iteration (the two of
        # warm-up cover the learner's 10 uniform steps and its first updates).
        assert (run["timed_env_steps"], run["timed_updates"]) == (run["processes"] * 2 * 8, 2)
        assert run["env_steps_per_s"] == pytest.approx(run["timed_env_steps"] / run["timed_s"], abs=0.051)
        assert run["updates_per_s"] == pytest.approx(run["timed_updates"] / run["timed_s"], abs=0.0051)
    assert scaling["scaling_efficiency"] == pytest.approx(
        two["env_steps_per_s"] / (2 * one["env_steps_per_s"]), abs=1e-3
    )
    assert "| 2 | 1 |" in (tmp_path / "scaling.md").read_text()


@pytest.mark.slow
def test_a_failed_scaling_run_shows_the_ranks_own_last_words(tmp_path):
    """A rank that stops is reported by its own sentence, not only by torchrun's summary of its exit code."""
    from arm_warp.rl.benchmark import _scaling_run

    with pytest.raises(RuntimeError) as error:
        _scaling_run("grasp", 2, 2, 1, 1, "cpu", 1, str(tmp_path / "run"), ("--batch-size", "0"))
    message = str(error.value)
    # (the first rank to stop has torchrun end the other, which may not have said it yet)
    said = [f"[default{rank}]:train.py: batch_size must be at least 1, got 0" in message for rank in (0, 1)]
    assert any(said), message
    assert "exitcode" in message, message
