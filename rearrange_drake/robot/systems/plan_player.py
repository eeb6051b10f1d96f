"""PlanPlayer: replays a saved plan open loop, with the planner system's ports.

Each push of the plan is sent as it was planned, whatever the blocks did; the run ends solved
when an observation is TERMINAL, or failed (reason: how many objects reached their goals) after
the last push. ``rearrange sim --plan`` is this system in the closed-loop diagram.
"""

from __future__ import annotations

import math

import numpy as np

from ...core.planning.actions import Push
from ...core.planning.policy import PlanStep
from .push_loop import PushLoop


def steps_from_plan(plan: dict) -> list[PlanStep]:
    """The pushes of a plan file (as read by ``rearrange_drake.core.plan_io.read_plan``) as
    PlanSteps; the predicted state is the push's ``state`` when the plan has one."""
    out = []
    for p in plan["pushes"]:
        push = Push(start=tuple(float(v) for v in p["start"]), direction=tuple(float(v) for v in p["direction"]),
                    max_distance=float(p.get("max_distance", p["distance"])), greedy=bool(p.get("greedy", True)),
                    block=int(p.get("block", -1)))
        state = np.asarray(p["state"], dtype=np.float64) if p.get("state") is not None else None
        out.append(PlanStep(push, float(p["distance"]), state, float(p.get("cost", math.nan))))
    return out


class PlanPlayer(PushLoop):
    """Sends the pushes of ``steps`` in order, one per push boundary (open loop).

    .. pydrake_system::

        name: PlanPlayer
        input_ports:
        - estimated_poses
        - push_status
        output_ports:
        - push_command
        - planner_status

    Ports and the remaining keyword arguments as for
    :class:`~rearrange_drake.robot.systems.push_loop.PushLoop`.
    """

    def __init__(self, steps, *, task, meters_per_unit: float, table_xy_bounds_m, **loop_kwargs):
        super().__init__(task=task, meters_per_unit=meters_per_unit, table_xy_bounds_m=table_xy_bounds_m,
                         **loop_kwargs)
        self.steps = list(steps)
        if len(self.steps) > self.max_pushes:
            self.max_pushes = len(self.steps)

    def start(self, observed, t):
        return self._next(observed, 0)

    def decide(self, observed, memory, aborted, t):
        return self._next(observed, int(memory))

    def _next(self, observed, k: int):
        if k >= len(self.steps):
            at = int(self.goals.num_at_goal(observed))
            return ("failed", None, k, 0.0,
                    f"plan finished ({len(self.steps)} pushes) with {at}/{self.goals.num_constrained} objects at goal")
        return "plan", self.steps[k], k + 1, 0.0, ""


__all__ = ["PlanPlayer", "steps_from_plan"]
