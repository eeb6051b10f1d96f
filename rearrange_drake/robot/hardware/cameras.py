"""``AddHardwareCameras``: image sources for real cameras described by camera files, ready for
``AddPoseEstimator(..., cameras=...)``."""

from __future__ import annotations

from typing import Mapping, Sequence

from ...core.errors import InputError
from ..perception.camera_model import CameraModel, load_camera_file
from .image_sources import AddLcmImageSource, VideoCaptureSource

SOURCES = ("lcm", "video")


def AddHardwareCameras(builder, cameras: Sequence, *, source: str = "lcm", lcm=None,
                       channels: Mapping[str, str] | None = None, video: Mapping[str, object] | None = None,
                       loop: bool = False) -> list:
    """Add one image source per camera to ``builder``; returns ``[(name, CameraModel, rgb_image
    OutputPort)]``, which ``AddPoseEstimator`` takes as its ``cameras`` (fused as in simulation).

    ``cameras``: camera files (paths) or ``CameraModel`` objects; each camera's intrinsics,
    distortion, world pose and fps come from its file, its name from the file's ``name``.
    ``source="lcm"``: ``lcmt_image_array`` on ``channels[name]`` (default Drake's
    ``DRAKE_RGBD_CAMERA_IMAGES_<name>``) over ``lcm`` (a DrakeLcmInterface or LcmInterfaceSystem).
    ``source="video"``: OpenCV ``VideoCapture`` of ``video[name]`` (a device index, URL, video file
    or image pattern; see ``open_video_source``), ``loop`` replays files forever.
    Raises ``InputError`` for a bad camera file, two cameras of one name, or a camera without a
    video source.
    """
    if source not in SOURCES:
        raise InputError("", "source", f"must be one of {', '.join(SOURCES)}, got {source!r}")
    models = [cam if isinstance(cam, CameraModel) else load_camera_file(cam) for cam in cameras]
    if not models:
        raise InputError("", "cameras", "give at least one camera file")
    seen: dict[str, int] = {}
    for i, m in enumerate(models):
        if m.name in seen:
            where = cameras[i] if not isinstance(cameras[i], CameraModel) else m.name
            raise InputError(str(where), "name", f"two cameras are named {m.name!r} (names must be distinct)")
        seen[m.name] = i
    if source == "lcm" and lcm is None:
        raise InputError("", "lcm", "source 'lcm' needs an LCM interface")
    out = []
    for m in models:
        if source == "lcm":
            port = AddLcmImageSource(builder, m, lcm=lcm, channel=(channels or {}).get(m.name))
        else:
            if not video or m.name not in video:
                raise InputError("", f"video.{m.name}", "missing: a device index, URL, video file or image pattern")
            system = builder.AddNamedSystem(f"{m.name}.image_source",
                                            VideoCaptureSource(m, video[m.name], loop=loop))
            port = system.GetOutputPort("rgb_image")
        out.append((m.name, m, port))
    return out


def AddScenarioHardwareCameras(builder, scenario, *, lcm_for_bus, video: Mapping[str, str] | None = None) -> list:
    """The image sources of ``scenario.hardware.cameras`` (or, when it names none, of the
    scenario's simulated ``cameras`` read over LCM); returns ``[(name, CameraModel, rgb_image
    OutputPort)]`` for ``AddPoseEstimator``.

    ``lcm_for_bus(bus)``: the DrakeLcmInterface (or LcmInterfaceSystem) of the bus named ``bus``.
    ``video``: camera name -> a VideoCapture source, overriding that camera's ``source`` and
    ``video``. Live image streams (LCM, devices, URLs) give no image once their frames stop for
    ``scenario.hardware.image_max_age_s``. Raises ``InputError`` naming the scenario key.
    """
    from pathlib import Path

    from ..perception.camera_model import camera_model_from_config
    from ..scenario import camera_configs
    from .config import HardwareCamera

    where = scenario.source or "<scenario>"
    hw = scenario.hardware
    video = dict(video or {})
    max_age = hw.image_max_age_s
    entries = []
    if hw.cameras:
        folder = Path(scenario.source).parent if scenario.source and scenario.source != "<scenario>" else Path(".")
        for name, cam in hw.cameras.items():
            path = Path(cam.file)
            path = path if path.is_absolute() else folder / path
            try:
                model = load_camera_file(path)
            except InputError as exc:
                raise InputError(where, f"hardware.cameras.{name}.file", str(exc)) from None
            entries.append((name, model, cam))
    else:
        for name, config in camera_configs(scenario).items():
            entries.append((name, camera_model_from_config(config, name),
                            HardwareCamera(file="", source="lcm", lcm_bus=config.lcm_bus)))
    if not entries:
        raise InputError(where, "hardware.cameras", "the apriltag estimator on hardware needs at least one camera "
                                                    "(hardware.cameras or cameras)")
    unknown = sorted(set(video) - {name for name, _, _ in entries})
    if unknown:
        raise InputError("", "--video", f"no camera named {unknown[0]!r} (cameras: "
                                        f"{', '.join(n for n, _, _ in entries)})")
    out = []
    for name, model, cam in entries:
        model = model if model.name == name else _renamed(model, name)
        source, target = (("video", video[name]) if name in video else (cam.source, cam.video))
        if source == "lcm":
            try:
                lcm = lcm_for_bus(cam.lcm_bus)
            except InputError as exc:
                raise InputError(where, f"hardware.cameras.{name}.lcm_bus", exc.message) from None
            port = AddLcmImageSource(builder, model, lcm=lcm, channel=cam.channel or None, max_age_s=max_age)
        else:
            live = str(target).isdigit() or "://" in str(target)
            system = builder.AddNamedSystem(f"{name}.image_source", VideoCaptureSource(
                model, target, max_age_s=max_age if live else None))
            port = system.GetOutputPort("rgb_image")
        out.append((name, model, port))
    return out


def _renamed(model: CameraModel, name: str) -> CameraModel:
    import dataclasses

    return dataclasses.replace(model, name=name)
