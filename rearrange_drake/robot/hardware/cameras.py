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
