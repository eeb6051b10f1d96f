"""Resuming a simulated closed-loop run from its run log.

``rearrange run --out RUN.json`` rewrites the log after every push. In simulation the log also
holds ``resume_state``: the true pose (position and quaternion) of every block at the last push
boundary, once the blocks have settled. ``rearrange run SCENARIO --resume RUN.json`` builds a
new diagram whose blocks start exactly there (tipped or rolled blocks included) and goes on.
The log's finished pushes are kept and the new ones appended. Push indices, simulated time,
wall time, the counters and the caps (pushes, simulated seconds) all carry on from the log.
The replan counter carries on too, so the plans' seeds do not repeat. ``segments`` lists where
each part of the run began.

Not carried over, by design:

- the arm's posture (it starts at home, as every run does);
- the plan in progress (the first decision is a full plan, with the first plan's budget);
- the blocks' velocities (zero: the state is taken with the blocks at rest);
- the estimator's memory (estimates start afresh).

A push that was sent but had not ended when the run stopped is dropped; the resumed run plans
from the state before it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.problem import Task
from .systems.push_loop import RunSoFar

MAX_RUN_LOG_BYTES = 64 * 2**20
"""Largest run log read back (a 2,000-push log is about 2 MB)."""
RESUMABLE_KEYS = ("problem", "seed", "estimator", "algorithm")
"""Header fields that must match between the log and the command that resumes it."""


@dataclass(frozen=True)
class Resume:
    """A run log read back for resuming (:func:`LoadRunLog`).

    ``source``: the log's path; ``so_far``: pushes, simulated seconds, replans and repairs so
    far; ``pushes``: the log's finished push records; ``pushes_done`` / ``pushes_aborted`` /
    ``unconfirmed``: its counters; ``wall_time_s``: wall seconds so far; ``block_transforms_m``:
    (n, 7) x, y, z (m), quaternion w, x, y, z of each block; ``not_flat_events`` and
    ``segments`` of the log.
    """

    source: str
    so_far: RunSoFar
    pushes: tuple[dict, ...]
    pushes_done: int
    pushes_aborted: int
    unconfirmed: int
    wall_time_s: float
    block_transforms_m: np.ndarray
    state: dict | None = None
    not_flat_events: tuple[dict, ...] = ()
    segments: tuple[dict, ...] = ()


def resume_state(transforms_m: np.ndarray, *, after_push: int | None, sim_time_s: float) -> dict:
    """The log's ``resume_state`` from (n, 7) block poses (:meth:`BlockPoses.transforms`)."""
    return {"after_push": after_push, "sim_time_s": round(float(sim_time_s), 4),
            "block_poses_m": [[round(float(v), 7) for v in row] for row in np.asarray(transforms_m, float)]}


def _fail(source: str, key: str, message: str) -> InputError:
    return InputError(source, key, message)


def _read(path) -> dict:
    source = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_RUN_LOG_BYTES + 1)
    except FileNotFoundError:
        raise _fail(source, "", "no such run log") from None
    except OSError as exc:
        raise _fail(source, "", f"cannot read file: {exc.strerror or exc}") from None
    if len(raw) > MAX_RUN_LOG_BYTES:
        raise _fail(source, "", f"larger than {MAX_RUN_LOG_BYTES // 2**20} MiB: not a run log")
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise _fail(source, "", "not UTF-8 text: not a run log") from None
    except json.JSONDecodeError as exc:
        raise _fail(source, "", f"invalid JSON: line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise _fail(source, "", "invalid JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise _fail(source, "", "not a run log (expected a JSON object)")
    return data


def _count(source: str, data: dict, key: str) -> int:
    v = data.get(key, 0)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise _fail(source, key, f"must be an integer >= 0, got {v!r:.40}")
    return v


def _seconds(source: str, data: dict, key: str, where: str | None = None) -> float:
    v = data.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise _fail(source, where or key, f"must be a number of seconds >= 0, got {v!r:.40}")
    return float(v)


def LoadRunLog(path, *, header: dict, num_blocks: int, table_xy_bounds_m) -> Resume:
    """Read and check the run log ``path`` for resuming the run ``header`` describes (the
    command's problem, seed, estimator and algorithm must be the log's). Raises InputError
    naming the file and field: not a run log, another run, a run that already ended (solved
    or failed), no ``resume_state`` (a hardware run, or no push ended), or poses that do not
    fit ``num_blocks`` blocks on the table."""
    source = str(path)
    data = _read(path)
    if data.get("format") != "rearrange-run" or data.get("command") != "run":
        raise _fail(source, "format", "not a log of `rearrange run` (format rearrange-run, command run)")
    for key in RESUMABLE_KEYS:
        if data.get(key) != header.get(key):
            raise _fail(source, key, f"the logged run has {data.get(key)!r:.60}, this command {header.get(key)!r:.60}: "
                                     f"resume with the run's own settings")
    if data.get("mode") in ("solved", "failed"):
        reason = f" ({data.get('reason')!s:.80})" if data.get("reason") else ""
        raise _fail(source, "mode", f"the run already ended {data['mode']}{reason}: nothing to resume")
    rs = data.get("resume_state")
    if not isinstance(rs, dict):
        raise _fail(source, "resume_state", "missing: only a simulated run, logged after at least one push, "
                                            "can be resumed")
    after = rs.get("after_push")
    if after is not None and (isinstance(after, bool) or not isinstance(after, int) or after < 0):
        raise _fail(source, "resume_state.after_push", f"must be a push index >= 0 or null, got {after!r:.40}")
    t0 = _seconds(source, rs, "sim_time_s", "resume_state.sim_time_s")
    poses = rs.get("block_poses_m")
    if not isinstance(poses, list) or len(poses) != num_blocks:
        n = len(poses) if isinstance(poses, list) else None
        raise _fail(source, "resume_state.block_poses_m", f"must list {num_blocks} block poses, got {n}")
    rows = []
    for k, row in enumerate(poses):
        if (not isinstance(row, list) or len(row) != 7
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in row)):
            raise _fail(source, f"resume_state.block_poses_m[{k}]", "must be 7 finite numbers: x, y, z (m), "
                                                                     "quaternion w, x, y, z")
        rows.append(row)
    X = np.asarray(rows, dtype=np.float64).reshape(num_blocks, 7)
    x0, x1, y0, y1 = table_xy_bounds_m
    for k in range(num_blocks):
        x, y, z = X[k, :3]
        qn = float(np.linalg.norm(X[k, 3:]))
        if not (x0 <= x <= x1 and y0 <= y <= y1 and -0.01 <= z <= 1.0):
            raise _fail(source, f"resume_state.block_poses_m[{k}]", f"block at ({x:.3f}, {y:.3f}, {z:.3f}) m is not "
                                                                     "on the table")
        if abs(qn - 1.0) > 1e-3:
            raise _fail(source, f"resume_state.block_poses_m[{k}]", f"quaternion norm {qn:.4f} is not 1")
    pushes = data.get("pushes", [])
    if not isinstance(pushes, list):
        raise _fail(source, "pushes", "must be a list of push records")
    kept = []
    for i, p in enumerate(pushes):
        if not isinstance(p, dict) or isinstance(p.get("index"), bool) or not isinstance(p.get("index"), int):
            raise _fail(source, f"pushes[{i}]", "not a push record (no integer index)")
        if after is not None and p["index"] <= after:
            kept.append(p)
    if [p["index"] for p in kept] != list(range(len(kept))):
        raise _fail(source, "pushes", "push indices are not 0, 1, 2, ... up to resume_state.after_push")
    aborted = sum(1 for p in kept if p.get("fault"))
    events = data.get("not_flat_events", [])
    segments = data.get("segments", [])
    if not isinstance(events, list) or not isinstance(segments, list):
        raise _fail(source, "not_flat_events" if not isinstance(events, list) else "segments", "must be a list")
    so_far = RunSoFar(pushes_sent=len(kept), sim_time_s=t0, replans=_count(source, data, "replans"),
                      repairs=_count(source, data, "repairs"))
    return Resume(source=source, so_far=so_far, pushes=tuple(kept), pushes_done=len(kept) - aborted,
                  pushes_aborted=aborted, unconfirmed=_count(source, data, "unconfirmed"),
                  wall_time_s=_seconds(source, data, "wall_time_s"), block_transforms_m=X, state=dict(rs),
                  not_flat_events=tuple(e for e in events if isinstance(e, dict)),
                  segments=tuple(s for s in segments if isinstance(s, dict)))


def ResumedSpec(spec, resume: Resume):
    """``spec`` with its blocks starting where ``resume`` left them (:func:`SpecWithBlockPoses`)."""
    return SpecWithBlockPoses(spec, resume.block_transforms_m)


def planar_poses_m(transforms_m: np.ndarray) -> np.ndarray:
    """(n, 3) x_m, y_m and yaw (rad, of each block's x axis about world z, as
    :class:`~rearrange_drake.robot.systems.block_poses.BlockPoses` reports it) from (n, 7)
    x, y, z (m), quaternion w, x, y, z."""
    X = np.asarray(transforms_m, dtype=np.float64)
    w, qx, qy, qz = X[:, 3], X[:, 4], X[:, 5], X[:, 6]
    return np.column_stack([X[:, 0], X[:, 1], np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))])


def SpecWithBlockPoses(spec, transforms_m: np.ndarray):
    """``spec`` with its blocks starting at ``transforms_m`` ((n, 7) x, y, z (m), quaternion
    w, x, y, z): the full poses for the station, the planar ones (x, y and yaw about world z)
    for the task's initial state; the goals stay the ones resolved for the run."""
    X = np.asarray(transforms_m, dtype=np.float64)
    planar_m = planar_poses_m(X)
    task = Task(problem=spec.task.problem, initial_state=spec.to_problem(planar_m), goals=spec.task.goals)
    return replace(spec, task=task, initial_block_poses_m=planar_m, initial_block_transforms_m=X.copy())


def shift_segment_log(resume: Resume, log: dict) -> dict:
    """A resumed part's run log (``log``, counted from its own start) turned into the whole
    run's: the earlier pushes first, indices, times, counters and events shifted by what
    ``resume`` had done, and one more entry in ``segments``. Replans and repairs are already
    the run's totals (the planner's counters went on from the log's)."""
    n0, t0 = resume.so_far.pushes_sent, resume.so_far.sim_time_s
    out = dict(log)
    shifted = []
    for p in log.get("pushes", []):
        q = dict(p)
        q["index"] = p["index"] + n0
        for key in ("t_sent_s", "t_end_s"):
            if q.get(key) is not None:
                q[key] = round(q[key] + t0, 4)
        shifted.append(q)
    out["pushes"] = list(resume.pushes) + shifted
    out["pushes_sent"] = log["pushes_sent"] + n0
    out["pushes_done"] = log["pushes_done"] + resume.pushes_done
    out["pushes_aborted"] = log["pushes_aborted"] + resume.pushes_aborted
    out["unconfirmed"] = log["unconfirmed"] + resume.unconfirmed
    out["sim_time_s"] = round((log["sim_time_s"] or 0.0) + t0, 3)
    out["wall_time_s"] = round((log["wall_time_s"] or 0.0) + resume.wall_time_s, 3)
    out["real_time_rate"] = round(out["sim_time_s"] / max(out["wall_time_s"], 1e-9), 4)
    if "not_flat_events" in log:
        out["not_flat_events"] = list(resume.not_flat_events) + [
            {**e, "after_push": None if e.get("after_push") is None else e["after_push"] + n0,
             "t_s": round(e["t_s"] + t0, 3)} for e in log["not_flat_events"]]
    if isinstance(log.get("resume_state"), dict):
        rs = dict(log["resume_state"])
        rs["after_push"] = None if rs["after_push"] is None else rs["after_push"] + n0
        rs["sim_time_s"] = round(rs["sim_time_s"] + t0, 4)
        out["resume_state"] = rs
    elif resume.state is not None:
        out["resume_state"] = dict(resume.state)  # no push of this part ended: still the log's boundary
    earlier = list(resume.segments) or [{"first_push": 0, "sim_time_s": 0.0, "wall_time_s": 0.0}]
    out["segments"] = earlier + [{"first_push": n0, "sim_time_s": round(t0, 4),
                                  "wall_time_s": round(resume.wall_time_s, 3),
                                  "resumed_from": Path(resume.source).name}]
    return out


__all__ = ["LoadRunLog", "MAX_RUN_LOG_BYTES", "Resume", "ResumedSpec", "SpecWithBlockPoses", "planar_poses_m",
           "resume_state", "shift_segment_log"]
