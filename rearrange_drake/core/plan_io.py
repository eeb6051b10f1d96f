"""Plan files: a planner result as JSON, read back with validation.

A plan file is one JSON object (``format: rearrange-plan``, ``version: 1``). Lengths
are in the problem's length unit (``units.length``; ``units.meters_per_unit`` converts
to metres), angles in radians. States are lists of ``[x, y, theta]`` in block-id order.
Each push is the pusher's pre-push pose ``start`` ``[x, y, theta]`` (theta is the push
direction's angle; the fence lies across it), the unit ``direction`` ``[vx, vy]``, the
pusher travel actually executed (``distance``, at most ``max_distance``), whether it is
``greedy``, the targeted ``block``, the predicted ``cost`` to goal after it and,
optionally, the predicted ``state`` after it. Write a plan with
:func:`~rearrange_drake.core.files.write_json_atomic`.

``problem_fingerprint`` identifies the problem the plan was made for
(:func:`problem_fingerprint`); :func:`check_plan_problem` refuses a plan for a different
problem, even one with the same name. Plan files written before fingerprints existed
have none: they are checked by name, block count and block sizes only.

:func:`read_plan` checks all of that and raises :class:`InputError` naming the file
and the field; :func:`task_from_plan` rebuilds the planning task of a plan (the
problem file with the plan's initial state), e.g. for a robot layer to execute it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InputError
from .problem_file import load_problem

if TYPE_CHECKING:
    from .problem import Problem, Task

PLAN_FORMAT = "rearrange-plan"
PLAN_VERSION = 1
UNIT_TOLERANCE = 1e-6  # |direction| must be 1 within this


# --------------------------------------------------------------------------- writing
def _f(v: float, digits: int = 6) -> float:
    return round(float(v), digits) + 0.0


def _poses(state: np.ndarray, digits: int = 6) -> list[list[float]]:
    return [[_f(v, digits) for v in row] for row in np.asarray(state, dtype=np.float64).reshape(-1, 3)]


def _push_json(step: Any, include_state: bool) -> dict[str, Any]:
    out = step.to_json()
    if include_state:
        out["state"] = _poses(step.state)
    return out


def _reordered(result: Any) -> int | None:
    """Pushes a plan's reordering for transit brought forward (None: not reordered)."""
    reorder = getattr(result, "reorder", None)
    return None if reorder is None else int(reorder.moves)


def plan_to_json(result: Any, task: Task, *, include_states: bool = False,
                 problem_file: str | None = None) -> dict[str, Any]:
    """A :class:`~rearrange_drake.core.planning.PlanResult` of ``task`` as JSON-ready data.

    ``include_states`` adds each push's predicted state after it; ``problem_file``
    overrides the recorded problem path (default: the file the problem came from).
    """
    problem = task.problem
    ws = problem.workspace
    return {
        "format": PLAN_FORMAT,
        "version": PLAN_VERSION,
        "problem": problem.name,
        "problem_file": str(problem_file if problem_file is not None else problem.source),
        "problem_fingerprint": problem_fingerprint(problem),
        "algorithm": result.algorithm,
        "engine": result.engine,
        "seed": int(result.seed),
        "solved": bool(result.solved),
        "objects_at_goal": int(result.objects_at_goal),
        "num_objects": int(result.num_objects),
        "num_blocks": int(problem.num_blocks),
        "cost": _f(result.cost),
        "planning_time_s": _f(result.planning_time_s, 4),
        "shortening_time_s": _f(getattr(result, "shortening_time_s", 0.0), 4),
        "pushes_before_shortening": getattr(result, "pushes_before_shortening", None),
        "reordered_pushes": _reordered(result),
        "compile_time_s": _f(result.compile_time_s, 4),
        "iterations": int(result.iterations),
        "rollouts": int(result.rollouts),
        "units": {"length": problem.units.length, "meters_per_unit": float(problem.units.meters_per_unit),
                  "angle": "rad"},
        "pusher": {"shape": problem.pusher.shape, "length": float(problem.pusher.length),
                   "thickness": float(problem.pusher.thickness)},
        "workspace": {"size": [float(ws.width), float(ws.height)], "out_of_bounds": float(ws.out_of_bounds),
                      "bounds": [float(v) for v in ws.bounds]},
        "blocks": [{"id": b.id, "class": b.cls, "color": b.color, "size": [float(v) for v in b.size],
                    "symmetry": int(b.symmetry)} for b in problem.blocks],
        "initial_state": _poses(result.initial_state),
        "final_state": _poses(result.final_state),
        "pushes": [_push_json(s, include_states) for s in result.steps],
        "trace": [[_f(t, 4), _f(c), int(a), int(n)] for t, c, a, n in result.trace],
    }


def problem_fingerprint(problem: Problem) -> str:
    """sha256 (hex) of a canonical JSON of what a plan is made for: units, workspace, pusher,
    blocks (class, size, symmetry), the initial spec (without ``max_attempts``) and the goals.
    Name, description, colours, planner and surrogate settings do not count; numbers count
    to 12 significant digits."""
    def canon(v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): canon(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [canon(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
        if isinstance(v, (bool, str)) or v is None:
            return v
        if isinstance(v, (int, np.integer)):
            return int(v)
        return float(f"{float(v):.12g}") + 0.0

    ws, ini = problem.workspace, problem.initial
    data = {
        "units": [problem.units.length, problem.units.meters_per_unit],
        "workspace": [ws.width, ws.height, ws.out_of_bounds],
        "pusher": [problem.pusher.shape, problem.pusher.length, problem.pusher.thickness],
        "blocks": [[b.cls, b.size, b.symmetry] for b in problem.blocks],
        "initial": {"mode": ini.mode, "poses": ini.poses, "region": ini.region,
                    "packing_factor": ini.packing_factor, "gap": ini.gap, "class_regions": ini.class_regions},
        "goals": [[g.selector, g.selector_value, g.kind, g.points, g.weights, g.tolerance, g.unlimited]
                  for g in problem.goal_specs],
    }
    text = json.dumps(canon(data), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- reading
_REQUIRED = {
    "problem": str, "problem_file": str, "algorithm": str, "engine": str, "seed": int, "solved": bool,
    "objects_at_goal": int, "num_objects": int, "cost": float, "planning_time_s": float,
    "compile_time_s": float, "iterations": int, "rollouts": int, "units": dict, "pusher": dict,
    "workspace": dict, "initial_state": list, "final_state": list, "pushes": list,
}


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _check_type(source: str, key: str, v: Any, kind: type) -> None:
    if kind is float:
        ok = _is_number(v)
        name = "a finite number"
    elif kind is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
        name = "an integer"
    elif kind is bool:
        ok = isinstance(v, bool)
        name = "true or false"
    else:
        ok = isinstance(v, kind)
        name = {str: "a string", dict: "a mapping", list: "a list"}[kind]
    if not ok:
        raise InputError(source, key, f"must be {name}, got {v!r:.60}")


def _check_vector(source: str, key: str, v: Any, length: int) -> None:
    if not isinstance(v, list) or len(v) != length or not all(_is_number(x) for x in v):
        raise InputError(source, key, f"must be a list of {length} finite numbers, got {v!r:.60}")


def _check_states(source: str, key: str, v: Any, n: int) -> None:
    if not isinstance(v, list) or len(v) != n:
        got = len(v) if isinstance(v, list) else repr(v)[:40]
        raise InputError(source, key, f"must be a list of {n} poses [x, y, theta], got {got}")
    for i, pose in enumerate(v):
        _check_vector(source, f"{key}[{i}]", pose, 3)


def validate_plan(data: Any, source: str = "<plan>") -> dict[str, Any]:
    """Check plan data (as parsed from JSON); returns it, or raises InputError."""
    if not isinstance(data, dict):
        raise InputError(source, "", f"must be a JSON object, got {type(data).__name__}")
    if "format" in data and data["format"] != PLAN_FORMAT:
        raise InputError(source, "format", f"must be {PLAN_FORMAT!r}, got {data['format']!r:.60}")
    if "version" in data and data["version"] != PLAN_VERSION:
        raise InputError(source, "version", f"unsupported plan version {data['version']!r:.20} "
                                            f"(this reader knows {PLAN_VERSION})")
    for key, kind in _REQUIRED.items():
        if key not in data:
            raise InputError(source, key, "missing required field")
        _check_type(source, key, data[key], kind)
    units = data["units"]
    for key in ("length", "meters_per_unit"):
        if key not in units:
            raise InputError(source, f"units.{key}", "missing required field")
    _check_type(source, "units.length", units["length"], str)
    _check_type(source, "units.meters_per_unit", units["meters_per_unit"], float)
    if units["meters_per_unit"] <= 0:
        raise InputError(source, "units.meters_per_unit", f"must be > 0, got {units['meters_per_unit']!r}")
    if units.get("angle", "rad") != "rad":
        raise InputError(source, "units.angle", f"plan angles must be 'rad', got {units.get('angle')!r:.20}")
    pusher = data["pusher"]
    for key in ("shape", "length", "thickness"):
        if key not in pusher:
            raise InputError(source, f"pusher.{key}", "missing required field")
    if pusher["shape"] not in ("fence", "square"):
        raise InputError(source, "pusher.shape", f"must be fence or square, got {pusher['shape']!r:.20}")
    for key in ("length", "thickness"):
        _check_type(source, f"pusher.{key}", pusher[key], float)
        if pusher[key] <= 0:
            raise InputError(source, f"pusher.{key}", f"must be > 0, got {pusher[key]!r}")
    ws = data["workspace"]
    if "size" not in ws:
        raise InputError(source, "workspace.size", "missing required field")
    _check_vector(source, "workspace.size", ws["size"], 2)
    if min(ws["size"]) <= 0:
        raise InputError(source, "workspace.size", f"must be positive, got {ws['size']!r}")

    n = len(data["initial_state"])
    if n == 0:
        raise InputError(source, "initial_state", "no blocks")
    if "num_blocks" in data and data["num_blocks"] != n:
        raise InputError(source, "initial_state", f"has {n} poses but num_blocks is {data['num_blocks']!r:.20}")
    _check_states(source, "initial_state", data["initial_state"], n)
    _check_states(source, "final_state", data["final_state"], n)
    if "blocks" in data:
        _check_type(source, "blocks", data["blocks"], list)
        if len(data["blocks"]) != n:
            raise InputError(source, "blocks", f"must list {n} blocks (one per pose), got {len(data['blocks'])}")
        for i, b in enumerate(data["blocks"]):
            _check_type(source, f"blocks[{i}]", b, dict)
            if "size" in b:
                _check_vector(source, f"blocks[{i}].size", b["size"], 2)

    for k, p in enumerate(data["pushes"]):
        key = f"pushes[{k}]"
        _check_type(source, key, p, dict)
        for f in ("start", "direction", "distance", "greedy", "block"):
            if f not in p:
                raise InputError(source, f"{key}.{f}", "missing required field")
        _check_vector(source, f"{key}.start", p["start"], 3)
        _check_vector(source, f"{key}.direction", p["direction"], 2)
        norm = math.hypot(*p["direction"])
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            raise InputError(source, f"{key}.direction", f"must be a unit vector, got length {norm:.9g}")
        _check_type(source, f"{key}.distance", p["distance"], float)
        if p["distance"] < 0:
            raise InputError(source, f"{key}.distance", f"must be >= 0, got {p['distance']!r}")
        if "max_distance" in p:
            _check_type(source, f"{key}.max_distance", p["max_distance"], float)
            if p["distance"] > p["max_distance"] + 1e-6:
                raise InputError(source, f"{key}.distance",
                                 f"{p['distance']!r} exceeds max_distance {p['max_distance']!r}")
        _check_type(source, f"{key}.greedy", p["greedy"], bool)
        _check_type(source, f"{key}.block", p["block"], int)
        if not 0 <= p["block"] < n:
            raise InputError(source, f"{key}.block", f"no block with id {p['block']} (ids are 0..{n - 1})")
        if "cost" in p:
            _check_type(source, f"{key}.cost", p["cost"], float)
        if "state" in p:
            _check_states(source, f"{key}.state", p["state"], n)
    if "problem_fingerprint" in data:
        fp = data["problem_fingerprint"]
        if not (isinstance(fp, str) and len(fp) == 64 and all(c in "0123456789abcdef" for c in fp)):
            raise InputError(source, "problem_fingerprint", f"must be 64 lowercase hex digits, got {fp!r:.60}")
    if "trace" in data:
        _check_type(source, "trace", data["trace"], list)
        for i, row in enumerate(data["trace"]):
            _check_vector(source, f"trace[{i}]", row, 4)
    return data


def read_plan(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a plan file; raises InputError naming the file and field."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(source, "", "no such plan file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "", f"cannot read file: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(source, "", f"invalid JSON: line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    return validate_plan(data, source)


def plan_states(plan: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(initial_state, final_state) of a plan as (n, 3) arrays."""
    return (np.asarray(plan["initial_state"], dtype=np.float64),
            np.asarray(plan["final_state"], dtype=np.float64))


def check_plan_problem(plan: dict[str, Any], problem: Problem, source: str = "<plan>") -> None:
    """Raise InputError (naming the plan file ``source``) unless ``plan`` was made for
    ``problem``: the same name, block count and block sizes and, when the plan records a
    ``problem_fingerprint``, the same fingerprint (older plans without one pass on the rest)."""
    if plan["problem"] != problem.name:
        raise InputError(source, "problem", f"plan is for problem {plan['problem']!r:.60}, "
                                            f"not {problem.name!r:.60}")
    n = len(plan["initial_state"])
    if n != problem.num_blocks:
        raise InputError(source, "initial_state", f"plan has {n} blocks, problem {problem.name!r:.60} has "
                                                  f"{problem.num_blocks}")
    for i, (b, pb) in enumerate(zip(plan.get("blocks", []), problem.blocks)):
        if "size" in b and any(abs(float(u) - float(v)) > 1e-6 for u, v in zip(b["size"], pb.size)):
            raise InputError(source, f"blocks[{i}].size", f"{b['size']} differs from the problem's {list(pb.size)}")
    if "problem_fingerprint" in plan and plan["problem_fingerprint"] != problem_fingerprint(problem):
        raise InputError(source, "problem_fingerprint",
                         f"the problem {problem.name!r:.60} ({problem.source}) differs from the one this plan was "
                         f"made for (blocks, goals, workspace, pusher or initial state changed); plan it again")


def task_from_plan(plan: dict[str, Any], problem_file: str | None = None, source: str = "<plan>") -> Task:
    """The task a plan was made for: its problem file (or ``problem_file``) with the
    plan's initial state (goals resolved against it). Raises InputError naming the plan
    file ``source`` when the problem is not the plan's (:func:`check_plan_problem`)."""
    problem = load_problem(problem_file or plan["problem_file"])
    check_plan_problem(plan, problem, source)
    initial, _ = plan_states(plan)
    return problem.make_task(initial_state=initial)
