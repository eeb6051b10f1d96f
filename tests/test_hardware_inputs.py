"""Hardware inputs, offline: camera calibration on synthetic images (a ChArUco board warped into
views of a known camera, tags at known poses), the VideoCapture and LCM image sources, and the
estimator fed by hardware cameras from camera files."""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError
from rearrange_drake.robot.perception.camera_model import (CameraModel, load_camera_file, rpy_to_matrix,
                                                           write_camera_file)
from rearrange_drake.robot.perception.synthetic import render_tags

W, H = 640, 480
K_TRUE = dict(fx=600.0, fy=612.0, cx=322.5, cy=236.0)
BOARD = dict(squares=(7, 5), square_m=0.04, marker_m=0.03, dictionary="DICT_5X5_100")
PPM = 5000  # board image pixels per metre
UNDER_TABLE = str(Path(__file__).resolve().parents[1] / "models" / "cameras" / "under_table.yaml")


def _pose(rpy_deg, p) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = rpy_to_matrix(np.radians(rpy_deg))
    X[:3, 3] = p
    return X


def _board_views(tmp_path, n=8, seed=3):
    """PNG files of the ChArUco board seen by a camera with K_TRUE from n known poses."""
    rng = np.random.default_rng(seed)
    board = cv2.aruco.CharucoBoard(BOARD["squares"], BOARD["square_m"], BOARD["marker_m"],
                                   cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100))
    bw, bh = (s * BOARD["square_m"] for s in BOARD["squares"])
    tex = board.generateImage((int(round(bw * PPM)), int(round(bh * PPM))), marginSize=0, borderBits=1)
    K = np.array([[K_TRUE["fx"], 0, K_TRUE["cx"]], [0, K_TRUE["fy"], K_TRUE["cy"]], [0, 0, 1.0]])
    corners_b = np.array([[0, 0, 0], [bw, 0, 0], [bw, bh, 0], [0, bh, 0]], dtype=np.float64)
    src = (corners_b[:, :2] * PPM - 0.5).astype(np.float32)  # board point (X, Y) -> texture pixel
    S = np.array([[4.0, 0, 1.5], [0, 4.0, 1.5], [0, 0, 1]])
    paths = []
    for i in range(n):
        rpy = np.radians([rng.uniform(-35, 35), rng.uniform(-35, 35), rng.uniform(-20, 20)])
        R = rpy_to_matrix(rpy)
        centre = np.array([bw / 2, bh / 2, 0.0])
        t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.5, 0.65)]) - R @ centre
        dst, _ = cv2.projectPoints(corners_b, cv2.Rodrigues(R)[0], t, K, None)
        Hm = cv2.getPerspectiveTransform(src, dst.reshape(4, 2).astype(np.float32))
        # Rendered 4x supersampled, then area-averaged (pixel centres: u_big = 4 u + 1.5).
        big = cv2.warpPerspective(tex, S @ Hm, (4 * W, 4 * H), flags=cv2.INTER_LINEAR, borderValue=150)
        img = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
        path = tmp_path / f"board_{i}.png"
        cv2.imwrite(str(path), img)
        paths.append(str(path))
    return paths


def _board_args(paths, out):
    return ["calibrate", "intrinsics", *paths, "--board", "7x5", "--square-m", "0.04", "--marker-m", "0.03",
            "--dictionary", "DICT_5X5_100", "--out", str(out)]


def test_calibrate_intrinsics_recovers_the_camera(tmp_path, capsys):
    paths = _board_views(tmp_path)
    out = tmp_path / "cam.yaml"
    assert main(_board_args(paths, out)) == 0
    text = capsys.readouterr().out
    assert "reprojection error" in text and "placeholder" in text
    cam = load_camera_file(out)
    # Tolerance: 1 % of the focal lengths, 2 px for the principal point (640 x 480 views, 8 images).
    assert cam.fx == pytest.approx(K_TRUE["fx"], rel=0.01) and cam.fy == pytest.approx(K_TRUE["fy"], rel=0.01)
    assert abs(cam.cx - K_TRUE["cx"]) < 2.0 and abs(cam.cy - K_TRUE["cy"]) < 2.0
    assert (cam.width, cam.height) == (W, H) and len(cam.distortion) == 5
    assert max(abs(v) for v in cam.distortion) < 0.05  # the synthetic views have none
    rms = float(text.split("reprojection error: ")[1].split()[0])
    assert rms < 0.5


def test_calibrate_intrinsics_keeps_the_pose_of_an_existing_camera_file(tmp_path, capsys):
    paths = _board_views(tmp_path, n=4)
    base = CameraModel("under", W, H, 500.0, 500.0, 320.0, 240.0, _pose([1, 2, 3], [0.1, 0.2, -0.5]), fps=15.0)
    write_camera_file(base, tmp_path / "base.yaml")
    out = tmp_path / "cam.yaml"
    assert main(_board_args(paths, out) + ["--camera", str(tmp_path / "base.yaml"), "--no-distortion"]) == 0
    cam = load_camera_file(out)
    np.testing.assert_allclose(cam.X_WC, base.X_WC, atol=1e-9)
    assert cam.name == "under" and cam.fps == 15.0 and cam.distortion == ()
    assert cam.fx == pytest.approx(K_TRUE["fx"], rel=0.02)


@pytest.mark.parametrize("args, message", [
    (["--board", "7by5"], "--board: must be SQUARES_XxSQUARES_Y"),
    (["--marker-m", "0.05"], "must be smaller than the square"),
    (["--dictionary", "DICT_NOPE"], "unknown ArUco dictionary"),
])
def test_calibrate_intrinsics_bad_options(tmp_path, capsys, args, message):
    paths = _board_views(tmp_path, n=1)
    argv = _board_args(paths, tmp_path / "cam.yaml")
    for k in range(0, len(args), 2):
        argv[argv.index(args[k]) + 1] = args[k + 1]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "cam.yaml").exists()


def test_calibrate_intrinsics_without_the_board_in_the_images(tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((H, W), 128, np.uint8))
    assert main(_board_args([str(blank)] * 3, tmp_path / "cam.yaml")) == 2
    err = capsys.readouterr().err.strip()
    assert "is seen in 0 of 3 images" in err and len(err.splitlines()) == 1


def test_calibrate_intrinsics_refuses_views_that_leave_the_focal_length_open(tmp_path, capsys):
    paths = _board_views(tmp_path, n=1)
    assert main(_board_args(paths * 3, tmp_path / "cam.yaml") + ["--no-distortion"]) == 2
    err = capsys.readouterr().err.strip()
    assert "board_0.png: the board is tilted the same way in every image" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "cam.yaml").exists()


# --------------------------------------------------------------------------- pose from tags
TAG_BLOCK_M = 0.06  # rendered face side; the marker is 0.8 of it
TAGS = [(0, -0.15, -0.10, 0.3), (1, 0.15, -0.10, -1.0), (2, 0.15, 0.10, 2.0), (3, -0.15, 0.10, 0.0),
        (4, 0.0, 0.0, 0.7)]


@pytest.mark.parametrize("face", ["bottom", "top"])
def test_calibrate_pose_recovers_the_camera_pose(tmp_path, capsys, face):
    if face == "bottom":  # under the table, looking up, tags face down at z = 0
        X_true, plane, roll = _pose([-4.0, -6.0, 3.0], [0.01, -0.01, -0.55]), 0.0, 180.0
    else:  # overhead, looking down, tags face up on 0.06 m blocks
        X_true, plane, roll = _pose([180 - 6.0, 4.0, -2.0], [-0.02, 0.03, 0.62]), TAG_BLOCK_M, 0.0
    true_cam = CameraModel("cam", W, H, **K_TRUE, X_WC=X_true)
    img = render_tags(true_cam, TAGS, face=face, plane_z_m=plane, block_size_m=TAG_BLOCK_M)
    cv2.imwrite(str(tmp_path / "tags.png"), img)
    tags = {"family": "tag36h11", "tag_size_m": 0.8 * TAG_BLOCK_M,
            "tags": {i: {"translation_m": [x, y, plane], "rotation_rpy_deg": [roll, 0.0, math.degrees(yaw)]}
                     for i, x, y, yaw in TAGS}}
    tags["tags"][9] = {"translation_m": [0.3, 0.3, 0.0], "rotation_rpy_deg": [0, 0, 0]}  # not in the image
    (tmp_path / "tags.yaml").write_text(yaml.safe_dump(tags))
    guess = CameraModel("cam", W, H, **K_TRUE, X_WC=np.eye(4))  # intrinsics known, pose not yet
    write_camera_file(guess, tmp_path / "cam.yaml")
    out = tmp_path / "posed.yaml"
    assert main(["calibrate", "pose", str(tmp_path / "tags.png"), "--camera", str(tmp_path / "cam.yaml"),
                 "--tags", str(tmp_path / "tags.yaml"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tags used: 0, 1, 2, 3, 4; not seen: 9" in text and "reprojection error" in text
    cam = load_camera_file(out)
    # Tolerance: 5 mm and 0.5 deg.
    assert np.linalg.norm(cam.p_WC - X_true[:3, 3]) < 0.005
    angle = math.degrees(math.acos(np.clip((np.trace(cam.R_WC.T @ X_true[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 0.5
    assert (cam.fx, cam.cx) == (K_TRUE["fx"], K_TRUE["cx"])


@pytest.mark.parametrize("tags, message", [
    ({"family": "tag25h9", "tag_size_m": 0.05, "tags": {0: {"translation_m": [0, 0, 0], "rotation_rpy_deg": [0, 0, 0]}}},
     "family: must be one of tag36h11"),
    ({"tag_size_m": -1, "tags": {}}, "tag_size_m: must be > 0"),
    ({"tag_size_m": 0.05, "tags": {0: {"translation_m": [0, 0], "rotation_rpy_deg": [0, 0, 0]}}},
     "tags.0.translation_m: must be a list of 3 numbers"),
    ({"tag_size_m": 0.05, "tags": {0: {"translation_m": [0, 0, 0]}}},
     "tags.0: give exactly one of rotation_rpy_deg and rotation_matrix"),
    ({"tag_size_m": 0.05, "tags": {77: {"translation_m": [0, 0, 0], "rotation_rpy_deg": [0, 0, 0]}}},
     "none of the tag file's tags is seen (tags seen: 0, 1, 2, 3, 4)"),
    ({"tag_size_m": 0.05, "tag": {}}, "tag: unknown field"),
])
def test_calibrate_pose_bad_tag_files(tmp_path, capsys, tags, message):
    cam = CameraModel("cam", W, H, **K_TRUE, X_WC=_pose([0, 0, 0], [0, 0, -0.55]))
    cv2.imwrite(str(tmp_path / "tags.png"), render_tags(cam, TAGS, face="bottom", plane_z_m=0.0,
                                                        block_size_m=TAG_BLOCK_M))
    write_camera_file(cam, tmp_path / "cam.yaml")
    (tmp_path / "tags.yaml").write_text(yaml.safe_dump(tags))
    assert main(["calibrate", "pose", str(tmp_path / "tags.png"), "--camera", str(tmp_path / "cam.yaml"),
                 "--tags", str(tmp_path / "tags.yaml"), "--out", str(tmp_path / "out.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and str(tmp_path) in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out.yaml").exists()


def test_calibrate_pose_image_size_must_match_the_camera(tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "small.png"), np.full((240, 320), 128, np.uint8))
    write_camera_file(CameraModel("cam", W, H, **K_TRUE, X_WC=np.eye(4)), tmp_path / "cam.yaml")
    (tmp_path / "tags.yaml").write_text(yaml.safe_dump(
        {"tag_size_m": 0.05, "tags": {0: {"translation_m": [0, 0, 0], "rotation_rpy_deg": [0, 0, 0]}}}))
    assert main(["calibrate", "pose", str(tmp_path / "small.png"), "--camera", str(tmp_path / "cam.yaml"),
                 "--tags", str(tmp_path / "tags.yaml"), "--out", str(tmp_path / "out.yaml")]) == 2
    assert "small.png: image is 320x240 pixels, the camera file says 640x480" in capsys.readouterr().err


# --------------------------------------------------------------------------- image sources
def _frames(n=4, w=64, h=48):
    """n distinct RGB frames (a bright square moving right on a level that grows with k)."""
    out = []
    for k in range(n):
        f = np.zeros((h, w, 3), np.uint8)
        f[:, :, 0] = 40 + 50 * k
        f[:, :, 1] = 30
        f[:, :, 2] = 200 - 40 * k
        f[10:30, 8 + 10 * k:18 + 10 * k] = 255
        out.append(f)
    return out


def _small_camera(w=64, h=48, fps=10.0):
    return CameraModel("cam", w, h, 60.0, 60.0, w / 2, h / 2, np.eye(4), fps=fps)


def _replay(source_system, times):
    from pydrake.systems.analysis import Simulator

    sim = Simulator(source_system)
    sim.Initialize()
    port = source_system.GetOutputPort("rgb_image")
    out = [port.Eval(sim.get_context()).data.copy()]
    for t in times:
        sim.AdvanceTo(t)
        out.append(port.Eval(sim.get_context()).data.copy())
    return out


def test_video_capture_source_replays_an_image_sequence_in_order(tmp_path):
    from rearrange_drake.robot.hardware.image_sources import VideoCaptureSource

    frames = _frames()
    for k, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"frame_{k:03d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    for pattern in ("frame_%03d.png", "frame_*.png"):
        src = VideoCaptureSource(_small_camera(), str(tmp_path / pattern))
        assert src.period_s == pytest.approx(0.1)
        got = _replay(src, [0.15, 0.25, 0.35, 0.55])  # frame k at k * 0.1 s; the last one stays
        for k in range(4):
            np.testing.assert_array_equal(got[k][:, :, :3], frames[k])
            assert (got[k][:, :, 3] == 255).all()
        np.testing.assert_array_equal(got[4][:, :, :3], frames[3])
        assert src.frames_read == 4


def test_video_capture_source_reads_a_video_file_in_order(tmp_path):
    from rearrange_drake.robot.hardware.image_sources import VideoCaptureSource

    frames = _frames()
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    got = _replay(VideoCaptureSource(_small_camera(fps=None), str(path)), [0.15, 0.25, 0.35])  # fps from the file
    for k in range(4):
        err = np.abs(got[k][:, :, :3].astype(int) - frames[k]).mean()
        others = [np.abs(got[k][:, :, :3].astype(int) - frames[j]).mean() for j in range(4) if j != k]
        assert err < 6 and err < min(others) / 3, (k, err, others)  # MJPG is lossy: nearest frame is frame k


def test_video_capture_source_errors(tmp_path):
    from rearrange_drake.robot.hardware.image_sources import VideoCaptureSource

    cam = _small_camera()
    for source, message in [(tmp_path / "missing.avi", "no such file"),
                            (tmp_path / "none_*.png", "cannot open video source"),
                            (tmp_path, "is a folder")]:
        with pytest.raises(InputError, match=message) as exc:
            VideoCaptureSource(cam, str(source))
        assert str(source) in str(exc.value) and "\n" not in str(exc.value)
    cv2.imwrite(str(tmp_path / "big_0.png"), np.zeros((50, 70, 3), np.uint8))
    with pytest.raises(InputError, match="frames are 70x50 pixels, the camera file says 64x48"):
        VideoCaptureSource(cam, str(tmp_path / "big_*.png"))  # checked on the first frame, when made


def _lcm_image(rgb, method, *, stride_pad=0, fmt="rgb"):
    from drake import lcmt_image

    h, w = rgb.shape[:2]
    m = lcmt_image()
    m.width, m.height = w, h
    m.channel_type = lcmt_image.CHANNEL_TYPE_UINT8
    m.header.frame_name = "rgb"
    if fmt == "rgba":
        px = np.dstack((rgb, np.full((h, w), 255, np.uint8)))
        m.pixel_format = lcmt_image.PIXEL_FORMAT_RGBA
    else:
        px = rgb
        m.pixel_format = lcmt_image.PIXEL_FORMAT_RGB
    channels = px.shape[2]
    if method == "png":
        data = cv2.imencode(".png", cv2.cvtColor(px, cv2.COLOR_RGB2BGR if channels == 3 else cv2.COLOR_RGBA2BGRA))[1]
        m.compression_method = lcmt_image.COMPRESSION_METHOD_PNG
        data = data.tobytes()
        m.row_stride = w * channels
    else:
        rows = np.zeros((h, w * channels + stride_pad), np.uint8)
        rows[:, : w * channels] = px.reshape(h, -1)
        data = rows.tobytes()
        m.row_stride = w * channels + stride_pad
        m.compression_method = lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED
        if method == "zlib":
            data = zlib.compress(data)
            m.compression_method = lcmt_image.COMPRESSION_METHOD_ZLIB
    m.data = data
    m.size = len(data)
    return m


@pytest.mark.parametrize("method, kwargs", [("raw", {}), ("raw", {"stride_pad": 5, "fmt": "rgba"}),
                                            ("png", {}), ("png", {"fmt": "rgba"}), ("zlib", {})])
def test_lcm_image_source_decodes_image_arrays(method, kwargs):
    from drake import lcmt_image_array
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem

    from rearrange_drake.robot.hardware.image_sources import DRAKE_CAMERA_CHANNEL_PREFIX, AddLcmImageSource

    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    interface = builder.AddSystem(LcmInterfaceSystem(lcm))
    cam = _small_camera()
    port = AddLcmImageSource(builder, cam, lcm=interface)
    builder.ExportOutput(port, "rgb_image")
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    out = diagram.GetOutputPort("rgb_image")
    assert out.Eval(sim.get_context()).width() == 0  # nothing received yet: an empty image
    frame = _frames()[2]
    msg = lcmt_image_array()
    msg.num_images = 1
    msg.images = [_lcm_image(frame, method, **kwargs)]
    lcm.Publish(DRAKE_CAMERA_CHANNEL_PREFIX + "cam", msg.encode())
    sim.AdvanceTo(0.01)
    img = out.Eval(sim.get_context())
    assert (img.width(), img.height()) == (64, 48)
    np.testing.assert_array_equal(img.data[:, :, :3], frame)
    assert (img.data[:, :, 3] == 255).all()


def test_lcm_image_source_gives_no_image_once_the_stream_stops():
    from drake import lcmt_image_array
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem

    from rearrange_drake.robot.hardware.hardware_sim import encode_image_array
    from rearrange_drake.robot.hardware.image_sources import DRAKE_CAMERA_CHANNEL_PREFIX, AddLcmImageSource

    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    interface = builder.AddSystem(LcmInterfaceSystem(lcm))
    port = AddLcmImageSource(builder, _small_camera(), lcm=interface, max_age_s=0.2)
    builder.ExportOutput(port, "rgb_image")
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    out = diagram.GetOutputPort("rgb_image")
    frame = np.dstack((_frames()[1], np.full((48, 64), 255, np.uint8)))
    for k in range(1, 11):  # 10 frames at 20 Hz (the hardware simulator's encoding: zlib RGB)
        lcm.Publish(DRAKE_CAMERA_CHANNEL_PREFIX + "cam", encode_image_array(frame, "cam", k * 50000))
        sim.AdvanceTo(k * 0.05)
    img = out.Eval(sim.get_context())
    assert (img.width(), img.height()) == (64, 48)
    np.testing.assert_array_equal(img.data, frame)
    sim.AdvanceTo(0.5 + 0.15)  # the stream stopped 0.15 s ago: the last frame still stands
    assert out.Eval(sim.get_context()).width() == 64
    sim.AdvanceTo(0.5 + 0.35)  # 0.35 s > max_age_s: no image (the estimate goes stale)
    assert out.Eval(sim.get_context()).width() == 0
    lcm.Publish(DRAKE_CAMERA_CHANNEL_PREFIX + "cam", encode_image_array(frame, "cam", 900000))
    sim.AdvanceTo(1.0)
    assert out.Eval(sim.get_context()).width() == 64  # back when frames come again


@pytest.mark.parametrize("compress", [False, True])
def test_lcm_image_decoder_reads_drakes_own_image_messages(compress):
    from drake import lcmt_image_array
    from pydrake.common.value import AbstractValue
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmPublisherSystem
    from pydrake.systems.primitives import ConstantValueSource
    from pydrake.systems.sensors import ImageRgba8U, ImageToLcmImageArrayT, PixelType

    from rearrange_drake.robot.hardware.image_sources import decode_lcmt_image

    lcm = DrakeLcm("memq://")
    got = []
    lcm.Subscribe("IMAGES", lambda data: got.append(lcmt_image_array.decode(data)))
    image = ImageRgba8U(8, 6)
    image.mutable_data[:] = np.random.default_rng(0).integers(0, 256, (6, 8, 4), dtype=np.uint8)
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    to_lcm = builder.AddSystem(ImageToLcmImageArrayT(do_compress=compress))  # what ApplyCameraConfig uses
    builder.Connect(source.get_output_port(), to_lcm.DeclareImageInputPort[PixelType.kRgba8U]("rgb"))
    publisher = builder.AddSystem(LcmPublisherSystem.Make(channel="IMAGES", lcm_type=lcmt_image_array, lcm=lcm,
                                                          publish_period=0.1, use_cpp_serializer=True))
    builder.Connect(to_lcm.image_array_t_msg_output_port(), publisher.get_input_port())
    sim = Simulator(builder.Build())
    sim.AdvanceTo(0.05)
    lcm.HandleSubscriptions(0)
    np.testing.assert_array_equal(decode_lcmt_image(got[-1].images[0]), image.data)


def test_lcm_image_decoder_reads_jpeg():
    from drake import lcmt_image

    from rearrange_drake.robot.hardware.image_sources import decode_lcmt_image

    frame = _frames()[1]
    m = _lcm_image(frame, "png")
    m.data = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 98])[1].tobytes()
    m.size = len(m.data)
    m.compression_method = lcmt_image.COMPRESSION_METHOD_JPEG
    assert np.abs(decode_lcmt_image(m)[:, :, :3].astype(int) - frame).mean() < 3  # JPEG is lossy


def test_lcm_image_decoder_errors():
    from drake import lcmt_image

    from rearrange_drake.robot.hardware.image_sources import decode_lcmt_image

    m = _lcm_image(_frames()[0], "raw")
    m.data = m.data[:100]
    m.size = 100
    with pytest.raises(InputError, match="100 bytes is too short for 64x48x3 pixels"):
        decode_lcmt_image(m, "cam")
    m = _lcm_image(_frames()[0], "png")
    m.data = b"not a png"
    m.size = len(m.data)
    with pytest.raises(InputError, match="does not decode"):
        decode_lcmt_image(m, "cam")
    m.pixel_format = lcmt_image.PIXEL_FORMAT_DEPTH
    with pytest.raises(InputError, match="unsupported pixel format"):
        decode_lcmt_image(m, "cam")


# --------------------------------------------------------------------------- cameras -> estimator
def test_hardware_cameras_from_camera_files_feed_the_estimator(tmp_path):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from rearrange_drake.robot.hardware.cameras import AddHardwareCameras
    from rearrange_drake.robot.perception.wiring import AddPoseEstimator

    L = 0.0254
    cam = load_camera_file(UNDER_TABLE)
    blocks = [(0, -0.1, -0.05, 0.3), (1, 0.08, 0.06, -2.0), (2, 0.0, 0.1, 1.2)]
    moved = [(i, x + 0.02, y - 0.01, yaw + 0.2) for i, x, y, yaw in blocks]
    for k, scene in enumerate((blocks, moved)):
        img = render_tags(cam, scene, face="bottom", plane_z_m=0.0, block_size_m=L)
        cv2.imwrite(str(tmp_path / f"f_{k}.png"), img)
    builder = DiagramBuilder()
    cameras = AddHardwareCameras(builder, [UNDER_TABLE], source="video",
                                 video={"under_table": str(tmp_path / "f_*.png")})
    assert [(n, m.name) for n, m, _ in cameras] == [("under_table", "under_table")]
    est = AddPoseEstimator(builder, scenario="apriltag", block_ids=[0, 1, 2], block_size_m=L, cameras=cameras)
    builder.ExportOutput(est, "estimated_poses")
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    for scene, t in ((blocks, None), (moved, 0.25)):
        if t is not None:
            sim.AdvanceTo(t)  # the camera file has no fps: 30 Hz; the estimator updates every 0.1 s
        poses = diagram.GetOutputPort("estimated_poses").Eval(sim.get_context())
        assert poses.seen_now.all()
        truth = np.array([b[1:] for b in scene])
        assert np.abs(poses.poses[:, :2] - truth[:, :2]).max() < 1e-3
        assert np.abs((poses.poses[:, 2] - truth[:, 2] + math.pi) % (2 * math.pi) - math.pi).max() < math.radians(1)


def test_hardware_cameras_errors(tmp_path):
    from pydrake.systems.framework import DiagramBuilder

    from rearrange_drake.robot.hardware.cameras import AddHardwareCameras

    f = UNDER_TABLE
    with pytest.raises(InputError, match="two cameras are named 'under_table'"):
        AddHardwareCameras(DiagramBuilder(), [f, f], source="video", video={"under_table": 0})
    with pytest.raises(InputError, match="video.under_table: missing"):
        AddHardwareCameras(DiagramBuilder(), [f], source="video", video={})
    with pytest.raises(InputError, match="source: must be one of lcm, video"):
        AddHardwareCameras(DiagramBuilder(), [f], source="usb")
    (tmp_path / "bad.yaml").write_text("width: 640\n")
    with pytest.raises(InputError, match="bad.yaml: height: missing"):
        AddHardwareCameras(DiagramBuilder(), [str(tmp_path / "bad.yaml")], source="video", video={})


def test_camera_file_fps_round_trips_and_is_checked(tmp_path):
    from rearrange_drake.robot.perception.camera_model import parse_camera_dict

    cam = _small_camera(fps=15.0)
    write_camera_file(cam, tmp_path / "c.yaml")
    assert load_camera_file(tmp_path / "c.yaml").fps == 15.0
    d = cam.to_dict()
    d["fps"] = 0
    with pytest.raises(InputError, match="fps: must be > 0"):
        parse_camera_dict(d, "c.yaml")
