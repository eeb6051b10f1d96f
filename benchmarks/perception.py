"""AprilTag pose estimation on rendered scenes of the sorting-32 scenario: accuracy, detection rate and time.

The station (``MakeRearrangementStation``, scenario ``sorting-32``, estimator ``apriltag``) is
built once per camera setting; for each of ``--frames`` frames the 32 blocks are placed at
random non-overlapping poses (seeded, inside the workspace's inner region, uniform yaw) by
setting the plant's free-body poses (no physics), the camera image is rendered (timed), and the
estimator's frame code (``AprilTagPoseEstimator.estimate_images``, the same code its 10 Hz
update runs) estimates the poses (timed). Errors are against the plant's poses.

A tag is *visible* when its block's face (the black square and its white margin, 95 % of the side) lies
inside the image and at least 99 % of the face's pixels in the camera's label image belong to
its block (so the arm hiding a tag from the overhead camera makes it not visible). Detection
rate = visible tags estimated / tags visible; also reported over tags whose black square alone
is visible (the margin may be hidden), and the count of tags estimated although not visible.
Settings: the default under-table camera and the overhead camera (``rearrange_drake.robot.perception
.cameras``), each with the arm at home and with the arm reaching over the workspace (its fence
tip 4 cm above the table at a random point of the inner region, solved by IK per frame); plus
the packed initial state of sorting-32 (every yaw 0: edges aligned with the pixel grid), the
under-table images with Gaussian blur (0.8 px) and noise (4 grey levels) added, 1280 x 960, and
the camera of the shipped scenario file as it is, and two other ArUco corner refinements
(the estimator uses "contour"), and the camera model without the half-pixel shift of Drake's
renders (``DRAKE_RENDER_SHIFT_PX``). Also the station's wall time per simulated
second with each estimator (``--sim-seconds``).

Writes ``benchmarks/results/perception.json``; ``benchmarks/perception.md`` is written by hand
from it. One core, niced:

    nice -n 15 python benchmarks/perception.py --frames 20
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
L = 0.0254


def random_poses(rng, n, half_extent_m, min_gap_m):
    """n block centres (x, y, yaw) uniform in the box, centres at least min_gap_m apart."""
    out = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 100000:
            raise RuntimeError("could not place blocks")
        p = rng.uniform(-1, 1, 2) * half_extent_m
        if all(math.dist(p, q[:2]) >= min_gap_m for q in out):
            out.append((p[0], p[1], rng.uniform(-math.pi, math.pi)))
    return np.array(out)


def build(setting: dict, cache_dir):
    from rearrange_drake.robot.perception.cameras import overhead_camera, under_table_camera
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station import MakeRearrangementStation

    scenario = LoadScenario(filename="sorting-32")
    scenario.estimator = "apriltag"
    if setting["camera"] == "scenario":  # the scenario file's own (first) camera
        from rearrange_drake.robot.scenario import camera_configs

        config = next(iter(camera_configs(scenario).values()))
    else:
        make = under_table_camera if setting["camera"] == "under_table" else overhead_camera
        config = make(width=setting.get("width", 640), height=setting.get("height", 480))
    config.label = True  # for the visibility ground truth only
    scenario.cameras = {config.name: config}
    diagram = MakeRearrangementStation(scenario, block_cache_dir=cache_dir)
    return scenario, config, diagram


def arm_over_table_ik(plant, plant_context, target_xyz, q0):
    """Joint angles that put the pusher tip at target_xyz (IK, position only)."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    ik = InverseKinematics(plant, plant_context, with_joint_limits=True)
    tip = plant.GetFrameByName("pusher_tip")
    t = np.asarray(target_xyz)
    ik.AddPositionConstraint(tip, np.zeros(3), plant.world_frame(), t - 1e-3, t + 1e-3)
    prog = ik.get_mutable_prog()
    q = ik.q()
    prog.SetInitialGuess(q, q0)
    result = Solve(prog)
    if not result.is_success():
        return None
    return result.GetSolution(q)


def run_setting(setting, args, rng):
    from pydrake.math import RigidTransform, RotationMatrix

    from rearrange_drake.robot.perception.camera_model import camera_model_from_config
    from rearrange_drake.robot.perception.detection import make_detector
    from rearrange_drake.robot.perception.fusion import CameraView, estimate_frame
    from rearrange_drake.robot.perception.plane_pose import tag_corners_in_block
    from rearrange_drake.core.problem_file import load_problem

    scenario, config, diagram = build(setting, args.cache)
    name = config.name
    estimator = diagram.GetSubsystemByName("pose_estimator")
    plant = diagram.GetSubsystemByName("plant")
    sensor = diagram.GetSubsystemByName(f"rgbd_sensor_{name}")
    ctx = diagram.CreateDefaultContext()
    plant_ctx = plant.GetMyMutableContextFromRoot(ctx)
    sensor_ctx = sensor.GetMyContextFromRoot(ctx)
    rgb_port = diagram.GetOutputPort(f"{name}.rgb_image")
    label_port = sensor.GetOutputPort("label_image")
    cam = camera_model_from_config(config)
    view = estimator.views[name]
    n = 32
    bodies = [plant.GetBodyByName(f"block_{k}") for k in range(n)]
    block_labels = [int(b.index()) for b in bodies]
    iiwa = plant.GetModelInstanceByName("iiwa")
    q_home = plant.GetPositions(plant_ctx, iiwa).copy()
    # which label value the plant gave each block (read back from a render)
    problem = load_problem("sorting-32")
    inner = np.array([problem.workspace.width, problem.workspace.height]) / 2 - problem.workspace.out_of_bounds
    half = inner * 1e-3 - 0.5 * L * math.sqrt(2)

    noise_rng = np.random.default_rng([args.seed, 99])
    detector = make_detector(setting["corner_refinement"]) if "corner_refinement" in setting else None
    views = None
    if setting.get("no_pixel_shift"):  # the camera model without the Drake render half-pixel shift
        v = estimator.views[name]
        views = {name: CameraView(camera_model_from_config(config, rendered_by_drake=False), v.face, v.plane_z_m)}
    frames = []
    n_frames = args.frames + 1  # frame 0 warms the renderer and is not timed
    for f in range(n_frames):
        if setting.get("packed"):
            task = problem.make_task(scenario.seed)
            poses = np.array(task.initial_state, dtype=float)
            poses[:, :2] *= 1e-3
        else:
            poses = random_poses(rng, n, half, L * math.sqrt(2) + 1e-3)
        for body, (x, y, yaw) in zip(bodies, poses):
            plant.SetFreeBodyPose(plant_ctx, body, RigidTransform(RotationMatrix.MakeZRotation(yaw), [x, y, L / 2]))
        if setting.get("arm_over"):
            target = [rng.uniform(-half[0], half[0]), rng.uniform(-half[1], half[1]), 0.04]
            plant.SetPositions(plant_ctx, iiwa, q_home)
            q = arm_over_table_ik(plant, plant_ctx, target, plant.GetPositions(plant_ctx))
            if q is None:
                raise RuntimeError(f"IK failed for {target}")
            plant.SetPositions(plant_ctx, iiwa, plant.GetPositionsFromArray(iiwa, q))
        truth = diagram.GetOutputPort("block_poses").Eval(ctx).reshape(-1, 3)
        t0 = time.perf_counter()
        image = rgb_port.Eval(ctx)
        t1 = time.perf_counter()
        data = image.data
        if setting.get("noise_std") or setting.get("blur_px"):  # a camera's blur and noise (not timed)
            gray = cv2.cvtColor(data, cv2.COLOR_RGBA2GRAY).astype(np.float64)
            if setting.get("blur_px"):
                gray = cv2.GaussianBlur(gray, (0, 0), setting["blur_px"])
            gray = gray + noise_rng.normal(0.0, setting.get("noise_std", 0.0), gray.shape)
            data = np.clip(np.rint(gray), 0, 255).astype(np.uint8)
        t_est = time.perf_counter()
        if detector is None and views is None:
            frame = estimator.estimate_images({name: data})  # what the 10 Hz update runs
        else:
            frame = estimate_frame({name: data}, views or estimator.views, tag_side_m=estimator.tag_side_m,
                                   block_ids=range(n), detector=detector or make_detector())
        t2 = time.perf_counter()
        labels = label_port.Eval(sensor_ctx).data[:, :, 0]
        # visibility from the label image
        visible = np.zeros(n, dtype=bool)  # the whole face (tag and white margin) unhidden
        visible_square = np.zeros(n, dtype=bool)  # the tag's black square unhidden
        for k, (x, y, yaw) in enumerate(truth):
            c, s = math.cos(yaw), math.sin(yaw)
            for side, flags in ((0.95 * L, visible), (estimator.tag_side_m, visible_square)):
                corners = tag_corners_in_block(view.face, side) @ np.array([[c, s], [-s, c]]) + [x, y]
                px = cam.project(np.column_stack((corners, np.full(4, view.plane_z_m))))
                if not np.all(np.isfinite(px)) or px[:, 0].min() < 0 or px[:, 1].min() < 0 or \
                        px[:, 0].max() > cam.width - 1 or px[:, 1].max() > cam.height - 1:
                    continue
                mask = np.zeros(labels.shape, np.uint8)
                cv2.fillConvexPoly(mask, np.round(px).astype(np.int32), 1)
                vals = labels[mask > 0]
                # the plant labels each body's geometry with its body index
                flags[k] = len(vals) > 0 and np.mean(vals == block_labels[k]) >= 0.99
        est_ids = set(frame.poses)
        rec = {"render_s": t1 - t0, "estimate_s": t2 - t_est, "visible": int(visible.sum()),
               "visible_square": int(visible_square.sum()),
               "detected_visible_square": int(sum(1 for k in range(n) if visible_square[k] and k in est_ids)),
               "detected_visible": int(sum(1 for k in range(n) if visible[k] and k in est_ids)),
               "detected_not_visible": int(sum(1 for k in range(n) if not visible[k] and k in est_ids)),
               "rejected": dict(frame.rejected), "pos_err_m": [], "yaw_err_deg": []}
        for k in range(n):
            if k in est_ids:
                x, y, yaw = frame.poses[k]
                rec["pos_err_m"].append(math.hypot(x - truth[k, 0], y - truth[k, 1]))
                rec["yaw_err_deg"].append(math.degrees(abs((yaw - truth[k, 2] + math.pi) % (2 * math.pi) - math.pi)))
        if f > 0:
            frames.append(rec)
        if args.save_images and f == 1:
            out = HERE / "results" / f"perception_{setting['label']}.png"
            cv2.imwrite(str(out), cv2.cvtColor(image.data, cv2.COLOR_RGBA2BGR))
    pos = np.concatenate([r["pos_err_m"] for r in frames]) * 1e3
    yaw = np.concatenate([r["yaw_err_deg"] for r in frames])
    vis = sum(r["visible"] for r in frames)
    det = sum(r["detected_visible"] for r in frames)
    render = np.array([r["render_s"] for r in frames]) * 1e3
    est = np.array([r["estimate_s"] for r in frames]) * 1e3
    rejected = {k: sum(r["rejected"][k] for r in frames) for k in frames[0]["rejected"]}
    summary = {
        "setting": setting,
        "camera": {"width": config.width, "height": config.height, "fov_y_deg": getattr(config.focal, "y", None),
                   "X_WC_translation_m": cam.p_WC.tolist(), "looks_up": cam.looks_up},
        "frames": len(frames), "tags_visible": vis, "tags_detected_of_visible": det,
        "detection_rate": det / vis if vis else None,
        "detected_not_visible": sum(r["detected_not_visible"] for r in frames),
        "tag_squares_visible": sum(r["visible_square"] for r in frames),
        "detected_of_visible_squares": sum(r["detected_visible_square"] for r in frames),
        "position_error_mm": {"mean": float(pos.mean()), "median": float(np.median(pos)),
                              "p95": float(np.percentile(pos, 95)), "max": float(pos.max())},
        "yaw_error_deg": {"mean": float(yaw.mean()), "median": float(np.median(yaw)),
                          "p95": float(np.percentile(yaw, 95)), "max": float(yaw.max())},
        "render_ms": {"mean": float(render.mean()), "median": float(np.median(render)), "max": float(render.max())},
        "estimate_ms": {"mean": float(est.mean()), "median": float(np.median(est)), "max": float(est.max())},
        "rejected": rejected,
    }
    return summary


def sim_overhead(args):
    """Wall seconds per simulated second of the sorting-32 station (arm holding its home posture)
    with the ground-truth estimator and with the AprilTag estimator (render + estimate at 10 Hz)."""
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.perception.cameras import under_table_camera
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station import MakeRearrangementStation

    out = {}
    for estimator in ("ground_truth", "apriltag"):
        scenario = LoadScenario(filename="sorting-32")
        scenario.estimator = estimator
        scenario.cameras = {"under_table": under_table_camera()}
        diagram = MakeRearrangementStation(scenario, block_cache_dir=args.cache)
        sim = Simulator(diagram)
        ctx = sim.get_mutable_context()
        diagram.GetInputPort("iiwa.feedforward_torque").FixValue(ctx, np.zeros(7))
        diagram.GetInputPort("iiwa.position").FixValue(ctx, np.zeros(7))
        diagram.GetInputPort("iiwa.position").FixValue(ctx, diagram.GetOutputPort("iiwa.position_measured").Eval(ctx))
        sim.Initialize()
        sim.AdvanceTo(0.05)  # warm-up (first render)
        t0 = time.perf_counter()
        sim.AdvanceTo(0.05 + args.sim_seconds)
        wall = time.perf_counter() - t0
        est = diagram.GetOutputPort("estimated_poses").Eval(ctx)
        out[estimator] = {"wall_s_per_sim_s": wall / args.sim_seconds, "seen_now": int(est.seen_now.sum()),
                          "estimate_time_s": est.time_s}
        print(f"station sim, estimator {estimator:12s}: {wall / args.sim_seconds:.2f} wall s per sim s, "
              f"seen now {int(est.seen_now.sum())}/32", flush=True)
    return out


SETTINGS = {
    "under_table": {"camera": "under_table"},
    "under_table_arm": {"camera": "under_table", "arm_over": True},
    "overhead": {"camera": "overhead"},
    "overhead_arm": {"camera": "overhead", "arm_over": True},
    "under_table_packed": {"camera": "under_table", "packed": True},
    "under_table_noisy": {"camera": "under_table", "blur_px": 0.8, "noise_std": 4.0},
    "under_table_1280": {"camera": "under_table", "width": 1280, "height": 960},
    "scenario_camera": {"camera": "scenario"},
    "under_table_subpix": {"camera": "under_table", "corner_refinement": "subpix"},
    "under_table_no_refinement": {"camera": "under_table", "corner_refinement": "none"},
    "under_table_no_pixel_shift": {"camera": "under_table", "no_pixel_shift": True},
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--settings", default=",".join(SETTINGS), help="comma-separated: " + ", ".join(SETTINGS))
    ap.add_argument("--out", default=str(HERE / "results" / "perception.json"))
    ap.add_argument("--cache", default=None, help="block model cache folder (default ~/.cache/rearrange_drake)")
    ap.add_argument("--save-images", action="store_true", help="write one rendered frame per setting (PNG)")
    ap.add_argument("--sim-seconds", type=float, default=1.0,
                    help="simulated seconds for the station overhead measurement (0: skip)")
    args = ap.parse_args(argv)
    results = {}
    load_start = list(os.getloadavg())
    if args.sim_seconds > 0:
        results["station_sim"] = sim_overhead(args)
    for label in [x for x in args.settings.split(",") if x]:
        setting = dict(SETTINGS[label], label=label)
        rng = np.random.default_rng([args.seed, list(SETTINGS).index(label)])
        t0 = time.perf_counter()
        results[label] = run_setting(setting, args, rng)
        r = results[label]
        print(f"{label:20s} detected {r['tags_detected_of_visible']}/{r['tags_visible']} "
              f"pos mean {r['position_error_mm']['mean']:.3f} max {r['position_error_mm']['max']:.3f} mm, "
              f"yaw mean {r['yaw_error_deg']['mean']:.3f} max {r['yaw_error_deg']['max']:.3f} deg, "
              f"render {r['render_ms']['median']:.1f} ms, estimate {r['estimate_ms']['median']:.1f} ms (median) "
              f"rejected {r['rejected']}  [{time.perf_counter() - t0:.0f} s]", flush=True)
    from importlib.metadata import version

    import cv2

    meta = {"date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "frames_per_setting": args.frames, "seed": args.seed, "python": platform.python_version(),
            "drake": version("drake"), "opencv": cv2.__version__,
            "machine": platform.machine(), "cpus": os.cpu_count(), "niceness": os.nice(0),
            "load_average_1_5_15_min_at_start": load_start,
            "load_average_1_5_15_min_at_end": list(os.getloadavg()),
            "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])}
    Path(args.out).write_text(json.dumps({"meta": meta, "results": results}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
