"""What a plan costs a robot, in the problem's length units: pusher travel while pushing
and in transit between pushes."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PathLengths:
    """Pusher path of a plan (length units): ``pushing`` (each push's executed distance),
    ``transit`` (straight lines from one push's end to the next push's start; the first
    push's approach and the final retreat are not counted), and their ``total``."""

    pushing: float
    transit: float

    @property
    def total(self) -> float:
        return self.pushing + self.transit


def path_lengths(steps) -> PathLengths:
    """The :class:`PathLengths` of a sequence of :class:`~.policy.PlanStep`."""
    pushing = transit = 0.0
    end = None
    for st in steps:
        p = st.push
        if end is not None:
            transit += math.hypot(p.start[0] - end[0], p.start[1] - end[1])
        pushing += float(st.distance)
        end = (p.start[0] + p.direction[0] * st.distance, p.start[1] + p.direction[1] * st.distance)
    return PathLengths(pushing, transit)


__all__ = ["PathLengths", "path_lengths"]
