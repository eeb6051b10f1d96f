"""The AprilTag estimator on the packed letters where closed-loop runs left the blocks.

For each run log of ``rearrange run`` (its ``resume_state``: every block's full pose after the
last push, from the simulator), the station of the log's scenario is built with the blocks
there, the scenario's cameras render once, and the estimator's frame code runs on the images
twice: with one detection pass only, and with the second pass for missing blocks
(``detection.detect_tags(expected_ids=...)``). Prints one JSON line per log: blocks seen by
each, the ids the second pass added, and the position / yaw error (mm, degrees; yaw modulo
the cube's 90 degrees) of every block seen, against the simulator's poses.

Usage (repository root)::

    python benchmarks/tag_retry.py benchmarks/results/closed_loop_drake_runs/word-icra-apriltag-*.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from rearrange_drake.core.geometry import wrap_angle
    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.robot.perception.detection import make_detector
    from rearrange_drake.robot.perception.fusion import estimate_frame
    from rearrange_drake.robot.resume import SpecWithBlockPoses, planar_poses_m
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station import MakeRearrangementStation
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("logs", nargs="+")
    args = ap.parse_args(argv)
    for path in args.logs:
        log = json.loads(Path(path).read_text())
        if not isinstance(log.get("resume_state"), dict):
            print(json.dumps({"log": path, "skipped": "no resume_state"}))
            continue
        scenario = LoadScenario(filename=log["scenario"])
        scenario.estimator = "apriltag"
        task = load_problem(log["problem_file"]).make_task(int(log["seed"]))
        X = np.array(log["resume_state"]["block_poses_m"], dtype=float)
        spec = SpecWithBlockPoses(ResolveStationSpec(scenario, task=task), X)
        station = MakeRearrangementStation(scenario, spec=spec)
        estimator = station.GetSubsystemByName("pose_estimator")
        context = station.CreateDefaultContext()
        images = {n: station.GetOutputPort(f"{n}.rgb_image").Eval(context).data for n in estimator.views}
        truth = planar_poses_m(X)
        row = {"log": path, "after_push": log["resume_state"].get("after_push"), "blocks": len(truth)}
        first = None
        for name, ids in (("one_pass", None), ("retry", range(len(truth)))):
            # without block ids the frame code has no expected ids, so no second pass (every id
            # in these scenes is a block's)
            frame = estimate_frame(images, estimator.views, tag_side_m=estimator.tag_side_m, block_ids=ids,
                                   detector=make_detector())
            errs = {i: (math.hypot(x - truth[i, 0], y - truth[i, 1]) * 1e3,
                        math.degrees(abs(float(wrap_angle(t - truth[i, 2], math.pi / 2)))))
                    for i, (x, y, t) in frame.poses.items()}
            row[name] = {"seen": len(frame.poses),
                         "position_error_mm_max": round(max(e[0] for e in errs.values()), 3),
                         "yaw_error_deg_median": round(float(np.median([e[1] for e in errs.values()])), 2),
                         "yaw_error_deg_max": round(max(e[1] for e in errs.values()), 2)}
            if first is None:
                first = set(frame.poses)
            else:
                row["added"] = {int(i): {"position_error_mm": round(errs[i][0], 3), "yaw_error_deg": round(errs[i][1], 2)}
                                for i in sorted(set(frame.poses) - first)}
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
