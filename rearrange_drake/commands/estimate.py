"""``rearrange estimate``: block poses (JSON) from the AprilTags in one image, for hardware users.

Same code path as the simulated station's AprilTag estimator: tag36h11 detection with corner
refinement, corner rays intersected with the known tag plane, the same plausibility checks.
"""

from __future__ import annotations

import argparse
import math


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (metres), got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v


def register(subs) -> None:
    from .options import int_list, positive_number

    p = subs.add_parser(
        "estimate", help="print the block poses seen in one camera image (JSON)",
        description="Detect the blocks' tag36h11 AprilTags in IMAGE and print their planar poses "
                    "(x_m, y_m, yaw_rad in the world frame) as JSON. The camera file (YAML) holds the "
                    "intrinsics and the camera's world pose (see models/cameras/under_table.yaml). A "
                    "camera looking up reads bottom tags on the table plane z = 0; one looking down reads "
                    "top tags at z = block height.")
    p.add_argument("image", metavar="IMAGE", help="image file (PNG, JPEG, ...; colour or gray)")
    p.add_argument("--camera", required=True, metavar="CAMERA.yaml", help="camera file: intrinsics and pose")
    p.add_argument("--block-size-m", type=positive_number("metres"), default=0.0254, metavar="L",
                   help="block side in metres (default 0.0254); the tag's black square is 0.8 of it")
    p.add_argument("--ids", type=int_list("ids"), metavar="IDS",
                   help="block ids in the scene, e.g. 0-31; other ids are rejected as unknown (default: any)")
    p.add_argument("--face", choices=("auto", "bottom", "top"), default="auto",
                   help="which faces' tags the camera sees (default auto: bottom if it looks up)")
    p.add_argument("--plane-z-m", type=_finite, metavar="Z",
                   help="height of the tag plane in metres (default 0 for bottom tags, L for top tags)")
    p.add_argument("--corner-refinement", choices=("contour", "subpix", "apriltag", "none"), default="contour",
                   help="ArUco corner refinement (default contour)")
    p.set_defaults(func=cmd_estimate)


def _read_image(path: str):
    import cv2
    import numpy as np

    from ..core.errors import InputError

    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise InputError(path, "", "image not found") from None
    except IsADirectoryError:
        raise InputError(path, "", "is a folder, not an image") from None
    except OSError as exc:
        raise InputError(path, "", f"cannot read image: {exc.strerror}") from None
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE) if data else None
    if image is None:
        raise InputError(path, "", "not an image OpenCV can decode (PNG, JPEG, ...)")
    return image


def cmd_estimate(args) -> int:
    import json

    from ..core.errors import InputError
    from ..robot.perception.camera_model import load_camera_file
    from ..robot.perception.detection import make_detector
    from ..robot.perception.fusion import CameraView, default_view, estimate_frame, tag_fraction

    camera = load_camera_file(args.camera)
    image = _read_image(args.image)
    h, w = image.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise InputError(args.image, "", f"image is {w}x{h} pixels but {args.camera} says "
                                         f"{camera.width}x{camera.height}")
    L = args.block_size_m
    view = default_view(camera, L)
    face = view.face if args.face == "auto" else args.face
    plane = args.plane_z_m if args.plane_z_m is not None else (0.0 if face == "bottom" else L)
    view = CameraView(camera, face, plane)
    tag_side = tag_fraction() * L
    frame = estimate_frame({camera.name: image}, {camera.name: view}, tag_side_m=tag_side, block_ids=args.ids,
                           detector=make_detector(args.corner_refinement))
    blocks = []
    for obs in sorted(frame.observations, key=lambda o: o.tag_id):
        if obs.status != "used":
            continue
        x, y, yaw = frame.poses[obs.tag_id]
        blocks.append({"id": obs.tag_id, "x_m": round(x, 6), "y_m": round(y, 6), "yaw_rad": round(yaw, 6),
                       "yaw_deg": round(math.degrees(yaw), 3),
                       "tag_side_m": round(sum(obs.pose.sides_m) / 4, 6), "fit_rms_m": round(obs.pose.rms_m, 7)})
    rejected = [{"id": o.tag_id, "reason": o.status,
                 "corners_px": [[round(float(u), 2), round(float(v), 2)] for u, v in o.corners_px]}
                for o in frame.observations if o.status != "used"]
    out = {"image": args.image, "camera": camera.name, "face": face, "plane_z_m": plane, "tag_side_m": tag_side,
           "blocks": blocks, "rejected_counts": frame.rejected, "rejected": rejected}
    if args.ids is not None:
        seen = {b["id"] for b in blocks}
        out["not_seen"] = [i for i in args.ids if i not in seen]
    print(json.dumps(out, indent=2))
    return 0
