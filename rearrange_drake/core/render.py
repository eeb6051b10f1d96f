"""Pictures of a task: the initial and final states side by side (like the top row of
the paper's Fig. 2), with the workspace, the out-of-bounds band, the goals and,
optionally, the pusher's path. Blocks that no goal constrains are drawn pale, and where there
are such blocks, each constrained block not at goal has a dotted line to its target.

Goals with a large tolerance (sorting-like: blocks need only get near a point) are
drawn as a goal marker with its tolerance region (a circle, an ellipse for unequal
x/y weights); exact goals are drawn as dashed goal squares at the goal poses.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib.patches import Ellipse, Polygon, Rectangle  # noqa: E402

from .geometry import box_corners  # noqa: E402
from .files import write_bytes_atomic  # noqa: E402
from .problem import Task  # noqa: E402

LARGE_TOLERANCE = 0.5
"""A goal whose tolerance is at least this fraction of its blocks' smallest side is
drawn as a tolerance region, otherwise as goal squares."""


def _group_color(task: Task, block_ids: Sequence[int]) -> str:
    colors = {task.problem.blocks[i].color for i in block_ids}
    return colors.pop() if len(colors) == 1 else "#555555"


def _outline(color: str) -> str:
    """A darker shade of ``color`` for goal outlines (grey goals would vanish on grey blocks)."""
    r, g, b = mcolors.to_rgb(color)
    return mcolors.to_hex((0.45 * r, 0.45 * g, 0.45 * b))


def _push_segments(pushes: Sequence[Any]) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """(start xy, end xy, greedy) of each push; accepts PlanSteps or plan-file dicts."""
    out = []
    for p in pushes:
        if isinstance(p, dict):
            start, direction, dist, greedy = p["start"], p["direction"], p["distance"], p.get("greedy", True)
        else:
            start, direction, dist, greedy = p.push.start, p.push.direction, p.distance, p.push.greedy
        a = np.array(start[:2], dtype=float)
        b = a + float(dist) * np.array(direction[:2], dtype=float)
        out.append((a, b, bool(greedy)))
    return out


def _draw_panel(ax, task: Task, state: np.ndarray, heading: str, pushes=None) -> None:
    problem = task.problem
    ws = problem.workspace
    xmin, xmax, ymin, ymax = ws.bounds
    ixmin, ixmax, iymin, iymax = ws.inner_bounds
    # workspace with the out-of-bounds band shaded
    ax.add_patch(Rectangle((xmin, ymin), ws.width, ws.height, facecolor="#d9d9d9", edgecolor="none", zorder=0))
    ax.add_patch(Rectangle((ixmin, iymin), ixmax - ixmin, iymax - iymin, facecolor="white",
                           edgecolor="#999999", linewidth=0.6, linestyle=":", zorder=0.1))
    ax.add_patch(Rectangle((xmin, ymin), ws.width, ws.height, facecolor="none", edgecolor="black",
                           linewidth=1.2, zorder=5))

    sizes = problem.block_sizes
    # goals
    for g in task.goals:
        color = _group_color(task, g.block_ids)
        min_side = float(min(sizes[i].min() for i in g.block_ids))
        slots = np.asarray(g.slots, dtype=float).reshape(-1, 3)
        if g.tolerance >= LARGE_TOLERANCE * min_side:
            wx, wy = max(g.weights[0], 1e-12), max(g.weights[1], 1e-12)
            for s in np.unique(np.round(slots, 9), axis=0):
                ax.add_patch(Ellipse((s[0], s[1]), 2 * g.tolerance / math.sqrt(wx), 2 * g.tolerance / math.sqrt(wy),
                                     facecolor=color, alpha=0.10, edgecolor=color, linewidth=1.0,
                                     linestyle="--", zorder=1))
                ax.plot([s[0]], [s[1]], marker="x", color=color, markersize=7, mew=2, zorder=6)
        else:
            size = sizes[g.block_ids[0]]
            for s in np.unique(np.round(slots, 9), axis=0):
                corners = box_corners(s, size)
                ax.add_patch(Polygon(corners, closed=True, facecolor=color, alpha=0.15, edgecolor="none",
                                     zorder=1))
                # the outline on top of the blocks, so that covered goals stay visible
                ax.add_patch(Polygon(corners, closed=True, facecolor="none", edgecolor=_outline(color),
                                     linewidth=0.9, linestyle=(0, (3, 2)), alpha=0.8, zorder=4.5))
                ax.plot([s[0]], [s[1]], marker="+", color=_outline(color), markersize=4, mew=0.8,
                        alpha=0.8, zorder=4.5)
    # blocks: those without a goal pale, so that the blocks to rearrange stand out among them
    from .goals import Goals

    goals = Goals(task)
    free = goals.arrays.block_group < 0
    for i, b in enumerate(problem.blocks):
        ax.add_patch(Polygon(box_corners(state[i], b.size), closed=True, facecolor=b.color,
                             alpha=0.3 if free[i] else 0.9, edgecolor="#777777" if free[i] else "#222222",
                             linewidth=0.4 if free[i] else 0.6, zorder=3))
    if free.any():  # a few blocks among free ones: a dotted line from each one not at goal to its target
        at_goal, target = goals.status(state)
        for i in np.flatnonzero(~free & ~at_goal):
            ax.plot([state[i, 0], target[i, 0]], [state[i, 1], target[i, 1]], color=_outline(problem.blocks[i].color),
                    linewidth=0.9, linestyle=":", zorder=4.6)
    # pusher path
    if pushes:
        segs = _push_segments(pushes)
        for a, b, greedy in segs:
            ax.plot([a[0], b[0]], [a[1], b[1]], color="#333333" if greedy else "#d62728",
                    linewidth=0.5, alpha=0.4, zorder=4)
            ax.plot([a[0]], [a[1]], marker="o", markersize=1.2, color="#333333", alpha=0.4, zorder=4)
    pad = 0.02 * max(ws.width, ws.height)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_visible(False)
    ax.set_title(heading, fontsize=10)


def _at_goal_text(task: Task, state: np.ndarray) -> str:
    from .goals import Goals

    goals = Goals(task)
    return f"{goals.num_at_goal(state)}/{goals.num_constrained} at goal"


def render_task(task: Task, initial_state: np.ndarray, final_state: np.ndarray, path: str | os.PathLike, *,
                title: str | None = None, pushes: Sequence[Any] | None = None, dpi: int = 130,
                labels: tuple[str, str] = ("initial", "final"), pushes_on_first: bool = False) -> Path:
    """Draw the initial and final states of ``task`` side by side and write a PNG to
    ``path`` atomically. ``pushes`` (PlanSteps or plan-file push dicts) draws the
    pusher's path on the final panel (on the first with ``pushes_on_first``): grey greedy
    pushes, red random ones. ``labels``: the two panels' names."""
    path = Path(path)
    initial_state = np.asarray(initial_state, dtype=float).reshape(-1, 3)
    final_state = np.asarray(final_state, dtype=float).reshape(-1, 3)
    ws = task.problem.workspace
    aspect = ws.height / ws.width
    fig, axes = plt.subplots(1, 2, figsize=(10, 5 * aspect + 0.8))
    try:
        first, second = labels
        _draw_panel(axes[0], task, initial_state, f"{first} ({_at_goal_text(task, initial_state)})",
                    pushes if pushes_on_first else None)
        final_heading = f"{second} ({_at_goal_text(task, final_state)}"
        final_heading += f", {len(pushes)} pushes)" if pushes is not None and not pushes_on_first else ")"
        _draw_panel(axes[1], task, final_state, final_heading, None if pushes_on_first else pushes)
        fig.suptitle(title or task.problem.name, fontsize=11)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        write_bytes_atomic(buf.getvalue(), path)
    finally:
        plt.close(fig)
    return path
