"""Hostile inputs against the command line: exit code, wall time, peak memory and the first
line of stderr for each, written as the table of ``benchmarks/robustness.md``.

Run from the repository root, with the package installed (``pip install -e .``)::

    python benchmarks/robustness.py --out benchmarks/robustness.md

Each case writes its input into a temporary folder, runs one ``rearrange`` command in a
fresh process (``os.wait4`` gives that process's own peak RSS) under a wall-clock cap, and
checks the outcome the project promises (bad input: exit 2 and one line). A case that
takes longer than its cap is killed and reported as such.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
CAP_S = 120.0

TINY = """\
name: {name}
units: {{length: unit, meters_per_unit: 0.00635, angle: deg}}
workspace: {{size: {size}, out_of_bounds: 2}}
pusher: {{shape: fence, length: 3, thickness: 0.5}}
blocks:
  size: [{side}, {side}]
  classes:
  - {{name: red, count: {count}}}
  - {{name: blue, count: {count}}}
initial:
{initial}
goals:
- {{blocks: {{class: red}}, type: euclidean, points: [[{gx}, 0, 0]], weights: [1, 1, 0], tolerance: {tol}}}
- {{blocks: {{class: blue}}, type: euclidean, points: [[-9, 0, 0]], weights: [1, 1, 0], tolerance: {tol}}}
planner: {{greedy_distance: 20, random_distance: 4, time_limit_s: {limit}}}
"""


def problem(name="hostile", size="[40, 40]", side=4, count=4, initial="  random: {}", gx=9, tol=9, limit=5):
    return TINY.format(name=name, size=size, side=side, count=count, initial=initial, gx=gx, tol=tol, limit=limit)


BOMB = "".join([" &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n"] + [
    f"x{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" for i in range(1, 9)])


def bomb_in(text: str, key: str) -> str:
    """``text`` with the value of the first ``key:`` line replaced by a billion-laughs alias."""
    anchors = "x0:" + BOMB
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.lstrip().startswith(f"{key}:"):
            indent = line[: len(line) - len(line.lstrip())]
            lines[i] = f"{indent}{key}: *l8"
            break
    return anchors + "\n".join(lines) + "\n"


@dataclass
class Case:
    item: str  # the item number
    name: str
    setup: Callable[[Path], list[str]]  # writes inputs into the folder, returns argv after `rearrange`
    expect: tuple[int, ...]  # acceptable exit codes
    note: str = ""


def _write(folder: Path, name: str, text: str) -> str:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def _poses(n: int, spacing: float) -> str:
    per_row = int(n ** 0.5) + 1
    rows = [f"  - [{(i % per_row) * spacing - per_row * spacing / 2:.3f}, "
            f"{(i // per_row) * spacing - per_row * spacing / 2:.3f}, 0]" for i in range(n)]
    return "  poses:\n" + "\n".join(rows)


def cases() -> list[Case]:
    camera = (REPO / "models" / "cameras" / "under_table.yaml").read_text()
    scenario = (REPO / "models" / "scenarios" / "tiny.yaml").read_text().replace(
        "../problems/tiny-2.yaml", str(REPO / "models" / "problems" / "tiny-2.yaml"))
    return [
        Case("1", "alias bomb in `name`", lambda d: ["plan", _write(d, "b.yaml", bomb_in(problem(), "name")),
                                                      "--time-limit", "1"], (2,)),
        Case("1", "alias bomb in `workspace.size`",
             lambda d: ["plan", _write(d, "b.yaml", bomb_in(problem(), "size")), "--time-limit", "1"], (2,)),
        Case("1", "alias bomb in a camera file's `width`",
             lambda d: ["estimate", _gray_png(d), "--camera", _write(d, "cam.yaml", bomb_in(camera, "width"))], (2,)),
        Case("1", "alias bomb in a scenario file",
             lambda d: ["run", _write(d, "s.yaml", bomb_in(scenario, "seed"))], (2,)),
        Case("1", "nesting 5,000 deep", lambda d: ["plan", _write(d, "deep.yaml",
                                                                  "x: " + "[" * 5000 + "]" * 5000 + "\n")], (2,)),
        Case("1", "a 17 MiB file", lambda d: ["plan", _write(d, "big.yaml", "# " + "x" * (17 << 20) + "\n")], (2,)),
        Case("1", "a NUL character", lambda d: ["plan", _write(d, "nul.yaml", problem().replace("fence", "fe\x00nce"))],
             (2,)),
        Case("2", "bench: a trial whose seed cannot be placed",
             lambda d: ["bench", "--problems", _write(d, "jam.yaml", JAM), "--algorithms", "ils", "--seeds", "0-5",
                        "--workers", "2", "--time-limit", "1", "--max-iterations", "5", "--out", str(d / "o"),
                        "--quiet"], (0, 1), "the trials that can be placed run; the others are recorded as failed"),
        Case("2", "bench: a bad problem file",
             lambda d: ["bench", "--problems", _write(d, "bad.yaml", problem(tol=-1)), "--algorithms", "ils",
                        "--trials", "4", "--out", str(d / "o"), "--quiet"], (2,)),
        Case("4", "40 blocks at packing 0.45, seed 7",
             lambda d: ["plan", _write(d, "p45.yaml", problem(size="[22.9, 22.9]", side=2, count=20, tol=12,
                                                                 initial="  random: {region: inner}")),
                        "--seed", "7", "--max-iterations", "50"], (0, 1)),
        Case("4", "packing 2.0 (infeasible)",
             lambda d: ["plan", _write(d, "p2.yaml", problem(count=60)), "--max-iterations", "5"], (2,)),
        Case("4", "20,000 blocks at packing 0.05",
             lambda d: ["plan", _write(d, "p20k.yaml", problem(size="[1300, 1300]", side=2, count=10000, gx=100,
                                                               tol=700, limit=1)),
                        "--max-iterations", "5"], (0, 1)),
        Case("5", "10,000 explicit poses",
             lambda d: ["plan", _write(d, "e10k.yaml", problem(size="[1000, 1000]", side=2, count=5000, gx=100,
                                                               tol=600, limit=1, initial=_poses(10000, 5))),
                        "--max-iterations", "5"], (0, 1)),
        Case("5", "100,000 explicit poses (the limit)",
             lambda d: ["plan", _write(d, "e100k.yaml", problem(size="[3200, 3200]", side=2, count=50000, gx=100,
                                                                tol=2000, limit=1, initial=_poses(100000, 5))),
                        "--max-iterations", "2"], (0, 1), "most of the time is PyYAML reading the file"),
        Case("5", "over the block limit (200,002 blocks)",
             lambda d: ["plan", _write(d, "huge.yaml", problem(size="[100000, 100000]", side=2, count=100001,
                                                               gx=100, tol=60000, limit=1)),
                        "--max-iterations", "5"], (2,)),
        Case("6", "a goal in the out-of-bounds band", lambda d: ["plan", _write(d, "band.yaml", problem(gx=19.5, tol=0.5)),
                                                                  "--time-limit", "2"], (2,)),
        Case("7", "0.0001-unit blocks (time limit)",
             lambda d: ["plan", _write(d, "tiny.yaml", problem(side=0.0001)), "--time-limit", "5"], (2,)),
        Case("8", "a plan run against another problem of the same name",
             lambda d: ["sim", _write(d, "other.yaml", problem(name="same", gx=8)), "--plan", _plan_for(d), "--quiet"],
             (2,)),
        Case("9", "a duplicate key", lambda d: ["plan", _write(d, "dup.yaml", problem() + "name: again\n")], (2,)),
        Case("9", "two classes of one name",
             lambda d: ["plan", _write(d, "dupc.yaml", problem().replace("name: blue", "name: red"))], (2,)),
        Case("10", "a size of 0.0001 in `rearrange word`",
             lambda d: ["word", "IcRa", "--out", str(d / "w.yaml"), "--block-size", "0.0001"], (2,)),
        Case("10", "`1e-9` as a tolerance", lambda d: ["plan", _write(d, "e.yaml", problem(tol="1e-9"))], (2,)),
        Case("10", "a word that does not fit",
             lambda d: ["word", "IcRa", "--out", str(d / "w.yaml"), "--workspace", "100x100"], (2,)),
    ]


JAM = """\
name: jam
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace: {size: [20, 20], out_of_bounds: 2}
pusher: {shape: square, size: 1}
blocks: {size: [4, 4], classes: [{name: red, count: 6}]}
initial: {random: {max_attempts: 256}}
goals: [{blocks: {class: red}, type: euclidean, points: [[0, 0, 0]], weights: [1, 1, 0], tolerance: 8}]
planner: {time_limit_s: 1}
"""


def _gray_png(folder: Path) -> str:
    import cv2
    import numpy as np

    path = folder / "gray.png"
    cv2.imwrite(str(path), np.full((480, 640, 3), 128, np.uint8))
    return str(path)


def _plan_for(folder: Path) -> str:
    """A plan made for a problem named ``same`` (goal at +9), to run against another ``same``."""
    path = _write(folder, "same.yaml", problem(name="same"))
    out = folder / "plan.json"
    subprocess.run([sys.executable, "-m", "rearrange_drake.cli", "plan", path, "--out", str(out), "--quiet",
                    "--time-limit", "10"], check=False, capture_output=True)
    return str(out)


def run_case(case: Case) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        argv = case.setup(folder)
        cmd = [sys.executable, "-c", _WRAP, sys.executable, "-m", "rearrange_drake.cli", *argv]
        env = dict(os.environ, DRAKE_ALLOW_NETWORK="none")
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                                start_new_session=True)
        killed = False
        try:
            out, err = proc.communicate(timeout=CAP_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            killed = True
        wall = time.perf_counter() - t0
        tail = out.decode().split()
        peak_mb = round(int(tail[-1]) / 1024.0, 1) if tail and tail[-1].isdigit() else None
        text = err.decode("utf-8", "replace")
        lines = [line for line in text.splitlines() if line.strip()]
        first = lines[0] if lines else ""
        tmp_str = str(folder)
        first = _clean(first.replace(tmp_str, "TMP"))
        return {"item": case.item, "case": case.name, "exit": None if killed else proc.returncode,
                "killed": killed, "wall_s": round(wall, 2), "peak_mb": peak_mb, "stderr_lines": len(lines),
                "traceback": "Traceback" in text, "first_line": first[:160],
                "ok": (not killed and proc.returncode in case.expect and "Traceback" not in text
                       and (proc.returncode != 2 or len(lines) == 1)),
                "expect": list(case.expect), "note": case.note}


# Runs one command and prints its peak RSS (KiB; the largest of it and the processes it
# waited for), so that each case's memory is its own.
_WRAP = ("import resource, subprocess, sys\n"
         "code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode\n"
         "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
         "sys.exit(code if code >= 0 else 128 - code)\n")


def _clean(text: str) -> str:
    """``text`` without this machine's interpreter and repository paths."""
    for prefix, name in ((sys.base_prefix, "<python>"), (sys.prefix, "<python>"), (str(REPO), ".")):
        text = text.replace(prefix, name)
    return text


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def killed_bench(sig: int) -> dict:
    """Item 3: start ``rearrange bench`` with 2 workers, kill it with ``sig`` once its workers
    run, and count the processes it leaves behind 3 s later."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "rearrange_drake.cli", "bench", "--problems", "sorting-24", "--algorithms",
               "ils", "--trials", "6", "--workers", "2", "--out", str(Path(tmp) / "o"), "--quiet"]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                env=dict(os.environ, DRAKE_ALLOW_NETWORK="none"))
        kids: set[int] = set()
        while time.perf_counter() - t0 < 60 and len(kids) < 3:  # 2 workers and the resource tracker
            time.sleep(0.2)
            kids = _children(proc.pid)
        os.kill(proc.pid, sig)
        _, err = proc.communicate()
        time.sleep(3.0)
        left = [k for k in kids if Path(f"/proc/{k}").exists()]
        for k in left:
            os.kill(k, signal.SIGKILL)
        text = _clean(err.decode("utf-8", "replace").replace(tmp, "TMP"))
        lines = [line for line in text.splitlines() if line.strip()]
        name = signal.Signals(sig).name
        return {"item": "3", "case": f"bench killed with {name} ({len(kids)} child processes)",
                "exit": proc.returncode, "killed": False, "wall_s": round(time.perf_counter() - t0, 2),
                "peak_mb": None, "stderr_lines": len(lines), "traceback": "Traceback" in text,
                "first_line": (lines[0] if lines else f"{len(left)} child processes left 3 s later")[:160],
                "ok": not left and "Traceback" not in text, "expect": [], "note": f"{len(left)} left"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="write the markdown report here")
    ap.add_argument("--json", type=Path, help="write the raw results here")
    ap.add_argument("--only", help="run only cases whose name contains this text")
    args = ap.parse_args()
    rows = []
    for case in cases():
        if args.only and args.only not in case.name:
            continue
        r = run_case(case)
        rows.append(r)
        print(json.dumps(r), flush=True)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if args.only and args.only not in "bench killed":
            continue
        r = killed_bench(sig)
        rows.append(r)
        print(json.dumps(r), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    if args.out:
        args.out.write_text(report(rows))
    return 0 if all(r["ok"] for r in rows) else 1


BEFORE = {
    # what the same input did before the fixes (issue 12's report, or measured on that code)
    "alias bomb in `name`": "91 s, 11.7 GB, MemoryError traceback, exit 1, 2 GB of stderr",
    "alias bomb in `workspace.size`": "as above",
    "nesting 5,000 deep": "RecursionError traceback, exit 1",
    "a NUL character": "ReaderError traceback (found by the fuzz test)",
    "bench: a trial whose seed cannot be placed": "BrokenProcessPool, cause lost, other trials lost, exit 1",
    "bench: a bad problem file": "BrokenProcessPool for every trial, exit 1",
    "40 blocks at packing 0.45, seed 7": "7 of seeds 0-29 refused as bad input (exit 2)",
    "20,000 blocks at packing 0.05": "exit 2, 'cannot place' (the attempt budget, unsaid)",
    "10,000 explicit poses": "killed at 60 s in an O(n^2) check",
    "100,000 explicit poses (the limit)": "not run (10,000 already hung)",
    "over the block limit (200,002 blocks)": "no limit",
    "a goal in the out-of-bounds band": "accepted; the planner spent its whole limit",
    "0.0001-unit blocks (time limit)": "the limit overran (123 s on a 120 s limit)",
    "a plan run against another problem of the same name": "ran the plan, exit 0",
    "a duplicate key": "last value won, silently",
    "two classes of one name": "merged, silently",
    "a size of 0.0001 in `rearrange word`": "'got [0.0, 0.0]'",
    "`1e-9` as a tolerance": "read as a string: 'must be a finite number'",
    "a word that does not fit": "no hint of --workspace",
}


def report(rows: list[dict]) -> str:
    out = ["# Hostile inputs", "",
           "Generated by `python benchmarks/robustness.py --out benchmarks/robustness.md` (from the repository "
           "root). Each case runs one `rearrange` command in a fresh process; wall time includes the interpreter "
           "and import start-up (about 1 s). Peak memory is the peak RSS of the command's process (or of the "
           "largest of its worker processes). 'As promised': the exit code the project promises for the case, "
           "no traceback, and for exit 2 exactly one line on stderr.", "",
           f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}.", "",
           "| item | input | before the fixes | exit | wall (s) | peak RSS (MB) | stderr | as promised |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        peak = "–" if r["peak_mb"] is None else f"{r['peak_mb']:.0f}"
        exit_ = "killed at cap" if r["killed"] else str(r["exit"])
        msg = r["first_line"].replace("|", "\\|")
        if r["item"] == "3":
            msg = f"{r['note']} 3 s later; {msg}"
        before = BEFORE.get(r["case"], "workers and the resource tracker stayed alive" if r["item"] == "3" else "–")
        out.append(f"| {r['item']} | {r['case']} | {before} | {exit_} | {r['wall_s']:.1f} | {peak} | `{msg}` "
                   f"({r['stderr_lines']} line{'s' if r['stderr_lines'] != 1 else ''}) | "
                   f"{'yes' if r['ok'] else 'NO'} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.exit(main())
