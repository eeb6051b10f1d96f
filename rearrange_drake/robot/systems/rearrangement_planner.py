"""RearrangementPlanner: ILS (or epsilon-greedy) on the planar surrogate, closing the loop.

At the first full estimate it plans from the observed block poses; after each push it follows,
repairs or replans the plan (:class:`rearrange_drake.core.planning.replanning.Replanner`) and
sends the next push. See :mod:`.push_loop` for the loop itself (ports, timing, faults).
"""

from __future__ import annotations

import math

from ...core.planning.replanning import PLANNER_OVERRIDES, LoopMemory, Replanner, ReplanSettings
from ..closed_loop_config import ClosedLoopConfig, resolved_observe_s, resolved_planning_clock
from .push_loop import PushLoop, RunSoFar


def planner_overrides(config: ClosedLoopConfig, *, meters_per_unit: float) -> dict:
    """``config``'s values of the planner overrides (:data:`PLANNER_OVERRIDES`), in the problem's
    units: a field ``NAME_m`` is in metres, one named ``NAME`` passes as it is; None: the problem's."""
    out = {}
    for name in PLANNER_OVERRIDES:
        if hasattr(config, name):
            out[name] = getattr(config, name)
        else:
            metres = getattr(config, f"{name}_m")
            out[name] = None if metres is None else metres / meters_per_unit
    return out


def replan_settings(config: ClosedLoopConfig, *, meters_per_unit: float, problem,
                    table_xy_bounds_m, hardware: bool = False) -> ReplanSettings:
    """The closed-loop settings (SI) in the problem's units: deviations and margins divided by
    metres per unit; the pusher region is the workspace grown by ``pusher_margin_m`` on every
    side, within the table (less the fence's reach is left to the arm's own checks); the
    planning clock resolved for simulation or ``hardware``."""
    mpu = float(meters_per_unit)
    x0, x1, y0, y1 = problem.workspace.bounds
    m = config.pusher_margin_m / mpu
    tx0, tx1, ty0, ty1 = (v / mpu for v in table_xy_bounds_m)
    pusher = (max(x0 - m, tx0), min(x1 + m, tx1), max(y0 - m, ty0), min(y1 + m, ty1))
    dev = config.deviation_m / mpu if math.isfinite(config.deviation_m) else math.inf
    return ReplanSettings(algorithm=config.algorithm, stall_algorithm=config.stall_algorithm,
                          engine=config.engine, deviation=dev,
                          deviation_rad=config.deviation_rad, repair=config.repair,
                          first_plan_time_s=config.first_plan_time_s, replan_time_s=config.replan_time_s,
                          max_iterations=config.max_iterations, max_stalled_replans=config.max_stalled_replans,
                          stall_budget_growth=config.stall_budget_growth,
                          block_margin=config.block_margin_m / mpu, pusher_bounds=pusher,
                          goal_margin=config.goal_margin_m / mpu, shorten_time_s=config.replan_shorten_time_s,
                          **planner_overrides(config, meters_per_unit=mpu),
                          clock=resolved_planning_clock(config, hardware=hardware),
                          greedy_head_steps=config.greedy_head_steps, replan_at_random=config.replan_at_random,
                          head_random_candidates=config.head_random_candidates,
                          head_turn_cost=(None if config.head_turn_cost_m_per_rad is None
                                          else config.head_turn_cost_m_per_rad / mpu),
                          head_greedy_candidates=config.head_greedy_candidates,
                          head_disturb_margin=(None if config.head_disturb_margin_m is None
                                               else config.head_disturb_margin_m / mpu))


class RearrangementPlanner(PushLoop):
    """Plans pushes from the estimated poses and sends them one at a time.

    .. pydrake_system::

        name: RearrangementPlanner
        input_ports:
        - estimated_poses
        - push_status
        output_ports:
        - push_command
        - planner_status

    ``estimated_poses``: abstract EstimatedPoses (SI); ``push_status``: the PushController's
    abstract PushStatus; ``push_command``: abstract PushCommand (SI, world frame);
    ``planner_status``: abstract PlannerStatus. ``task``: goals resolved once for the run;
    ``config``: :class:`ClosedLoopConfig`; ``seed`` seeds every plan (plan k: ``[seed, k]``).
    ``hardware``: the estimates come from real cameras (``config.observe_s`` None then averages
    :data:`~rearrange_drake.robot.closed_loop_config.HARDWARE_OBSERVE_S`). ``so_far``: a resumed run's :class:`RunSoFar` (its caps, replan and repair counters, and
    so the plans' seeds, go on from it; the first plan from this diagram's first estimate gets
    the first plan's budget). Call :meth:`warmup` before simulating so that the first plan does not include the
    surrogate's kernel loading.
    """

    def __init__(self, *, task, meters_per_unit: float, table_xy_bounds_m, config: ClosedLoopConfig | None = None,
                 seed: int = 0, so_far: RunSoFar = RunSoFar(), hardware: bool = False):
        config = config or ClosedLoopConfig()
        super().__init__(task=task, meters_per_unit=meters_per_unit, table_xy_bounds_m=table_xy_bounds_m,
                         settle_s=config.settle_s, first_estimate_timeout_s=config.first_estimate_timeout_s,
                         max_unseen_s=config.max_unseen_s, max_pushes=config.max_pushes,
                         max_sim_time_s=config.max_sim_time_s, period_s=config.period_s,
                         confirm_s=config.confirm_s,
                         observe_s=resolved_observe_s(config, hardware=hardware), so_far=so_far)
        self.config = config
        self.settings = replan_settings(config, meters_per_unit=meters_per_unit, problem=task.problem,
                                        table_xy_bounds_m=table_xy_bounds_m, hardware=hardware)
        self.replanner = Replanner(task, self.settings, seed=seed)
        self.done_goals = self.replanner.goals  # solved only within the tightened tolerances

    def warmup(self) -> float:
        """Load (or compile) the surrogate's kernels; returns the seconds it took."""
        return self.replanner.warmup()

    def start(self, observed, t):
        d, mem = self.replanner.start(observed, LoopMemory(replans=self.so_far.replans, repairs=self.so_far.repairs))
        return d.kind, d.step, mem, d.planning_wall_s, d.reason

    def decide(self, observed, memory, aborted, t):
        d, mem = self.replanner.after_push(observed, memory, aborted=aborted)
        return d.kind, d.step, mem, d.planning_wall_s, d.reason

    def counters(self, memory):
        return (memory.replans, memory.repairs) if memory is not None else (0, 0)

    def planned_by(self, memory) -> str:
        return memory.algorithm if memory is not None else ""


__all__ = ["RearrangementPlanner", "replan_settings"]
