"""The command lines: a USD export a person can open, camera frames, the benchmark in CPU mode, and one clear line
for every bad argument."""

import json
import os
import subprocess
import sys

import pytest
from conftest import ROOT, load_script
from pxr import Usd, UsdGeom


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, check=False)


def test_export_usd_writes_named_animated_arms(tmp_path):
    out = tmp_path / "stage.usda"
    result = _run("scripts/export_usd.py", "--task", "grasp", "--num-envs", "4", "--steps", "50", "--out", str(out))
    assert result.returncode == 0, result.stderr
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() >= 50
    for w in range(4):
        wrist = stage.GetPrimAtPath(f"/World/world_{w}/ur5e/wrist_3_link")
        assert wrist.IsValid(), f"world {w} has no wrist_3_link"
        translate = UsdGeom.Xformable(wrist).GetOrderedXformOps()[0]
        samples = translate.GetTimeSamples()
        assert len(samples) >= 50
        assert translate.Get(samples[0]) != translate.Get(samples[-1])  # it moved
        # The render meshes of the committed robot stage are there.
        assert any(p.IsA(UsdGeom.Mesh) for p in Usd.PrimRange(wrist))
    assert stage.GetPrimAtPath("/World/world_0/ur5e/robotiq_base/wrist_camera").IsA(UsdGeom.Camera)


def test_camera_frames_writes_a_png_of_four_worlds_and_a_caption(tmp_path):
    from PIL import Image

    out = tmp_path / "frames.png"
    result = _run(
        "scripts/camera_frames.py", "--num-envs", "4", "--steps", "2", "--spread", "--learning-view", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    image = Image.open(out)
    assert image.size == (2 * 80, 4 * 60)  # colour and depth side by side, a row per world
    caption = (tmp_path / "frames.md").read_text()
    assert caption.count("\n| ") == 5 and "metal" in caption and "glass" in caption


def test_bench_cpu_mode_times_every_stage(tmp_path):
    out = tmp_path / "bench.json"
    result = _run(
        "scripts/bench.py",
        "--num-envs",
        "2",
        "--steps",
        "2",
        "--repeats",
        "1",
        "--full-frame-max",
        "2",
        "--train-iterations",
        "2",
        "--population",
        "2",
        "--batch-size",  # a small learner: (d) and (e) time it; the default one's CNN steps take seconds here
        "16",
        "--updates-per-iteration",
        "2",
        "--device",
        "cpu",
        "--json",
        str(out),
        "--markdown",
        str(tmp_path / "bench.md"),
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(out.read_text())
    (r,) = report["results"]
    assert r["num_envs"] == 2 and r["a_physics_ms"] > 0 and r["b_step_ms"] > 0 and r["b_full_frame_step_ms"] > 0
    assert r["full_frame_worlds"] == 2
    assert {"camera", "lidar", "force_torque", "vision_statistics", "reset_refresh"} <= set(r["ms_per_update"])
    assert all(v > 0 for v in r["ms_per_update"].values())
    # (c) policy inference through ArmVecEnv and (d) the training loop, with updates in every timed iteration.
    learner = [
        "c_policy_step_ms",
        "c_env_steps_per_s",
        "d_iteration_ms",
        "d_collect_ms_per_iteration",
        "d_update_ms_per_iteration",
        "d_log_ms_per_iteration",
        "d_train_env_steps_per_s",
        "d_updates_per_s",
    ]
    assert all(r[k] > 0 for k in learner), {k: r[k] for k in learner}
    # The torch side is (c) − (b), a difference of two timings: at 2 worlds it may be negative within their noise.
    assert r["c_torch_ms"] == pytest.approx(r["c_policy_step_ms"] - r["b_step_ms"], abs=2e-3)
    assert r["c_torch_memory_gb"] is None and r["d_torch_memory_gb"] is None  # GPU figures
    assert r["d_buffer_capacity"] == 2 * 8 * (report["warmup_iterations"] + 2) and report["warmup_iterations"] >= 2
    assert r["d_collect_ms_per_iteration"] + r["d_update_ms_per_iteration"] <= r["d_iteration_ms"] + 1e-2
    assert report["device"] == "cpu" and report["git_commit"]
    # (e) two runs (the grid's first cells) of 2 worlds each, trained at once.
    (p,) = r["population"]
    assert p["runs"] == 2 and p["cells"] == ["dpg_ddpg_seed42", "no_dpg_seed42"]
    assert p["e_buffer_capacity_per_run"] == r["d_buffer_capacity"]
    # Both rates are rounded to 0.1 (on the CPU at 2 worlds a run makes about 1 env step/s): twice the rounded per-run
    # rate lies within 0.1 of the rounded sum.
    assert p["e_env_steps_per_s"] == pytest.approx(2 * p["e_env_steps_per_s_per_run"], rel=1e-3, abs=0.1 + 1e-9)
    assert p["e_iteration_ms"] > 0 and p["e_build_s"] > 0 and p["e_warmup_s"] > 0
    text = (tmp_path / "bench.md").read_text()
    assert "| 2 |" in text and "| 2 × 2 |" in text


BAD_ARGUMENTS = [
    ("scripts/export_usd.py", ["--task", "juggle", "--out", "x.usda"], "invalid choice: 'juggle'"),
    ("scripts/export_usd.py", ["--num-envs", "0", "--out", "x.usda"], "must be at least 1"),
    ("scripts/export_usd.py", ["--out", "/no/such/folder/x.usda"], "does not exist"),
    ("scripts/simulate.py", ["--num-envs", "0"], "must be at least 1"),
    ("scripts/train_population.py", ["--seed 1"], "each RUN needs its --log-dir"),
    (
        "scripts/train_population.py",
        ["--log-dir a", "--log-dir b --episode-length-s 3"],
        "must agree; run 2 has episode_length_s 3.0 against run 1's",
    ),
    (
        "scripts/train_population.py",
        ["--log-dir a --reward.arm shaped", "--log-dir b --reward.arm paper --control-dt 0.04"],
        "run 2 has control_dt 0.04 against run 1's 0.02",
    ),
    ("scripts/train_population.py", ["--log-dir a --demo-episodes 1", "--log-dir b"], "one demo_episodes"),
    (
        "scripts/train.py",
        ["--task", "place", "--demo-episodes", "1", "--episode-length-s", "5"],
        "the scripted place takes 7 s and would be cut before it lets go in episodes of 5 s",
    ),
    ("scripts/simulate.py", ["--device", "cuda:7"], "not available here"),
    ("scripts/simulate.py", ["--task", "juggle"], "invalid choice: 'juggle'"),
    ("scripts/camera_frames.py", ["--out", "frames.jpg"], "must name a .png file"),
    ("scripts/camera_frames.py", ["--steps", "-1", "--out", "x.png"], "must be 0 or more"),
    ("scripts/bench.py", ["--num-envs", "0"], "must be at least 1"),
    ("scripts/bench.py", ["--train-iterations", "0"], "must be at least 1"),
    ("scripts/bench.py", ["--full-frame-max", "-1"], "must be 0 or more"),
    ("scripts/bench.py", ["--json", "/no/such/folder/b.json"], "does not exist"),
    ("scripts/bench.py", ["--gpus", "1"], "must be at least 2"),
    ("scripts/bench.py", ["--gpus", "2", "--num-envs", "2", "4"], "takes one --num-envs"),
    ("scripts/evaluate.py", ["--checkpoint", "/no/such/model.pt"], "there is no checkpoint file"),
    ("scripts/evaluate.py", ["--checkpoint", "x.pt", "--levels", "1.5"], "lies in [0, 1]"),
    ("scripts/ablation.py", ["--merge-only", "--out", "tests"], "there are no run files"),
    ("scripts/ablation.py", ["--variants", "full"], "invalid choice: 'full'"),
    ("scripts/ablation.py", ["--demo-episodes", "1"], "pass it with --tasks grasp alone"),
    ("scripts/ablation.py", ["--tasks", "grasp", "--demo-bc-weight", "1"], "pass --demo-episodes too"),
    ("scripts/ablation.py", ["--control-dt", "0.05"], "a whole, even number, got 25"),
    ("scripts/ablation.py", ["--exploration-std", "0.1", "--exploration-std-min", "0.2"], "exploration_std_min <="),
    ("scripts/analysis/clone_ceiling.py", ["--inputs", "proprio,clock"], "joins proprio, gripper, closure"),
    ("scripts/analysis/clone_ceiling.py", ["--rounds", "1"], "the last recorded round is held out"),
    ("scripts/scripted_grasp.py", ["--noise-std", "0"], "must be above 0"),
    ("scripts/scripted_grasp.py", ["--control-dt", "0.05"], "a whole, even number, got 25"),
    ("scripts/analysis/reward_ledger.py", ["--checkpoint", "/no/such/model.pt"], "there is no checkpoint file"),
    ("scripts/analysis/force_confidence.py", ["--control-dt", "0.05"], "a whole, even number, got 25"),
    ("scripts/analysis/force_confidence.py", ["--out", "/no/such/folder/f.json"], "does not exist"),
    ("scripts/analysis/best_checkpoint.py", ["/no/such/run"], "holds no summary.json"),
    ("scripts/analysis/reward_ledger.py", ["--checkpoint", "x.pt", "--out", "/no/such/l.json"], "does not exist"),
]


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip() and "CUDA driver" not in line]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.mark.parametrize(("script", "args", "needle"), BAD_ARGUMENTS)
def test_bad_argument_gives_one_line_and_nonzero_exit(script, args, needle, capsys, monkeypatch):
    """Each script's ``main`` in this process (the interpreter's start-up and imports cost seconds a case): the
    exit status and what it printed on stderr."""
    monkeypatch.chdir(ROOT)
    main = load_script(script).main
    try:
        code = main(args)
    except SystemExit as stop:
        code = stop.code
    assert code not in (0, None)
    assert needle in _one_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    ("script", "args", "needle"),
    [
        ("scripts/export_usd.py", ["--task", "juggle", "--out", "x.usda"], "invalid choice: 'juggle'"),
        ("scripts/evaluate.py", ["--checkpoint", "/no/such/model.pt"], "there is no checkpoint file"),
    ],
)
def test_a_script_run_by_the_interpreter_stops_with_one_line(script, args, needle):
    """The same through ``python script``: an argparse error and one of the script's own checks."""
    result = _run(script, *args)
    assert result.returncode != 0
    assert needle in _one_line(result.stderr)


def test_git_commit_is_the_checkout_unless_arm_warp_commit_names_the_code(monkeypatch):
    from arm_warp import cli

    monkeypatch.delenv("ARM_WARP_COMMIT", raising=False)
    head = cli.git_commit().removesuffix("+dirty")
    assert len(head) == 40 and int(head, 16) >= 0
    # A copy of the tree on the GPU machine carried a stale repository: the variable must win over its HEAD.
    monkeypatch.setenv("ARM_WARP_COMMIT", "3f2699b")
    assert cli.git_commit() == "3f2699b"


def test_device_script_runs_stages_in_the_background_and_hands_their_files_over(tmp_path):
    """`run.sh bg STAGES` returns at once and leaves its stages running in a session of their own; `bgwait` waits for
    them, copies their files into its own OUT and returns their exit status (3 while they still run)."""
    runs, out = tmp_path / "runs", tmp_path / "out"
    out.mkdir()
    path = f"{os.path.dirname(sys.executable)}:/usr/bin:/bin"  # (the stage's python3 is this one)
    env = {"PATH": path, "HOME": os.environ["HOME"], "OUT": str(out), "ARM_WARP_COMMIT": "x", "RUNS": str(runs)}

    def run_sh(*args):
        cmd = ["bash", "tools/device/run.sh", *args]
        return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False, timeout=120)

    assert run_sh("bgwait", "0").returncode == 1  # nothing started yet
    started = run_sh("bg", "check")  # the CUDA tests: skipped on a CPU machine, their printout a file of OUT
    assert started.returncode == 0 and "started" in started.stdout, started.stdout + started.stderr
    assert run_sh("bg", "check").returncode == 1  # one set of bg stages at a time
    assert not (out / "test_cuda.txt").exists()
    waited = run_sh("bgwait", "100")
    assert waited.returncode == 0 and "ended with exit 0" in waited.stdout, waited.stdout
    assert "skipped" in (out / "test_cuda.txt").read_text()
    started = run_sh("bg", "nosuchstage")
    assert started.returncode == 0, started.stdout + started.stderr
    waited = run_sh("bgwait", "30")
    assert waited.returncode == 2 and "unknown stage 'nosuchstage'" in waited.stdout
