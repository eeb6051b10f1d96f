"""Problem model: workspace, pusher, blocks, goals and planner parameters.

A problem file is YAML; :mod:`.problem_file` reads and validates it (``problems/README.md``
has the schema). Lengths are in the file's ``units.length`` unit throughout the planar
core; angles in files are in ``units.angle`` (``deg`` or ``rad``) and are radians
everywhere in code. The workspace is centred at the origin.

Load a problem with :func:`~rearrange_drake.core.problem_file.load_problem`, then
:meth:`Problem.make_task` draws an initial state from a seed (:mod:`.initial_states`) and
resolves the goals into a :class:`Task` (:mod:`.goal_groups`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .goal_groups import GoalGroup, resolve_goals
from .initial_states import check_state, make_initial_state
from .yaml_nodes import excerpt

KNOWN_LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
VELOCITY_SETS = ("nesw", "oct", "com")
BLOCK_REGIONS = ("inner", "workspace")  # where pushed blocks must stay (PlannerParams.block_region)

__all__ = ["BLOCK_REGIONS", "KNOWN_LENGTH_UNITS", "VELOCITY_SETS", "Block", "GoalGroup", "GoalSpec",
           "InitialSpec", "PlannerParams", "Problem", "Pusher", "SurrogateParams", "Task", "Units", "Workspace",
           "check_planner_value"]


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
    # greedy pushes sampled per greedy step; the one that lowers the cost most is executed
    # (1: the paper's policy, which executes the first one sampled)
    greedy_candidates: int = 1
    # wall seconds (within the time limit) spent after TERMINAL looking for a shorter plan:
    # a second search whose greedy steps take the best of ``shorten_candidates`` pushes, then
    # dropping the pushes the better plan reaches TERMINAL without (0: keep the plan as
    # found, as the paper does)
    shorten_time_s: float = 10.0
    shorten_candidates: int = 16
    # which blocks in the way of a block not at its goal (near its straight path to the goal,
    # or behind it) random pushes may also move, across that path: "free" (blocks with no goal;
    # the paper's problems have none, so there it changes nothing), "all" (also blocks already
    # at goal, e.g. a letter closed around a block of another letter), "none" (only blocks not
    # at goal are pushed, as in the paper)
    push_obstacles: str = "free"
    # while a block of another goal is inside the box of a shape goal (an assignment whose
    # slots fill most of their box: a letter), greedy pushes move that block first and leave
    # the shape's own blocks alone, so the shape does not close around it (false: the paper's
    # policy; no effect on problems without such goals)
    clear_shapes: bool = True
    # with clear_shapes: a shape's own block in one of its holes (a cell of a block-aligned
    # letter's grid that is no slot, e.g. the counter of R) also counts as an intruder, moved
    # first while the letter's other blocks wait, so the letter does not close around it
    # (false: only blocks of other goals count; benchmarks/plan_length.md)
    clear_holes: bool = False
    # where pushed blocks must stay: "inner" (only the pusher may enter the
    # out-of-bounds band: the paper's purpose for it) or "workspace" (blocks may enter
    # the band too); see surrogate.base.block_bounds
    block_region: str = "inner"
    # ILS only: after this many policy steps without progress (search.KICK_GAIN), perturb the best plan
    # (a local search whose annealing starts from KICK_RHO_FACTOR times rho0, accepted whatever it
    # costs) and go on from there; a branch that stalls this long without beating the best is
    # dropped and the best is perturbed again (0: never, the paper's ILS)
    kick_after_steps: int = 0
    # what a kick appends: "random" (the more random local search above), "extract" (one push of
    # a block not at goal out over two of its sides, face centred, in the direction of the
    # velocity set that disturbs the rest least: a flat face turns a turned block flush, and out
    # of its neighbours' way the search brings it back; policy.EpsilonGreedyPolicy.extraction), or "mixed"
    # (the two in turn, extraction first)
    kick_move: str = "random"
    # ILS only: after this many policy steps in which the best plan has not progressed (kicks
    # included), start the search again from the initial state, keeping the best plan of all
    # starts: a start that walled a block in for good is left behind (0: never, the paper's ILS)
    restart_after_steps: int = 0
    # where the pusher's face may meet the block it targets: "full" (any lateral offset at which
    # the pusher hits the block, the paper's sampler) or "centre" (only offsets at which the
    # pusher's face spans the block's centre line, less the hit margin: two-point stable fence
    # pushes, whose turning a real plant follows far better than that of pushes on a corner,
    # benchmarks/surrogate_vs_drake.md)
    push_offsets: str = "full"
    # the chance that a greedy step instead pushes a free block (no goal) that is in the way of
    # a block not at goal out of its path, over random_distance, kept if the cost does not rise
    # (0: never, the paper's policy; no effect on problems without free blocks)
    clear_probability: float = 0.0
    # the least a greedy push must lower the cost by (cost units: weighted length) to be executed,
    # unless it brings one more block within tolerance: no pushes that gain a hair (0: any
    # decrease, the paper's policy); Word-IcRa's plans lost 40% of their pushes with 1 mm
    # (benchmarks/plan_length.md)
    greedy_min_gain: float = 0.0
    # what a greedy push pays (cost units) for each block at goal, other than its target, that it
    # moves by more than a third of that block's tolerance: executed only if it lowers the cost by
    # more, and the best of several candidates by cost plus penalty (0: none, the paper's policy).
    # For plants the surrogate mispredicts: in the Drake Word-IcRa runs the pushes that nudged
    # placed blocks lost more blocks than they placed (benchmarks/closed_loop.md)
    disturb_penalty: float = 0.0
    # random pushes sampled per random step; the one that moves the fewest blocks at goal (other
    # than its target) by more than a third of their tolerance is executed, the first sampled of
    # those tied (1: the paper's policy, which executes the first one sampled). For plants the
    # surrogate mispredicts: in the Drake Word-IcRa runs the random pushes the surrogate has
    # disturb placed blocks lost 95 and placed 11, the others lost 11; but ILS then leaves local
    # minima less well (with disturb_penalty, planar Word-IcRa 1/3; benchmarks/closed_loop.md)
    random_candidates: int = 1
    # goals whose several points each take any number of blocks (``capacity: unlimited``):
    # "unlimited" (each block heads for its nearest point, the paper's cost) or "balanced" (the
    # search's cost caps each point at ceil(blocks / points) of the group's blocks, so that no
    # region fills past its share while a block nearest to it has nowhere to go; TERMINAL is
    # still the problem's own goal, which every balanced TERMINAL meets; benchmarks/generality.md)
    region_capacity: str = "unlimited"
    # regions that take any number of blocks (an unlimited goal of more than one block, e.g. a
    # sorting region): a block within this fraction of the tolerance of its point adds nothing to
    # the search's cost, so that greedy pushes stop packing the region towards its point (where
    # its blocks wall in blocks of other classes) once they are well inside it; which blocks are
    # at goal does not change (0: the paper's cost; in [0, 1); sort-300 solved 10/10 with 0.5,
    # median 76 s, where seed 0 ended at 270/300 after 600 s without; smaller regions lost a
    # seed with it, so it is off by default: benchmarks/generality.md)
    region_dead_zone: float = 0.0
    # words: the search's distance of a block to a letter's slot goes around the other letters
    # (a path that keeps clear of their footprints; core.detours), so that greedy pushes do
    # not carry blocks through a letter on the way to theirs (false: the paper's straight
    # distance; no effect on problems with fewer than two letter-like goals)
    detours: bool = False
    # for a robot that executes the plan: once planned, the plan's pushes are reordered to cut the
    # pusher's transit between them, a radian of fence turn counted as this many metres of transit
    # (0.35: the fit of the Drake arm's motion, benchmarks/push_cycle.md); only pushes that
    # commute, checked by rolling them out again, change places, so the plan does the same
    # (planning.reorder; null: the search's order, as the paper)
    reorder_turn_cost_m_per_rad: float | None = None


_PLANNER_FIELDS = tuple(f.name for f in fields(PlannerParams))
INTEGER_PLANNER_FIELDS = ("local_search_steps", "greedy_candidates", "shorten_candidates", "kick_after_steps",
                          "random_candidates", "restart_after_steps")
"""The :class:`PlannerParams` fields that are integers (the other numbers are floats)."""
PUSH_OBSTACLES = ("none", "free", "all")
PUSH_OFFSETS = ("full", "centre")
REGION_CAPACITIES = ("unlimited", "balanced")
KICK_MOVES = ("random", "extract", "mixed")
"""The values of :attr:`PlannerParams.kick_move`."""
BOOL_PLANNER_FIELDS = ("clear_shapes", "clear_holes", "detours")
"""The :class:`PlannerParams` fields that are true or false."""
MAX_GREEDY_CANDIDATES = 256


def check_planner_value(key: str, value: Any) -> None:
    """Raise ValueError (``must be ..., got ...``) unless ``value`` is valid for the
    :class:`PlannerParams` field ``key``: the one rule for problem files and ``--set``."""
    if key not in _PLANNER_FIELDS:
        raise ValueError(f"is not a planner parameter (one of {', '.join(_PLANNER_FIELDS)})")
    choices = {"velocity_set": VELOCITY_SETS, "block_region": BLOCK_REGIONS, "push_obstacles": PUSH_OBSTACLES,
               "push_offsets": PUSH_OFFSETS, "region_capacity": REGION_CAPACITIES,
               "kick_move": KICK_MOVES}.get(key)
    if choices is not None:
        if value not in choices:
            raise ValueError(f"must be one of {', '.join(choices)}, got {excerpt(value)}")
        return
    if key in ("prepush_clearance", "reorder_turn_cost_m_per_rad") and value is None:
        return
    if key in BOOL_PLANNER_FIELDS:
        if not isinstance(value, bool):
            raise ValueError(f"must be true or false, got {excerpt(value)}")
        return
    number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if key in INTEGER_PLANNER_FIELDS:
        top = MAX_GREEDY_CANDIDATES if key in ("greedy_candidates", "shorten_candidates", "random_candidates") else None
        low = 0 if key in ("kick_after_steps", "restart_after_steps") else 1
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= low
                and (top is None or value <= top)):
            bound = f" and <= {top}" if top else ""
            raise ValueError(f"must be an integer >= {low}{bound}, got {excerpt(value)}")
    elif key in ("greedy_probability", "clear_probability"):
        if not (number and 0.0 <= value <= 1.0):
            raise ValueError(f"must be a number in [0, 1], got {excerpt(value)}")
    elif key == "region_dead_zone":
        if not (number and 0.0 <= value < 1.0):
            raise ValueError(f"must be a number in [0, 1), got {excerpt(value)}")
    elif key in ("prepush_clearance", "shorten_time_s", "greedy_min_gain", "disturb_penalty",
                 "reorder_turn_cost_m_per_rad"):
        if not (number and value >= 0.0):
            null = " or null" if key in ("prepush_clearance", "reorder_turn_cost_m_per_rad") else ""
            raise ValueError(f"must be a number >= 0{null}, got {excerpt(value)}")
    elif not (number and value > 0.0):
        raise ValueError(f"must be a number > 0, got {excerpt(value)}")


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
    other classes go in ``region``. ``max_attempts`` is the candidate-pose budget of one
    seed's placement (:mod:`.initial_states`: a seed that spends it raises PlacementError);
    whether a file is valid does not depend on it.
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
