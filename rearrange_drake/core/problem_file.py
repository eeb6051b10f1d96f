"""Problem files: the YAML reader and validator that makes a :class:`~.problem.Problem`.

:func:`load_problem` takes a file path or a library name (:func:`library_names`);
:func:`parse_problem` validates a problem given as plain data. Every error is a
:class:`~rearrange_drake.core.errors.ProblemError` naming the file and the key path, e.g.
``problems/x.yaml: goals[0].tolerance: must be > 0, got -1``. Validation draws the initial
state of seed 0 and resolves the goals on it, so that a file that cannot be placed or whose
goals select no blocks fails at load time, not in the middle of a campaign.
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from .colors import default_color
from .data_paths import library_dir
from .errors import ProblemError
from .files import read_yaml
from .goal_groups import resolve_goals
from .initial_states import MAX_BLOCKS, check_feasible, check_state, make_initial_state, placement_groups
from .problem import (INTEGER_PLANNER_FIELDS, KNOWN_LENGTH_UNITS, Block, GoalSpec, InitialSpec, PlannerParams,
                      Problem, Pusher, SurrogateParams, Units, Workspace, check_planner_value)
from .yaml_nodes import YamlNode, excerpt, pose_array, typename


def library_names() -> list[str]:
    """Names of the problems in the library, sorted."""
    d = library_dir()
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []


def resolve_problem_path(name_or_path: str) -> Path:
    """A file path as given, or the library file of that name."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise ProblemError(str(p), "", "no such problem file")
        return p
    candidate = library_dir() / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    names = library_names()
    close = [n for n in names if n.startswith(name_or_path.split("-")[0])][:6]
    hint = f" (did you mean {', '.join(close)}?)" if close else " (run `rearrange problems` for the list)"
    raise ProblemError(name_or_path, "", f"no such problem file or library problem{hint}")


def load_problem(name_or_path: str) -> Problem:
    """Load and validate a problem from a file path or a library name."""
    path = resolve_problem_path(name_or_path)
    data = read_yaml(path, error=ProblemError)
    return parse_problem(data, source=str(path), default_name=path.stem)


def parse_problem(data: Any, *, source: str = "<problem>", default_name: str = "problem") -> Problem:
    """Validate a problem given as plain data (the parsed YAML mapping)."""
    root = YamlNode(data, source, "")
    root.check_keys({"name", "description", "units", "workspace", "pusher", "blocks", "initial",
                     "goals", "planner", "surrogate"},
                    {"units", "workspace", "pusher", "blocks", "initial", "goals"})
    name = root.string("name", default_name)
    description = root.string("description", "")

    # units
    un = root.child("units")
    un.check_keys({"length", "meters_per_unit", "angle"}, {"length", "angle"})
    length = un.string("length")
    if length in KNOWN_LENGTH_UNITS:
        mpu = un.number("meters_per_unit", KNOWN_LENGTH_UNITS[length], positive=True)
        if not math.isclose(mpu, KNOWN_LENGTH_UNITS[length]):
            raise un.fail("meters_per_unit", f"{length} is {KNOWN_LENGTH_UNITS[length]} m, got {mpu:g}")
    else:
        mpu = un.number("meters_per_unit", positive=True)
    angle = un.string("angle", choices=("deg", "rad"))
    units = Units(length=length, meters_per_unit=mpu, angle=angle)
    ascale = math.pi / 180.0 if angle == "deg" else 1.0

    # workspace
    wn = root.child("workspace")
    wn.check_keys({"size", "out_of_bounds"}, {"size", "out_of_bounds"})
    w, h = wn.vector("size", 2)
    if w <= 0 or h <= 0:
        raise wn.fail("size", f"must be positive, got [{w:g}, {h:g}]")
    oob = wn.number("out_of_bounds", nonneg=True)
    if 2 * oob >= min(w, h):
        raise wn.fail("out_of_bounds", f"band {oob:g} leaves no inner region in a {w:g} x {h:g} workspace")
    workspace = Workspace(w, h, oob)

    # pusher
    pn = root.child("pusher")
    pn.require_mapping()
    shape = pn.string("shape", choices=("fence", "square"))
    if shape == "fence":
        pn.check_keys({"shape", "length", "thickness"}, {"shape", "length", "thickness"})
        pusher = Pusher("fence", pn.number("length", positive=True), pn.number("thickness", positive=True))
    else:
        pn.check_keys({"shape", "size"}, {"shape", "size"})
        s = pn.number("size", positive=True)
        pusher = Pusher("square", s, s)
    if max(pusher.length, pusher.thickness) >= min(w, h) / 2:
        raise pn.fail("", "pusher is as large as half the workspace")

    blocks = _parse_blocks(root.child("blocks"), workspace)
    n = len(blocks)
    initial = _parse_initial(root.child("initial"), n, ascale, workspace, blocks)
    planner = _parse_planner(root.child("planner")) if root.has("planner") else PlannerParams()
    goal_specs = _parse_goals(root.child("goals"), blocks, ascale, workspace,
                              _centre_reach(workspace, blocks, initial, planner.block_region), planner.block_region)
    surrogate = _parse_surrogate(root.child("surrogate")) if root.has("surrogate") else SurrogateParams()

    problem = Problem(name=name, source=source, units=units, workspace=workspace, pusher=pusher,
                      blocks=blocks, initial=initial, goal_specs=goal_specs, planner=planner,
                      surrogate=surrogate, description=description)
    # valid or not from the file, not from a seed: block count, regions, packing factors
    # (a seed that still cannot be placed is that run's PlacementError, not bad input)
    check_feasible(problem)
    if initial.mode == "poses":
        check_state(problem, initial.poses, key="initial.poses")
    # goal selectors must resolve on some state (e.g. the class exists, rest is non-empty)
    resolve_goals(problem, _probe_state(problem))
    return problem


def _probe_state(problem: Problem) -> np.ndarray:
    """A state to resolve the goal selectors on at load time: the file's poses, the packed
    cluster of seed 0 (which fails for every seed when it does not fit), or for ``random``
    each block at its region's centre (which blocks a selector takes does not depend on
    where they are; nothing is placed)."""
    if problem.initial.mode != "random":
        return make_initial_state(problem, np.random.default_rng(0))
    state = np.zeros((problem.num_blocks, 3))
    for _, (xmin, xmax, ymin, ymax), members in placement_groups(problem):
        state[members, 0], state[members, 1] = (xmin + xmax) / 2, (ymin + ymax) / 2
    return state


def _parse_blocks(bn: YamlNode, ws: Workspace) -> tuple[Block, ...]:
    bn.check_keys({"size", "symmetry", "classes", "list"})
    size = bn.vector("size", 2, (4.0, 4.0))
    if min(size) <= 0:
        raise bn.fail("size", f"must be positive, got {list(size)}")
    symmetry = bn.integer("symmetry", 4 if size[0] == size[1] else 2, lo=1)
    if bn.has("classes") == bn.has("list"):
        raise bn.fail("", "give exactly one of 'classes' (counts per class) or 'list' (one entry per block)")
    out: list[Block] = []
    if bn.has("classes"):
        first: dict[str, str] = {}  # class name -> key path of its entry
        for item in bn.child("classes").items():
            item.check_keys({"name", "color", "count"}, {"name", "count"})
            cname = item.string("name")
            if cname in first:
                raise item.fail("name", f"class {excerpt(cname)} is already defined at {first[cname]}")
            first[cname] = item.path
            color = item.string("color", default_color(cname))
            count = item.integer("count", lo=1)
            if len(out) + count > MAX_BLOCKS:
                raise item.fail("count", f"{len(out) + count} blocks in all; a problem may have at most {MAX_BLOCKS}")
            for _ in range(count):
                out.append(Block(len(out), cname, color, size, symmetry))
    else:
        for i, item in enumerate(bn.child("list").items()):
            item.check_keys({"id", "class", "color", "size", "symmetry"}, {"class"})
            bid = item.integer("id", i, lo=0)
            if bid != i:
                raise item.fail("id", f"block ids must be 0, 1, 2, ... in order; expected {i}, got {bid}")
            cname = item.string("class")
            bsize = item.vector("size", 2, size)
            if min(bsize) <= 0:
                raise item.fail("size", f"must be positive, got {list(bsize)}")
            out.append(Block(i, cname, item.string("color", default_color(cname)), bsize,
                             item.integer("symmetry", 4 if bsize[0] == bsize[1] else 2, lo=1)))
    if not out:
        raise bn.fail("", "no blocks")
    return tuple(out)


def _parse_region(node: YamlNode, key: str, ws: Workspace) -> tuple[float, float, float, float]:
    if node.has(key) and node.data[key] == "inner":
        return ws.inner_bounds
    r = node.vector(key, 4)
    xmin, xmax, ymin, ymax = r
    bx = ws.bounds
    if not (xmin < xmax and ymin < ymax):
        raise node.fail(key, f"must be [xmin, xmax, ymin, ymax] with min < max, got {list(r)}")
    if xmin < bx[0] or xmax > bx[1] or ymin < bx[2] or ymax > bx[3]:
        raise node.fail(key, f"region {list(r)} is outside the workspace {list(bx)}")
    return r


def _parse_initial(node: YamlNode, n: int, ascale: float, ws: Workspace, blocks) -> InitialSpec:
    node.check_keys({"poses", "random", "packed"})
    modes = [k for k in ("poses", "random", "packed") if node.has(k)]
    if len(modes) != 1:
        raise node.fail("", "give exactly one of 'poses', 'random' or 'packed'")
    mode = modes[0]
    if mode == "poses":
        return InitialSpec("poses", poses=pose_array(node, "poses", n, ascale))
    sub = node.child(mode)
    if sub.data is None:
        sub = YamlNode({}, sub.source, sub.path)
    if mode == "random":
        sub.check_keys({"region", "packing_factor", "max_attempts", "class_regions"})
        if sub.has("region") and sub.has("packing_factor"):
            raise sub.fail("", "give 'region' or 'packing_factor', not both")
        if sub.has("class_regions") and sub.has("packing_factor"):
            raise sub.fail("", "give 'class_regions' or 'packing_factor', not both")
        region = _parse_region(sub, "region", ws) if sub.has("region") else ws.inner_bounds
        pf = sub.number("packing_factor", None, positive=True, hi=1.0) if sub.has("packing_factor") else None
        class_regions = (_parse_class_regions(sub.child("class_regions"), ws, blocks)
                         if sub.has("class_regions") else None)
        return InitialSpec("random", region=region, packing_factor=pf,
                           max_attempts=sub.integer("max_attempts", 500000, lo=1),
                           class_regions=class_regions)
    sub.check_keys({"region", "gap"})
    region = _parse_region(sub, "region", ws) if sub.has("region") else ws.inner_bounds
    return InitialSpec("packed", region=region, gap=sub.number("gap", 0.0, nonneg=True))


def _parse_class_regions(node: YamlNode, ws: Workspace, blocks) -> dict[str, tuple[float, float, float, float]]:
    """``class_regions``: a non-empty mapping of existing class names to regions."""
    if not isinstance(node.data, dict) or not node.data:
        raise ProblemError(node.source, node.path,
                           f"must be a non-empty mapping of class name to [xmin, xmax, ymin, ymax], "
                           f"got {typename(node.data)}")
    classes = {b.cls for b in blocks}
    out = {}
    for name in node.data:
        if not isinstance(name, str) or name not in classes:
            raise node.fail(name if isinstance(name, str) and len(name) <= 60 else excerpt(name),
                            f"no blocks of class {excerpt(name)} (classes: {', '.join(sorted(classes))})")
        out[name] = _parse_region(node, name, ws)
    return out


def _centre_reach(ws: Workspace, blocks, initial: InitialSpec, block_region: str) -> tuple[float, ...]:
    """A box (xmin, xmax, ymin, ymax) that holds every block centre a push can make.

    Pushed blocks must stay inside the block region (``block_region``: the inner region or
    the whole workspace); a block that starts past it may move but reach no further out
    (plus 1% of the smallest block side of slack), and a centre is at least half the
    smallest block side inside its footprint. So the box is the region grown by the
    largest start excursion and slack, shrunk by that half side: a bound, never tighter
    than the truth.
    """
    rx0, rx1, ry0, ry1 = ws.inner_bounds if block_region == "inner" else ws.bounds
    sides = [min(b.size) for b in blocks]
    if initial.mode == "poses":
        boxes = []
        for (x, y, th), b in zip(initial.poses, blocks):
            ca, sa = abs(math.cos(th)), abs(math.sin(th))
            ex = 0.5 * (b.size[0] * ca + b.size[1] * sa)
            ey = 0.5 * (b.size[0] * sa + b.size[1] * ca)
            boxes.append((x - ex, x + ex, y - ey, y + ey))
    else:
        boxes = [initial.region or ws.inner_bounds, *(initial.class_regions or {}).values()]
    grow = max(max(0.0, rx0 - b[0], b[1] - rx1, ry0 - b[2], b[3] - ry1) for b in boxes)
    m = grow + 0.01 * min(sides) + 1e-9 - 0.5 * min(sides)
    x0, x1, y0, y1 = rx0 - m, rx1 + m, ry0 - m, ry1 + m
    if x0 > x1:
        x0 = x1 = (rx0 + rx1) / 2
    if y0 > y1:
        y0 = y1 = (ry0 + ry1) / 2
    return x0, x1, y0, y1


def _check_reachable(item: YamlNode, j: int, p, weights, tol: float, reach, ws: Workspace,
                     block_region: str) -> None:
    """Raise unless some block centre in ``reach`` can be within ``tol`` of goal point ``p``
    (weighted distance, angle left out: it only adds)."""
    x0, x1, y0, y1 = reach
    dx = max(x0 - p[0], 0.0, p[0] - x1)
    dy = max(y0 - p[1], 0.0, p[1] - y1)
    if math.sqrt(weights[0] * dx * dx + weights[1] * dy * dy) <= tol:
        return
    ix0, ix1, iy0, iy1 = ws.inner_bounds
    in_band = not (ix0 <= p[0] <= ix1 and iy0 <= p[1] <= iy1)
    where, hint = "is out of every block's reach", ""
    if in_band and block_region == "inner":
        where = "is in the out-of-bounds band, where blocks may not go"
        hint = " (planner.block_region: workspace lets blocks into the band)"
    raise item.fail(f"points[{j}]", f"goal ({p[0]:g}, {p[1]:g}) {where}: block centres stay within "
                                    f"x {x0:.4g}..{x1:.4g}, y {y0:.4g}..{y1:.4g}, more than the "
                                    f"tolerance {tol:g} away{hint}")


def _parse_goals(node: YamlNode, blocks, ascale: float, ws: Workspace, reach, block_region: str
                 ) -> tuple[GoalSpec, ...]:
    """``goals``: each a selector, points and distance settings; a point that no block can come
    within tolerance of (see :func:`_centre_reach`) is refused."""
    classes = {b.cls for b in blocks}
    out = []
    items = node.items()
    if not items:
        raise node.fail("", "no goals")
    for item in items:
        item.check_keys({"blocks", "type", "points", "weights", "tolerance", "capacity"},
                        {"blocks", "type", "points", "tolerance"})
        kind = item.string("type", choices=("euclidean", "assignment"))
        sel = item.child("blocks")
        if sel.data in ("all", "rest"):
            selector, value = sel.data, None
        else:
            sel.check_keys({"ids", "class", "nearest_to"})
            if len(sel.data) != 1:
                raise sel.fail("", "give one of 'ids', 'class', 'nearest_to' (or the word all or rest)")
            selector = next(iter(sel.data))
            value = sel.data[selector]
            if selector == "class":
                if not isinstance(value, str) or value not in classes:
                    raise sel.fail("class", f"no blocks of class {excerpt(value)} "
                                            f"(classes: {', '.join(sorted(classes))})")
            elif selector == "ids":
                if (not isinstance(value, list) or not value
                        or any(isinstance(i, bool) or not isinstance(i, int) for i in value)):
                    raise sel.fail("ids", f"must be a non-empty list of block ids, got {excerpt(value)}")
                bad = [i for i in value if not 0 <= i < len(blocks)]
                if bad:
                    raise sel.fail("ids", f"no block with id {bad[0]} (ids are 0..{len(blocks) - 1})")
                if len(set(value)) != len(value):
                    raise sel.fail("ids", "lists a block twice")
                value = tuple(value)
            else:
                value = sel.vector("nearest_to", 2)
        points = pose_array(item, "points", -1, ascale)
        if len(points) == 0:
            raise item.fail("points", "no goal points")
        weights = item.vector("weights", 3, (1.0, 1.0, 0.0))
        if min(weights) < 0 or max(weights) == 0:
            raise item.fail("weights", f"must be >= 0 and not all zero, got {list(weights)}")
        tol = item.number("tolerance", positive=True)
        xmin, xmax, ymin, ymax = ws.bounds
        for j, p in enumerate(points):
            if not (xmin <= p[0] <= xmax and ymin <= p[1] <= ymax):
                raise item.fail(f"points[{j}]", f"goal ({p[0]:g}, {p[1]:g}) is outside the workspace {list(ws.bounds)}")
            _check_reachable(item, j, p, weights, tol, reach, ws, block_region)
        cap = item.data.get("capacity", "unlimited" if (kind == "euclidean" and len(points) == 1) else 1)
        if kind == "euclidean":
            if item.has("capacity"):
                raise item.fail("capacity", "only for type: assignment")
            unlimited = len(points) == 1
        else:
            if cap == "unlimited":
                unlimited = True
            elif isinstance(cap, int) and not isinstance(cap, bool) and cap >= 1:
                unlimited = False
                points = np.repeat(points, cap, axis=0)
            else:
                raise item.fail("capacity", f"must be a positive integer or 'unlimited', got {excerpt(cap)}")
        out.append(GoalSpec(item.path, selector, value, kind, points, weights, tol, unlimited))
    return tuple(out)


def _parse_planner(node: YamlNode) -> PlannerParams:
    """``planner``: any of the :class:`PlannerParams` fields, each checked by
    :func:`~rearrange_drake.core.problem.check_planner_value`; numbers are stored as floats."""
    keys = [f.name for f in fields(PlannerParams)]
    node.check_keys(set(keys))
    values = {}
    for key in keys:
        if not node.has(key):
            continue
        value = node.data[key]
        try:
            check_planner_value(key, value)
        except ValueError as exc:
            head, got, _ = str(exc).rpartition(", got ")  # echo the value as a short excerpt
            raise node.fail(key, f"{head}, got {excerpt(value)}" if got else str(exc)) from None
        values[key] = (float(value) if isinstance(value, (int, float)) and not isinstance(value, bool)
                        and key not in INTEGER_PLANNER_FIELDS else value)
    return PlannerParams(**values)


def _parse_surrogate(node: YamlNode) -> SurrogateParams:
    node.check_keys({"pusher_friction", "block_friction", "step", "iterations"})
    d = SurrogateParams()
    return SurrogateParams(
        pusher_friction=node.number("pusher_friction", d.pusher_friction, nonneg=True),
        block_friction=node.number("block_friction", d.block_friction, nonneg=True),
        step=node.number("step", None, positive=True) if node.has("step") else None,
        iterations=node.integer("iterations", d.iterations, lo=1),
    )
