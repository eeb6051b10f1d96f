"""``rearrange bench``: run trials of problems x algorithms into a results folder."""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
from typing import Any

from ..core.errors import InputError
from ..core.files import load_yaml_text
from ..core.yaml_nodes import excerpt

EXIT_OK, EXIT_TRIAL_ERRORS, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


def _list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("must list at least one name")
    return items


def _per_problem(text: str) -> dict[str, int]:
    out = {}
    for part in _list(text):
        name, sep, n = part.partition("=")
        try:
            v = int(n)
        except ValueError:
            v = -1
        if not sep or v < 1:
            raise argparse.ArgumentTypeError(f"must be PROBLEM=N with N >= 1, got {part!r}")
        out[name.strip()] = v
    return out


def parse_setting(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--set`` as (key, value), the value read as YAML (an argparse type;
    :func:`~rearrange_drake.bench.trial.check_override` checks it)."""
    key, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE, got {excerpt(text)}")
    try:
        return key.strip(), load_yaml_text(value, "--set")
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.message) from None


def register(subs) -> None:
    from ..core.planning import ALGORITHMS
    from ..core.surrogate.registry import ENGINES
    from .options import int_at_least, int_list, positive_seconds

    p = subs.add_parser(
        "bench", help="run benchmark trials (problems x algorithms) into a results folder",
        description="Run trials of problems x algorithms at the paper's settings and append one JSON line per "
                    "finished trial to OUT/trials.jsonl. Rerunning the same command resumes: finished trials are "
                    "skipped, interrupted ones rerun. Trial N of every algorithm uses seed N. A trial that raises "
                    "(e.g. its seed's initial state cannot be placed) is recorded as failed with its error and "
                    "counts as not solved; the others go on. Every problem file is loaded before any trial "
                    "starts. Exit code 0 when every trial ran, 1 if some trial failed with an error, 2 for bad "
                    "input, 130 on Ctrl-C, 143 on SIGTERM (finished trials are kept; the workers stop).")
    p.add_argument("--problems", type=_list, metavar="P1,P2,...",
                   help="problem names or YAML files; 'character' pools the 26 letters, taken in turn "
                        "(default: singulate-33,separate-25,character,sorting-24,sorting-100)")
    p.add_argument("--algorithms", type=_list, default=list(ALGORITHMS), metavar="A1,A2",
                   help=f"{' and/or '.join(ALGORITHMS)} (default all)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--trials", type=int_at_least(1), default=20, metavar="N",
                   help="trials per problem and algorithm: seeds 0..N-1 (default 20)")
    g.add_argument("--seeds", type=int_list("seeds"), metavar="LIST", help="explicit seeds, e.g. 0-19 or 3,5,8")
    p.add_argument("--trials-per", type=_per_problem, default={}, metavar="P=N,...",
                   help="fewer or more trials for some problems, e.g. sorting-100=10 (seeds 0..N-1)")
    p.add_argument("--workers", type=int_at_least(1), metavar="N",
                   help=f"worker processes (default: all cores, here {os.cpu_count()})")
    p.add_argument("--time-limit", type=positive_seconds, metavar="S",
                   help="planning time limit for every trial (default: each problem's planner.time_limit_s)")
    p.add_argument("--max-iterations", type=int_at_least(1), metavar="N",
                   help="stop each trial after N policy steps (for quick, deterministic runs)")
    p.add_argument("--engine", choices=tuple(ENGINES), default="quasistatic",
                   help="push simulator (default: quasistatic surrogate)")
    p.add_argument("--set", dest="settings", type=parse_setting, action="append", default=[], metavar="KEY=VALUE",
                   help="override a planner parameter for every trial, e.g. local_search_steps=30")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool (default) or Ray (pip install 'rearrange-drake[cluster]')")
    p.add_argument("--ray-address", metavar="ADDRESS",
                   help="Ray cluster address (ray://host:10001 or auto); default: start a local Ray with --workers CPUs")
    p.add_argument("--out", required=True, metavar="FOLDER", help="results folder (created; reused to resume)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_bench)


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "system": platform.platform()}


def cmd_bench(args) -> int:
    from ..bench.campaign import run_campaign
    from ..bench.executors import LocalExecutor, RayExecutor, Terminated, sigterm_raises
    from ..bench.spec import PAPER_PROBLEMS, check_algorithms, check_problems, trial_specs
    from ..bench.trial import check_override, check_problem_files

    problems = check_problems(args.problems or list(PAPER_PROBLEMS))
    algorithms = check_algorithms(args.algorithms)
    for name in args.trials_per:
        if name not in problems:
            raise InputError("", "--trials-per", f"{name!r} is not one of the --problems")
    planner = {}
    for key, value in args.settings:
        try:
            check_override(key, value)
        except ValueError as exc:
            raise InputError("", "--set", str(exc)) from None
        planner[key] = value
    if args.ray_address and args.executor != "ray":
        raise InputError("", "--ray-address", "needs --executor ray")
    settings = {"engine": args.engine, "time_limit_s": args.time_limit, "max_iterations": args.max_iterations,
                "planner": planner}
    seeds = args.seeds if args.seeds is not None else list(range(args.trials))
    specs = []
    for problem in problems:
        s = list(range(args.trials_per[problem])) if problem in args.trials_per else seeds
        specs += trial_specs([problem], algorithms, s, settings)
    specs.sort(key=lambda t: (t.seed, problems.index(t.problem), algorithms.index(t.algorithm)))
    check_problem_files(specs)  # a bad file is bad input before any worker starts
    workers = args.workers or os.cpu_count() or 1
    executor = (RayExecutor(args.ray_address, num_cpus=workers) if args.executor == "ray"
                else LocalExecutor(workers))
    meta = {"command": "rearrange " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["bench"]
            else "rearrange bench ...",
            "machine": _machine(), "executor": args.executor, "workers": workers,
            "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    results = os.path.join(args.out, "trials.jsonl")
    try:
        with sigterm_raises():
            summary = run_campaign(args.out, specs, executor, settings=settings, meta=meta,
                                   progress=None if args.quiet else sys.stderr)
    except Terminated:
        print(f"rearrange: bench terminated (SIGTERM); the workers were stopped, finished trials are kept in "
              f"{results}; rerun the same command to resume", file=sys.stderr, flush=True)
        return EXIT_TERMINATED
    failed = f", {len(summary.failed)} failed with an error" if summary.failed else ""
    print(f"bench: {summary.skipped + summary.finished}/{summary.total} trials finished "
          f"({summary.skipped} from before, {summary.finished} now), {summary.solved} solved{failed}; results in "
          f"{results}", flush=True)
    lines = ([f"bench: trial {key} failed (recorded): {err}" for key, err in summary.failed]
             + [f"bench: trial {key} not run (reruns on resume): {err}" for key, err in summary.errors])
    for line in lines[:20]:
        print(line, file=sys.stderr)
    if len(lines) > 20:
        print(f"bench: ... and {len(lines) - 20} more (see `rearrange report {args.out}`)", file=sys.stderr)
    return EXIT_TRIAL_ERRORS if summary.failed or summary.errors else EXIT_OK
