"""Running a rearrangement diagram to the end, and what a run reports.

:func:`SimulateRearrangement` advances a diagram from
:func:`~rearrange_drake.robot.diagram.MakeRearrangementDiagram` until its planner reports
solved or failed (or a simulated-time cap), calling back after every finished push so that a
caller can write its log incrementally. :func:`run_report` turns the run into the JSON-ready
run log (``rearrange run --out``, ``rearrange sim --out``); :func:`AddGoalMarkers` draws the
goals in Meshcat.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core.colors import hex_to_rgb
from ..core.geometry import wrap_angle
from ..core.goals import Goals
from .systems.push_loop import LoopState, PlannerStatus, PushRecord


NOT_FLAT_TILT_DEG = 5.0
NOT_FLAT_HEIGHT_M = 0.005
"""A block whose final tilt, roll or height (off the blocks' median) exceeds these is listed
in the run log's ``blocks_not_flat`` (tipped, rolled onto a side or upside down, or resting on
another block)."""


@dataclass
class RunOutcome:
    """How a run ended: the planner's last status and state, the true final block poses
    (x_m, y_m, yaw_rad; simulation only, else None), simulated and wall seconds, and whether
    the run was interrupted (Ctrl-C) before the planner finished."""

    status: PlannerStatus
    loop: LoopState
    final_poses_m: np.ndarray | None
    sim_time_s: float
    wall_time_s: float
    interrupted: bool = False
    final_heights_tilts: np.ndarray | None = None  # (n, 3): height (m), tilt and roll (deg) of each block; simulation only


def SimulateRearrangement(diagram, simulator, *, max_sim_s: float | None = None,
                          on_push: Callable[[LoopState], None] | None = None,
                          on_progress: Callable[[PlannerStatus, float, float], None] | None = None,
                          chunk_s: float = 0.1) -> RunOutcome:
    """Advance ``simulator`` (over ``diagram``, initialized or not) until the subsystem
    ``planner`` reports solved or failed, or ``max_sim_s`` simulated seconds.

    ``on_push(loop_state)`` is called once after each push whose outcome has been observed;
    ``on_progress(status, sim_s, wall_s)`` after every chunk of ``chunk_s`` simulated seconds.
    Ctrl-C ends the run (``interrupted``) instead of raising.
    """
    planner = diagram.GetSubsystemByName("planner")
    context = simulator.get_mutable_context()
    pctx = planner.GetMyContextFromRoot(context)
    wall0 = time.perf_counter()
    reported = 0
    interrupted = False
    try:
        simulator.Initialize()
        while True:
            loop = planner.get_loop_state(pctx)
            done = sum(1 for r in loop.records if r.finished)
            if on_push is not None and done > reported:
                reported = done
                on_push(loop)
            status = loop.status
            t = context.get_time()
            if on_progress is not None:
                on_progress(status, t, time.perf_counter() - wall0)
            if status.finished or (max_sim_s is not None and t >= max_sim_s - 1e-9):
                break
            target = t + chunk_s if max_sim_s is None else min(t + chunk_s, max_sim_s)
            simulator.AdvanceTo(target)
    except KeyboardInterrupt:
        interrupted = True
    loop = planner.get_loop_state(pctx)
    final = lift = None
    if diagram.HasOutputPort("block_poses"):
        final = np.asarray(diagram.GetOutputPort("block_poses").Eval(context), float).reshape(-1, 3).copy()
        lift = block_heights_tilts(diagram, context)
    return RunOutcome(loop.status, loop, final, context.get_time(), time.perf_counter() - wall0, interrupted,
                      final_heights_tilts=lift)


def _num(v, digits: int = 6):
    v = float(v)
    return round(v, digits) if math.isfinite(v) else None


def _state_json(x) -> list | None:
    return None if x is None else [[_num(v, 4) for v in row] for row in np.asarray(x, dtype=float)]


def push_record_json(r: PushRecord, *, states: bool = False) -> dict:
    """One push of the run log (problem units unless the key names a unit). ``states``: add the
    block states (n, 3) the push was decided from (``before``), the surrogate's prediction
    after it (``predicted``) and the observation after it (``observed``), to render pushes."""
    out = {
        "index": r.index, "kind": r.kind, "fault": r.fault, "detail": r.detail, "retries": r.retries,
        "planning_wall_s": _num(r.planning_wall_s, 4),
        "start": [_num(v) for v in r.start], "direction": [_num(v) for v in r.direction],
        "distance": _num(r.distance), "greedy": r.greedy, "planned_by": r.planned_by or None,
        "command": {"start_xy_m": [_num(v) for v in r.command.start_xy_m],
                    "direction": [_num(v) for v in r.command.direction], "distance_m": _num(r.command.distance_m)},
        "t_sent_s": _num(r.t_sent_s, 4), "t_end_s": _num(r.t_end_s, 4),
        "prediction_error_mean_mm": _num(r.error_mean_m * 1e3, 4),
        "prediction_error_max_mm": _num(r.error_max_m * 1e3, 4),
        "prediction_yaw_error_mean_deg": _num(math.degrees(r.yaw_error_mean_rad), 3),
        "prediction_yaw_error_max_deg": _num(math.degrees(r.yaw_error_max_rad), 3),
        "objects_at_goal": r.objects_at_goal if r.finished else None,
        "lost": list(r.lost) if r.finished else None, "gained": list(r.gained) if r.finished else None,
        "lost_unpredicted": list(r.lost_unpredicted) if r.finished else None,
    }
    if states:
        out.update(before=_state_json(r.before), predicted=_state_json(r.predicted), observed=_state_json(r.observed))
    return out


def block_goal_errors(task, state: np.ndarray, meters_per_unit: float) -> list[dict]:
    """Each block's pose (problem units), its goal, whether it is at goal, and its position
    (mm) and yaw (deg, modulo the block's symmetry, when the goal weights yaw) errors."""
    goals = Goals(task)
    at_goal, target = goals.status(state)
    ga = goals.arrays
    rows = []
    for b in task.problem.blocks:
        k = b.id
        g = int(ga.block_group[k])
        row = {"id": k, "class": b.cls, "pose": [_num(v, 4) for v in state[k]]}
        if g < 0:
            row.update(goal=None, at_goal=None, position_error_mm=None, yaw_error_deg=None)
        else:
            err = float(np.hypot(*(state[k, :2] - target[k, :2]))) * meters_per_unit * 1e3
            yaw = (abs(float(wrap_angle(state[k, 2] - target[k, 2], ga.period[k])))
                   if ga.weights[g][2] > 0 else None)
            row.update(goal=[_num(v, 4) for v in target[k]], at_goal=bool(at_goal[k]),
                       position_error_mm=_num(err, 3), yaw_error_deg=_num(math.degrees(yaw), 3) if yaw is not None else None)
        rows.append(row)
    return rows


def _block_poses_system(diagram):
    if not diagram.HasSubsystemNamed("station"):
        return None
    station = diagram.GetSubsystemByName("station")
    if not station.HasSubsystemNamed("block_poses"):
        return None
    return station.GetSubsystemByName("block_poses")


def block_heights_tilts(diagram, context) -> np.ndarray | None:
    """(n, 3) true height (m), tilt and roll (deg) of each block from the diagram's ``station``
    (:meth:`BlockPoses.heights_and_tilts`), or None when it has no simulated plant."""
    poses = _block_poses_system(diagram)
    return None if poses is None else poses.heights_and_tilts(poses.GetMyContextFromRoot(context))


def block_transforms(diagram, context) -> np.ndarray | None:
    """(n, 7) true full pose of each block, x, y, z (m) and quaternion w, x, y, z
    (:meth:`BlockPoses.transforms`), or None when the diagram has no simulated plant."""
    poses = _block_poses_system(diagram)
    return None if poses is None else poses.transforms(poses.GetMyContextFromRoot(context))


def not_flat_ids(heights_tilts: np.ndarray) -> list[int]:
    """Indices of the blocks not lying flat on their bottom face in an (n, 2 or 3) array of
    heights (m), tilts and rolls (deg): the rule of :func:`add_heights_tilts`."""
    ht = np.asarray(heights_tilts, dtype=float)
    z = np.median(ht[:, 0])
    roll = ht[:, 2] if ht.shape[1] > 2 else np.zeros(len(ht))
    bad = (ht[:, 1] > NOT_FLAT_TILT_DEG) | (np.abs(ht[:, 0] - z) > NOT_FLAT_HEIGHT_M) | (roll > NOT_FLAT_TILT_DEG)
    return [int(i) for i in np.flatnonzero(bad)]


def add_heights_tilts(rows: list[dict], heights_tilts: np.ndarray) -> list[int]:
    """Add ``height_m``, ``tilt_deg`` and (given a third column) ``roll_deg`` to each of ``rows``
    (:func:`block_goal_errors`); returns the ids of the blocks not lying flat on their bottom
    face: tilted more than NOT_FLAT_TILT_DEG, more than NOT_FLAT_HEIGHT_M off the blocks'
    median height, or rolled more than NOT_FLAT_TILT_DEG (onto a side, or upside down)."""
    ht = np.asarray(heights_tilts, dtype=float)
    for row, v in zip(rows, ht):
        row["height_m"] = _num(v[0], 5)
        row["tilt_deg"] = _num(v[1], 2)
        if len(v) > 2:
            row["roll_deg"] = _num(v[2], 1)
    return [rows[i]["id"] for i in not_flat_ids(ht)]


def run_report(spec, outcome: RunOutcome, *, header: dict, states: bool = False) -> dict:
    """The run log: ``header`` (what was run), the outcome, every push (with the block states
    around it if ``states``: :func:`push_record_json`), and (once the run has ended) each
    block's error against its goal from the true final poses (or the last observation, on
    hardware)."""
    st = outcome.status
    loop = outcome.loop
    report = dict(header)
    report.update({
        "mode": st.mode if not outcome.interrupted else "interrupted", "solved": st.mode == "solved",
        "reason": st.reason if not outcome.interrupted else "interrupted", "objects_at_goal": st.objects_at_goal,
        "num_objects": st.num_objects, "pushes_sent": st.pushes_sent, "pushes_done": st.pushes_done,
        "pushes_aborted": st.pushes_aborted, "replans": st.replans, "repairs": st.repairs,
        "unconfirmed": st.unconfirmed, "sim_time_s": _num(outcome.sim_time_s, 3), "wall_time_s": _num(outcome.wall_time_s, 3),
        "real_time_rate": _num(outcome.sim_time_s / max(outcome.wall_time_s, 1e-9), 4),
        "units": {"length": spec.problem.units.length, "meters_per_unit": spec.meters_per_unit, "angle": "rad"},
        "pushes": [push_record_json(r, states=states) for r in loop.records],
    })
    final = None
    if outcome.final_poses_m is not None:
        final = spec.to_problem(outcome.final_poses_m)
        report["final_source"] = "ground_truth"
    elif loop.observed is not None:
        final = loop.observed
        report["final_source"] = "estimate"
    if final is not None:
        rows = block_goal_errors(spec.task, final, spec.meters_per_unit)
        if outcome.final_poses_m is not None and outcome.final_heights_tilts is not None:
            report["blocks_not_flat"] = add_heights_tilts(rows, outcome.final_heights_tilts)
        report["blocks"] = rows
        pos = [r["position_error_mm"] for r in rows if r["position_error_mm"] is not None]
        yaw = [r["yaw_error_deg"] for r in rows if r["yaw_error_deg"] is not None]
        report["final_objects_at_goal"] = int(sum(1 for r in rows if r["at_goal"]))
        report["goal_position_error_mm"] = {"mean": _num(np.mean(pos), 3) if pos else None,
                                            "max": _num(np.max(pos), 3) if pos else None}
        report["goal_yaw_error_deg"] = {"mean": _num(np.mean(yaw), 3) if yaw else None,
                                        "max": _num(np.max(yaw), 3) if yaw else None}
    return report


def AddGoalMarkers(meshcat, task, meters_per_unit: float, prefix: str = "goals") -> int:
    """Translucent block-sized squares at the goal slots (the group's colour), plus a fainter
    square of the tolerance for single-slot goal regions. Returns how many were drawn. Call
    before a recording starts: a recording keeps transforms only."""
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform, RotationMatrix

    problem = task.problem
    mpu = float(meters_per_unit)
    count = 0
    for gi, g in enumerate(task.goals):
        try:
            rgb = hex_to_rgb(problem.blocks[g.block_ids[0]].color) if g.block_ids else (0.5, 0.5, 0.5)
        except ValueError:
            rgb = (0.5, 0.5, 0.5)
        sx, sy = problem.blocks[g.block_ids[0]].size if g.block_ids else (1.0, 1.0)
        for si, (x, y, th) in enumerate(g.slots):
            path = f"{prefix}/{gi}/{si}"
            meshcat.SetObject(path, Box(sx * mpu, sy * mpu, 0.0008), Rgba(*rgb, 0.4))
            meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeZRotation(float(th)),
                                                      [float(x) * mpu, float(y) * mpu, 0.0005]))
            count += 1
        if g.unlimited and len(g.slots) == 1:
            x, y, _ = g.slots[0]
            side = 2 * float(g.tolerance) * mpu
            path = f"{prefix}/{gi}/tolerance"
            meshcat.SetObject(path, Box(side, side, 0.0004), Rgba(*rgb, 0.15))
            meshcat.SetTransform(path, RigidTransform([float(x) * mpu, float(y) * mpu, 0.0002]))
            count += 1
    return count


__all__ = ["AddGoalMarkers", "RunOutcome", "SimulateRearrangement", "add_heights_tilts", "block_goal_errors",
           "block_heights_tilts", "block_transforms", "push_record_json", "run_report"]
