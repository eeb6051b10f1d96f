"""The planner's time limit holds on degenerate inputs: a push whose rollout would take
millions of surrogate substeps (tiny blocks or tolerances) is refused at setup, and a
search near that bound stops within a fraction of a second of its limit."""

from __future__ import annotations

from pathlib import Path

import pytest

from rearrange_drake.cli import main
from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.planning.planner import MAX_SUBSTEPS_PER_PUSH, Planner
from rearrange_drake.core.problem_file import load_problem

PROBLEM = """\
name: tiny-blocks
units: {{length: unit, meters_per_unit: 0.00635, angle: deg}}
workspace: {{size: [40, 40], out_of_bounds: 2}}
pusher: {{shape: fence, length: 3, thickness: 0.5}}
blocks:
  size: [{side}, {side}]
  classes:
  - {{name: red, count: 12}}
  - {{name: blue, count: 12}}
initial:
  random: {{}}
goals:
- {{blocks: {{class: red}}, type: euclidean, points: [[9, 9, 0]], weights: [1, 1, 0], tolerance: {tol}}}
- {{blocks: {{class: blue}}, type: euclidean, points: [[-9, -9, 0]], weights: [1, 1, 0], tolerance: {tol}}}
planner: {{greedy_distance: 20, random_distance: 8}}
"""


def _write(tmp_path: Path, side: float, tol: float = 9) -> Path:
    path = tmp_path / "tiny-blocks.yaml"
    path.write_text(PROBLEM.format(side=side, tol=tol))
    return path


def test_tiny_blocks_are_refused_naming_the_blocks(tmp_path, capsys):
    path = _write(tmp_path, 0.0001)
    assert main(["plan", str(path), "--time-limit", "5", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{path}: blocks:" in err and "substeps" in err and str(MAX_SUBSTEPS_PER_PUSH) in err


def test_tiny_tolerance_is_refused_naming_the_goals(tmp_path):
    task = load_problem(str(_write(tmp_path, 4, tol=1e-4))).make_task(0)
    with pytest.raises(ProblemError, match=r": goals: .*tightest goal tolerance"):
        Planner(task)


def test_search_near_the_substep_bound_keeps_its_time_limit(tmp_path):
    # 20 / (5% of 0.022) = 18,200 substeps per greedy push: just inside the bound, so
    # every rollout is as slow as the planner allows; the search must still stop on time.
    task = load_problem(str(_write(tmp_path, 0.022))).make_task(1)
    planner = Planner(task)
    result = planner.plan(seed=1, time_limit_s=1.0)
    assert result.rollouts > 0
    assert result.planning_time_s < 1.5
