"""The analysis commands of ``scripts/analysis/``, each on a tiny input on the CPU: what they write, checked against
figures worked out by hand from the input, or against the result files under ``results/`` that they wrote before."""

import gzip
import json
import math
import os
import shutil

import numpy as np
import pytest
from conftest import ROOT, load_script

RESULTS = os.path.join(ROOT, "results")


def _script(name: str):
    """The module of ``scripts/analysis/NAME.py``, to call its ``main(argv)`` in this process."""
    return load_script(f"scripts/analysis/{name}.py")


# --- block_means, learnability: training logs and summaries -----------------------------------------------------------


def test_block_means_averages_each_label_over_blocks(tmp_path, capsys):
    block_means = _script("block_means")
    log = tmp_path / "run_log.txt.gz"
    iterations = [(0.1, 300.0, -0.01, "nan"), (0.2, 200.0, -0.02, 30.0), (0.6, 100.0, -0.03, "nan")]
    with gzip.open(log, "wt") as f:
        for i, (reach, rmse, actor, turn) in enumerate(iterations):
            f.write(f"#### Learning iteration {i}/3 ####\n")
            f.write(f"   reward/reach: {reach:.4f}\n   Pose rmse mm: {rmse}\n   Pose rmse in view mm: {i + 1}.5\n")
            f.write(f"   Mean actor loss: {actor:.1e}\n   Close turn deg: {turn}\n")
    out = tmp_path / "run_blocks.txt"
    labels = ["reward/reach", "Pose rmse", "Mean actor loss", "Close turn deg", "reward/lift"]
    assert block_means.main([str(log), "--block", "2", "--out", str(out), *labels]) == 0
    assert out.read_text().splitlines() == [
        "means over blocks of 2 iterations (the last block may be shorter)",
        "reward/reach (3): 0.150 0.600",
        "Pose rmse (3): 250.000 100.000",  # "Pose rmse in view mm" is another label
        "Mean actor loss (3): -0.015 -0.030",
        "Close turn deg (3): 30.000 nan",  # an iteration's NaN (nothing to average) counts in no block's mean
        "reward/lift (0): ",
    ]
    assert capsys.readouterr().out == out.read_text()
    with pytest.raises(SystemExit) as exit_info:
        block_means.main([str(log), "--block", "0"])
    assert exit_info.value.code == 2
    with pytest.raises(SystemExit) as exit_info:
        block_means.main([str(tmp_path / "missing.txt")])
    assert exit_info.value.code == 1
    # read as a population of two runs, the reports dealt to them in turn (a: iterations 0 and 2, b: 1); a label
    # ending in a colon takes no unit word ("Pose rmse:" is in none of the lines)
    assert block_means.main([str(log), "reward/reach", "Pose rmse:", "--runs", "a", "b"]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == [
        "reward/reach [a] (2): 0.350",
        "reward/reach [b] (1): 0.200",
        "Pose rmse: [a] (0): ",
        "Pose rmse: [b] (0): ",
    ]


def _summary(commit: str, seed: int) -> dict:
    """A train.py summary of 10 iterations: 2 episodes an iteration, successes from the sixth (1, 2, … 5 in all)."""
    curve = [
        {"iteration": i, "env_steps": 100 * (i + 1), "episodes": 2 * (i + 1), "successes": max(0, i - 4)}
        for i in range(10)
    ]
    return {
        "command": f"python scripts/train.py --task grasp --num-envs 2 --log-dir /tmp/run --seed {seed}",
        "git_commit": commit,
        "device_name": "CPU",
        "date": "2026-01-01",
        "task": "grasp",
        "num_envs": 2,
        "train_wall_s": 50.0,
        "total_env_steps": 1000,
        "curve": curve,
    }


def test_learnability_tables_and_plots_runs(tmp_path):
    from PIL import Image

    learnability = _script("learnability")
    (tmp_path / "a_summary.json").write_text(json.dumps(_summary("abcdef1234", 1)))
    (tmp_path / "b_summary.json").write_text(json.dumps(_summary("1234567890", 2)))
    with gzip.open(tmp_path / "a_log.txt.gz", "wt") as f:  # a's log: the plot's second panel
        f.write("".join(f"reward/reach: {0.01 * i:.4f}\n" for i in range(10)))
    prefix = str(tmp_path / "out" / "learnability")
    runs = [f"a={tmp_path / 'a_summary.json'}", f"b={tmp_path / 'b_summary.json'}"]
    assert learnability.main([*runs, "--out", prefix, "--shared"]) == 0
    lines = (tmp_path / "out" / "learnability.md").read_text().splitlines()
    # The last fifth: from iteration 7 (16 episodes, 3 successes) to 9 (20, 5): 2 of 4. First success at iteration 5.
    assert "| a | `--seed 1` | 10 | 1,000 | 50 | 20 | 20 | 5 | 0.5000 (4) | 600 | `abcdef1`, CPU, 2026-01-01 |" in lines
    assert lines[-1] == "Together: 40 env steps/s (the sum of the runs' rates)."
    assert Image.open(prefix + ".png").size == (2 * 768, 480)  # two panels of 6.4 x 4 inches at 120 dpi
    with pytest.raises(SystemExit) as exit_info:
        learnability.main(["no-equals-sign", "--out", prefix])
    assert exit_info.value.code == 2
    # The committed table of the privileged-actor run, again from its summary.
    run = os.path.join(RESULTS, "gpu", "h200_oracle_fixed")
    shutil.copy(os.path.join(run, "oracle_summary.json"), tmp_path / "oracle_summary.json")
    assert learnability.main([f"oracle={tmp_path / 'oracle_summary.json'}", "--out", str(tmp_path / "oracle")]) == 0
    with open(os.path.join(run, "learnability.md"), encoding="utf-8") as f:
        assert (tmp_path / "oracle.md").read_text() == f.read()
    assert Image.open(tmp_path / "oracle.png").size == (768, 480)  # no log beside the summary: one panel


# --- count_update_ops, profile_update, profile_camera: the learner's update and the camera ----------------------------


def test_sweep_table_reads_the_sweeps_files_and_times_sr_0_5_by_hand(tmp_path, capsys):
    """Two runs: 'base' whose 256-episode training SR reaches 0.5 at the iteration trained by 30 s (200 successes of
    the 300 episodes since the latest iteration that leaves ≥ 256), and 'twin', never; 'late' did not finish."""
    from arm_warp.rl.study import seconds_to_success_rate

    sweep_table = _script("sweep_table")
    folder = tmp_path / "sweep"
    runs = {"base": "", "twin": "--critics 2 --reward.arm shaped", "late": "--return-steps 3"}
    folder.mkdir()
    (folder / "sweep.json").write_text(
        json.dumps({"git_commit": "abcdef123", "seconds": 60, "num_envs": 4, "runs": runs, "command": "run.sh sweep"})
    )
    points = {
        "base": [(100, 10, 10.0), (200, 50, 20.0), (400, 210, 30.0), (600, 400, 40.0), (800, 600, 50.0)],
        "twin": [(100, 10, 10.0), (200, 20, 20.0), (400, 40, 30.0), (600, 60, 40.0), (800, 80, 50.0)],
    }
    for name, curve in points.items():
        (folder / name).mkdir()
        curve = [
            {"iteration": i, "env_steps": 32 * (i + 1), "episodes": e, "successes": k, "wall_s": w}
            for i, (e, k, w) in enumerate(curve)
        ]
        summary = {"curve": curve, "last_iteration": 4, "total_gradient_updates": 80, "train_wall_s": 50.0}
        summary["resumed_from_iteration"] = 2 if name == "twin" else 0
        if name == "twin":
            summary["demonstrations"] = {"episodes": 1, "transitions": 800, "successes": 3, "wall_s": 36.2}
            summary["demonstrations"] |= {"return": 2.5, "return_terms": {"task": 0.75, "perception": 1.75, "lift": 0}}
        (folder / name / "summary.json").write_text(json.dumps({**summary, "device_name": "NVIDIA H100"}))
        evaluation = {"table3": {"sr": 0.25, "sr_hard": 0.125, "pose_rmse_mm": 41.0, "out_of_view_share": 0.5}}
        if name == "base":
            evaluation["table3"] |= {"close_turn_deg": 12.4, "close_share": 0.375}
        (folder / name / "evaluation.json").write_text(json.dumps(evaluation))
    assert seconds_to_success_rate(json.loads((folder / "base" / "summary.json").read_text())["curve"], 0.5) == 30.0
    out = tmp_path / "out"
    assert sweep_table.main([str(folder), "--out", str(out)]) == 0
    rows = {r["run"]: r for r in json.loads((out / "sweep.json").read_text())["rows"]}
    assert rows["base"]["train_s_to_sr_0_5"] == 30.0 and rows["twin"]["train_s_to_sr_0_5"] is None
    # The last fifth of five iterations is the last one: 200 successes of 200 episodes for 'base', 20 of 200.
    assert rows["base"]["train_sr_last_fifth"] == 1.0 and rows["twin"]["train_sr_last_fifth"] == 0.1
    assert rows["late"]["trained"] is False and rows["base"]["sr"] == 0.25
    assert (rows["base"]["reward_arm"], rows["twin"]["reward_arm"]) == ("paper", "shaped")
    assert rows["base"]["task"] == "grasp" and "Learner sweep on grasp, " in (out / "sweep.md").read_text()
    table = (out / "sweep.md").read_text()
    assert "| base | `(the grid's learner)` | 5 | 0.00 M | 80 | 1.00 | 30 | 0.25 | 0.12 | 41 | 0.50 |" in table
    assert "H100" in table and (out / "README.md").is_file()
    assert (
        "- twin: 1 scripted episode(s) a world, 800 transitions, 3 successful episodes, a return of 2.50 an episode "
        "(task 0.75, perception 1.75), 36 s" in table
    )
    assert "- base:" not in table
    assert "Resumed (`--resume`): twin from iteration 2 (50 s of training in all)." in table
    assert "in brackets): base 12° (0.38)." in table  # (twin's evaluation predates the close turn: not listed)
    with pytest.raises(SystemExit) as stop:
        sweep_table.main([str(tmp_path / "nothing"), "--out", str(out)])
    assert stop.value.code != 0


def test_the_best_saved_checkpoint_is_the_most_successful_training_window_by_hand(tmp_path, capsys):
    """Cumulative episodes 10 20 … 60 and successes 0 1 5 9 10 11 over iterations 0–5, a window of 2: iteration 0's
    window holds 0 of 10 (no success: never chosen), 2's 5 of 20, 4's 5 of 20 (a tie: the earlier wins), 5's 2 of 20."""
    from arm_warp.rl.study import best_saved_iteration

    curve = [
        {"iteration": i, "env_steps": 8 * (i + 1), "episodes": 10 * (i + 1), "successes": k, "wall_s": float(i)}
        for i, k in enumerate([0, 1, 5, 9, 10, 11])
    ]
    assert best_saved_iteration(curve, [0, 2, 4, 5], 2) == (2, 0.25)
    assert best_saved_iteration(curve, [5, 4], 2) == (4, 0.25)
    assert best_saved_iteration(curve, [0], 2) is None and best_saved_iteration(curve, [7], 2) is None
    # The script over a run's folder, and the sweep's table with the column it feeds.
    run = tmp_path / "sweep" / "base"
    run.mkdir(parents=True)
    summary = {"curve": curve, "last_iteration": 5, "checkpoint": str(run / "model_5.pt")}
    summary |= {"total_gradient_updates": 12, "train_wall_s": 5.0, "device_name": "NVIDIA H200"}
    (run / "summary.json").write_text(json.dumps(summary))
    for i in (2, 4, 5):
        (run / f"model_{i}.pt").write_bytes(b"")
    best_checkpoint = _script("best_checkpoint")
    assert best_checkpoint.main([str(run), "--window", "2", "--json", str(run / "best.json")]) == 0
    assert capsys.readouterr().out.split() == [str(run / "model_2.pt"), "2", "0.25"]
    window = {"train_sr": 0.1, "window": 2}  # (iteration 5's: 2 successes of 20 episodes)
    sweep = {"git_commit": "abcdef123", "seconds": 5, "num_envs": 4, "runs": {"base": ""}, "command": "run.sh sweep"}
    (tmp_path / "sweep" / "sweep.json").write_text(json.dumps(sweep))
    for name, sr in (("evaluation.json", 0.125), ("evaluation_best.json", 0.5)):
        (run / name).write_text(json.dumps({"table3": {"sr": sr, "sr_hard": sr / 2}}))
    assert _script("sweep_table").main([str(tmp_path / "sweep"), "--out", str(tmp_path / "out")]) == 0
    table = (tmp_path / "out" / "sweep.md").read_text()
    assert "| 0.12 | 0.06 | — | — | 2 (2 before), 0.25 → 0.50 / 0.25 |" in table
    # The best checkpoint's target policy evaluated too: its SR beside the online one's.
    (run / "evaluation_best_target.json").write_text(json.dumps({"table3": {"sr": 0.75, "sr_hard": 0.5}}))
    assert _script("sweep_table").main([str(tmp_path / "sweep"), "--out", str(tmp_path / "out")]) == 0
    assert "2 (2 before), 0.25 → 0.50 / 0.25, target policy 0.75 |" in (tmp_path / "out" / "sweep.md").read_text()
    (run / "evaluation_best_target.json").unlink()
    # A best checkpoint that is the last one: the sweep evaluates it once, and the column shows that evaluation.
    (run / "best.json").write_text(json.dumps({"checkpoint": str(run / "model_5.pt"), "iteration": 5} | window))
    (run / "evaluation_best.json").unlink()
    assert _script("sweep_table").main([str(tmp_path / "sweep"), "--out", str(tmp_path / "out")]) == 0
    assert "| 0.12 | 0.06 | — | — | 5 (2 before), 0.10 → 0.12 / 0.06 |" in (tmp_path / "out" / "sweep.md").read_text()
    # The saved checkpoints before the last, evaluated too: their SR and the last's, (0.5 + 0.25 + 0.125) / 3.
    for i, sr in ((4, 0.25), (2, 0.5)):
        (run / f"evaluation_at_{i}.json").write_text(json.dumps({"table3": {"sr": sr}}))
    assert _script("sweep_table").main([str(tmp_path / "sweep"), "--out", str(tmp_path / "out")]) == 0
    table = (tmp_path / "out" / "sweep.md").read_text()
    assert "| — | — | 0.292 (0.125–0.500), 3 from 2 to 5 | 5 (2 before), 0.10 → 0.12 / 0.06 |" in table
    assert "late SR: mean (min–max), checkpoints |" in table and table.count("|---") == 13
    # And their target policies: (0.75 + 0.5 + 0.25) / 3 by hand, beside the last's 0.25.
    for name, sr in (("evaluation_target.json", 0.25), ("evaluation_at_4_target.json", 0.5)):
        (run / name).write_text(json.dumps({"table3": {"sr": sr}}))
    (run / "evaluation_at_2_target.json").write_text(json.dumps({"table3": {"sr": 0.75}}))
    assert _script("sweep_table").main([str(tmp_path / "sweep"), "--out", str(tmp_path / "out")]) == 0
    table = (tmp_path / "out" / "sweep.md").read_text()
    assert "| 0.292 (0.125–0.500), 3 from 2 to 5 | 0.25 | 0.500 (0.250–0.750), 3 from 2 to 5 | 5 (2 before)" in table
    assert table.count("|---") == 15
    with pytest.raises(SystemExit) as stop:
        best_checkpoint.main([str(tmp_path)])
    assert stop.value.code != 0


def test_reward_ledger_sums_a_return_and_splits_it_by_success_by_hand():
    """Three worlds' episodes (two terms, eq. 5's term beside them): the returns, their means with the standard error
    of the mean, and the successful and failed episodes' discounted returns, worked out by hand."""
    summarize = _script("reward_ledger").summarize
    episode = {
        "terms": np.array([[1.0, 2.0], [0.0, 3.0], [0.0, 4.0]]),
        "discounted": np.array([[0.5, 1.0], [0.0, 1.5], [0.0, 2.5]]),
        "modality": np.array([1.0, 1.0, 2.0]),
        "modality_discounted": np.array([0.5, 0.5, 0.5]),
        "success": np.array([True, False, False]),
        "first_success": np.array([40, 0, 0]),
        "pay_before": np.array([0.1, 0.2, 0.3]),
        "pay_after": np.array([0.4, np.nan, np.nan]),
        "in_view": np.array([1.0, 0.5, 0.0]),
        # distance, eq. 3, eq. 5, three confidences, three accuracies: two steps at 0.12 m and one at 0.6 m
        "steps": np.array([[0.12, 0.1, 0.0, *[1.0] * 6], [0.14, 0.3, 0.2, *[0.5] * 6], [0.6, 0.05, 0.01, *[0.0] * 6]]),
    }
    s = summarize(episode, ("task", "perception"))
    bins = {tuple(row["range_m"]): row for row in s["by_distance"]}
    assert bins[(0.1, 0.15)]["steps"] == 2 and bins[(0.1, 0.15)]["eq3"] == 0.2 and bins[(0.1, 0.15)]["eq5"] == 0.1
    assert bins[(0.1, 0.15)]["c_vision"] == 0.75 and bins[(0.5, 10.0)]["r_lidar"] == 0.0
    assert bins[(0.0, 0.1)]["steps"] == 0 and bins[(0.0, 0.1)]["eq3"] is None
    assert s["episodes"] == 3 and s["successes"] == 1
    assert s["return"] == [4.6667, 0.6667]  # 4, 4, 6: mean 14/3, std √(4/3), / √3
    assert s["return_discounted"][0] == pytest.approx((2.0 + 2.0 + 3.0) / 3, abs=1e-4)
    assert s["return_discounted_successful"] == [2.0, None] and s["return_discounted_failed"] == [2.5, 0.5]
    assert s["terms"]["task"][0] == pytest.approx(1 / 3, abs=1e-4)
    assert s["terms"]["eq5"][0] == pytest.approx(4 / 3, abs=1e-4)
    assert s["first_success_step"] == [40.0, None] and s["perception_pay_after_success"] == [0.4, None]
    assert s["perception_pay_before_success"][0] == pytest.approx(0.2) and s["target_in_view"][0] == 0.5


def test_failure_anatomy_tables_phases_draws_and_the_script_by_hand():
    """Four worlds' episodes of a policy and the script on the same draws: the phases counted, the success by object
    and by Table 3's occlusion ranges, the worlds only the script won with where the policy stopped, by hand; and a
    quarter turn about z that takes x to y."""
    import torch

    anatomy = _script("failure_anatomy")
    drawn = {"object": np.array(["cube", "cube", "cone", "cone"]), "occlusion": np.array([0.05, 0.2, 0.6, 0.65])}
    drawn["narrow_side"] = np.array(["square footprint"] * 2 + ["any yaw holds"] * 2)  # the rows by it come first
    policy = {
        "draws": drawn,
        "success": np.array([True, False, False, False]),
        "phase": np.array(["success", "near, never shut", "lifted, dropped", "never near"]),
        "first_success": np.array([50, 0, 0, 0]),
        "offset_at_shut_mm": np.array([4.0, np.nan, 20.0, np.nan]),
        "turn_at_shut_deg": np.array([10.0, np.nan, 40.0, np.nan]),
        "width_at_shut_mm": np.array([60.0, np.nan, 90.0, np.nan]),
    }
    script = {
        "draws": drawn,
        "success": np.array([True, True, True, False]),
        "phase": np.array(["success", "success", "success", "shut, not lifted"]),
        "first_success": np.array([70, 90, 80, 0]),
        "offset_at_shut_mm": np.array([1.0, 3.0, 2.0, 6.0]),
        "turn_at_shut_deg": np.array([0.0, 0.5, 0.0, 1.0]),
        "width_at_shut_mm": np.array([50.0, 50.0, 80.0, 82.0]),
    }
    t = anatomy.tabulate({"target": policy, "scripted": script})
    assert t["phases"]["target"]["near, never shut"] == 1 and t["phases"]["scripted"]["success"] == 3
    assert t["first_success_step"] == {"target": 50.0, "scripted": 80.0}
    # the centring's medians over the episodes that shut near the object (never shut: NaN, left out)
    at_shut = t["at_shut"]
    assert at_shut["offset_at_shut_mm"]["target"] == {"all": 12.0, "cone": 20.0, "cube": 4.0} | {
        "any yaw holds": 20.0,
        "square footprint": 4.0,
    }
    assert list(at_shut["offset_at_shut_mm"]["target"]) == ["all", "any yaw holds", "square footprint", "cone", "cube"]
    assert at_shut["offset_at_shut_mm"]["scripted"]["cone"] == 4.0
    assert at_shut["turn_at_shut_deg"]["target"]["square footprint"] == 10.0
    # wider than the fingers hold: over HOLD_WIDTH (81 mm), of the closes that happened
    assert at_shut["too wide"]["target"]["all"] == [1, 2] and at_shut["too wide"]["target"]["cone"] == [1, 1]
    assert at_shut["too wide"]["scripted"]["any yaw holds"] == [1, 2] and at_shut["too wide"]["scripted"]["cube"] == [
        0,
        2,
    ]
    assert t["by_draw"]["narrow_side"]["square footprint"] == {"target": [1, 2, 0.5], "scripted": [2, 2, 1.0]}
    assert t["by_draw"]["object"]["cube"] == {"target": [1, 2, 0.5], "scripted": [2, 2, 1.0]}
    assert t["by_draw"]["occlusion"]["0.5–0.7"]["scripted"] == [1, 2, 0.5]
    assert t["by_draw"]["occlusion"]["0.3–0.5"]["target"] == [0, 0, None]
    row = t["against_script"]["target"]
    assert (row["both"], row["policy only"], row["script only"], row["neither"]) == (1, 0, 2, 1)
    assert row["objects where only the script succeeds"] == {"cube": 1, "cone": 1}
    assert row["phases where only the script succeeds"]["lifted, dropped"] == 1
    assert row["phases where only the script succeeds"]["never near"] == 0
    out = {"behaviours": ["target", "scripted"], "tables": t, "checkpoint": "c.pt", "variant": "dpg_ddpg"}
    out |= {"reward_arm": "shaped", "worlds": 4, "episode_steps": 125, "seed": 1, "git_commit": "abc1234"}
    text = anatomy.markdown(out | {"device": "cpu", "wall_s": 1.0})
    assert "| target | 1 | 1 | 1 | 0 | 1 | 0 | 50.0 |" in text and "| cube | 4.0 | 2.0 |" in text
    assert "| cone | 1/1 | 1/2 |" in text
    assert "| occlusion | 0.5–0.7 | 0/2 (0.00) | 1/2 (0.50) |" in text
    half = math.sqrt(0.5)
    turned = anatomy.rotate(torch.tensor([[0.0, 0.0, half, half]]), torch.tensor([[1.0, 0.0, 0.0]]))
    torch.testing.assert_close(turned, torch.tensor([[0.0, 1.0, 0.0]]))


def test_failure_anatomy_grasp_yaw_of_a_cube_across_a_turned_closing_axis_by_hand():
    """An 80 mm cube turned 10° about z, fingers closing along a TCP x axis at 40°: 30° off the nearest face normal,
    the width across them 80 (cos 30° + sin 30°) = 109.3 mm; a TCP turned to 100° closes across a face, 80 mm."""
    anatomy = _script("failure_anatomy")
    corners = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.04, 0.04) for z in (0.0, 0.08)])

    def about_z(deg):
        return [0.0, 0.0, math.sin(math.radians(deg) / 2), math.cos(math.radians(deg) / 2)]

    pose = np.array([[0.5, 0.1, 0.0, *about_z(10.0)]] * 2)
    tcp = np.array([about_z(40.0), about_z(100.0)])
    out = anatomy.grasp_yaw(np.stack([corners, corners]), pose, tcp)
    # to the nearest direction within 1 mm of the narrowest width (WIDTH_TOLERANCE): 0.5° of the face normal
    np.testing.assert_allclose(out["turn_deg"], [29.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(out["width_m"], [0.08 * (math.cos(math.pi / 6) + 0.5), 0.08], atol=1e-3)
    np.testing.assert_allclose(out["narrowest_m"], [0.08, 0.08], atol=1e-6)


def test_count_update_ops_counts_more_ops_with_the_actor(tmp_path):
    out = tmp_path / "ops.txt"
    argv = ["--num-envs", "1", "--batch-size", "4", "--iterations", "1", "--steps-per-iteration", "2"]
    assert _script("count_update_ops").main([*argv, "--warmup-updates", "1", "--out", str(out)]) == 0
    header, *lines = out.read_text().splitlines()
    assert header.startswith("# python ") and "git commit" in header
    counts = {}
    for line in lines[::2]:
        what, n = line.removeprefix("top-level ops in one update (").split("): ")
        counts[what] = int(n)
    assert set(counts) == {"critic and actor", "critic only"}
    assert counts["critic and actor"] > counts["critic only"] > 100
    assert all(line.startswith("most frequent: ") and "aten::" in line for line in lines[1::2])


def test_profile_update_times_the_step_at_each_batch(tmp_path):
    out = tmp_path / "profile.json"
    argv = ["--num-envs", "1", "--batch-sizes", "4", "8", "--updates", "2", "--fill-iterations", "1", "--device", "cpu"]
    assert _script("profile_update").main([*argv, "--buffer-capacity", "64", "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    assert run["git_commit"] and run["device"] == "cpu" and [r["batch_size"] for r in run["rows"]] == [4, 8]
    for row in run["rows"]:  # on a CPU: the eager step and its op count; the graph and the kernels need CUDA
        assert row["eager_ms"] > 0 and row["top_level_ops"] > 100
        assert not {"graph_ms", "kernel_ms", "kernels"} & set(row)


def test_profile_camera_times_every_stage(tmp_path):
    profile_camera = _script("profile_camera")
    out = tmp_path / "profile.txt"
    assert profile_camera.main(["--configs", "1:16x12", "--reps", "1", "--device", "cpu", "--out", str(out)]) == 0
    header, line = out.read_text().splitlines()
    assert header.startswith("# python ")
    prefix, timings = line.split(": ", 1)
    assert prefix == "N=1 16x12 (0.0 M rays)"
    stages = dict(t.removesuffix(" ms").rsplit(" ", 1) for t in timings.split(", "))
    orders = [f"{kind}_{order}" for order in ("pixel", "view", "tiled") for kind in ("tracer", "depth_only")]
    assert list(stages) == ["refit", *orders, "camera_update", "vision_stats"]
    assert all(float(t) > 0 for t in stages.values())
    with pytest.raises(SystemExit) as exit_info:
        profile_camera.main(["--configs", "16x12", "--device", "cpu"])
    assert exit_info.value.code == 2


# --- probe, probe_baseline: the perception probe ----------------------------------------------------------------------


def _fake_frames(path) -> dict:
    """16 depth views of a flat bench 0.5 m away, an 8x8-pixel box top 5 cm above it at a new place in each; labels
    at the top's centre, red on a grey bench in the colour view. Worlds 0–7, two frames each; the last frame out of
    view; every fourth occluded."""
    from arm_warp.sensors.camera import FOV_DEG

    tx, ty = (math.tan(math.radians(f / 2)) for f in FOV_DEG)
    n, height, width = 16, 60, 80
    depth = np.full((n, height, width), 0.5, np.float16)
    rgb = np.full((n, 3, height, width), 128, np.uint8)
    target = np.zeros((n, 7), np.float32)
    target[:, 6] = 1.0
    centroid = np.zeros((n, 2))
    mask = np.zeros((n, height, width), bool)
    for i in range(n):
        c0, r0 = 10 + 4 * i, 15 + 2 * (i % 5)
        depth[i, r0 : r0 + 8, c0 : c0 + 8] = 0.45
        mask[i, r0 : r0 + 8, c0 : c0 + 8] = True
        rgb[i, :, r0 : r0 + 8, c0 : c0 + 8] = np.array([200, 30, 30], np.uint8)[:, None, None]
        d = float(depth[i, r0, c0])
        c, r = c0 + 3.5, r0 + 3.5
        centroid[i] = c, r
        target[i, :3] = [(2 * (c + 0.5) / width - 1) * tx * d, (1 - 2 * (r + 0.5) / height) * ty * d, -d]
    frames = {
        "depth": depth,
        "rgb": rgb,
        "target": target,
        "occlusion": np.where(np.arange(n) % 4 == 0, 0.7, 0.0).astype(np.float32),
        "target_px": np.full(n, 64),
        "centroid": centroid,
        "mask": np.packbits(mask, axis=-1),
        "proj": centroid.copy(),  # the label at the box top's centre projects onto its pixels' centroid
        "world": np.repeat(np.arange(8), 2),
        "episode": np.zeros(n, np.int32),
        "episode_step": np.tile([2, 4], 8).astype(np.int32),
        "inview": np.arange(n) < n - 1,
        "symmetry": np.zeros(n, np.int32),  # scene.SYMMETRY_NONE: every box top at the identity orientation
        "turn": np.full(n, math.radians(10.0), np.float32),  # the fingers 10° off the narrow side of every other box
        "fold": np.where(np.arange(n) % 2 == 1, 4, 0).astype(np.int32),
    }
    np.savez(path, **frames)
    return frames


def _mean_rmse_mm(frames: dict, holdout: int) -> float:
    """RMSE [mm] on the held-out frames in view of predicting the mean of the training worlds' frames in view."""
    target, world, inview = frames["target"][:, :3].astype(np.float64), frames["world"], frames["inview"]
    error = target[(world >= holdout) & inview].mean(0) - target[(world < holdout) & inview]
    return 1000 * math.sqrt((error**2).sum(1).mean())


def test_probe_fixed_orientation_is_the_rotation_the_frames_share_under_their_symmetry():
    """Targets turned 30° about z, without symmetry: the best fixed rotation is that turn. Cubes turned 0° and 90°
    about z are the same cube: one rotation fits both, with no error."""
    import torch

    from arm_warp.rl.perception import orientation_error_deg
    from arm_warp.sim.scene import SYMMETRY_CUBE, SYMMETRY_NONE

    probe = _script("probe")

    def about_z(deg):
        return [0.0, 0.0, math.sin(math.radians(deg) / 2), math.cos(math.radians(deg) / 2)]

    q = torch.tensor([about_z(30.0)] * 8)
    fixed = probe.fixed_orientation(q, torch.full((8,), SYMMETRY_NONE))
    error = orientation_error_deg(fixed.expand(8, 3, 3), q, torch.full((8,), SYMMETRY_NONE))
    assert float(error.max()) < 1.0
    q = torch.tensor([about_z(0.0), about_z(90.0)] * 4)
    fixed = probe.fixed_orientation(q, torch.full((8,), SYMMETRY_CUBE))
    assert float(orientation_error_deg(fixed.expand(8, 3, 3), q, torch.full((8,), SYMMETRY_CUBE)).max()) < 1.0


def test_probe_turn_to_the_narrow_side_and_its_error_under_the_fold_by_hand():
    """The turn about z from the fingers' closing axis (the TCP's x) to an object's narrow direction, its error as an
    estimate of fold × turn, and the best fixed estimate, worked by hand."""
    probe = _script("probe")

    def about_z(deg):
        return [0.0, 0.0, math.sin(math.radians(deg) / 2), math.cos(math.radians(deg) / 2)]

    identity = about_z(0.0)
    # A box turned 30° with its narrow side along its x; one at 170° with it at 20° (190°: −170°); the TCP turned 90°.
    objects = np.array([about_z(30.0), about_z(170.0), identity])
    narrow = np.radians([0.0, 20.0, 0.0])
    tcp = np.array([identity, identity, about_z(90.0)])
    assert np.degrees(probe.closing_turn(objects, narrow, tcp)) == pytest.approx([30.0, -170.0, -90.0], abs=1e-4)
    # fold 4, 10° off, estimated as no turn: 10°; 50° off is 40° off the next side; fold 2, 100° off: 80°.
    turn, fold = np.radians([10.0, 50.0, 100.0, 25.0]), np.array([4, 4, 2, 2])
    estimate = np.array([0.0, 0.0, 0.0, 2 * math.radians(25.0)])
    assert probe.yaw_error_deg(estimate, turn, fold) == pytest.approx([10.0, 40.0, 80.0, 0.0], abs=1e-9)
    # Turns of 10° and 20° at fold 2 (20° and 40° folded): their circular mean, 30°; fold 4 alone at 10°: 40°.
    fixed = probe.fixed_yaw(np.radians([10.0, 20.0, 10.0]), np.array([2, 2, 4]))
    assert {k: math.degrees(v) for k, v in fixed.items()} == pytest.approx({2: 30.0, 4: 40.0})


def test_probe_collect_keeps_every_camera_frame(tmp_path):
    out = tmp_path / "frames.npz"
    assert _script("probe").main(["collect", "--worlds", "2", "--steps", "4", "--out", str(out)]) == 0
    with np.load(out) as f:
        frames = {k: f[k] for k in f.files}
    # The camera runs at 30 Hz, the control at 50 Hz: frames after control steps 2 and 4 of both worlds.
    assert frames["world"].tolist() == [0, 1, 0, 1]
    assert frames["episode_step"].tolist() == [2, 2, 4, 4]
    assert frames["depth"].shape == (4, 60, 80) and frames["depth"].dtype == np.float16
    assert frames["target"].shape == (4, 7) and frames["proj"].shape == (4, 2)
    assert frames["symmetry"].shape == (4,) and frames["symmetry"].dtype == np.int32
    assert frames["fold"].shape == (4,) and set(frames["fold"].tolist()) <= {0, 2, 4}
    assert (np.abs(frames["turn"]) <= math.pi).all()
    assert ((frames["depth"] == 0) | (frames["depth"] > 0.05)).all()
    u, v = frames["proj"].T
    inside = (u > -0.5) & (u < 79.5) & (v > -0.5) & (v < 59.5) & (frames["target"][:, 2] < 0)
    assert (frames["inview"] == inside).all()  # the in-view flag is the label projected into the image
    seen = frames["target_px"] > 0
    assert (frames["centroid"][seen] >= 0).all() and (frames["centroid"][seen] < [80, 60]).all()
    # The target's mask, bit-packed along its rows: its pixels are those counted, their centroid the one kept.
    mask = np.unpackbits(frames["mask"], axis=-1, count=80).astype(bool)
    assert mask.shape == (4, 60, 80) and (mask.sum((1, 2)) == frames["target_px"]).all()
    rows, cols = np.nonzero(mask[0])
    assert not seen[0] or np.allclose([cols.mean(), rows.mean()], frames["centroid"][0])
    assert "git_commit" in json.loads(str(frames["provenance"]))

    # The scripted grasp's views, turning the wrist or not: its approach starts above the object, so the target is in
    # view from the first frame.
    for policy in ("scripted", "home"):
        scripted = tmp_path / f"{policy}.npz"
        assert (
            _script("probe").main(
                ["collect", "--worlds", "2", "--steps", "4", "--policy", policy, "--out", str(scripted)]
            )
            == 0
        )
        with np.load(scripted) as f:
            assert f["world"].tolist() == [0, 1, 0, 1] and f["inview"].all() and (f["target_px"] > 0).all()


def test_probe_train_scores_held_out_worlds_and_tables_them(tmp_path, capsys):
    probe = _script("probe")
    frames = _fake_frames(tmp_path / "frames.npz")
    out = tmp_path / "probe_t.json"
    argv = ["train", "t", "--data", str(tmp_path / "frames.npz"), "--encoder", "hires_d", "--steps", "4"]
    assert probe.main([*argv, "--eval-every", "2", "--bs", "4", "--holdout-worlds", "6", "--out", str(out)]) == 0
    run = json.loads(out.read_text())
    assert {"command", "git_commit", "date", "device", "args", "encoder_params", "head_params", "log"} <= set(run)
    assert run["args"]["encoder"] == "hires_d" and run["args"]["train_subset"] == "all"
    assert [e["step"] for e in run["log"]] == [2, 4]
    res = run["log"][-1]["res"]
    # Worlds 0-5: 12 frames, all in view, 3 of them occluded (frames 0, 4, 8).
    assert [res[k]["n"] for k in ("all", "inview", "inview_occ<0.2", "inview_occ>=0.2")] == [12, 12, 9, 3]
    assert res["inview"]["mean_mm"] == pytest.approx(_mean_rmse_mm(frames, 6), rel=1e-5)
    assert all(math.isfinite(res[k]["rmse_mm"]) for k in res if res[k]["n"])
    # Every label lies 0.45 m from the camera, in the far bin.
    assert [res[k]["n"] for k in ("inview_dist<0.2", "inview_dist0.2-0.35", "inview_dist>=0.35")] == [0, 0, 12]
    capsys.readouterr()

    # An orientation head beside the pose: scored in degrees in view, against the best fixed rotation, which for
    # targets all at the identity is the identity (0°).
    turned = tmp_path / "probe_o.json"
    assert probe.main([*argv[:6], "--steps", "2", "--bs", "4", "--orientation", "1", "--out", str(turned)]) == 0
    res = json.loads(turned.read_text())["log"][-1]["res"]
    assert res["inview"]["orientation_fixed_deg"] == pytest.approx(0.0, abs=0.5)
    assert 0.0 <= res["inview"]["orientation_deg"] <= 180.0 and "orientation_deg" not in res["all"]
    capsys.readouterr()

    # A yaw head: scored over the held-out frames in view of targets with a narrow side (the odd frames of worlds
    # 0–5, frame 1 taken out of view), every one 10° off: the best fixed turn is 10° (no error), no turn 10° off.
    np.savez(tmp_path / "frames_y.npz", **{**frames, "inview": frames["inview"] & (np.arange(16) != 1)})
    yawed = tmp_path / "probe_y.json"
    y = ["train", "y", "--data", str(tmp_path / "frames_y.npz"), "--encoder", "hires_d", "--steps", "2", "--bs", "4"]
    assert probe.main([*y, "--yaw", "1", "--out", str(yawed)]) == 0
    res = json.loads(yawed.read_text())["log"][-1]["res"]
    assert res["inview"]["yaw_n"] == 5 and "yaw_deg" not in res["all"]
    assert res["inview"]["yaw_fixed_deg"] == pytest.approx(0.0, abs=1e-4)
    assert res["inview"]["yaw_zero_deg"] == pytest.approx(10.0, abs=1e-4)
    assert 0.0 <= res["inview"]["yaw_deg"] <= 45.0 and res["inview_fold4"]["yaw_n"] == 5
    assert res["inview_fold2"]["n"] == 0 and "yaw_deg" not in res["inview_fold2"]
    assert probe.main(["scores", "y", "--dir", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert "| no turn's [deg] |" in table and "| y | 2 | inview_fold4 | 5 |" in table and "| 5 | " in table
    capsys.readouterr()

    # Two files joined: the held-out worlds of each score, apart too; --train-sources 1 trains on the second alone.
    two = tmp_path / "probe_two.json"
    joined = ["train", "two", "--data", str(tmp_path / "frames.npz"), str(tmp_path / "frames.npz"), "--steps", "2"]
    assert probe.main([*joined, "--bs", "4", "--train-sources", "1", "--eval-every", "2", "--out", str(two)]) == 0
    res = json.loads(two.read_text())["log"][-1]["res"]
    assert [res[k]["n"] for k in ("all", "all@0", "all@1", "inview@0", "inview_occ<0.2@1")] == [24, 12, 12, 12, 9]
    assert res["inview@0"]["mean_mm"] == pytest.approx(_mean_rmse_mm(frames, 6), rel=1e-5)  # the same frames' mean
    assert res["inview@0"]["rmse_mm"] == pytest.approx(res["inview@1"]["rmse_mm"], rel=1e-5)
    capsys.readouterr()
    assert probe.main(["scores", "two", "--dir", str(tmp_path)]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert len(rows) == len(res) and rows[0].startswith("| two | 2 | all | 24 | ")
    assert probe.main(["encoders", "two", "--dir", str(tmp_path)]) == 0
    assert " | frames.npz + frames.npz* | all | " in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        probe.main([*joined, "--train-sources", "2", "--out", str(two)])
    assert exit_info.value.code == 1
    assert probe.main([*joined[:4], *joined[5:], "--bs", "4", "--train-sources", "0", "--out", str(two)]) == 0
    capsys.readouterr()

    assert probe.main(["table", "t", "--dir", str(tmp_path)]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert len(rows) == 2 and rows[0].startswith(f"| t | `{run['git_commit'][:7]}` | raw | xyz | 0 | 2 | ")
    assert probe.main(["encoders", "t", "--dir", str(tmp_path)]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    params = f"{run['encoder_params']} + {run['head_params']}"
    assert len(rows) == 2 and rows[1].startswith(f"| t | hires_d | {params} | 16.9 | ")  # 16.9 M multiply-adds

    # The committed tables, again from the committed runs.
    perception = os.path.join(RESULTS, "perception")
    with open(os.path.join(perception, "README.md"), encoding="utf-8") as f:
        readme = f.read().splitlines()
    assert probe.main(["table", "--dir", perception]) == 0
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 44 and all(line in readme for line in table)
    with open(os.path.join(perception, "probe_encoders.md"), encoding="utf-8") as f:
        encoders_md = f.read().splitlines()
    names = ["enc_base", "enc_temp", "enc_hires", "enc_hires_d", "enc_base_inviewtrain"]
    assert probe.main(["encoders", *names, "--dir", perception]) == 0
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 27 and all(line in encoders_md for line in table)

    # The geometric prior's and the random shift's tables, whole, from their runs.
    geo_runs = "base_inview_long geo_inview_long geo_aux_inview_long geo_heat_inview_long base_w128 geo_heat_w128"
    shift_runs = "base_inview_long base_shift4_inview_long base_w128 base_shift4_w128"
    rgb_runs = "base_inview_long base_rgb_inview_long"
    fine_runs = "base_inview_long geo_heat_inview_long geo_fine_heat_inview_long geo_fine_label_inview_long"
    long_runs = "base_w128 base_w128_long geo_heat_w128 geo_fine_label_w128_long"
    mask_runs = "base_now geo_fine_mask_now seg_mask_now"
    tables = {
        "probe_geo.md": geo_runs,
        "probe_shift.md": shift_runs,
        "probe_rgb.md": rgb_runs,
        "probe_fine.md": fine_runs,
        "probe_long.md": long_runs,
        "probe_mask.md": mask_runs,
    }
    for table_file, runs in tables.items():
        assert probe.main(["encoders", *[f"enc_{r}" for r in runs.split()], "--dir", perception]) == 0
        with open(os.path.join(perception, table_file), encoding="utf-8") as f:
            assert capsys.readouterr().out == f.read(), table_file

    with pytest.raises(SystemExit) as exit_info:
        probe.main(["train", "x", "--data", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x.json")])
    assert exit_info.value.code == 1

    # The geometric prior trains too, as a residual of the pose MLP; it is a position, not image coordinates.
    geo = ["train", "g", "--data", str(tmp_path / "frames.npz"), "--encoder", "geo", "--steps", "2", "--bs", "4"]
    g = ["--aux-centroid", "1", "--shift", "2", "--eval-every", "2", "--out", str(tmp_path / "probe_g.json")]
    assert probe.main([*geo, *g]) == 0
    scored = json.loads((tmp_path / "probe_g.json").read_text())["log"][-1]["res"]["inview"]
    assert all(math.isfinite(scored[k]) for k in ("rmse_mm", "median_mm", "prior_rmse_mm"))
    capsys.readouterr()
    assert probe.main(["encoders", "g", "--dir", str(tmp_path)]) == 0
    row = capsys.readouterr().out.splitlines()[2].split(" | ")
    assert len(row) == 16 and row[10:14] == ["frames.npz", "all", "1", "2"]  # a shift column: the run shifted
    assert row[15].rstrip(" |") == f"{scored['prior_rmse_mm']:.0f}"
    # The colour view joins the depth, shifted with it; the target map may be pulled to the label's projection.
    assert probe.main([*geo, *g, "--rgb", "--aux-at", "label", "--encoder", "geo_fine"]) == 0
    assert json.loads((tmp_path / "probe_g.json").read_text())["args"]["rgb"] is True
    capsys.readouterr()
    assert probe.main(["encoders", "g", "--dir", str(tmp_path)]) == 0
    row = capsys.readouterr().out.splitlines()[2].split(" | ")
    assert row[1] == "geo_fine (RGB-D)" and row[12] == "1 at the label"
    # The mask loss trains the target map on the camera's mask, shifted with the views.
    assert probe.main([*geo, *g, "--aux-mask", "1", "--encoder", "seg"]) == 0
    capsys.readouterr()
    assert probe.main(["encoders", "g", "--dir", str(tmp_path)]) == 0
    row = capsys.readouterr().out.splitlines()[2].split(" | ")
    assert row[1] == "seg" and row[12] == "1; mask 1"
    with np.load(tmp_path / "frames.npz") as f:
        np.savez(tmp_path / "depth_only.npz", **{k: f[k] for k in f.files if k not in ("rgb", "proj", "mask")})
    depth_only = ["--data", str(tmp_path / "depth_only.npz")]
    bad_runs = (["--target", "uvz"], ["--shift", "-1"], ["--encoder", "base", "--target", "uvz", "--shift", "1"])
    bad_masks = (["--aux-mask", "-1"], ["--aux-mask", "1", "--encoder", "base"], [*depth_only, "--aux-mask", "1"])
    bad_views = (["--rgb", "--norm", "median"], [*depth_only, "--rgb"], [*depth_only, "--aux-at", "label"])
    for bad in (*bad_runs, *bad_masks, *bad_views):
        with pytest.raises(SystemExit) as exit_info:
            probe.main([*geo, *bad, "--out", str(tmp_path / "x.json")])
        assert exit_info.value.code == 1


def test_a_shifted_view_moves_its_label_to_where_the_pinhole_now_projects_it():
    """One valid pixel, row 2 and column 3 of a 6 × 8 view, at 0.5 m; its label that pixel's centre through the
    pinhole. Cropped at column 1, row 3 of the view padded by 2, the pixel lands at row 1, column 4, and the label is
    that pixel's centre at the same depth: u from −0.125 to 0.125, v from 0.5 to 0.833."""
    import torch

    probe = _script("probe")
    tx, ty = probe.TAN_HALF_FOV
    depth = torch.zeros(1, 1, 6, 8)
    depth[0, 0, 2, 3] = 0.5

    def label(row, col):  # the centre of a pixel 0.5 m away, in the camera frame (x right, y up, looking along -z)
        u, v = 2 * (col + 0.5) / 8 - 1, 1 - 2 * (row + 0.5) / 6
        return torch.tensor([[u * tx * 0.5, v * ty * 0.5, -0.5]])

    views, xyz, moved = probe.shift_frames(depth, label(2, 3), torch.tensor([[1, 3]]), pad=2)
    assert views.shape == depth.shape and views[0, 0, 1, 4] == 0.5 and views.sum() == 0.5
    # A colour channel behind the depth moves with it.
    coloured, _, _ = probe.shift_frames(torch.cat([depth, 2 * depth], 1), label(2, 3), torch.tensor([[1, 3]]), pad=2)
    assert coloured.shape == (1, 2, 6, 8) and coloured[0, 1, 1, 4] == 1.0 and coloured[0, 1].sum() == 1.0
    torch.testing.assert_close(xyz, label(1, 4))
    torch.testing.assert_close(moved, torch.tensor([[2 / 8, -2 / 6]]))
    # Edges are replicated: a view of 0.5 m everywhere stays so under any crop.
    flat, _, _ = probe.shift_frames(torch.full((1, 1, 6, 8), 0.5), label(2, 3), torch.tensor([[0, 4]]), pad=2)
    assert (flat == 0.5).all()


@pytest.mark.parametrize("name", ["geo", "geo_fine", "seg"])
def test_geo_encoder_back_projects_the_keypoint_at_the_depth_under_it(name):
    """A bench 0.5 m away with a box top 5 cm above it on the 2x2 cells of rows 5-6, columns 8-9 of the 20x15 map
    (pixels 20-27, 32-39); the target map (geo's 20x15 cells, geo_fine's and seg's pixels) made to peak there, its
    logits +50 on the box and −50 elsewhere: the prior is the top's centre through the pinhole, δ behind it, under
    the softmax and under seg's mask alike. Worked by hand: (u, v) = (-0.1, -0.2), d = 0.45 m."""
    import torch
    from torch import nn

    from arm_warp.sensors.camera import FOV_DEG

    _script("probe")  # puts the analysis folder on the path
    from probe_encoders import ENCODERS

    encoder = ENCODERS[name](1, 60, 80, 16)
    depth = torch.full((1, 1, 60, 80), 0.5)
    depth[:, :, 20:28, 32:40] = 0.45
    cell = encoder.cell

    class Peak(nn.Module):
        def forward(self, x):
            logits = torch.full((x.shape[0], 1, 60 // cell, 80 // cell), -50.0)
            logits[:, :, 20 // cell : 28 // cell, 32 // cell : 40 // cell] = 50.0
            return logits

    if cell == 1:
        encoder.refine = Peak()
    else:
        encoder.target_logits = Peak()
    with torch.no_grad():
        encoder.log_beta.zero_()
        encoder.behind.fill_(0.06)
        feature, tokens = encoder(depth)
    tx, ty = (math.tan(math.radians(f / 2)) for f in FOV_DEG)
    expected = [-0.1 * tx * 0.45, 0.2 * ty * 0.45, -(0.45 + 0.06)]
    np.testing.assert_allclose(encoder.xyz[0].numpy(), expected, atol=1e-5)
    assert feature.shape == (1, 16) and tokens.shape == (1, 80, 16)
    # The heatmap loss is least about the map's own peak, and counts only the rows where the target is seen.
    seen = torch.tensor([True])
    near, far = (encoder.heatmap_loss(torch.tensor([c]), seen) for c in ([-0.1, -0.2], [0.5, 0.5]))
    assert near < far and encoder.heatmap_loss(torch.tensor([[0.5, 0.5]]), ~seen) == 0
    # The mask loss is nil against the box's own mask and 50 (the logits' size) against its complement, on the box's
    # cells and off them alike.
    box = torch.zeros(1, 1, 60, 80)
    box[:, :, 20:28, 32:40] = 1.0
    assert encoder.mask_loss(box) < 1e-6
    assert encoder.mask_loss(1 - box).item() == pytest.approx(50.0, rel=1e-4)


def test_probe_baseline_finds_a_box_on_a_flat_bench(tmp_path):
    frames = _fake_frames(tmp_path / "frames.npz")
    out = tmp_path / "baseline.json"
    assert _script("probe_baseline").main(["--data", str(tmp_path / "frames.npz"), "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert "git_commit" in report and report["holdout_worlds"] == 6
    methods = report["methods"]
    assert methods["mean of worlds 6-7 | held-out"]["inview"]["rmse"] == pytest.approx(_mean_rmse_mm(frames, 6))
    assert methods["mean of worlds 6-7 | all"]["inview"]["n"] == 15
    # Every segmentation finds the box, and the back-projected centre of its top is the label.
    names = ("label centroid (true mask)", "label centroid at the label's depth", "median", "plane", "ransac")
    for name in (*names, "ransac+filter", "ransac+filter +bias"):
        for split, n in (("held-out", 12), ("all", 15)):
            scores = methods[f"{name} | {split}"]
            assert scores["found"] == 1.0 and scores["inview"]["n"] == n
            assert scores["inview"]["rmse"] < 1e-3  # [mm]
            occluded = 3 if split == "held-out" else 4
            assert scores["occl_lt_0p2"]["n"] == n - occluded and scores["occl_0p6_0p8"]["n"] == occluded
    table = (tmp_path / "baseline.md").read_text().splitlines()
    assert len(table) == 4 + len(methods) == 26
    assert table[4].startswith("| mean of worlds 6-7 | held-out | 1.00 | 12 | ")
