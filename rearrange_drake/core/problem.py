"""Problem model: workspace, pusher, blocks, goals and planner parameters.

A problem file is YAML (loaded with ``yaml.safe_load``); see ``problems/README.md``
for the schema. Lengths are in the file's ``units.length`` unit throughout the
planar core; angles in files are in ``units.angle`` (``deg`` or ``rad``) and are
radians everywhere in code. The workspace is centred at the origin.

Use :func:`load_problem` for a path or library name, :meth:`Problem.make_task`
to draw an initial state from a seed and resolve the goals into a :class:`Task`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .data_paths import library_dir
from .errors import ProblemError
from .files import read_yaml
from .geometry import box_corners, boxes_overlap, first_free_pose

KNOWN_LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
VELOCITY_SETS = ("nesw", "oct", "com")
BLOCK_REGIONS = ("inner", "workspace")  # where pushed blocks must stay (PlannerParams.block_region)


# --------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Units:
    """Length unit of the problem (``length``) and its size in metres."""

    length: str = "unit"
    meters_per_unit: float = 0.00635
    angle: str = "deg"


@dataclass(frozen=True)
class Workspace:
    """A ``width`` x ``height`` rectangle centred at the origin.

    The outer band of thickness ``out_of_bounds`` is the virtual out-of-bounds
    region: the pusher may start there and blocks may pass through it, but no
    block may leave the full rectangle.
    """

    width: float
    height: float
    out_of_bounds: float

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Full workspace (xmin, xmax, ymin, ymax)."""
        return (-self.width / 2, self.width / 2, -self.height / 2, self.height / 2)

    @property
    def inner_bounds(self) -> tuple[float, float, float, float]:
        """The region inside the out-of-bounds band (xmin, xmax, ymin, ymax)."""
        b = self.out_of_bounds
        return (-self.width / 2 + b, self.width / 2 - b, -self.height / 2 + b, self.height / 2 - b)

    @property
    def inner_area(self) -> float:
        return (self.width - 2 * self.out_of_bounds) * (self.height - 2 * self.out_of_bounds)


@dataclass(frozen=True)
class Pusher:
    """Pusher footprint: ``length`` across the push direction, ``thickness`` along it.

    ``shape`` is ``fence`` or ``square`` (then length == thickness).
    """

    shape: str = "fence"
    length: float = 3.0
    thickness: float = 0.5


@dataclass(frozen=True)
class Block:
    """One block: id (its index), class name, display colour, size (x, y) and symmetry order."""

    id: int
    cls: str
    color: str
    size: tuple[float, float]
    symmetry: int


@dataclass(frozen=True)
class GoalGroup:
    """A resolved goal over a set of blocks.

    ``slots`` (k x 3: x, y, theta rad) are goal poses. With ``unlimited`` each block
    takes its nearest slot (weighted Euclidean to a shared point); otherwise the
    blocks are matched one-to-one to slots by linear assignment (k >= blocks).
    A block is at goal when its weighted distance to its slot is <= ``tolerance``.
    """

    block_ids: tuple[int, ...]
    slots: np.ndarray
    weights: tuple[float, float, float]
    tolerance: float
    unlimited: bool
    kind: str  # "euclidean" or "assignment", as written in the file


@dataclass(frozen=True)
class PlannerParams:
    """The per-problem planner parameters that the paper tunes (section VI-B).

    ``greedy_probability`` is the plain policy's chance of a greedy action (the
    paper's section VI "epsilon"); ILS anneals the chance of a *random* action
    from ``rho0`` (Algorithm 2). Distances are pusher travel in length units.
    """

    velocity_set: str = "nesw"
    greedy_distance: float = 20.0
    random_distance: float = 8.0
    greedy_probability: float = 0.85
    rho0: float = 1.7
    time_limit_s: float = 20.0
    local_search_steps: int = 50
    prepush_clearance: float | None = None  # None: 5% of the smallest block side
    # where pushed blocks must stay: "inner" (only the pusher may enter the
    # out-of-bounds band: the paper's purpose for it) or "workspace" (blocks may enter
    # the band too); see surrogate.engine.block_bounds
    block_region: str = "inner"


@dataclass(frozen=True)
class SurrogateParams:
    """Settings of the planar quasi-static push surrogate (length units)."""

    pusher_friction: float = 0.3
    block_friction: float = 0.3
    step: float | None = None  # pusher travel per substep; None: min(5% of the smallest block side, tightest tolerance)
    iterations: int = 2


@dataclass(frozen=True)
class InitialSpec:
    """How the initial state is made.

    ``mode``: ``poses`` (explicit, block-id order), ``random`` (uniform, non-overlapping,
    random orientation, inside ``region`` or a centred square sized for
    ``packing_factor``), or ``packed`` (a tight mixed grid cluster, shuffled by seed).
    In ``random`` mode, ``class_regions`` (class name -> (xmin, xmax, ymin, ymax)) puts
    the blocks of each listed class in their own region ("pre-sorted"); blocks of
    other classes go in ``region``.
    """

    mode: str
    poses: np.ndarray | None = None
    region: tuple[float, float, float, float] | None = None
    packing_factor: float | None = None
    gap: float = 0.0
    max_attempts: int = 500000
    class_regions: dict[str, tuple[float, float, float, float]] | None = None


@dataclass(frozen=True)
class GoalSpec:
    """A goal as written in the file, before blocks are resolved against a state."""

    key: str  # key path, for error messages
    selector: str  # "ids", "class", "nearest_to", "rest", "all"
    selector_value: Any
    kind: str  # "euclidean" | "assignment"
    points: np.ndarray
    weights: tuple[float, float, float]
    tolerance: float
    unlimited: bool


@dataclass(frozen=True)
class Problem:
    """A rearrangement problem as loaded from a file (goals not yet resolved)."""

    name: str
    source: str
    units: Units
    workspace: Workspace
    pusher: Pusher
    blocks: tuple[Block, ...]
    initial: InitialSpec
    goal_specs: tuple[GoalSpec, ...]
    planner: PlannerParams = field(default_factory=PlannerParams)
    surrogate: SurrogateParams = field(default_factory=SurrogateParams)
    description: str = ""

    @property
    def num_blocks(self) -> int:
        return len(self.blocks)

    @property
    def packing_factor(self) -> float:
        """Total block area / area inside the out-of-bounds band."""
        return sum(b.size[0] * b.size[1] for b in self.blocks) / self.workspace.inner_area

    @property
    def block_sizes(self) -> np.ndarray:
        return np.array([b.size for b in self.blocks], dtype=np.float64)

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """Draw (or return) the initial state, an (n, 3) array of x, y, theta [rad]."""
        return make_initial_state(self, rng)

    def make_task(self, seed_or_rng: int | np.random.Generator | None = 0,
                  initial_state: np.ndarray | None = None) -> "Task":
        """Draw the initial state from the seed (unless given) and resolve the goals."""
        rng = np.random.default_rng(seed_or_rng) if not isinstance(seed_or_rng, np.random.Generator) else seed_or_rng
        state = self.initial_state(rng) if initial_state is None else np.asarray(initial_state, dtype=np.float64)
        check_state(self, state)
        return Task(problem=self, initial_state=state, goals=resolve_goals(self, state))

    def with_planner(self, **changes: Any) -> "Problem":
        """A copy with some planner parameters replaced."""
        return replace(self, planner=replace(self.planner, **changes))


@dataclass(frozen=True)
class Task:
    """A problem instance: a concrete initial state and resolved goal groups."""

    problem: Problem
    initial_state: np.ndarray
    goals: tuple[GoalGroup, ...]


# --------------------------------------------------------------------------- reading YAML
class _Node:
    """Typed access to a YAML mapping with key paths for error messages."""

    def __init__(self, data: Any, source: str, path: str):
        self.data = data
        self.source = source
        self.path = path

    def fail(self, key: str, message: str) -> ProblemError:
        return ProblemError(self.source, self._join(key), message)

    def _join(self, key: str) -> str:
        if not key:
            return self.path or "(top level)"
        if key.startswith("["):
            return f"{self.path}{key}"
        return f"{self.path}.{key}" if self.path else key

    def require_mapping(self) -> "_Node":
        if not isinstance(self.data, dict):
            raise ProblemError(self.source, self.path or "(top level)",
                               f"must be a mapping, got {_typename(self.data)}")
        return self

    def check_keys(self, allowed: set[str], required: set[str] = frozenset()) -> None:
        self.require_mapping()
        for k in self.data:
            if not isinstance(k, str) or k not in allowed:
                raise self.fail(str(k), f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in sorted(required):
            if k not in self.data:
                raise self.fail(k, "missing required key")

    def has(self, key: str) -> bool:
        return isinstance(self.data, dict) and key in self.data

    def child(self, key: str) -> "_Node":
        return _Node(self.data.get(key), self.source, self._join(key))

    def items(self) -> list["_Node"]:
        if not isinstance(self.data, list):
            raise ProblemError(self.source, self.path, f"must be a list, got {_typename(self.data)}")
        return [_Node(v, self.source, f"{self.path}[{i}]") for i, v in enumerate(self.data)]

    def number(self, key: str, default: Any = ..., *, positive: bool = False, nonneg: bool = False,
               lo: float | None = None, hi: float | None = None) -> float:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, f"must be a finite number, got {v!r}")
        v = float(v)
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, got {v:g}")
        if nonneg and v < 0:
            raise self.fail(key, f"must be >= 0, got {v:g}")
        if lo is not None and v < lo:
            raise self.fail(key, f"must be >= {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise self.fail(key, f"must be <= {hi:g}, got {v:g}")
        return v

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None) -> int:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be an integer, got {v!r}")
        if lo is not None and v < lo:
            raise self.fail(key, f"must be >= {lo}, got {v}")
        return v

    def string(self, key: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def vector(self, key: str, length: int, default: Any = ...) -> tuple[float, ...]:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if (not isinstance(v, list) or len(v) != length
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)):
            raise self.fail(key, f"must be a list of {length} numbers, got {v!r}")
        return tuple(float(x) for x in v)


def _typename(v: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", type(None): "nothing"}.get(type(v), type(v).__name__)


def _pose_array(node: _Node, key: str, rows: int, angle_scale: float) -> np.ndarray:
    items = node.child(key).items()
    if rows >= 0 and len(items) != rows:
        raise node.fail(key, f"must have {rows} poses, got {len(items)}")
    out = np.zeros((len(items), 3))
    for i, item in enumerate(items):
        v = item.data
        if (not isinstance(v, list) or len(v) not in (2, 3)
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)):
            raise ProblemError(item.source, item.path, f"must be [x, y] or [x, y, theta], got {v!r}")
        out[i, :len(v)] = v
    out[:, 2] *= angle_scale
    return out


# --------------------------------------------------------------------------- loading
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
    root = _Node(data, source, "")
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
    goal_specs = _parse_goals(root.child("goals"), blocks, ascale, workspace)
    planner = _parse_planner(root.child("planner"), ascale) if root.has("planner") else PlannerParams()
    surrogate = _parse_surrogate(root.child("surrogate")) if root.has("surrogate") else SurrogateParams()

    problem = Problem(name=name, source=source, units=units, workspace=workspace, pusher=pusher,
                      blocks=blocks, initial=initial, goal_specs=goal_specs, planner=planner,
                      surrogate=surrogate, description=description)
    if initial.mode == "poses":
        check_state(problem, initial.poses, key="initial.poses")
    if initial.mode in ("random", "packed"):
        # fail at load time, not in the middle of a campaign, when a packing cannot be placed
        make_initial_state(problem, np.random.default_rng(0))
    # goal selectors must resolve on some state (e.g. the class exists, rest is non-empty)
    resolve_goals(problem, _probe_state(problem))
    return problem


def _probe_state(problem: Problem) -> np.ndarray:
    if problem.initial.mode == "poses":
        return problem.initial.poses
    return make_initial_state(problem, np.random.default_rng(0))


def _parse_blocks(bn: _Node, ws: Workspace) -> tuple[Block, ...]:
    bn.check_keys({"size", "symmetry", "classes", "list"})
    size = bn.vector("size", 2, (4.0, 4.0))
    if min(size) <= 0:
        raise bn.fail("size", f"must be positive, got {list(size)}")
    symmetry = bn.integer("symmetry", 4 if size[0] == size[1] else 2, lo=1)
    if bn.has("classes") == bn.has("list"):
        raise bn.fail("", "give exactly one of 'classes' (counts per class) or 'list' (one entry per block)")
    out: list[Block] = []
    if bn.has("classes"):
        for item in bn.child("classes").items():
            item.check_keys({"name", "color", "count"}, {"name", "count"})
            cname = item.string("name")
            color = item.string("color", _default_color(cname))
            count = item.integer("count", lo=1)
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
            out.append(Block(i, cname, item.string("color", _default_color(cname)), bsize,
                             item.integer("symmetry", 4 if bsize[0] == bsize[1] else 2, lo=1)))
    if not out:
        raise bn.fail("", "no blocks")
    return tuple(out)


_COLORS = {"red": "#d62728", "blue": "#1f77b4", "green": "#2ca02c", "yellow": "#e8c81a",
           "orange": "#ff7f0e", "purple": "#9467bd", "grey": "#7f7f7f", "gray": "#7f7f7f",
           "black": "#222222", "pink": "#e377c2", "cyan": "#17becf", "brown": "#8c564b"}


def _default_color(cname: str) -> str:
    return _COLORS.get(cname.lower(), "#7f7f7f")


def _parse_region(node: _Node, key: str, ws: Workspace) -> tuple[float, float, float, float]:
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


def _parse_initial(node: _Node, n: int, ascale: float, ws: Workspace, blocks) -> InitialSpec:
    node.check_keys({"poses", "random", "packed"})
    modes = [k for k in ("poses", "random", "packed") if node.has(k)]
    if len(modes) != 1:
        raise node.fail("", "give exactly one of 'poses', 'random' or 'packed'")
    mode = modes[0]
    if mode == "poses":
        return InitialSpec("poses", poses=_pose_array(node, "poses", n, ascale))
    sub = node.child(mode)
    if sub.data is None:
        sub = _Node({}, sub.source, sub.path)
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


def _parse_class_regions(node: _Node, ws: Workspace, blocks) -> dict[str, tuple[float, float, float, float]]:
    """``class_regions``: a non-empty mapping of existing class names to regions."""
    if not isinstance(node.data, dict) or not node.data:
        raise ProblemError(node.source, node.path,
                           f"must be a non-empty mapping of class name to [xmin, xmax, ymin, ymax], "
                           f"got {_typename(node.data)}")
    classes = {b.cls for b in blocks}
    out = {}
    for name in node.data:
        if not isinstance(name, str) or name not in classes:
            raise node.fail(str(name), f"no blocks of class {name!r} (classes: {', '.join(sorted(classes))})")
        out[name] = _parse_region(node, name, ws)
    return out


def _parse_goals(node: _Node, blocks, ascale: float, ws: Workspace) -> tuple[GoalSpec, ...]:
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
                if value not in classes:
                    raise sel.fail("class", f"no blocks of class {value!r} (classes: {', '.join(sorted(classes))})")
            elif selector == "ids":
                if (not isinstance(value, list) or not value
                        or any(isinstance(i, bool) or not isinstance(i, int) for i in value)):
                    raise sel.fail("ids", f"must be a non-empty list of block ids, got {value!r}")
                bad = [i for i in value if not 0 <= i < len(blocks)]
                if bad:
                    raise sel.fail("ids", f"no block with id {bad[0]} (ids are 0..{len(blocks) - 1})")
                if len(set(value)) != len(value):
                    raise sel.fail("ids", "lists a block twice")
                value = tuple(value)
            else:
                value = sel.vector("nearest_to", 2)
        points = _pose_array(item, "points", -1, ascale)
        if len(points) == 0:
            raise item.fail("points", "no goal points")
        xmin, xmax, ymin, ymax = ws.bounds
        for j, p in enumerate(points):
            if not (xmin <= p[0] <= xmax and ymin <= p[1] <= ymax):
                raise item.fail(f"points[{j}]", f"goal ({p[0]:g}, {p[1]:g}) is outside the workspace {list(ws.bounds)}")
        weights = item.vector("weights", 3, (1.0, 1.0, 0.0))
        if min(weights) < 0 or max(weights) == 0:
            raise item.fail("weights", f"must be >= 0 and not all zero, got {list(weights)}")
        tol = item.number("tolerance", positive=True)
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
                raise item.fail("capacity", f"must be a positive integer or 'unlimited', got {cap!r}")
        out.append(GoalSpec(item.path, selector, value, kind, points, weights, tol, unlimited))
    return tuple(out)


def _parse_planner(node: _Node, ascale: float) -> PlannerParams:
    node.check_keys({"velocity_set", "greedy_distance", "random_distance", "greedy_probability",
                     "rho0", "time_limit_s", "local_search_steps", "prepush_clearance", "block_region"})
    d = PlannerParams()
    clearance = node.number("prepush_clearance", None, nonneg=True) if node.has("prepush_clearance") else None
    return PlannerParams(
        velocity_set=node.string("velocity_set", d.velocity_set, choices=VELOCITY_SETS),
        greedy_distance=node.number("greedy_distance", d.greedy_distance, positive=True),
        random_distance=node.number("random_distance", d.random_distance, positive=True),
        greedy_probability=node.number("greedy_probability", d.greedy_probability, lo=0.0, hi=1.0),
        rho0=node.number("rho0", d.rho0, positive=True),
        time_limit_s=node.number("time_limit_s", d.time_limit_s, positive=True),
        local_search_steps=node.integer("local_search_steps", d.local_search_steps, lo=1),
        prepush_clearance=clearance,
        block_region=node.string("block_region", d.block_region, choices=BLOCK_REGIONS),
    )


def _parse_surrogate(node: _Node) -> SurrogateParams:
    node.check_keys({"pusher_friction", "block_friction", "step", "iterations"})
    d = SurrogateParams()
    return SurrogateParams(
        pusher_friction=node.number("pusher_friction", d.pusher_friction, nonneg=True),
        block_friction=node.number("block_friction", d.block_friction, nonneg=True),
        step=node.number("step", None, positive=True) if node.has("step") else None,
        iterations=node.integer("iterations", d.iterations, lo=1),
    )


# --------------------------------------------------------------------------- states and goals
def check_state(problem: Problem, state: np.ndarray, key: str = "state", tolerance: float = 1e-6) -> None:
    """Raise ProblemError if ``state`` has the wrong shape, a block outside the workspace,
    or two blocks overlapping by more than ``tolerance`` (length units)."""
    state = np.asarray(state, dtype=np.float64)
    n = problem.num_blocks
    if state.shape != (n, 3) or not np.all(np.isfinite(state)):
        raise ProblemError(problem.source, key, f"must be {n} finite poses [x, y, theta], got shape {state.shape}")
    sizes = problem.block_sizes
    xmin, xmax, ymin, ymax = problem.workspace.bounds
    for i in range(n):
        c = box_corners(state[i], sizes[i])
        if c[:, 0].min() < xmin - tolerance or c[:, 0].max() > xmax + tolerance \
                or c[:, 1].min() < ymin - tolerance or c[:, 1].max() > ymax + tolerance:
            raise ProblemError(problem.source, f"{key}[{i}]",
                               f"block {i} at ({state[i, 0]:g}, {state[i, 1]:g}) is outside the workspace")
    for i in range(n):
        for j in range(i + 1, n):
            if boxes_overlap(state[i], sizes[i], state[j], sizes[j], tolerance):
                raise ProblemError(problem.source, f"{key}[{j}]", f"block {j} overlaps block {i}")


def resolve_goals(problem: Problem, state: np.ndarray) -> tuple[GoalGroup, ...]:
    """Turn the goal specs into goal groups with concrete block ids for this initial state."""
    n = problem.num_blocks
    taken: dict[int, str] = {}
    groups: list[tuple[GoalSpec, tuple[int, ...]]] = []
    deferred_rest = []
    for spec in problem.goal_specs:
        if spec.selector == "rest":
            deferred_rest.append(spec)
            continue
        if spec.selector == "all":
            ids = tuple(range(n))
        elif spec.selector == "class":
            ids = tuple(b.id for b in problem.blocks if b.cls == spec.selector_value)
        elif spec.selector == "ids":
            ids = tuple(spec.selector_value)
        else:  # nearest_to
            p = np.asarray(spec.selector_value)
            free = [i for i in range(n) if i not in taken]
            ids = (min(free, key=lambda i: float(np.hypot(*(state[i, :2] - p)))),)
        for i in ids:
            if i in taken:
                raise ProblemError(problem.source, spec.key, f"block {i} already has a goal in {taken[i]}")
            taken[i] = spec.key
        groups.append((spec, ids))
    if len(deferred_rest) > 1:
        raise ProblemError(problem.source, deferred_rest[1].key, "only one goal may select 'rest'")
    for spec in deferred_rest:
        ids = tuple(i for i in range(n) if i not in taken)
        if not ids:
            raise ProblemError(problem.source, spec.key, "'rest' selects no blocks")
        for i in ids:
            taken[i] = spec.key
        groups.append((spec, ids))

    out = []
    for spec, ids in groups:
        if spec.kind == "euclidean":
            if spec.unlimited:
                out.append(GoalGroup(ids, spec.points.copy(), spec.weights, spec.tolerance, True, "euclidean"))
            else:
                if len(spec.points) != len(ids):
                    raise ProblemError(problem.source, f"{spec.key}.points",
                                       f"type euclidean needs one point per block or one shared point: "
                                       f"{len(ids)} blocks, {len(spec.points)} points")
                for i, p in zip(ids, spec.points):  # one group per block: fixed goal
                    out.append(GoalGroup((i,), p[None, :].copy(), spec.weights, spec.tolerance, True, "euclidean"))
        else:
            if not spec.unlimited and len(spec.points) < len(ids):
                raise ProblemError(problem.source, f"{spec.key}.points",
                                   f"assignment has {len(spec.points)} goal slots for {len(ids)} blocks")
            out.append(GoalGroup(ids, spec.points.copy(), spec.weights, spec.tolerance, spec.unlimited, "assignment"))
    return tuple(out)


def blocks_without_goal(problem: Problem, goals: tuple[GoalGroup, ...]) -> list[int]:
    """Ids of blocks that no goal constrains (free to end anywhere)."""
    has = {i for g in goals for i in g.block_ids}
    return [i for i in range(problem.num_blocks) if i not in has]


# --------------------------------------------------------------------------- initial states
def make_initial_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """Draw the initial state described by ``problem.initial`` with ``rng``."""
    spec = problem.initial
    if spec.mode == "poses":
        return spec.poses.copy()
    if spec.mode == "packed":
        return _packed_state(problem, rng)
    return _random_state(problem, rng)


def _random_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    spec = problem.initial
    sizes = problem.block_sizes
    n = len(sizes)
    if spec.packing_factor is not None:
        area = float(np.sum(sizes[:, 0] * sizes[:, 1])) / spec.packing_factor
        xmin, xmax, ymin, ymax = problem.workspace.inner_bounds
        side = math.sqrt(area)
        if side > min(xmax - xmin, ymax - ymin) + 1e-9:
            raise ProblemError(problem.source, "initial.random.packing_factor",
                               f"{spec.packing_factor:g} needs a {side:.3g} square region, larger than the inner region")
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        region = (cx - side / 2, cx + side / 2, cy - side / 2, cy + side / 2)
        key = "initial.random.packing_factor"
    else:
        region = spec.region
        key = "initial.random.region"
    # per-block regions: a class's own region (class_regions) or the common one
    class_regions = spec.class_regions or {}
    block_regions = [class_regions.get(b.cls, region) for b in problem.blocks]
    # random sequential placement; when one block jams (no free spot in ``per_block``
    # tries), start the whole placement again, up to ``max_attempts`` tries in all
    per_block = 320
    attempts = 0
    while True:
        state = np.zeros((n, 3))
        for i in range(n):
            xmin, xmax, ymin, ymax = block_regions[i]
            for _ in range(per_block // 32):
                attempts += 32
                th = rng.uniform(-math.pi, math.pi, 32)
                c = np.abs(np.cos(th)); sn = np.abs(np.sin(th))
                ex = 0.5 * (sizes[i, 0] * c + sizes[i, 1] * sn)
                ey = 0.5 * (sizes[i, 0] * sn + sizes[i, 1] * c)
                ux, uy = rng.random(32), rng.random(32)
                fits = (xmax - xmin >= 2 * ex) & (ymax - ymin >= 2 * ey)
                cand = np.stack([xmin + ex + ux * (xmax - xmin - 2 * ex),
                                 ymin + ey + uy * (ymax - ymin - 2 * ey), th], axis=1)[fits]
                k = first_free_pose(cand, sizes[i], state[:i], sizes[:i], 0.0)
                if k >= 0:
                    state[i] = cand[k]
                    break
            else:
                break  # block i jammed
            if attempts > spec.max_attempts:
                break
        else:
            return state
        if attempts > spec.max_attempts:
            cls = problem.blocks[i].cls
            if cls in class_regions:
                rkey, members = f"initial.random.class_regions.{cls}", [j for j in range(n)
                                                                       if problem.blocks[j].cls == cls]
            else:
                rkey, members = key, [j for j in range(n) if problem.blocks[j].cls not in class_regions]
            area = float(sum(sizes[j, 0] * sizes[j, 1] for j in members))
            xmin, xmax, ymin, ymax = block_regions[i]
            pf = area / ((xmax - xmin) * (ymax - ymin))
            raise ProblemError(problem.source, rkey,
                               f"cannot place {len(members)} blocks without overlap in region "
                               f"{[round(v, 4) for v in block_regions[i]]} "
                               f"(packing factor {pf:.2f}) in {spec.max_attempts} attempts")


def _packed_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """A tight axis-aligned grid cluster, near-square, centred in the region; ids shuffled."""
    spec = problem.initial
    sizes = problem.block_sizes
    n = len(sizes)
    pitch_x = float(sizes[:, 0].max()) + spec.gap
    pitch_y = float(sizes[:, 1].max()) + spec.gap
    xmin, xmax, ymin, ymax = spec.region
    cols = max(1, int(math.ceil(math.sqrt(n * pitch_y / pitch_x))))
    rows = int(math.ceil(n / cols))
    if cols * pitch_x - spec.gap > xmax - xmin + 1e-9 or rows * pitch_y - spec.gap > ymax - ymin + 1e-9:
        raise ProblemError(problem.source, "initial.packed", f"a {cols} x {rows} cluster does not fit the region")
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    cells = [(c, r) for r in range(rows) for c in range(cols)][:n]
    order = rng.permutation(n)
    state = np.zeros((n, 3))
    for block, cell in zip(order, cells):
        state[block, 0] = cx + (cell[0] - (cols - 1) / 2) * pitch_x
        state[block, 1] = cy + (cell[1] - (rows - 1) / 2) * pitch_y
    return state
