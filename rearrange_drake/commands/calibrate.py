"""``rearrange calibrate``: write a camera file from calibration images.

``calibrate intrinsics IMAGES... --board 7x5 --square-m S --marker-m M --out CAMERA.yaml``:
intrinsics and distortion from images of a ChArUco board (OpenCV's ``calibrateCamera``).
``calibrate pose IMAGE --camera CAMERA.yaml --tags TAGS.yaml --out CAMERA.yaml``: the camera's
world pose from AprilTags at known places (``cv2.solvePnP``). Both print the RMS reprojection
error in pixels and write the camera file atomically.
"""

from __future__ import annotations

import argparse


def _board(text: str):
    from ..robot.hardware.calibration import parse_board_size

    try:
        return parse_board_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(subs) -> None:
    from .options import output_path, positive_number

    p = subs.add_parser("calibrate", help="calibrate a camera (intrinsics from a ChArUco board, pose from tags)",
                        description="Write a camera file (models/cameras/under_table.yaml shows the format) "
                                    "from calibration images.")
    kinds = p.add_subparsers(dest="calibration", metavar="{intrinsics,pose}")
    kinds.required = True

    i = kinds.add_parser("intrinsics", help="intrinsics and distortion from images of a ChArUco board",
                         description="Detect a ChArUco board in each image and fit the camera's intrinsics "
                                     "(fx, fy, cx, cy, pixels) and distortion with OpenCV; print the RMS "
                                     "reprojection error (px) and write the camera file. The name, pose and fps "
                                     "are kept from --camera (which may be the --out file); without it the pose "
                                     "is a placeholder until `rearrange calibrate pose`.")
    i.add_argument("images", nargs="+", metavar="IMAGES", help="board images (PNG, JPEG, ...), 3 or more, "
                                                              "the board at different angles and places")
    i.add_argument("--board", required=True, type=_board, metavar="SQUARES_XxSQUARES_Y",
                   help="chessboard squares along x and y, e.g. 7x5")
    i.add_argument("--square-m", required=True, type=positive_number("metres"), metavar="S",
                   help="side of a chessboard square in metres")
    i.add_argument("--marker-m", required=True, type=positive_number("metres"), metavar="M",
                   help="side of an ArUco marker in metres (smaller than the square)")
    i.add_argument("--dictionary", default="DICT_5X5_100", metavar="DICT",
                   help="the board's ArUco dictionary (default DICT_5X5_100)")
    i.add_argument("--legacy-pattern", action="store_true",
                   help="the board was made by OpenCV before 4.6 (layout differs for an even number of rows)")
    i.add_argument("--no-distortion", action="store_true", help="fit a distortion-free pinhole model")
    i.add_argument("--k3", action="store_true",
                   help="also fit the radial coefficient k3 (wide-angle lenses; default k3 = 0)")
    i.add_argument("--camera", metavar="CAMERA.yaml", help="camera file to take the name, pose and fps from")
    i.add_argument("--name", help="camera name (default: from --camera, else the --out file's stem)")
    i.add_argument("--out", required=True, type=output_path, metavar="CAMERA.yaml", help="camera file to write")
    i.set_defaults(func=cmd_intrinsics)

    q = kinds.add_parser("pose", help="the camera's world pose from AprilTags at known places",
                         description="Detect the tag36h11 tags of the tag file in IMAGE and fit the camera's "
                                     "world pose to their corners (cv2.solvePnP with the camera file's intrinsics "
                                     "and distortion); print the RMS reprojection error (px) and write the camera "
                                     "file. Tag file format: rearrange_drake/robot/hardware/calibration.py.")
    q.add_argument("image", metavar="IMAGE", help="image of the tags (PNG, JPEG, ...)")
    q.add_argument("--camera", required=True, metavar="CAMERA.yaml", help="camera file with the intrinsics")
    q.add_argument("--tags", required=True, metavar="TAGS.yaml",
                   help="tag file: family, tag_size_m and the world pose of each tag")
    q.add_argument("--out", required=True, type=output_path, metavar="CAMERA.yaml", help="camera file to write")
    q.set_defaults(func=cmd_pose)


def _write(model, path, header: str) -> None:
    from ..core.files import write_text_atomic
    from ..robot.perception.camera_model import camera_file_text

    write_text_atomic(camera_file_text(model, header=header), path)


def cmd_intrinsics(args) -> int:
    import numpy as np

    from ..core.errors import InputError
    from ..robot.hardware.calibration import calibrate_intrinsics, make_charuco_board
    from ..robot.perception.camera_model import CameraModel, load_camera_file
    from .estimate import _read_image
    from .options import check_writable

    check_writable(args.out, "--out")
    try:
        board = make_charuco_board(args.board, args.square_m, args.marker_m, args.dictionary,
                                   legacy_pattern=args.legacy_pattern)
    except ValueError as exc:
        raise InputError("", "--board", str(exc)) from None
    base = load_camera_file(args.camera) if args.camera else None
    images = ((path, _read_image(path)) for path in args.images)  # one at a time
    result = calibrate_intrinsics(images, board, fix_distortion=args.no_distortion, fit_k3=args.k3)
    name = args.name or (base.name if base else args.out.stem) or "camera"
    K = result.K
    model = CameraModel(name=name, width=result.width, height=result.height, fx=float(K[0, 0]), fy=float(K[1, 1]),
                        cx=float(K[0, 2]), cy=float(K[1, 2]), X_WC=base.X_WC if base else np.eye(4),
                        distortion=() if args.no_distortion else result.distortion, fps=base.fps if base else None)
    used = sum(1 for _, n in result.corners_per_image if n)
    header = (f"Intrinsics: `rearrange calibrate intrinsics`, {used} of {len(args.images)} images of a "
              f"{args.board[0]}x{args.board[1]} ChArUco board, RMS reprojection error {result.rms_px:.3f} px.")
    if base is None:
        header += "\nPose: placeholder (identity), not calibrated: run `rearrange calibrate pose`."
    _write(model, args.out, header)
    for path, n in result.corners_per_image:
        print(f"  {path}: {n} corners" if n else f"  {path}: skipped (board not found)")
    sd = result.std_px
    print(f"intrinsics: fx {model.fx:.2f} +- {sd[0]:.2f}, fy {model.fy:.2f} +- {sd[1]:.2f}, "
          f"cx {model.cx:.2f} +- {sd[2]:.2f}, cy {model.cy:.2f} +- {sd[3]:.2f} px, "
          f"distortion {[round(v, 5) for v in model.distortion]}")
    print(f"reprojection error: {result.rms_px:.3f} px (RMS over {used} images)")
    print(f"wrote {args.out}" + ("" if base else " (pose is a placeholder: run `rearrange calibrate pose`)"))
    return 0


def cmd_pose(args) -> int:
    import dataclasses

    from ..robot.hardware.calibration import calibrate_pose, load_tag_file
    from ..robot.perception.camera_model import load_camera_file
    from .estimate import _read_image
    from .options import check_writable

    check_writable(args.out, "--out")
    camera = load_camera_file(args.camera)
    tags = load_tag_file(args.tags)
    image = _read_image(args.image)
    result = calibrate_pose(image, camera, tags, source=args.image)
    model = dataclasses.replace(camera, X_WC=result.X_WC)
    header = (f"Pose: `rearrange calibrate pose` from {len(result.used)} tags, RMS reprojection error "
              f"{result.rms_px:.3f} px.")
    _write(model, args.out, header)
    pose = model.to_dict()["pose"]
    rot = pose.get("rotation_rpy_deg", pose.get("rotation_matrix"))
    print(f"tags used: {', '.join(map(str, result.used))}"
          + (f"; not seen: {', '.join(map(str, result.not_seen))}" if result.not_seen else "")
          + (f"; seen but not in {args.tags}: {', '.join(map(str, result.unknown))}" if result.unknown else ""))
    print(f"pose: translation_m {[round(v, 5) for v in pose['translation_m']]}, "
          f"rotation {[round(v, 4) for v in rot] if 'rotation_rpy_deg' in pose else rot}")
    print(f"reprojection error: {result.rms_px:.3f} px (RMS over {4 * len(result.used)} corners)")
    if result.rms_px > 2.0:
        print("warning: reprojection error above 2 px: check the tag file's poses and tag_size_m, and the "
              "camera file's intrinsics")
    if len(result.used) < 2:
        print("note: one tag only; a pose from 3 or more tags spread over the table is far more accurate")
    print(f"wrote {args.out}")
    return 0
