"""Run one benchmark trial and describe it as one JSON-ready record."""

from __future__ import annotations

import os
import platform
import resource
import time
from dataclasses import replace
from typing import Any

from ..core.planning.planner import Planner
from ..core.problem import PlannerParams, check_planner_value
from ..core.problem_file import load_problem
from .spec import TrialSpec

RECORD_VERSION = 1
# Planner parameters a campaign may override for every trial (``--set KEY=VALUE``).
OVERRIDABLE = ("velocity_set", "greedy_distance", "random_distance", "greedy_probability", "rho0",
               "local_search_steps", "prepush_clearance", "block_region")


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


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Plan ``spec`` and return its record: outcome, effort and a thinned time trace of
    (seconds, best cost, objects at goal, pushes). Planning time excludes the one-off
    kernel load/compile, which is reported as ``compile_time_s``."""
    settings = spec.settings
    problem = load_problem(spec.problem_file)
    params = planner_params(problem.planner, settings.get("planner", {}))
    time_limit_s = settings.get("time_limit_s") or params.time_limit_s
    task = problem.make_task(spec.seed)
    planner = Planner(task, algorithm=spec.algorithm, engine=settings.get("engine", "quasistatic"), params=params)
    compile_s = planner.warmup()
    t0 = time.perf_counter()
    result = planner.plan(seed=spec.seed, time_limit_s=time_limit_s, max_iterations=settings.get("max_iterations"),
                          keep_states=False)
    wall = time.perf_counter() - t0
    return {
        "version": RECORD_VERSION,
        "key": spec.key,
        "problem": spec.problem,
        "problem_file": spec.problem_file,
        "letter": spec.letter,
        "algorithm": spec.algorithm,
        "seed": spec.seed,
        "num_objects": result.num_objects,
        "num_blocks": problem.num_blocks,
        "packing_factor": round(problem.packing_factor, 4),
        "time_limit_s": time_limit_s,
        "solved": bool(result.solved),
        "time_to_solve_s": round(result.planning_time_s, 4) if result.solved else None,
        "planning_time_s": round(result.planning_time_s, 4),
        "objects_at_goal": result.objects_at_goal,
        "pushes": result.num_pushes,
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
