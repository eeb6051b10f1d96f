"""Run one benchmark trial and describe it as one JSON-ready record.

A trial that raises is described too (:func:`trial_outcome`): its record has ``error``
(the one-line message), ``error_type`` and ``solved: false``. Such a trial failed; it is
not bad input, unless ``bad_input`` is set: an :class:`InputError` raised outside drawing
the seed's initial state (e.g. the problem file no longer loads), which fails every seed
alike.
"""

from __future__ import annotations

import os
import platform
import resource
import time
import traceback
from dataclasses import replace
from typing import Any

from ..core.errors import InputError
from ..core.planning.metrics import path_lengths
from ..core.planning.planner import Planner
from ..core.problem import PlannerParams, check_planner_value
from ..core.problem_file import load_problem
from .spec import TrialSpec

RECORD_VERSION = 1
# Planner parameters a campaign may override for every trial (``--set KEY=VALUE``).
OVERRIDABLE = ("velocity_set", "greedy_distance", "random_distance", "greedy_probability", "rho0",
               "local_search_steps", "prepush_clearance", "block_region", "greedy_candidates",
               "shorten_time_s", "shorten_candidates", "push_obstacles", "clear_shapes",
               "kick_after_steps", "kick_move", "push_offsets", "clear_probability", "greedy_min_gain",
               "clear_holes", "region_capacity", "disturb_penalty", "random_candidates",
               "reorder_turn_cost_m_per_rad", "region_dead_zone", "detours", "restart_after_steps")


def check_override(key: str, value: Any) -> None:
    """Raise ValueError unless ``key`` is in :data:`OVERRIDABLE` and ``value`` is valid for it
    (the problem files' rule, :func:`~rearrange_drake.core.problem.check_planner_value`)."""
    if key not in OVERRIDABLE:
        raise ValueError(f"unknown planner setting {key!r} (one of {', '.join(OVERRIDABLE)})")
    try:
        check_planner_value(key, value)
    except ValueError as exc:
        raise ValueError(f"{key} {exc}") from None


def planner_params(base: PlannerParams, overrides: dict[str, Any]) -> PlannerParams:
    """``base`` with the campaign's overrides applied (checked by :func:`check_override`)."""
    for key, value in overrides.items():
        check_override(key, value)
    return replace(base, **overrides)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def check_problem_files(specs: list[TrialSpec]) -> None:
    """Load every problem file the trials plan (each once), so that a bad file is an
    :class:`InputError` before any trial starts."""
    for name in dict.fromkeys(s.problem_file for s in specs):
        load_problem(name)


def _load(spec: TrialSpec):
    problem = load_problem(spec.problem_file)
    params = planner_params(problem.planner, spec.settings.get("planner", {}))
    return problem, params, spec.settings.get("time_limit_s") or params.time_limit_s


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Plan ``spec`` and return its record: outcome, effort and a thinned time trace of
    (seconds, best cost, objects at goal, pushes). Planning time excludes the one-off
    kernel load/compile, which is reported as ``compile_time_s``. Raises what loading,
    drawing the initial state or planning raises."""
    problem, params, time_limit_s = _load(spec)
    task = problem.make_task(spec.seed)
    return _plan(spec, problem, params, time_limit_s, task)


def trial_outcome(spec: TrialSpec) -> dict[str, Any]:
    """:func:`run_trial`'s record, or, if the trial raises, its error record (see the
    module docstring); never raises an Exception. What the workers run."""
    t0 = time.perf_counter()
    try:
        problem, params, time_limit_s = _load(spec)
    except Exception as exc:
        return error_record(spec, exc, time.perf_counter() - t0, bad_input=isinstance(exc, InputError))
    try:
        task = problem.make_task(spec.seed)
    except Exception as exc:  # this seed's initial state (e.g. it could not be placed)
        return error_record(spec, exc, time.perf_counter() - t0, problem=problem, time_limit_s=time_limit_s)
    try:
        return _plan(spec, problem, params, time_limit_s, task)
    except Exception as exc:
        return error_record(spec, exc, time.perf_counter() - t0, problem=problem, time_limit_s=time_limit_s,
                            bad_input=isinstance(exc, InputError))


def error_record(spec: TrialSpec, exc: BaseException, wall_s: float, *, problem=None,
                 time_limit_s: float | None = None, bad_input: bool = False) -> dict[str, Any]:
    """The record of a trial that raised ``exc`` after ``wall_s`` seconds."""
    message = " ".join(str(exc).split()) or type(exc).__name__
    frames = traceback.extract_tb(exc.__traceback__)
    where = f"{os.path.basename(frames[-1].filename)}:{frames[-1].lineno} in {frames[-1].name}" if frames else ""
    rec: dict[str, Any] = {
        **_identity(spec),
        "solved": False,
        "time_to_solve_s": None,
        "error": message,
        "error_type": type(exc).__name__,
        "error_where": where,
        "bad_input": bool(bad_input),
        "time_limit_s": time_limit_s,
    }
    if problem is not None:
        rec["num_blocks"] = problem.num_blocks
        rec["packing_factor"] = round(problem.packing_factor, 4)
    rec.update({"wall_time_s": round(wall_s, 3), "peak_rss_mb": round(_peak_rss_mb(), 1), "host": platform.node(),
                "pid": os.getpid()})
    return rec


def _identity(spec: TrialSpec) -> dict[str, Any]:
    """The fields that name a trial, first in every record."""
    return {"version": RECORD_VERSION, "key": spec.key, "problem": spec.problem, "problem_file": spec.problem_file,
            "letter": spec.letter, "algorithm": spec.algorithm, "seed": spec.seed}


def _plan(spec: TrialSpec, problem, params: PlannerParams, time_limit_s: float, task) -> dict[str, Any]:
    settings = spec.settings
    engine = settings.get("engine", "quasistatic")
    try:
        planner = Planner(task, algorithm=spec.algorithm, engine=engine, params=params)
    except ImportError as exc:  # as `rearrange plan` reports it
        raise InputError("", "--engine", f"{engine} is not available: {exc}") from None
    compile_s = planner.warmup()
    t0 = time.perf_counter()
    result = planner.plan(seed=spec.seed, time_limit_s=time_limit_s, max_iterations=settings.get("max_iterations"),
                          keep_states=False)
    wall = time.perf_counter() - t0
    path = path_lengths(result.steps)
    return {
        **_identity(spec),
        "num_objects": result.num_objects,
        "num_blocks": problem.num_blocks,
        "packing_factor": round(problem.packing_factor, 4),
        "time_limit_s": time_limit_s,
        "solved": bool(result.solved),
        "time_to_solve_s": round(result.planning_time_s, 4) if result.solved else None,
        "planning_time_s": round(result.planning_time_s, 4),
        "objects_at_goal": result.objects_at_goal,
        "pushes": result.num_pushes,
        "pushes_before_shortening": result.pushes_before_shortening,
        "shortening_time_s": round(result.shortening_time_s, 4),
        "path_push": round(path.pushing, 3),
        "path_transit": round(path.transit, 3),
        "rollouts": result.rollouts,
        "iterations": result.iterations,
        "final_cost": round(result.cost, 6),
        "compile_time_s": round(compile_s, 3),
        "wall_time_s": round(wall, 3),
        "peak_rss_mb": round(_peak_rss_mb(), 1),
        "trace": [[round(t, 3), round(c, 5), int(a), int(n)] for t, c, a, n in result.trace],
        "params": {k: getattr(params, k) for k in OVERRIDABLE},
        "engine": result.engine,
        "host": platform.node(),
        "pid": os.getpid(),
    }
