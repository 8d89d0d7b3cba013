"""The evaluation's metrics against hand-computed answers, and the ablation script end to end on a tiny grid."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from scipy import stats

from arm_warp.rl import evaluation, study


def test_rmse_in_millimetres():
    assert evaluation.rmse_mm(np.array([0.003, 0.004])) == pytest.approx(math.sqrt((9 + 16) / 2))
    assert evaluation.rmse_mm(np.array([])) is None


def test_sr_hard_counts_the_episodes_drawn_above_half_occlusion_and_reports_the_realised_beside():
    success = np.array([1, 0, 1, 0], bool)
    drawn, realised = np.array([0.6, 0.7, 0.2, 0.55]), np.array([0.3, 0.7, 0.6, 0.1])
    rates = evaluation.success_rates(success, drawn, realised)
    assert rates["sr"] == 0.5 and rates["episodes"] == 4
    assert rates["sr_hard"] == pytest.approx(1 / 3) and rates["episodes_hard"] == 3  # drawn 0.6, 0.7, 0.55
    assert rates["realised_occlusion_hard"] == pytest.approx((0.3 + 0.7 + 0.1) / 3)
    assert rates["sr_hard_realised"] == 0.5 and rates["episodes_hard_realised"] == 2  # realised 0.7, 0.6
    # Exactly 50 % is not "above 50 %"; no hard episode gives no SR-hard rather than a made-up 0.
    assert evaluation.success_rates(np.array([True]), np.array([0.5]), np.array([0.9]))["sr_hard"] is None


def test_close_turn_counts_only_the_episodes_that_closed_near_a_narrow_sided_target():
    # Five episodes: two made no such close (-1); the others closed 10°, 30° and 50° off the narrow side.
    m = evaluation.close_turns(np.array([-1.0, 10.0, 50.0, -1.0, 30.0]))
    assert m == {"close_turn_deg": 30.0, "close_turn_median_deg": 30.0, "closes_counted": 3, "close_share": 0.6}
    none = evaluation.close_turns(np.array([-1.0, -1.0]))
    assert none["close_turn_deg"] is None and none["closes_counted"] == 0 and none["close_share"] == 0.0


def test_error_bins_by_occlusion():
    errors = np.array([0.001, 0.002, 0.010, 0.020, 0.030])
    occlusion = np.array([0.0, 0.19, 0.2, 0.65, 1.0])
    degrees = np.array([1.0, 3.0, 10.0, 20.0, 30.0])
    bins = {b["bin"]: b for b in evaluation.error_by_occlusion(errors, occlusion, degrees)}
    assert bins["0-20%"]["count"] == 2 and bins["0-20%"]["rmse_mm"] == pytest.approx(math.sqrt(2.5))
    assert bins["0-20%"]["orientation_deg"] == pytest.approx(2.0) and bins["40-60%"]["orientation_deg"] is None
    assert bins["20-40%"]["rmse_mm"] == pytest.approx(10.0) and bins["40-60%"]["rmse_mm"] is None
    assert bins["60-80%"]["rmse_mm"] == pytest.approx(20.0) and bins["80-100%"]["count"] == 1


def test_decay_coefficient_on_a_synthetic_sweep():
    levels = [0.0, 0.25, 0.5, 0.75, 1.0]
    exact = evaluation.decay_coefficient(levels, [0.9 - 0.4 * x for x in levels])
    assert exact["k"] == pytest.approx(0.4) and exact["se"] == pytest.approx(0.0, abs=1e-12)
    # Worked by hand: slope -0.275 / 0.625 = -0.44; residuals 0, .01, .02, -.07, .04; se = sqrt(.007 / 3 / .625).
    noisy = evaluation.decay_coefficient(levels, [0.9, 0.8, 0.7, 0.5, 0.5])
    assert noisy["k"] == pytest.approx(0.44) and noisy["se"] == pytest.approx(math.sqrt(0.007 / 3 / 0.625))
    reference = stats.linregress(levels, [0.9, 0.8, 0.7, 0.5, 0.5])
    assert noisy["k"] == pytest.approx(-reference.slope) and noisy["se"] == pytest.approx(reference.stderr)
    with pytest.raises(ValueError, match="two distinct"):
        evaluation.decay_coefficient([0.5, 0.5], [0.1, 0.2])


def test_welch_t_test_matches_scipy():
    a, b = [0.62, 0.70, 0.66], [0.50, 0.58, 0.49, 0.55]
    ours = evaluation.welch_t_test(a, b)
    reference = stats.ttest_ind(a, b, equal_var=False)
    assert ours["t"] == pytest.approx(reference.statistic) and ours["p"] == pytest.approx(reference.pvalue)
    assert ours["df"] == pytest.approx(reference.df)
    assert evaluation.welch_t_test([0.0, 0.0], [0.0, 0.0])["p"] is None


def test_convergence_curve_is_the_success_share_of_each_span():
    run = {"train": {"curve": [{"env_steps": 10 * (i + 1), "episodes": 4 * (i + 1), "successes": i} for i in range(4)]}}
    steps, rate = study.curve(run, points=2)
    np.testing.assert_array_equal(steps, [20, 40])
    np.testing.assert_allclose(rate, [1 / 8, 2 / 8])  # cumulative counts: 1 success of 8 episodes, then 2 of 8


def _run_file(variant: str, seed: int, sr: float, sr_hard: float) -> dict:
    """A synthetic result file of one grid cell, with what the merge reads."""
    bins = [{"bin": b, "count": 1, "rmse_mm": 10.0} for b in ("0-20%", "20-40%", "40-60%", "60-80%", "80-100%")]
    table3 = {
        "sr": sr,
        "sr_hard": sr_hard,
        "episodes": 10,
        "episodes_hard": 4,
        "pose_rmse_mm": 10.0,
        "pose_rmse_by_occlusion": bins,
    }
    curve = [{"env_steps": 100 * (i + 1), "episodes": 5 * (i + 1), "successes": i} for i in range(5)]
    return {
        "task": "grasp",
        "variant": variant,
        "seed": seed,
        "device_name": "cpu",
        "git_commit": "x",
        "budget": {"iterations": 5},
        "commands": ["python a", "python b"],
        "train": {"curve": curve},
        "metrics": {"table3": table3, "decay": None},
    }


def test_contributions_are_full_minus_variant_with_welch_p_and_the_chain_beside_them(tmp_path):
    cells = {
        "dpg_ddpg": ([0.8, 0.6], [0.5, 0.3]),
        "no_im": ([0.5, 0.3], [0.2, 0.2]),
        "no_dpg": ([0.7, 0.7], [0.4, 0.4]),
    }
    for variant, (sr, hard) in cells.items():
        for seed, (a, b) in zip((42, 123), zip(sr, hard, strict=True), strict=True):
            (tmp_path / f"grasp_{variant}_seed{seed}.json").write_text(json.dumps(_run_file(variant, seed, a, b)))
    rows = study.merge(str(tmp_path))["contributions"]
    module = {r["step"]: r for r in rows if r["kind"] == "module"}
    assert set(module) == {"dpg_ddpg - no_dpg", "dpg_ddpg - no_im"}
    im = module["dpg_ddpg - no_im"]
    assert im["delta_sr"] == pytest.approx(0.7 - 0.4) and im["delta_sr_hard"] == pytest.approx(0.4 - 0.2)
    assert im["p_sr"] == pytest.approx(stats.ttest_ind([0.8, 0.6], [0.5, 0.3], equal_var=False).pvalue)
    assert im["lacks"] == "intrinsic motivation"
    chain = {r["step"]: r for r in rows if r["kind"] == "chain"}
    assert set(chain) == {"no_dpg -> dpg_ddpg"}  # no_attn is missing, so no_im -> no_attn -> no_dpg is not there
    assert chain["no_dpg -> dpg_ddpg"]["delta_sr"] == pytest.approx(0.7 - 0.7)
    summary = (tmp_path / "summary.md").read_text()
    assert (
        "SR(DPG-DDPG) − SR(variant)" in summary
        and "| grasp, shaped reward | no_im | intrinsic motivation | 0.300 |" in summary
    )


def test_the_sr_table_beside_the_last_checkpoint_s_gives_the_selected_one_s(tmp_path):
    """Each run's selected checkpoint's SR (``selected``; None where that is the last), mean ± std over the seeds by
    hand; a variant with a file from before the selection gets none rather than a mean over fewer seeds."""
    for seed, sr, chosen in ((1, 0.1, 0.5), (2, 0.3, None)):
        run = _run_file("dpg_ddpg", seed, sr, 0.0)
        run["selected"] = None if chosen is None else {"iteration": 40, "table3": {"sr": chosen}}
        (tmp_path / f"grasp_dpg_ddpg_seed{seed}.json").write_text(json.dumps(run))
    (tmp_path / "grasp_no_im_seed1.json").write_text(json.dumps(_run_file("no_im", 1, 0.2, 0.0)))
    rows = {r["variant"]: r for r in study.merge(str(tmp_path))["sr"]}
    full = rows["dpg_ddpg"]
    assert full["sr_mean"] == pytest.approx(0.2) and full["sr_selected_mean"] == pytest.approx((0.5 + 0.3) / 2)
    assert full["sr_selected_std"] == pytest.approx(np.std([0.5, 0.3], ddof=1))
    assert rows["no_im"]["sr_selected_mean"] is None
    assert "| grasp, shaped reward | dpg_ddpg | 2 | 0.200 ± 0.141 |" in (tmp_path / "summary.md").read_text()


def test_the_selected_checkpoint_is_the_saved_one_ending_the_most_successful_window(tmp_path):
    """Saved at 9, 19 and 29 (the last): the ten iterations to 19 held 6 successes of 20 episodes, those to 9 and to
    29 fewer, so 19; with no success in any window, the last checkpoint the summary names."""
    for i in (9, 19, 29):
        (tmp_path / f"model_{i}.pt").write_bytes(b"")
    wins = [0] * 10 + [1 if i < 6 else 0 for i in range(10)] + [1 if i < 2 else 0 for i in range(10)]
    curve = [{"iteration": i, "episodes": 2 * (i + 1), "successes": sum(wins[: i + 1])} for i in range(30)]
    summary = {"curve": curve, "checkpoint": str(tmp_path / "model_29.pt"), "last_iteration": 29}
    choice = study.selected_checkpoint(str(tmp_path), summary, 10)
    assert choice == {"checkpoint": str(tmp_path / "model_19.pt"), "iteration": 19, "train_sr": 0.3, "window": 10}
    idle = {**summary, "curve": [{**p, "successes": 0} for p in curve]}
    assert study.selected_checkpoint(str(tmp_path), idle, 10)["checkpoint"] == summary["checkpoint"]


def test_a_finished_cell_is_evaluated_at_its_last_and_its_selected_checkpoint(tmp_path, monkeypatch):
    """One evaluate.py call takes both checkpoints, each with its own file, and the result file keeps the second's
    metrics as ``selected`` (the evaluation stubbed: each --out gets the index of its checkpoint as its SR)."""
    budget = study.Budget(iterations=30, num_envs=2, episodes=2, sweep_episodes=0, buffer_capacity=200)
    cell = study._cell("grasp", "dpg_ddpg", 1, budget, device="cpu", runs_dir=str(tmp_path / "runs"))
    os.makedirs(cell.log_dir)
    for i in (9, 19, 29):
        open(os.path.join(cell.log_dir, f"model_{i}.pt"), "wb").close()
    wins = [0] * 10 + [1] * 6 + [0] * 14
    curve = [{"iteration": i, "episodes": 2 * (i + 1), "successes": sum(wins[: i + 1])} for i in range(30)]
    summary = {"complete": True, "curve": curve, "checkpoint": os.path.join(cell.log_dir, "model_29.pt"),
               "last_iteration": 29, "train_wall_s": 1.0, "total_env_steps": 480, "total_gradient_updates": 60,
               "env_steps_per_s": 1.0, "segments": 1}  # fmt: skip
    with open(os.path.join(cell.log_dir, "summary.json"), "w") as f:
        json.dump(summary, f)
    calls = []

    def evaluate(out_dir, name, stage, argv, environment):
        calls.append(argv)
        outs, checkpoints = (
            argv[argv.index("--out") + 1 : argv.index("--checkpoint")],
            argv[argv.index("--checkpoint") + 1 :],
        )
        for i, (out, _) in enumerate(zip(outs, checkpoints, strict=True)):
            with open(out, "w") as f:
                json.dump({"device_name": "cpu", "table3": {"sr": float(i)}, "sweep": [], "decay": None}, f)
        return 0.5

    monkeypatch.setattr(study, "_call", evaluate)
    os.makedirs(tmp_path / "out")  # as run_one and run_population make it
    result = study._finish(cell, budget, device="cpu", out_dir=str(tmp_path / "out"), environment={})
    assert len(calls) == 1 and calls[0][-2:] == [summary["checkpoint"], os.path.join(cell.log_dir, "model_19.pt")]
    assert result["metrics"]["table3"]["sr"] == 0.0
    assert result["selected"]["iteration"] == 19 and result["selected"]["table3"]["sr"] == 1.0
    assert result["selected"]["train_sr"] == pytest.approx(6 / 20)


def test_a_grid_budget_s_recipe_reaches_every_run_s_configs(tmp_path):
    """The learner recipe of a Budget becomes its cells' train.py options, and those the configs each run trains with
    (0 for the least exploration std is a setting, not train.py's default 0.05)."""
    import argparse

    from arm_warp.rl.options import add_run_options, run_configs

    budget = study.Budget(
        iterations=2, num_envs=2, episodes=2, sweep_episodes=0, buffer_capacity=200, demo_episodes=1,
        demo_bc_weight=1.0, control_dt=0.04, exploration_std=0.05, exploration_std_min=0.0,
    )  # fmt: skip
    cell = study._cell("grasp", "no_im", 7, budget, device="cpu", runs_dir=str(tmp_path))
    parser = argparse.ArgumentParser()
    add_run_options(parser)
    args = parser.parse_args(cell.options)
    env_config, config = run_configs(args)
    assert env_config.control_dt == 0.04 and env_config.reward.arm == "paper" and config.seed == 7
    algorithm = config.algorithm
    assert (algorithm.demo_episodes, algorithm.demo_bc_weight, algorithm.buffer_capacity) == (1, 1.0, 200)
    assert (algorithm.exploration_std, algorithm.exploration_std_min) == (0.05, 0.0)
    # Left unset, the runs get train.py's own defaults.
    plain = study._cell("grasp", "no_im", 7, study.Budget(**{**budget.__dict__, "exploration_std_min": None}),
                        device="cpu", runs_dir=str(tmp_path))  # fmt: skip
    assert run_configs(parser.parse_args(plain.options))[1].algorithm.exploration_std_min == 0.05


@pytest.mark.slow
def test_ablation_tiny_grid_writes_run_files_table_and_plot(tmp_path):
    """The grid's four runs trained in populations (``--population``): a first call past its time limit trains the
    first two (``--population-size 2``) for an iteration and leaves the other two unbegun; the next trains all four
    together, each from where it stands, then evaluates and merges."""
    out, runs = tmp_path / "results", tmp_path / "runs"
    command = [
        sys.executable,
        "scripts/ablation.py",
        "--tasks",
        "grasp",
        "--variants",
        "dpg_ddpg",
        "no_im",
        "--seeds",
        "1",
        "2",
        "--budget",
        "2",
        "--num-envs",
        "2",
        "--episodes",
        "2",
        "--sweep-episodes",
        "2",
        "--buffer-capacity",
        "200",
        "--batch-size",  # a small learner: the default one's gradient steps take seconds each on this CPU
        "16",
        "--updates-per-iteration",
        "2",
        "--episode-length-s",
        "0.2",
        "--device",
        "cpu",
        "--population",
        "--out",
        str(out),
        "--runs-dir",
        str(runs),
    ]
    # A first call past its time limit stops the first population's runs after their first iteration, with a
    # checkpoint, and begins no other ...
    first = [*command, "--population-size", "2", "--time-limit-s", "0.001"]
    first = subprocess.run(first, cwd=ROOT, capture_output=True, text=True, check=False)
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
    assert "0 runs finished, 4 stopped to resume" in first.stdout and not list(out.glob("*_seed*.json"))
    assert (runs / "grasp_no_im_seed1" / "model_0.pt").exists() and not (runs / "grasp_dpg_ddpg_seed2").exists()
    assert "grasp_no_im_seed2: not begun by --time-limit-s" in first.stdout
    # ... and the next resumes each with the iterations it still owes (the first two from their checkpoints).
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    for variant in ("dpg_ddpg", "no_im"):
        for seed in (1, 2):
            run = json.loads((out / f"grasp_{variant}_seed{seed}.json").read_text())
            assert run["device_name"] and run["git_commit"] and run["budget"]["iterations"] == 2
            assert run["train"]["segments"] == 3 - seed and [p["iteration"] for p in run["train"]["curve"]] == [0, 1]
            assert run["metrics"]["table3"]["episodes"] == 2 and run["train"]["env_steps"] == 2 * 2 * 8
            assert run["train"]["curve"][-1]["env_steps"] == 2 * 2 * 8
            assert run["commands"][0].startswith("python scripts/train.py --task grasp")
            # The second call's population of the four runs (each as it would train alone): one process for those
            # that stood at iteration 1, one for those at 0.
            assert len(run["population"]["runs"]) == 4 and len(run["population"]["commands"]) == 2
            assert run["population"]["commands"][0].startswith("python scripts/train_population.py --num-envs 2")
            assert run["reward_arm"] == "paper" and "--reward.arm paper" in run["commands"][0]
            assert run["selected"] is None  # no training success: the last checkpoint is the selected one
            assert len(run["metrics"]["sweep"]) == 5 and "k" in run["metrics"]["decay"]
            table3 = run["metrics"]["table3"]
            assert 0.0 <= table3["drawn_occlusion_mean"] <= 0.7 and table3["realised_occlusion_mean"] is not None
            assert [b["bin"] for b in table3["pose_rmse_by_occlusion"]][:4] == ["0-20%", "20-40%", "40-60%", "60-80%"]
            assert "orientation_deg" in table3["pose_rmse_by_occlusion"][0] and "out_of_view_share" in table3
    rows = (out / "sr.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("task,variant,seeds,sr_mean")
    assert (out / "t_tests.csv").exists() and (out / "rmse_by_occlusion.csv").exists()
    assert "realised_occlusion_mean" in rows[0] and "orientation_deg_mean" in rows[0]
    contribution = (out / "contributions.csv").read_text().splitlines()
    assert len(contribution) >= 2 and "no_im" in contribution[1], contribution
    summary = (out / "summary.md").read_text()
    assert "| grasp, paper reward | dpg_ddpg | 2 |" in summary and "convergence_grasp_paper.png" in summary
    assert (out / "convergence_grasp_paper.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # A second call finds every file and only merges.
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert again.returncode == 0 and "0 runs to make" in again.stdout
