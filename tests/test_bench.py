"""rearrange bench / report: trial records, resumption, statistics, CLI errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from conftest import default_sigint
from rearrange_drake.bench.report import curves, make_report, summarize
from rearrange_drake.bench.results import CampaignFolder, read_trials
from rearrange_drake.bench.spec import TrialSpec, trial_specs
from rearrange_drake.bench.stats import censored_quantile, wilson_interval
from rearrange_drake.bench.trial import run_trial
from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError

TINY = ["--problems", "character,sorting-24", "--algorithms", "ils,egreedy", "--max-iterations", "30",
        "--time-limit", "60"]


def _keys(folder):
    return [r["key"] for r in read_trials(Path(folder) / "trials.jsonl")]


# --------------------------------------------------------------------------- specs and trials
def test_trial_n_uses_seed_n_for_every_algorithm_and_letters_in_turn():
    specs = trial_specs(["character", "sorting-24"], ["ils", "egreedy"], [0, 1, 27], {})
    assert len(specs) == 12 and len({s.key for s in specs}) == 12
    chars = [s for s in specs if s.problem == "character"]
    assert [(s.seed, s.letter) for s in chars if s.algorithm == "ils"] == [(0, "A"), (1, "B"), (27, "B")]
    assert {s.problem_file for s in chars if s.seed == 1} == {"character-B"}


def test_run_trial_record_is_deterministic_with_an_iteration_cap():
    spec = TrialSpec("sorting-24", "sorting-24", "ils", 3, None, {"max_iterations": 40, "time_limit_s": 60.0})
    a, b = run_trial(spec), run_trial(spec)
    for k in ("solved", "objects_at_goal", "pushes", "rollouts", "final_cost", "num_objects"):
        assert a[k] == b[k]
    assert a["iterations"] == 40 and a["rollouts"] > 0
    t = np.array(a["trace"])
    assert t.shape[1] == 4 and np.all(np.diff(t[:, 0]) >= 0) and t[-1, 3] == a["pushes"]
    assert t[-1, 2] == a["objects_at_goal"]
    json.dumps(a, allow_nan=False)  # JSON-clean


# --------------------------------------------------------------------------- results folder
def test_partial_last_line_is_cut_and_settings_must_match(tmp_path):
    store = CampaignFolder(tmp_path)
    assert store.open({"engine": "quasistatic"}, {}) == {}
    store.append({"key": "a/ils/0", "solved": True})
    with open(store.trials_path, "a") as f:
        f.write('{"key": "a/ils/1", "sol')  # a crash mid-write
    finished = CampaignFolder(tmp_path).open({"engine": "quasistatic"}, {})
    assert list(finished) == ["a/ils/0"]
    assert store.trials_path.read_text().endswith("}\n")  # repaired: the next append starts a clean line
    with pytest.raises(InputError, match=r"campaign.json: settings.engine: this folder was run with"):
        CampaignFolder(tmp_path).open({"engine": "box2d"}, {})


def test_corrupt_middle_line_is_an_error_naming_the_line(tmp_path):
    p = tmp_path / "trials.jsonl"
    p.write_text('{"key": "x"}\nnot json\n{"key": "y"}\n')
    with pytest.raises(InputError, match=r"trials.jsonl: line 2: not valid JSON"):
        read_trials(p)


# Loaded by the interrupted campaign's processes only (through PYTHONPATH): a trial of seed 1 or
# more waits until its worker is terminated, so the campaign is midway whatever the load on the
# machine when the test's Ctrl-C arrives (with trials of a few milliseconds, a busy machine had
# let it finish before the test noticed its third trial).
_HOLD_LATER_SEEDS = """
import time
import rearrange_drake.bench.trial as _trial
_outcome = _trial.trial_outcome
def trial_outcome(spec):
    if spec.seed >= 1:
        time.sleep(600)
    return _outcome(spec)
_trial.trial_outcome = trial_outcome
"""


def test_campaign_killed_midway_resumes_to_the_same_trials_none_twice(tmp_path):
    out = tmp_path / "camp"
    cmd = [sys.executable, "-m", "rearrange_drake", "bench", *TINY, "--trials", "6", "--workers", "2",
           "--out", str(out), "--quiet"]
    # the reference: the same campaign run straight through
    ref = tmp_path / "ref"
    assert main(["bench", *TINY, "--trials", "6", "--workers", "2", "--out", str(ref), "--quiet"]) == 0
    expected = sorted(_keys(ref))
    assert len(expected) == 24

    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_HOLD_LATER_SEEDS)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=default_sigint,
                            env=env)
    trials = out / "trials.jsonl"
    seed0 = sorted(k for k in expected if k.endswith("/0"))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not trials.exists() or len(_keys(out)) < len(seed0)):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # Ctrl-C midway: the seed-0 trials done, the others held
    assert proc.wait(timeout=60) == 130
    partial = _keys(out)
    assert sorted(partial) == seed0

    assert main(["bench", *TINY, "--trials", "6", "--workers", "2", "--out", str(out), "--quiet"]) == 0
    keys = _keys(out)
    assert sorted(keys) == expected  # same set, none twice
    assert keys[:len(partial)] == partial  # nothing already written was lost or rewritten
    # capped trials are deterministic: resumed results equal the straight-through ones
    by_key = {r["key"]: r for r in read_trials(out / "trials.jsonl")}
    for r in read_trials(ref / "trials.jsonl"):
        assert (by_key[r["key"]]["pushes"], by_key[r["key"]]["final_cost"]) == (r["pushes"], r["final_cost"])
    # a third run has nothing to do
    assert main(["bench", *TINY, "--trials", "6", "--out", str(out), "--quiet"]) == 0
    assert sorted(_keys(out)) == expected


# --------------------------------------------------------------------------- statistics
@pytest.mark.parametrize("k,n", [(19, 20), (0, 10), (10, 10), (5, 10), (1, 33), (96, 100)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ci.low, abs=1e-12) and hi == pytest.approx(ci.high, abs=1e-12)


def test_wilson_interval_known_values_and_bad_input():
    assert wilson_interval(19, 20) == pytest.approx((0.76387, 0.99112), abs=1e-5)
    assert wilson_interval(20, 20)[0] == pytest.approx(0.83887, abs=1e-5)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_censored_quantile_counts_unsolved_as_never():
    assert censored_quantile([1.0, 2.0, 3.0], 0.5) == 2.0
    assert censored_quantile([1.0, None, None], 0.5) == float("inf")
    assert censored_quantile([1.0, 3.0, None, None, 2.0], 0.5) == 3.0
    assert censored_quantile([float(i) for i in range(11)], 0.9) == pytest.approx(9.0)


def _rec(problem, algorithm, seed, solved, t, pushes, at_goal, n=24, limit=30.0):
    return {"key": f"{problem}/{algorithm}/{seed}", "problem": problem, "algorithm": algorithm, "seed": seed,
            "letter": None, "solved": solved, "time_to_solve_s": t if solved else None, "pushes": pushes,
            "objects_at_goal": at_goal, "num_objects": n, "num_blocks": n, "packing_factor": 0.3,
            "time_limit_s": limit, "rollouts": 100, "peak_rss_mb": 200.0,
            "trace": [[0.0, 10.0, 0, 0], [t if solved else limit / 2, 1.0, at_goal, pushes]]}


def test_report_statistics_on_a_hand_made_results_file(tmp_path):
    rs = [_rec("sorting-24", "ils", i, i != 3, 2.0 + i, 100 + 10 * i, 24 if i != 3 else 20) for i in range(10)]
    rs += [_rec("sorting-24", "egreedy", i, i < 5, 5.0 + i, 150, 24 if i < 5 else 18) for i in range(10)]
    s = summarize(rs[:10])
    assert (s["solved"], s["trials"]) == (9, 10)
    assert s["wilson"] == pytest.approx((0.59585, 0.98212), abs=1e-5)
    assert s["objects_at_goal_pct"] == pytest.approx(100 * (9 * 24 + 20) / 240)
    assert s["median_time_s"] == pytest.approx(7.5)  # times 2,3,4,6..11 and one never: (7+8)/2
    assert s["median_pushes"] == pytest.approx(145.0)
    e = summarize(rs[10:])
    assert e["median_time_s"] == float("inf") and e["wilson"] == pytest.approx((0.23659, 0.76341), abs=1e-5)

    grid = np.array([0.0, 4.5, 100.0])
    solved, at_goal = curves(rs[:10], grid)
    assert solved.tolist() == pytest.approx([0.0, 0.3, 0.9])
    assert at_goal[-1] == pytest.approx((9 * 24 + 20) / 240)

    text = make_report({"command": "rearrange bench x", "settings": {"engine": "quasistatic", "planner": {}}},
                       rs, out_path=tmp_path / "R.md", plot_path=tmp_path / "R.png")
    assert "**90%** (9/10) [60%, 98%]" in text and "97% ± 2%" in text  # ours beside the paper's
    assert "**50%** (5/10) [24%, 76%]" in text and "89% ± 3%" in text
    assert (tmp_path / "R.png").stat().st_size > 10_000


def test_report_cli_writes_markdown_and_plot(tmp_path):
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "trials.jsonl").write_text("".join(json.dumps(_rec("sorting-24", "ils", i, True, 1.0, 120, 24)) + "\n"
                                                 for i in range(3)))
    assert main(["report", str(folder), "--out", str(tmp_path / "RESULTS.md")]) == 0
    assert "sorting-24" in (tmp_path / "RESULTS.md").read_text()
    assert (tmp_path / "RESULTS_curves.png").exists()


# --------------------------------------------------------------------------- CLI errors
@pytest.mark.parametrize("argv,message", [
    (["--problems", "sorting-25"], "--problems: unknown problem 'sorting-25'"),
    (["--algorithms", "ils,greedy"], "--algorithms: unknown algorithm 'greedy'"),
    (["--set", "rho=3"], "--set: unknown planner setting 'rho'"),
    (["--set", "block_region=band"], "--set: block_region must be one of inner, workspace"),
    (["--set", "local_search_steps=2.5"], "--set: local_search_steps must be an integer >= 1"),
    (["--set", "greedy_probability=1.5"], "--set: greedy_probability must be a number in [0, 1]"),
    (["--seeds", "3,3"], "lists one of the seeds twice"),
    (["--trials-per", "sorting-100=x"], "must be PROBLEM=N"),
    (["--problems", "sorting-24", "--trials-per", "sorting-100=3"], "'sorting-100' is not one of the --problems"),
    (["--ray-address", "auto"], "--ray-address: needs --executor ray"),
])
def test_bench_cli_errors_are_one_line_exit_2(tmp_path, capsys, argv, message):
    assert main(["bench", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "o" / "trials.jsonl").exists()


def test_report_cli_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such results folder" in capsys.readouterr().err


# --------------------------------------------------------------------------- Ray
def test_ray_executor_runs_two_tiny_trials_on_a_local_ray(tmp_path):
    out = tmp_path / "ray"
    common = ["bench", "--problems", "sorting-24", "--algorithms", "ils", "--trials", "2", "--max-iterations", "20",
              "--time-limit", "60", "--workers", "2", "--quiet"]
    argv = [*common, "--executor", "ray", "--out", str(out)]
    assert main(argv) == 0
    recs = read_trials(out / "trials.jsonl")
    assert sorted(r["key"] for r in recs) == ["sorting-24/ils/0", "sorting-24/ils/1"]
    assert len({r["pid"] for r in recs}) >= 1 and all(r["iterations"] == 20 for r in recs)
    # the same format as the local pool: the local executor gives identical capped results
    local = tmp_path / "local"
    assert main([*common, "--executor", "local", "--out", str(local)]) == 0
    loc = {r["key"]: r for r in read_trials(local / "trials.jsonl")}
    for r in recs:
        assert set(r) == set(loc[r["key"]])
        assert (r["pushes"], r["final_cost"]) == (loc[r["key"]]["pushes"], loc[r["key"]]["final_cost"])
    # resuming with Ray skips both
    assert main(argv) == 0 and len(read_trials(out / "trials.jsonl")) == 2
