"""The pusher's transit between pushes, as the head of a closed-loop plan is chosen to cut it.

A robot's fence is symmetric under a half turn, so between two pushes it turns by the angle
between their directions folded into [0, 90] degrees, and it travels from where one push ended
to where the next starts. On the arm a quarter turn of the wrist costs more than most transits:
over 909 pushes of four closed-loop Sorting-32 runs in Drake, a push's motion took about
0.27 s more per radian of fence turn (0.42 s for a quarter turn) and 0.08 s more per 100 mm
of transit (``python benchmarks/closed_loop_drake.py motion --fit LOGS``,
``benchmarks/push_cycle.md``), so a quarter turn costs as much as about 0.55 m of transit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from ..problem import check_planner_value
from .actions import Push


def fence_turn_rad(a: Sequence[float], b: Sequence[float]) -> float:
    """The turn (rad, in [0, pi/2]) of a half-turn-symmetric fence from pushing along
    direction ``a`` to pushing along ``b`` (2-vectors, any length > 0)."""
    d = math.atan2(b[1], b[0]) - math.atan2(a[1], a[0])
    return abs((d + math.pi / 2) % math.pi - math.pi / 2)


def end_pose(push: Push, distance: float) -> tuple[float, float, float, float]:
    """Where the pusher is when ``push`` has travelled ``distance`` (length units):
    (x, y, direction x, direction y)."""
    return (push.start[0] + push.direction[0] * distance, push.start[1] + push.direction[1] * distance,
            push.direction[0], push.direction[1])


def transit_cost(previous: Sequence[float], push: Push, turn_cost: float) -> float:
    """The transit from ``previous`` (an :func:`end_pose`) to the start of ``push``, in length
    units: the distance between them plus ``turn_cost`` (length units per radian) times the
    fence's turn."""
    dist = math.hypot(push.start[0] - previous[0], push.start[1] - previous[1])
    return dist + turn_cost * fence_turn_rad(previous[2:4], push.direction)


@dataclass(frozen=True)
class HeadTransit:
    """How a plan's first greedy push is chosen (not in the paper): of ``candidates`` greedy
    pushes sampled from the plan's start, the one that lowers the cost (as any greedy push
    must) and is cheapest to reach (:func:`transit_cost` with ``turn_cost``, length units per
    radian) from ``previous``, the :func:`end_pose` of the push the robot executed last.
    ``disturb_margin`` (length units; None: unused): of those, only the ones that disturb the
    fewest placed blocks, counting those the push would disturb with its line shifted sideways
    by the margin (:meth:`~rearrange_drake.core.planning.policy.EpsilonGreedyPolicy.disturbed_with_margin`)."""

    previous: tuple[float, float, float, float]
    turn_cost: float
    candidates: int = 8
    disturb_margin: float | None = None

    def __post_init__(self):
        if len(self.previous) != 4 or not all(math.isfinite(float(v)) for v in self.previous):
            raise ValueError(f"previous must be 4 finite numbers (x, y, direction x, direction y), got {self.previous!r}")
        if not (math.isfinite(float(self.turn_cost)) and float(self.turn_cost) >= 0.0):
            raise ValueError(f"turn_cost must be a number >= 0, got {self.turn_cost!r}")
        m = self.disturb_margin
        if m is not None and not (isinstance(m, (int, float)) and not isinstance(m, bool) and math.isfinite(m)
                                  and m >= 0.0):
            raise ValueError(f"disturb_margin must be a number >= 0 or None, got {m!r}")
        try:
            check_planner_value("greedy_candidates", self.candidates)  # the same bound as a greedy step's
        except ValueError as exc:
            raise ValueError(f"candidates {exc}") from None

    def cost(self, push: Push) -> float:
        """The transit to ``push`` from :attr:`previous` (length units)."""
        return transit_cost(self.previous, push, self.turn_cost)


__all__ = ["HeadTransit", "end_pose", "fence_turn_rad", "transit_cost"]
