"""The command lines: a USD export a person can open, and one clear line for every bad argument."""

import os
import subprocess
import sys

import pytest
from pxr import Usd, UsdGeom

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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


@pytest.mark.parametrize(
    ("script", "args", "needle"),
    [
        ("scripts/export_usd.py", ["--task", "juggle", "--out", "x.usda"], "invalid choice: 'juggle'"),
        ("scripts/export_usd.py", ["--num-envs", "0", "--out", "x.usda"], "must be at least 1"),
        ("scripts/export_usd.py", ["--out", "/no/such/folder/x.usda"], "does not exist"),
        ("scripts/simulate.py", ["--num-envs", "0"], "must be at least 1"),
        ("scripts/simulate.py", ["--device", "cuda:7"], "not available here"),
        ("scripts/simulate.py", ["--task", "juggle"], "invalid choice: 'juggle'"),
    ],
)
def test_bad_argument_gives_one_line_and_nonzero_exit(script, args, needle):
    result = _run(script, *args)
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if line.strip() and "CUDA driver" not in line]
    assert len(lines) == 1, result.stderr
    assert needle in lines[0] and "Traceback" not in result.stderr
