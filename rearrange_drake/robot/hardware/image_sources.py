"""Camera images on hardware, as LeafSystems with an ``rgb_image`` output (ImageRgba8U) that the
AprilTag estimator takes unchanged.

- :class:`LcmImageSource` decodes Drake's ``lcmt_image_array`` messages (as published by
  ``ApplyCameraConfig`` / ``ImageToLcmImageArrayT`` and Drake's hardware drivers);
  :func:`AddLcmImageSource` puts it behind an ``LcmSubscriberSystem``.
- :class:`VideoCaptureSource` reads OpenCV ``VideoCapture`` frames (a device index, a stream URL,
  a video file, or an image sequence for replay).

Frames are passed on as the camera gives them: lens distortion is not removed here, the
estimator's ``CameraModel`` undistorts the tag corners with the camera file's ``distortion``.
"""

from __future__ import annotations

import glob
import os
import zlib

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ...core.errors import InputError
from ..perception.camera_model import CameraModel

DRAKE_CAMERA_CHANNEL_PREFIX = "DRAKE_RGBD_CAMERA_IMAGES_"
"""Drake's channel for camera ``<name>``'s images: ``DRAKE_RGBD_CAMERA_IMAGES_<name>``."""

DEFAULT_FPS = 30.0
"""Frame rate of a ``VideoCaptureSource`` when neither the argument, the camera file nor the
capture gives one (frames per second)."""


def _empty_image() -> ImageRgba8U:
    return ImageRgba8U(0, 0)


def _to_rgba(array: np.ndarray, order: str) -> np.ndarray:
    """(h, w, 4) uint8 RGBA from gray (h, w[, 1]), RGB/BGR (h, w, 3) or RGBA/BGRA (h, w, 4) data;
    ``order`` is "rgb" or "bgr" (the order of the colour channels)."""
    import cv2

    a = np.asarray(array)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        return cv2.cvtColor(a, cv2.COLOR_GRAY2RGBA)
    if a.shape[2] == 3:
        return cv2.cvtColor(a, cv2.COLOR_RGB2RGBA if order == "rgb" else cv2.COLOR_BGR2RGBA)
    if a.shape[2] == 4:
        return np.ascontiguousarray(a) if order == "rgb" else cv2.cvtColor(a, cv2.COLOR_BGRA2RGBA)
    raise ValueError(f"cannot convert an image of shape {a.shape} to RGBA")


def _channels_and_order(fmt: int):
    from drake import lcmt_image

    return {lcmt_image.PIXEL_FORMAT_GRAY: (1, "rgb"), lcmt_image.PIXEL_FORMAT_RGB: (3, "rgb"),
            lcmt_image.PIXEL_FORMAT_BGR: (3, "bgr"), lcmt_image.PIXEL_FORMAT_RGBA: (4, "rgb"),
            lcmt_image.PIXEL_FORMAT_BGRA: (4, "bgr")}.get(fmt)


def decode_lcmt_image(msg, source: str = "lcmt_image") -> np.ndarray:
    """(h, w, 4) uint8 RGBA pixels of one ``lcmt_image`` (8-bit gray, RGB, BGR, RGBA or BGRA;
    not compressed, zlib, PNG or JPEG as its ``compression_method`` says).

    Raises ``InputError`` naming ``source`` for any other format or data that does not decode.
    """
    import cv2
    from drake import lcmt_image

    shape = _channels_and_order(msg.pixel_format)
    if shape is None:
        raise InputError(source, "pixel_format", f"unsupported pixel format {msg.pixel_format} "
                                                 "(expected 8-bit gray, RGB, BGR, RGBA or BGRA)")
    if msg.channel_type != lcmt_image.CHANNEL_TYPE_UINT8:
        raise InputError(source, "channel_type", f"must be CHANNEL_TYPE_UINT8, got {msg.channel_type}")
    channels, order = shape
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise InputError(source, "width", f"image is {w}x{h} pixels")
    data = bytes(msg.data[: msg.size]) if msg.size >= 0 else b""
    method = msg.compression_method
    if method in (lcmt_image.COMPRESSION_METHOD_PNG, lcmt_image.COMPRESSION_METHOD_JPEG):
        decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        if decoded is None or decoded.dtype != np.uint8:
            raise InputError(source, "data", "does not decode as an 8-bit PNG/JPEG image")
        if decoded.shape[:2] != (h, w):
            raise InputError(source, "data", f"decodes to {decoded.shape[1]}x{decoded.shape[0]} pixels, "
                                             f"the message says {w}x{h}")
        # cv2.imdecode gives BGR(A) whatever the message's channel order was before encoding;
        # Drake's encoders store RGB(A) data in the file, so the channels come back in file order.
        return _to_rgba(decoded, "bgr")
    if method == lcmt_image.COMPRESSION_METHOD_ZLIB:
        try:
            data = zlib.decompress(data)
        except zlib.error as exc:
            raise InputError(source, "data", f"does not decompress (zlib): {exc}") from None
    elif method != lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED:
        raise InputError(source, "compression_method", f"unsupported compression method {method}")
    stride = int(msg.row_stride) if msg.row_stride else w * channels
    if stride < w * channels or len(data) < stride * (h - 1) + w * channels:
        raise InputError(source, "data", f"{len(data)} bytes is too short for {w}x{h}x{channels} "
                                         f"pixels with row stride {stride}")
    rows = np.frombuffer(data, dtype=np.uint8, count=min(len(data), stride * h))
    if len(rows) < stride * h:  # the last row may stop at its last pixel
        rows = np.concatenate((rows, np.zeros(stride * h - len(rows), dtype=np.uint8)))
    pixels = rows.reshape(h, stride)[:, : w * channels].reshape(h, w, channels)
    return _to_rgba(pixels, order)


class LcmImageSource(LeafSystem):
    """One camera's colour image from ``lcmt_image_array`` messages.

    .. pydrake_system::

        name: LcmImageSource
        input_ports:
        - lcmt_image_array
        output_ports:
        - rgb_image

    ``lcmt_image_array``: the message (an abstract Python ``drake.lcmt_image_array``, as an
    ``LcmSubscriberSystem`` made with ``use_cpp_serializer=False`` gives it). ``rgb_image``:
    ImageRgba8U of the message's image whose ``header.frame_name`` is ``frame_name`` (default:
    its first 8-bit gray/colour image); an empty (0 x 0) image until a message with one arrives,
    which the estimator skips. With ``max_age_s``, also an empty image once the message's
    ``header.utime`` has not changed for ``max_age_s`` seconds (the stream stopped: the estimate
    then goes stale instead of re-reading the last frame; checked every ``max_age_s / 4``).
    Raises ``InputError`` naming the camera for an image of a size other than the camera model's,
    or one that does not decode.
    """

    def __init__(self, camera: CameraModel, *, frame_name: str | None = None, max_age_s: float | None = None):
        super().__init__()
        from drake import lcmt_image_array

        self._camera = camera
        self._frame_name = frame_name
        self._input = self.DeclareAbstractInputPort("lcmt_image_array", AbstractValue.Make(lcmt_image_array()))
        tickets = {self.input_port_ticket(self._input.get_index())}
        self._max_age_s = None if max_age_s is None else float(max_age_s)
        if self._max_age_s is not None:
            if not (np.isfinite(self._max_age_s) and self._max_age_s > 0):
                raise ValueError(f"max_age_s must be > 0, got {max_age_s}")
            # (header.utime of the last message, time it first arrived)
            self._seen = self.DeclareAbstractState(AbstractValue.Make((-1, 0.0)))
            self.DeclarePeriodicUnrestrictedUpdateEvent(self._max_age_s / 4, 0.0, self._note_arrival)
            tickets |= {self.abstract_state_ticket(self._seen), self.time_ticket()}
        self.DeclareAbstractOutputPort("rgb_image", lambda: AbstractValue.Make(_empty_image()), self._calc, tickets)

    def _note_arrival(self, context, state):
        utime = int(self._input.Eval(context).header.utime) if self._input.HasValue(context) else -1
        if utime != context.get_abstract_state(self._seen).get_value()[0]:
            state.get_mutable_abstract_state(self._seen).set_value((utime, context.get_time()))

    def _stale(self, context) -> bool:
        if self._max_age_s is None:
            return False
        utime, t_arrived = context.get_abstract_state(self._seen).get_value()
        return utime < 0 or context.get_time() - t_arrived > self._max_age_s

    @property
    def camera(self) -> CameraModel:
        return self._camera

    def _pick(self, images):
        for img in images:
            if self._frame_name is not None:
                if img.header.frame_name == self._frame_name:
                    return img
            elif _channels_and_order(img.pixel_format) is not None:
                return img
        return None

    def _calc(self, context, output):
        msg = self._input.Eval(context)
        img = None if self._stale(context) else self._pick(list(msg.images)[: max(0, msg.num_images)])
        if img is None:
            output.set_value(_empty_image())
            return
        where = f"camera {self._camera.name!r} (lcmt_image {img.header.frame_name!r})"
        rgba = decode_lcmt_image(img, where)
        h, w = rgba.shape[:2]
        if (w, h) != (self._camera.width, self._camera.height):
            raise InputError(where, "", f"image is {w}x{h} pixels, the camera file says "
                                        f"{self._camera.width}x{self._camera.height}")
        out = ImageRgba8U(w, h)
        out.mutable_data[:] = rgba
        output.set_value(out)


def AddLcmImageSource(builder, camera: CameraModel, *, lcm, channel: str | None = None,
                      frame_name: str | None = None, max_age_s: float | None = None):
    """Add an ``LcmSubscriberSystem`` for ``lcmt_image_array`` on ``channel`` (default Drake's
    ``DRAKE_RGBD_CAMERA_IMAGES_<camera name>``) feeding an :class:`LcmImageSource`; returns the
    source's ``rgb_image`` OutputPort (``max_age_s``: see :class:`LcmImageSource`).

    ``lcm``: a DrakeLcmInterface or an ``LcmInterfaceSystem`` in ``builder``; with a bare
    DrakeLcm, something must call its ``HandleSubscriptions`` (an ``LcmInterfaceSystem`` in the
    diagram does it while simulating).
    """
    from drake import lcmt_image_array
    from pydrake.systems.lcm import LcmSubscriberSystem

    channel = channel or DRAKE_CAMERA_CHANNEL_PREFIX + camera.name
    subscriber = builder.AddNamedSystem(f"{camera.name}.lcm_images", LcmSubscriberSystem.Make(
        channel=channel, lcm_type=lcmt_image_array, lcm=lcm, use_cpp_serializer=False))
    source = builder.AddNamedSystem(f"{camera.name}.image_source", LcmImageSource(camera, frame_name=frame_name,
                                                                                      max_age_s=max_age_s))
    builder.Connect(subscriber.get_output_port(), source.get_input_port())
    return source.GetOutputPort("rgb_image")


class _ImageFiles:
    """A sorted list of image files (a glob pattern) read like a ``cv2.VideoCapture``."""

    def __init__(self, paths):
        self._paths = list(paths)
        self._next = 0

    def isOpened(self) -> bool:
        return bool(self._paths)

    def read(self):
        import cv2

        if self._next >= len(self._paths):
            return False, None
        frame = cv2.imread(self._paths[self._next], cv2.IMREAD_COLOR)
        self._next += 1
        return frame is not None, frame

    def get(self, prop):
        return 0.0

    def set(self, prop, value):
        return False

    def release(self):
        self._paths = []


def open_video_source(source, camera: CameraModel | None = None):
    """An opened capture for ``source``: an int or digit string (a device index), a URL
    (``rtsp://...``, ``http://...``), a video file, a printf image pattern (``frames/%04d.png``,
    read by OpenCV) or a glob pattern (``frames/*.png``, sorted by name).

    For a device, asks for the camera model's size and fps. Raises ``InputError`` naming the
    source when it cannot be opened.
    """
    import cv2

    text = str(source)
    what = f"video source {text!r}"
    if isinstance(source, (int, np.integer)) or text.isdigit():
        cap = cv2.VideoCapture(int(text))
        if cap.isOpened() and camera is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, camera.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, camera.height)
            if camera.fps:
                cap.set(cv2.CAP_PROP_FPS, camera.fps)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queue of old ones
        kind = "camera device"
    elif "://" in text:
        cap = cv2.VideoCapture(text)
        kind = "stream"
    elif any(c in text for c in "*?["):
        cap = _ImageFiles(sorted(p for p in glob.glob(text) if os.path.isfile(p)))
        kind = "image pattern (no file matches)"
    elif "%" in text:
        cap = cv2.VideoCapture(text, cv2.CAP_IMAGES)
        kind = "image sequence"
    else:
        if not os.path.exists(text):
            raise InputError(text, "", f"{what}: no such file (expected a device index, a URL, a video file "
                                       "or an image pattern)")
        if os.path.isdir(text):
            raise InputError(text, "", f"{what}: is a folder (for an image sequence give a pattern such as "
                                       f"{os.path.join(text, '*.png')!r})")
        cap = cv2.VideoCapture(text)
        kind = "video file"
    if not cap.isOpened():
        raise InputError(text, "", f"cannot open {what} ({kind})")
    return cap


class VideoCaptureSource(LeafSystem):
    """One camera's colour image read from an OpenCV ``VideoCapture``.

    .. pydrake_system::

        name: VideoCaptureSource
        output_ports:
        - rgb_image

    ``rgb_image``: ImageRgba8U, the last frame read (held in the state). The first frame is read
    when the system is made (the state's initial value: the estimator sees it at
    initialization), the next ones every 1/fps seconds of simulated time (``fps``, else the camera file's
    ``fps``, else the capture's, else :data:`DEFAULT_FPS`): replaying a video file or image
    sequence gives frame k at time k/fps; a live camera or stream paces itself when simulated in
    real time (the read waits for the next frame). At the end of a file the last frame stays
    (``loop=True`` starts again); with ``max_age_s`` (for live cameras) an empty image once no
    frame has come for that long. ``source``: see :func:`open_video_source`.

    The capture is a resource of the system, not of a context: one simulation per source.
    Raises ``InputError`` naming the source when it cannot be opened, gives no first frame (both
    when the system is made), or gives frames of a size other than the camera file's.
    """

    def __init__(self, camera: CameraModel, source, *, fps: float | None = None, loop: bool = False,
                 max_age_s: float | None = None):
        super().__init__()
        import cv2

        self._camera = camera
        self._max_age_s = None if max_age_s is None else float(max_age_s)
        self._last_frame_s = 0.0
        self._source = str(source)
        self._loop = bool(loop)
        self._cap = open_video_source(source, camera)
        rate = fps or camera.fps or self._cap.get(cv2.CAP_PROP_FPS) or DEFAULT_FPS
        if not (np.isfinite(rate) and rate > 0):
            raise InputError(self._source, "", f"fps must be > 0, got {rate}")
        self._period_s = 1.0 / float(rate)
        self._frames_read = 0
        first = self._next_image()
        if first is None:
            raise InputError(self._source, "", f"camera {camera.name!r}: the video source gives no frame")
        self._state = self.DeclareAbstractState(AbstractValue.Make(first))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period_s, self._period_s, self._update)
        self.DeclareStateOutputPort("rgb_image", self._state)

    @property
    def camera(self) -> CameraModel:
        return self._camera

    @property
    def period_s(self) -> float:
        """Seconds between frames."""
        return self._period_s

    @property
    def frames_read(self) -> int:
        """Frames read from the capture so far."""
        return self._frames_read

    def _read(self):
        ok, frame = self._cap.read()
        if not ok and self._loop and self._frames_read > 0 and hasattr(self._cap, "set"):
            import cv2

            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = self._cap.read()
        return frame if ok else None

    def _next_image(self):
        """The next frame as an ImageRgba8U, or None at the end of the source."""
        frame = self._read()
        if frame is None:
            return None
        h, w = frame.shape[:2]
        if (w, h) != (self._camera.width, self._camera.height):
            raise InputError(self._source, "", f"camera {self._camera.name!r}: frames are {w}x{h} pixels, "
                                               f"the camera file says {self._camera.width}x{self._camera.height}")
        self._frames_read += 1
        image = ImageRgba8U(w, h)
        image.mutable_data[:] = _to_rgba(frame, "bgr")
        return image

    def _update(self, context, state):
        image = self._next_image()
        if image is not None:  # else the end of the file or a dropped frame: keep the last one
            self._last_frame_s = context.get_time()
            state.get_mutable_abstract_state(self._state).set_value(image)
        elif self._max_age_s is not None and context.get_time() - self._last_frame_s > self._max_age_s:
            state.get_mutable_abstract_state(self._state).set_value(_empty_image())

    def release(self) -> None:
        """Close the capture (a device is freed for other programs)."""
        self._cap.release()
