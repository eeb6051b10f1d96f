"""The benchmark scripts' analyses refuse bad input with one line and exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "closed_loop_drake.py"


def _run(*args, cwd):
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("command", ["progress", "losses", "motion", "disturbances"])
def test_a_run_log_that_is_not_json_is_one_line_naming_it(tmp_path, command):
    bad = tmp_path / "run.json"
    bad.write_text('{"pushes": [')
    out = _run(command, str(bad), cwd=ROOT)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"closed_loop_drake.py: {bad}: not valid JSON (")


def test_a_missing_log_and_a_problem_file_read_from_elsewhere_are_one_line_each(tmp_path):
    out = _run("losses", str(tmp_path / "missing.json"), cwd=ROOT)
    assert out.returncode == 2 and "Traceback" not in out.stderr and "missing.json" in out.stderr
    log = tmp_path / "run.json"  # a log's problem file is relative to the repository root
    log.write_text(json.dumps({"problem_file": "problems/word-icra.yaml", "seed": 0, "pushes": []}))
    out = _run("disturbances", str(log), cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == ("closed_loop_drake.py: problems/word-icra.yaml: no such problem file "
                                  "(run from the repository root)")


def test_the_ablation_table_refuses_a_missing_folder_with_one_line(tmp_path):
    script = ROOT / "benchmarks" / "ablation.py"
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "nothing")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == f"ablation.py: {tmp_path / 'nothing'}: no such results folder"
