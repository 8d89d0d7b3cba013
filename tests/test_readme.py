"""The README's results tables are what the committed result files give (``scripts/analysis/readme_tables.py``)."""

import os
import subprocess
import sys

from conftest import ROOT


def test_readme_tables_are_generated_from_the_result_files():
    script = os.path.join(ROOT, "scripts", "analysis", "readme_tables.py")
    result = subprocess.run([sys.executable, script, "--check"], cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr


def test_a_hand_edited_table_is_caught(tmp_path):
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    edited = tmp_path / "README.md"
    edited.write_text(text.replace("| 1024 | 68,079 |", "| 1024 | 99,999 |"), encoding="utf-8")
    script = os.path.join(ROOT, "scripts", "analysis", "readme_tables.py")
    args = [sys.executable, script, "--readme", str(edited), "--check"]
    result = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 1 and "not what the result files give" in result.stderr
