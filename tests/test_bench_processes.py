"""rearrange bench across process boundaries: errors that travel from workers, trials
that raise, bad input, and workers that end with a killed parent."""

import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from rearrange_drake.bench import trial as trial_mod
from rearrange_drake.bench.campaign import run_campaign
from rearrange_drake.bench.executors import call_picklable
from rearrange_drake.bench.report import make_report, summarize
from rearrange_drake.bench.results import read_trials
from rearrange_drake.bench.spec import TrialSpec
from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError, ProblemError
from rearrange_drake.core.initial_states import PlacementError
from rearrange_drake.core.problem_file import parse_problem

QUICK = ["--algorithms", "ils", "--workers", "2", "--time-limit", "2", "--max-iterations", "5", "--quiet"]


def _jam(blocks: int, attempts: int) -> dict:
    """A small problem whose random initial state some seeds cannot place within ``attempts``."""
    return {"name": "jam", "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
            "workspace": {"size": [20, 20], "out_of_bounds": 2}, "pusher": {"shape": "square", "size": 1},
            "blocks": {"size": [4, 4], "classes": [{"name": "red", "count": blocks}]},
            "initial": {"random": {"max_attempts": attempts}},
            "goals": [{"blocks": {"class": "red"}, "type": "euclidean", "points": [[0, 0, 0]],
                       "weights": [1, 1, 0], "tolerance": 8}],
            "planner": {"time_limit_s": 2}}


def _jammed_problem(tmp_path) -> tuple[Path, int, list[int]]:
    """(problem file, a seed whose initial state cannot be placed, two seeds that can)."""
    for blocks, attempts in ((6, 256), (6, 224), (6, 192), (5, 160), (7, 320)):
        data = _jam(blocks, attempts)
        try:
            problem = parse_problem(data, source="jam.yaml")
        except ProblemError:
            continue
        bad, good = None, []
        for seed in range(40):
            try:
                problem.make_task(seed)
                good.append(seed)
            except PlacementError:
                bad = seed if bad is None else bad
            if bad is not None and len(good) >= 2:
                path = tmp_path / "jam.yaml"
                path.write_text(yaml.safe_dump(data, sort_keys=False))
                return path, bad, good[:2]
    raise AssertionError("no small problem with a seed that cannot be placed: adjust _jam")


# --------------------------------------------------------------------------- (a) errors survive pickling
@pytest.mark.parametrize("cls", [InputError, ProblemError, PlacementError])
def test_input_errors_survive_a_pickle_round_trip(cls):
    err = cls("problems/x.yaml", "goals[0].tolerance", "must be > 0, got -1")
    err.extra = 7  # extra attributes travel too
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls
    assert str(back) == str(err) == "problems/x.yaml: goals[0].tolerance: must be > 0, got -1"
    assert (back.source, back.key, back.message, back.extra) == (err.source, err.key, err.message, 7)
    assert str(pickle.loads(pickle.dumps(cls("", "", "just a message")))) == "just a message"


class _Unpicklable(Exception):
    def __init__(self, a, b):
        super().__init__(f"{a}/{b}")


def _raise_unpicklable():
    raise _Unpicklable("x", "y")


def _raise_problem_error():
    raise ProblemError("a.yaml", "k", "m")


def test_a_worker_error_that_would_not_unpickle_becomes_a_runtime_error():
    with pytest.raises(TypeError):  # what broke the pool
        pickle.loads(pickle.dumps(_Unpicklable("x", "y")))
    with pytest.raises(RuntimeError, match=r"^_Unpicklable: x/y$"):
        call_picklable(_raise_unpicklable)
    with pytest.raises(ProblemError, match="a.yaml: k: m"):  # errors that travel well stay as they are
        call_picklable(_raise_problem_error)


# --------------------------------------------------------------------------- (b) a trial that raises
def test_a_trial_whose_seed_cannot_be_placed_is_recorded_as_failed_and_the_others_run(tmp_path, capsys):
    path, bad, good = _jammed_problem(tmp_path)
    out = tmp_path / "camp"
    argv = ["bench", "--problems", str(path), "--seeds", ",".join(map(str, [good[0], bad, good[1]])), *QUICK,
            "--out", str(out)]
    t0 = time.monotonic()
    assert main(argv) == 1  # some trial failed with an error
    assert time.monotonic() - t0 < 60
    err = capsys.readouterr().err
    assert f"trial {path}/ils/{bad} failed (recorded): PlacementError:" in err and "BrokenProcessPool" not in err
    recs = {r["seed"]: r for r in read_trials(out / "trials.jsonl")}
    assert sorted(recs) == sorted([bad, *good])
    failed = recs[bad]
    assert failed["solved"] is False and failed["error_type"] == "PlacementError" and not failed["bad_input"]
    assert "initial.random" in failed["error"] and "cannot place" in failed["error"]
    for s in good:
        assert "error" not in recs[s] and recs[s]["iterations"] <= 5 and recs[s]["num_objects"] == 6

    # resuming keeps the failure (the seed fails the same way again): nothing reruns
    assert main(argv) == 1
    assert len(read_trials(out / "trials.jsonl")) == 3

    # the report counts it as a trial not solved and lists it with its message
    rs = read_trials(out / "trials.jsonl")
    s = summarize(rs)
    assert (s["trials"], s["errors"], s["ran"]) == (3, 1, 2) and s["solved"] <= 2 and s["rate"] <= 2 / 3
    text = make_report({}, rs, out_path=tmp_path / "R.md", plot_path=tmp_path / "R.png")
    assert "3 (1 failed with an error)" in text and "### Trials that failed with an error (1)" in text
    assert f"| {path}/ils/{bad} | PlacementError: " in text
    assert (tmp_path / "R.png").exists()


def test_trial_outcome_turns_exceptions_into_records_and_tells_bad_input(monkeypatch):
    spec = TrialSpec("sorting-24", "sorting-24", "ils", 0, None, {"max_iterations": 5, "time_limit_s": 2.0})

    def boom(*args, **kwargs):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(trial_mod, "Planner", boom)
    rec = trial_mod.trial_outcome(spec)
    assert (rec["key"], rec["solved"], rec["error_type"], rec["error"]) == (
        "sorting-24/ils/0", False, "ZeroDivisionError", "division by zero")
    assert rec["bad_input"] is False and rec["time_limit_s"] == 2.0 and rec["num_blocks"] == 24
    assert "in boom" in rec["error_where"]

    def bad_file(*args, **kwargs):
        raise ProblemError("x.yaml", "surrogate.step", "too fine")

    monkeypatch.setattr(trial_mod, "Planner", bad_file)
    rec = trial_mod.trial_outcome(spec)
    assert rec["bad_input"] is True and rec["error"] == "x.yaml: surrogate.step: too fine"


class _FakeExecutor:
    workers = 1

    def __init__(self, records):
        self.records = records

    def run(self, specs, on_record, on_error):
        for spec, rec in zip(specs, self.records):
            on_record(spec, rec)


def test_a_bad_input_record_from_a_worker_stops_the_campaign_unrecorded(tmp_path):
    specs = [TrialSpec("p", "p.yaml", "ils", i, None, {}) for i in range(2)]
    ok = {"key": specs[0].key, "solved": True}
    bad = {"key": specs[1].key, "solved": False, "error": "p.yaml: goals: no longer loads",
           "error_type": "ProblemError", "bad_input": True}
    with pytest.raises(InputError, match=r"^p.yaml: goals: no longer loads$"):
        run_campaign(str(tmp_path), specs, _FakeExecutor([ok, bad]), settings={}, meta={}, progress=None)
    assert [r["key"] for r in read_trials(tmp_path / "trials.jsonl")] == [specs[0].key]


# --------------------------------------------------------------------------- (c) bad input
def test_a_bad_problem_file_is_one_line_exit_2_before_any_trial(tmp_path, capsys):
    data = _jam(4, 500)
    data["goals"][0]["tolerance"] = -1
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "camp"
    assert main(["bench", "--problems", f"sorting-24,{path}", "--seeds", "0-3", *QUICK, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"rearrange: error: {path}: goals[0].tolerance: must be > 0, got -1"
    assert not out.exists()  # nothing started


# --------------------------------------------------------------------------- (d) killed campaigns
def _children(pid: int) -> set[int]:
    out: set[int] = set()
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out |= {int(x) for x in f.read().split()}
    except OSError:
        pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _threads(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("Threads:"))
    except (OSError, StopIteration):
        return 0


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


needs_proc = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")


@needs_proc
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_workers_and_resource_tracker_end_when_bench_is_killed(tmp_path, sig):
    out = tmp_path / "camp"
    cmd = [sys.executable, "-m", "rearrange_drake", "bench", "--problems", "sorting-24", "--algorithms", "ils",
           "--trials", "20", "--workers", "2", "--time-limit", "30", "--out", str(out), "--quiet"]
    errf = open(tmp_path / "stderr.txt", "w+")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=errf)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 15
        workers: list[int] = []
        while time.monotonic() < deadline:
            kids |= _children(proc.pid)
            workers = [k for k in kids if "spawn_main" in _cmdline(k)]
            # a worker's watchdog thread runs once its initializer has
            if len(workers) == 2 and all(_threads(w) >= 2 for w in workers):
                break
            time.sleep(0.05)
        assert len(workers) == 2, f"workers never started: {sorted(kids)}"
        kids |= _children(proc.pid)
        assert any("resource_tracker" in _cmdline(k) for k in kids)
        t0 = time.monotonic()
        proc.send_signal(sig)
        rc = proc.wait(timeout=10)
        while time.monotonic() - t0 < 10 and any(_alive(k) for k in kids):
            time.sleep(0.05)
        assert not [k for k in kids if _alive(k)], "processes left behind by the killed bench"
        if sig == signal.SIGTERM:
            errf.seek(0)
            assert rc == 143 and "bench terminated (SIGTERM)" in errf.read()
        else:
            assert rc == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)
        errf.close()


WORKER = textwrap.dedent("""
    import sys, time
    import rearrange_drake.bench.executors as ex
    ex._exit_with_parent = lambda signum: False  # no prctl: only the watchdog is left
    ex.worker_init(int(sys.argv[1]))
    print("ready", flush=True)
    time.sleep(60)
""")
PARENT = textwrap.dedent("""
    import os, subprocess, sys, time
    p = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid())], stdout=subprocess.PIPE)
    assert p.stdout.readline().strip() == b"ready"
    print(p.pid, flush=True)
    time.sleep(60)
""")


@needs_proc
def test_the_watchdog_ends_a_worker_whose_parent_died_without_prctl():
    parent = subprocess.Popen([sys.executable, "-c", PARENT, WORKER], stdout=subprocess.PIPE)
    worker = None
    try:
        worker = int(parent.stdout.readline())
        assert _alive(worker)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and _alive(worker):
            time.sleep(0.05)
        assert not _alive(worker)
    finally:
        if parent.poll() is None:
            parent.kill()
        if worker is not None and _alive(worker):
            os.kill(worker, signal.SIGKILL)
