"""The AprilTag pose estimator without a renderer: synthetic tag images (OpenCV's marker generator
warped by the homography of a pinhole camera, with blur and noise) give block poses within
tolerance; missing, unknown, duplicate and malformed tags are handled; camera files, the
``rearrange estimate`` command and the LeafSystems."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError
from rearrange_drake.robot.perception.camera_model import (CameraModel, load_camera_file, parse_camera_dict,
                                                     rpy_to_matrix)
from rearrange_drake.robot.perception.estimates import EstimatedPoses
from rearrange_drake.robot.perception.fusion import CameraView, PoseTracker, default_view, estimate_frame
from rearrange_drake.robot.perception.plane_pose import tag_corners_in_block
from rearrange_drake.robot.perception.synthetic import face_texture, render_tags

REPO = Path(__file__).resolve().parents[1]
L = 0.0254  # block side, m
TAG = 0.8 * L
DICT = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def camera(name="under", *, rpy=(0.0, 0.0, 0.0), xyz=(0.0, 0.0, -0.48), width=640, height=480, fov_y_deg=40.0):
    f = height / 2 / math.tan(math.radians(fov_y_deg) / 2)
    X = np.eye(4)
    X[:3, :3] = rpy_to_matrix(rpy)
    X[:3, 3] = xyz
    return CameraModel(name, width, height, f, f, width / 2 - 0.5, height / 2 - 0.5, X)


def look_at(name, eye, target=(0.0, 0.0, 0.0), *, down_hint=(0.0, 1.0, 0.0), fov_y_deg=40.0):
    """A camera at ``eye`` whose optical axis passes through ``target``."""
    z = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    x = np.cross(down_hint, z)
    x /= np.linalg.norm(x)
    cam = camera(name, fov_y_deg=fov_y_deg)
    X = np.eye(4)
    X[:3, :3] = np.column_stack((x, np.cross(z, x), z))
    X[:3, 3] = eye
    return CameraModel(name, cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, X)


UNDER = camera()
OVERHEAD = camera("overhead", rpy=(math.pi, 0.0, 0.0), xyz=(0.0, 0.0, 0.48 + L))
OBLIQUE = look_at("oblique", (0.1, -0.13, -0.3), (-0.02, -0.03, 0.0), down_hint=(0.3, 1.0, 0.0),
                  fov_y_deg=50.0)  # looks up, tilted


def random_blocks(rng, n, *, ids=None, spacing=0.05, extent=(0.36, 0.26)):
    """n non-overlapping blocks on a jittered grid, random yaw."""
    cols = int(extent[0] / spacing) + 1
    cells = rng.permutation(cols * (int(extent[1] / spacing) + 1))[:n]
    out = []
    for k, c in enumerate(cells):
        x = -extent[0] / 2 + spacing * (c % cols) + rng.uniform(-0.006, 0.006)
        y = -extent[1] / 2 + spacing * (c // cols) + rng.uniform(-0.006, 0.006)
        out.append((int(ids[k] if ids is not None else k), x, y, float(rng.uniform(-math.pi, math.pi))))
    return out


def errors(frame, blocks):
    pos, yaw = [], []
    for tag_id, x, y, th in blocks:
        px, py, pth = frame.poses[tag_id]
        pos.append(math.hypot(px - x, py - y))
        yaw.append(abs((pth - th + math.pi) % (2 * math.pi) - math.pi))
    return np.array(pos), np.degrees(yaw)


def view(cam):
    return default_view(cam, L)


# --------------------------------------------------------------------------- conventions
def test_corner_convention_matches_tags_module():
    from rearrange_drake.robot import tags

    for face in ("top", "bottom"):
        np.testing.assert_allclose(tag_corners_in_block(face, tags.TAG_FRACTION * L),
                                   tags.tag_corners_block_frame(face, L))
    assert tags.TAG_FRACTION == pytest.approx(0.8)


def _paste_marker(cam, rotate=None):
    """An image with one upright (or cv2.rotate-d) marker pasted at the image centre (no warp)."""
    img = np.full((cam.height, cam.width), 128, np.uint8)
    side = 64
    face = face_texture(7, 80)
    face = cv2.resize(face, (side + 16, side + 16), interpolation=cv2.INTER_NEAREST)
    if rotate is not None:
        face = cv2.rotate(face, rotate)
    r0, c0 = cam.height // 2 - face.shape[0] // 2, cam.width // 2 - face.shape[1] // 2
    img[r0:r0 + face.shape[0], c0:c0 + face.shape[1]] = face
    return img


@pytest.mark.parametrize("cam,cw_is_positive", [(UNDER, True), (OVERHEAD, False)])
def test_marker_read_upright_has_yaw_zero(cam, cw_is_positive):
    """Independent of the synthetic renderer: a marker upright in the image is yaw 0 (bottom tags
    from below and top tags from above both read normally); turned 90 deg on screen it is +-90 deg
    (from below, world counter-clockwise looks clockwise)."""
    v = view(cam)
    frame = estimate_frame({cam.name: _paste_marker(cam)}, {cam.name: v}, tag_side_m=1.0, side_tolerance=10.0)
    assert set(frame.poses) == {7}
    assert frame.poses[7][2] == pytest.approx(0.0, abs=1e-3)
    frame = estimate_frame({cam.name: _paste_marker(cam, cv2.ROTATE_90_CLOCKWISE)}, {cam.name: v}, tag_side_m=1.0,
                           side_tolerance=10.0)
    want = math.pi / 2 if cw_is_positive else -math.pi / 2
    assert frame.poses[7][2] == pytest.approx(want, abs=1e-3)


# --------------------------------------------------------------------------- accuracy
@pytest.mark.parametrize("cam", [UNDER, OVERHEAD, OBLIQUE], ids=lambda c: c.name)
def test_synthetic_poses_within_tolerance(cam, rng):
    blocks = random_blocks(rng, 12, extent=(0.24, 0.18))
    v = view(cam)
    img = render_tags(cam, blocks, face=v.face, plane_z_m=v.plane_z_m, block_size_m=L, blur_sigma_px=0.8,
                      noise_std=4.0, rng=rng)
    frame = estimate_frame({cam.name: img}, {cam.name: v}, tag_side_m=TAG, block_ids=range(12))
    assert set(frame.poses) == set(range(12)), frame.rejected
    pos, yaw = errors(frame, blocks)
    assert pos.max() < 1.0e-3 and pos.mean() < 0.5e-3, pos
    assert yaw.max() < 2.0 and yaw.mean() < 1.0, yaw
    assert sum(frame.rejected.values()) == 0


def test_wrong_plane_height_shifts_the_estimate(rng):
    """The plane matters: intersecting with a plane 1 cm off moves off-axis blocks measurably."""
    blocks = [(0, 0.15, 0.1, 0.3)]
    img = render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0, block_size_m=L)
    good = estimate_frame({"under": img}, {"under": CameraView(UNDER, "bottom", 0.0)}, tag_side_m=TAG)
    bad = estimate_frame({"under": img}, {"under": CameraView(UNDER, "bottom", 0.01)}, tag_side_m=TAG)
    assert math.dist(good.poses[0][:2], blocks[0][1:3]) < 0.5e-3
    assert math.dist(bad.poses[0][:2], blocks[0][1:3]) > 2e-3


def test_rays_that_miss_the_plane_give_no_pose():
    from rearrange_drake.robot.perception.plane_pose import planar_tag_pose, planar_tag_poses

    corners = np.array([[300.0, 220.0], [340.0, 220.0], [340.0, 260.0], [300.0, 260.0]])
    assert planar_tag_pose(UNDER, corners, plane_z_m=-1.0, face="bottom", tag_side_m=TAG) is None  # behind
    both = planar_tag_poses(UNDER, np.stack((corners, corners)), plane_z_m=0.0, face="bottom", tag_side_m=TAG)
    one = planar_tag_pose(UNDER, corners, plane_z_m=0.0, face="bottom", tag_side_m=TAG)
    assert both[0] == both[1] == one and one.x_m == pytest.approx(0.0, abs=1e-3)
    assert one.yaw_rad == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------- robustness
def test_missing_block_keeps_last_estimate_and_ages(rng):
    blocks = random_blocks(rng, 4)
    v = view(UNDER)
    tracker = PoseTracker(range(5))  # block 4 is never in view
    img = render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0, block_size_m=L)
    est = tracker.update(0.0, estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(5)))
    assert est.seen_now.tolist() == [True] * 4 + [False]
    assert np.isnan(est.poses[4]).all() and np.isnan(est.last_seen_s[4]) and est.age_s()[4] == np.inf
    first = est.pose(2)
    img = render_tags(UNDER, [b for b in blocks if b[0] != 2], face="bottom", plane_z_m=0.0, block_size_m=L)
    est = tracker.update(0.3, estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(5)))
    assert not est.seen_now[2] and est.seen_now[[0, 1, 3]].all()
    np.testing.assert_array_equal(est.pose(2), first)
    assert est.last_seen_s[2] == 0.0 and est.age_s()[2] == pytest.approx(0.3) and est.age_s()[0] == 0.0
    d = est.to_dict()
    json.dumps(d)  # JSON-ready: no NaN
    assert d["blocks"][4]["x_m"] is None and d["blocks"][4]["last_seen_s"] is None
    assert est.ever_seen.tolist() == [True] * 4 + [False]
    with pytest.raises(ValueError):
        est.poses[0, 0] = 1.0  # outputs are read-only


def test_no_image_and_empty_image_report_nothing():
    v = view(UNDER)
    frame = estimate_frame({}, {"under": v}, tag_side_m=TAG, block_ids=[0])
    assert frame.poses == {} and sum(frame.rejected.values()) == 0
    frame = estimate_frame({"under": np.zeros((480, 640, 4), np.uint8)}, {"under": v}, tag_side_m=TAG, block_ids=[0])
    assert frame.poses == {}


def test_unknown_ids_are_rejected_and_counted(rng):
    blocks = random_blocks(rng, 5, ids=[0, 1, 2, 100, 101])
    v = view(UNDER)
    img = render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0, block_size_m=L)
    frame = estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(3))
    assert set(frame.poses) == {0, 1, 2}
    assert frame.rejected["unknown_id"] == 2
    tracker = PoseTracker(range(3))
    tracker.update(0.0, frame)
    est = tracker.update(0.1, frame)
    assert est.rejected["unknown_id"] == 4 and est.rejected_now["unknown_id"] == 2


def test_duplicate_ids_are_all_rejected(rng):
    v = view(UNDER)
    tracker = PoseTracker(range(3))
    blocks = [(0, -0.1, 0.0, 0.2), (1, 0.0, 0.0, 0.0), (2, 0.1, 0.05, -1.0)]
    img = render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0, block_size_m=L)
    tracker.update(0.0, estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(3)))
    fake = blocks + [(1, 0.1, -0.08, 1.0)]  # a second tag 1 appears
    img = render_tags(UNDER, fake, face="bottom", plane_z_m=0.0, block_size_m=L)
    frame = estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(3))
    assert set(frame.poses) == {0, 2}
    assert frame.rejected["duplicate"] == 2
    est = tracker.update(0.1, frame)
    assert not est.seen_now[1] and est.pose(1)[:2] == pytest.approx([0.0, 0.0], abs=1e-3)
    assert est.rejected["duplicate"] == 2



def test_an_implausible_copy_of_an_id_does_not_hide_its_plausible_tag():
    """A cube's side tag seen obliquely next to its face-down tag is not a square on the tag plane:
    it is rejected as implausible and the real tag is used (before, both were duplicates)."""
    v = view(UNDER)
    blocks = [(0, -0.1, 0.0, 0.2), (1, 0.0, 0.0, 0.3), (99, 0.1, -0.05, -0.6)]  # 99: a stretched tag 1
    img = render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0, block_size_m=L,
                      textures={99: _malformed_texture(1, "stretched")})
    frame = estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(3))
    assert sorted(o.status for o in frame.observations if o.tag_id == 1) == ["implausible", "used"]
    assert set(frame.poses) == {0, 1} and frame.rejected["duplicate"] == 0 and frame.rejected["implausible"] == 1
    x, y, yaw = frame.poses[1]
    assert math.hypot(x, y) < 1e-3 and yaw == pytest.approx(0.3, abs=0.02)

def _malformed_texture(tag_id, kind, n=400):
    face = np.full((n, n), 255, np.uint8)
    marker = cv2.aruco.generateImageMarker(DICT, tag_id, 320)
    if kind == "small":  # a marker half the expected size
        m = cv2.resize(marker, (160, 160), interpolation=cv2.INTER_NEAREST)
        face[120:280, 120:280] = m
    elif kind == "stretched":  # not a square: 0.8 wide, 0.5 high
        m = cv2.resize(marker, (320, 200), interpolation=cv2.INTER_NEAREST)
        face[100:300, 40:360] = m
    return face


@pytest.mark.parametrize("kind", ["small", "stretched"])
def test_implausible_squares_are_rejected(kind):
    v = view(UNDER)
    blocks = [(0, -0.05, 0.02, 0.4), (1, 0.06, -0.03, -0.7)]
    img = render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0, block_size_m=L,
                      textures={1: _malformed_texture(1, kind)})
    frame = estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(2))
    assert set(frame.poses) == {0}
    assert frame.rejected["implausible"] == 1
    assert [o.status for o in frame.observations if o.tag_id == 1] == ["implausible"]


def test_corrupted_marker_is_not_used_as_its_block():
    """A marker with a blotch over its bits is either not decoded or rejected; never a wrong pose."""
    v = view(UNDER)
    tex = face_texture(3, 400)
    tex[150:250, 150:250] = 255 - tex[150:250, 150:250]
    img = render_tags(UNDER, [(3, 0.0, 0.0, 0.5)], face="bottom", plane_z_m=0.0, block_size_m=L, textures={3: tex})
    frame = estimate_frame({"under": img}, {"under": v}, tag_side_m=TAG, block_ids=range(4))
    for tag_id, pose in frame.poses.items():
        assert math.dist(pose[:2], (0.0, 0.0)) < 1e-3 and tag_id == 3


# --------------------------------------------------------------------------- several cameras
def test_two_cameras_fuse_and_disagreeing_cameras_are_rejected(rng):
    blocks = random_blocks(rng, 6, extent=(0.2, 0.14))
    views = {"under": view(UNDER), "oblique": view(OBLIQUE)}
    images = {name: render_tags(v.camera, blocks, face=v.face, plane_z_m=v.plane_z_m, block_size_m=L,
                                noise_std=2.0, rng=rng) for name, v in views.items()}
    frame = estimate_frame(images, views, tag_side_m=TAG, block_ids=range(6))
    assert set(frame.poses) == set(range(6))
    assert sum(o.status == "used" for o in frame.observations) == 12
    pos, yaw = errors(frame, blocks)
    assert pos.max() < 1e-3 and yaw.max() < 2.0
    # the oblique camera's calibration is 2 cm off: every block seen by both is inconsistent
    X = OBLIQUE.X_WC.copy()
    X[0, 3] += 0.02
    off = CameraModel("oblique", OBLIQUE.width, OBLIQUE.height, OBLIQUE.fx, OBLIQUE.fy, OBLIQUE.cx, OBLIQUE.cy, X)
    views["oblique"] = view(off)
    frame = estimate_frame(images, views, tag_side_m=TAG, block_ids=range(6))
    assert frame.poses == {} and frame.rejected["inconsistent"] == 12


# --------------------------------------------------------------------------- camera files
def test_example_camera_file_matches_the_default_camera():
    from rearrange_drake.robot.perception.camera_model import camera_model_from_config
    from rearrange_drake.robot.perception.cameras import under_table_camera

    m = load_camera_file(REPO / "models" / "cameras" / "under_table.yaml")
    d = camera_model_from_config(under_table_camera())
    assert (m.width, m.height) == (d.width, d.height) == (640, 480)
    np.testing.assert_allclose([m.fx, m.fy, m.cx, m.cy], [d.fx, d.fy, d.cx, d.cy])
    np.testing.assert_allclose(m.X_WC, d.X_WC, atol=1e-12)
    assert m.looks_up and not load_camera_file(REPO / "models" / "cameras" / "overhead.yaml").looks_up


def test_camera_model_from_config_and_rpy_match_drake():
    from pydrake.common.schema import Transform
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.systems.sensors import CameraConfig

    rpy = (0.3, -0.7, 2.1)
    np.testing.assert_allclose(rpy_to_matrix(rpy), RollPitchYaw(*rpy).ToRotationMatrix().matrix(), atol=1e-12)
    from rearrange_drake.robot.perception.camera_model import DRAKE_RENDER_SHIFT_PX, camera_model_from_config

    cfg = CameraConfig(width=320, height=200)
    cfg.X_PB = Transform(RigidTransform(RollPitchYaw(*rpy), [0.1, 0.2, -0.3]))
    cfg.X_BC = Transform(RigidTransform([0.01, 0.0, 0.0]))
    m = camera_model_from_config(cfg, "c")
    want = RigidTransform(RollPitchYaw(*rpy), [0.1, 0.2, -0.3]).multiply(RigidTransform([0.01, 0.0, 0.0]))
    np.testing.assert_allclose(m.X_WC, want.GetAsMatrix4(), atol=1e-12)
    assert m.cx == pytest.approx(cfg.principal_point()[0] + DRAKE_RENDER_SHIFT_PX)
    assert camera_model_from_config(cfg, rendered_by_drake=False).cy == pytest.approx(cfg.principal_point()[1])
    back = parse_camera_dict(m.to_dict())
    np.testing.assert_allclose(back.X_WC, m.X_WC, atol=1e-9)
    cfg.X_PB.base_frame = "iiwa_link_7"
    with pytest.raises(ValueError, match="fixed in the world"):
        camera_model_from_config(cfg)


GOOD = {"width": 640, "height": 480, "intrinsics": {"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5},
        "pose": {"translation_m": [0, 0, -0.5], "rotation_rpy_deg": [0, 0, 0]}}


@pytest.mark.parametrize("edit,key", [
    (lambda d: d.pop("intrinsics"), "intrinsics"),
    (lambda d: d["intrinsics"].pop("fy"), "intrinsics.fy"),
    (lambda d: d["intrinsics"].update(fx=-3), "intrinsics.fx"),
    (lambda d: d["intrinsics"].update(cx="a"), "intrinsics.cx"),
    (lambda d: d.update(width=0), "width"),
    (lambda d: d.update(height=480.5), "height"),
    (lambda d: d.update(lens=1), "lens"),
    (lambda d: d["pose"].update(translation_m=[0, 0]), "pose.translation_m"),
    (lambda d: d["pose"].update(rotation_matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "pose"),
    (lambda d: (d["pose"].pop("rotation_rpy_deg"), d["pose"].update(rotation_matrix=[[2, 0, 0], [0, 1, 0], [0, 0, 1]])),
     "pose.rotation_matrix"),
    (lambda d: d.update(distortion=[0.1, 0.2]), "distortion"),
])
def test_malformed_camera_file_names_the_field(tmp_path, edit, key):
    data = json.loads(json.dumps(GOOD))
    edit(data)
    path = tmp_path / "cam.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError) as info:
        load_camera_file(path)
    assert info.value.key == key and info.value.source == str(path)
    assert str(info.value).startswith(f"{path}: {key}: ")


def test_camera_file_not_yaml_or_missing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("width: [1, 2\n")
    with pytest.raises(InputError, match="invalid YAML"):
        load_camera_file(bad)
    with pytest.raises(InputError, match="camera file not found"):
        load_camera_file(tmp_path / "nope.yaml")


def test_distortion_is_undone():
    m = camera()
    dist = (-0.2, 0.05, 0.001, -0.001, 0.0)
    md = CameraModel(m.name, m.width, m.height, m.fx, m.fy, m.cx, m.cy, m.X_WC, dist)
    pts = np.array([[0.2, 0.1, 1.0], [-0.3, 0.2, 1.0]])
    px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), m.K, np.array(dist))
    np.testing.assert_allclose(md.normalized(px.reshape(-1, 2)), pts[:, :2], atol=1e-6)


# --------------------------------------------------------------------------- command line
def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("rearrange: error: ") and "Traceback" not in err
    return lines[0]


def test_cli_estimate_prints_poses(tmp_path, capsys, rng):
    cam_file = REPO / "models" / "cameras" / "under_table.yaml"
    cam = load_camera_file(cam_file)
    blocks = random_blocks(rng, 4, ids=[0, 1, 2, 9])
    img = render_tags(cam, blocks, face="bottom", plane_z_m=0.0, block_size_m=L, noise_std=2.0, rng=rng)
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    assert main(["estimate", str(path), "--camera", str(cam_file), "--ids", "0-3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["face"] == "bottom" and out["plane_z_m"] == 0.0
    got = {b["id"]: b for b in out["blocks"]}
    assert set(got) == {0, 1, 2} and out["not_seen"] == [3]
    assert out["rejected_counts"]["unknown_id"] == 1 and out["rejected"][0]["id"] == 9
    for tag_id, x, y, th in blocks[:3]:
        assert math.hypot(got[tag_id]["x_m"] - x, got[tag_id]["y_m"] - y) < 1e-3
        assert abs((got[tag_id]["yaw_rad"] - th + math.pi) % (2 * math.pi) - math.pi) < math.radians(2)


def test_cli_estimate_errors(tmp_path, capsys):
    cam_file = str(REPO / "models" / "cameras" / "under_table.yaml")
    missing = str(tmp_path / "none.png")
    assert main(["estimate", missing, "--camera", cam_file]) == 2
    assert _one_error_line(capsys.readouterr().err) == f"rearrange: error: {missing}: image not found"
    junk = tmp_path / "junk.png"
    junk.write_text("not a png")
    assert main(["estimate", str(junk), "--camera", cam_file]) == 2
    assert "not an image OpenCV can decode" in _one_error_line(capsys.readouterr().err)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 20), np.uint8))
    assert main(["estimate", str(small), "--camera", cam_file]) == 2
    assert "20x10 pixels" in _one_error_line(capsys.readouterr().err)
    bad = tmp_path / "cam.yaml"
    bad.write_text("width: 640\nheight: 480\nintrinsics: {fx: 1, fy: 1, cx: 1}\npose: {translation_m: [0, 0, 0]}\n")
    assert main(["estimate", str(small), "--camera", str(bad)]) == 2
    assert _one_error_line(capsys.readouterr().err) == f"rearrange: error: {bad}: intrinsics.cy: missing"
    assert main(["estimate", str(small), "--camera", cam_file, "--ids", "x"]) == 2
    assert "--ids" in _one_error_line(capsys.readouterr().err)


# --------------------------------------------------------------------------- LeafSystems
def _rgba(gray):
    from pydrake.systems.sensors import ImageRgba8U

    h, w = gray.shape
    img = ImageRgba8U(w, h)
    img.mutable_data[:, :, :3] = gray[:, :, None]
    img.mutable_data[:, :, 3] = 255
    return img


def test_apriltag_estimator_system_never_stalls(rng):
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.perception.estimator import AprilTagPoseEstimator

    blocks = random_blocks(rng, 3)
    system = AprilTagPoseEstimator([UNDER], [0, 1, 2, 3], L)  # block 3 never in view
    assert system.get_input_port(0).get_name() == "under.rgb_image"
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    port = system.get_input_port(0)
    port.FixValue(ctx, AbstractValue.Make(_rgba(render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0,
                                                            block_size_m=L))))
    sim.Initialize()
    est = system.GetOutputPort("estimated_poses").Eval(ctx)
    assert isinstance(est, EstimatedPoses) and est.time_s == 0.0
    assert est.seen_now.tolist() == [True, True, True, False]
    for tag_id, x, y, _ in blocks:
        assert math.dist(est.pose(tag_id)[:2], (x, y)) < 1e-3
    port.FixValue(ctx, AbstractValue.Make(_rgba(render_tags(UNDER, blocks[1:], face="bottom", plane_z_m=0.0,
                                                            block_size_m=L))))
    sim.AdvanceTo(0.25)
    est = system.GetOutputPort("estimated_poses").Eval(ctx)
    assert est.time_s == pytest.approx(0.2)
    assert est.seen_now.tolist() == [False, True, True, False]
    assert est.last_seen_s[0] == 0.0 and est.age_s()[0] == pytest.approx(0.2)
    assert math.dist(est.pose(blocks[0][0])[:2], blocks[0][1:3]) < 1e-3


def test_apriltag_estimator_reads_no_image_while_disabled(rng):
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.sensors import ImageRgba8U

    from rearrange_drake.robot.perception.estimator import AprilTagPoseEstimator

    blocks = random_blocks(rng, 2)
    system = AprilTagPoseEstimator([UNDER], [0, 1], L)
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    image, enabled = system.get_input_port(0), system.GetInputPort("enabled")
    image.FixValue(ctx, AbstractValue.Make(_rgba(render_tags(UNDER, blocks, face="bottom", plane_z_m=0.0,
                                                             block_size_m=L))))
    sim.Initialize()  # unconnected "enabled": always on
    assert system.GetOutputPort("estimated_poses").Eval(ctx).seen_now.all()
    # disabled, an image of the wrong size is never read (it would raise), and nothing changes
    image.FixValue(ctx, AbstractValue.Make(ImageRgba8U(8, 8)))
    enabled.FixValue(ctx, [0.0])
    sim.AdvanceTo(0.35)
    est = system.GetOutputPort("estimated_poses").Eval(ctx)
    assert est.time_s == 0.0 and est.seen_now.all()
    enabled.FixValue(ctx, [1.0])
    with pytest.raises(ValueError, match="image is 8x8"):
        sim.AdvanceTo(0.45)


def test_ground_truth_estimator_does_not_see_a_tipped_block_and_keeps_its_last_flat_pose():
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.perception.estimator import TIPPED_TILT_DEG, GroundTruthPoseEstimator

    est_sys = GroundTruthPoseEstimator([4, 7], max_tilt_deg=TIPPED_TILT_DEG, period_s=0.1)
    sim = Simulator(est_sys)
    ctx = sim.get_mutable_context()
    poses, tilts = est_sys.GetInputPort("block_poses"), est_sys.GetInputPort("block_tilts")
    poses.FixValue(ctx, [0.1, 0.2, 0.3, -0.1, 0.0, 1.0])
    tilts.FixValue(ctx, [0.0, 0.5])  # both lying flat (a rolled cube is flat too: tilt 0)
    sim.AdvanceTo(0.35)  # remembered at 0, 0.1, 0.2, 0.3
    out = est_sys.GetOutputPort("estimated_poses")
    assert out.Eval(ctx).seen_now.all()
    poses.FixValue(ctx, [0.12, 0.2, 0.3, -0.05, 0.01, 0.2])  # both moved ...
    tilts.FixValue(ctx, [0.0, 30.0])  # ... and block 7 tipped onto another's edge
    sim.AdvanceTo(0.75)
    est = out.Eval(ctx)
    assert est.seen_now.tolist() == [True, False]
    np.testing.assert_allclose(est.pose(4), [0.12, 0.2, 0.3])
    np.testing.assert_allclose(est.pose(7), [-0.1, 0.0, 1.0])  # its last flat pose ...
    assert est.last_seen_s.tolist() == [pytest.approx(0.75), pytest.approx(0.3)]  # ... and when it was seen
    tilts.FixValue(ctx, [0.0, 1.0])  # flat again: seen where it is
    est = out.Eval(ctx)
    assert est.seen_now.all() and est.pose(7)[0] == pytest.approx(-0.05)
    with pytest.raises(ValueError, match="max_tilt_deg"):
        GroundTruthPoseEstimator([0], max_tilt_deg=0.0)


def test_ground_truth_estimator_and_wiring():
    from types import SimpleNamespace

    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from rearrange_drake.robot.perception.wiring import AddPoseEstimator

    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource([0.1, 0.2, 3.5, -0.1, 0.0, math.pi]))
    port = AddPoseEstimator(builder, scenario=SimpleNamespace(estimator="ground_truth"), block_ids=[4, 7],
                            block_size_m=L, block_poses_port=src.get_output_port(), cameras=[])
    builder.ExportOutput(port, "estimated_poses")
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    ctx.SetTime(1.5)
    est = diagram.GetOutputPort("estimated_poses").Eval(ctx)
    assert est.ids.tolist() == [4, 7] and est.seen_now.all() and est.last_seen_s.tolist() == [1.5, 1.5]
    np.testing.assert_allclose(est.pose(4), [0.1, 0.2, 3.5 - 2 * math.pi])
    assert est.pose(7)[2] == math.pi  # yaw in (-pi, pi], like atan2: pi stays pi
    with pytest.raises(ValueError, match="needs at least one camera"):
        AddPoseEstimator(DiagramBuilder(), scenario=SimpleNamespace(estimator="apriltag"), block_ids=[0],
                         block_size_m=L, block_poses_port=None, cameras=[])
    with pytest.raises(ValueError, match="must be one of"):
        AddPoseEstimator(DiagramBuilder(), scenario=SimpleNamespace(estimator="magic"), block_ids=[0],
                         block_size_m=L, block_poses_port=None, cameras=[])


def test_a_packed_tag_the_default_windows_miss_is_found_by_the_second_pass():
    from rearrange_drake.robot.perception.detection import detect_tags, make_detector

    # a 60 x 90 px crop of the under-table camera's render at the end of a Word-IcRa run: block
    # 30 stood flat at its goal in the packed "a", next to block 26; the default adaptive-threshold
    # windows found its square but did not decode it, for 30 s of the run
    gray = cv2.imread(str(Path(__file__).parent / "data" / "packed_tags_under_table.png"), cv2.IMREAD_GRAYSCALE)
    detector = make_detector()
    assert [d.tag_id for d in detect_tags(gray, detector)] == [26]
    found = detect_tags(gray, detector, expected_ids=[26, 30])
    assert sorted(d.tag_id for d in found) == [26, 30]
    # only missing expected ids are added; with none expected missing there is no second pass
    assert [d.tag_id for d in detect_tags(gray, detector, expected_ids=[26])] == [26]
    assert [d.tag_id for d in detect_tags(gray, detector, expected_ids=[26, 5])] == [26]
    corners = next(d.corners_px for d in found if d.tag_id == 30)
    side = np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1)
    assert np.all(np.abs(side - side.mean()) < 1.5)  # a square (about 20 px a side), not a sliver
