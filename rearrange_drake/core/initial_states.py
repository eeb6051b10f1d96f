"""Initial states: drawn from a problem's ``initial`` spec, and checked.

``poses`` returns the file's poses; ``random`` places the blocks one by one at uniform
random poses without overlap (in a region, or in per-class regions); ``packed`` makes a
tight grid cluster with the block ids shuffled. States are (n, 3) arrays of x, y in length
units and theta in radians.

This module reads the problem by attribute only, so that the problem model can call it
(:meth:`Problem.make_task <rearrange_drake.core.problem.Problem.make_task>`) without an
import circle.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import ProblemError
from .geometry import box_corners, boxes_overlap, first_free_pose

if TYPE_CHECKING:
    from .problem import Problem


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
