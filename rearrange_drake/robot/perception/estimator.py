"""Pose estimator LeafSystems: ``AprilTagPoseEstimator`` (camera images -> block poses) and
``GroundTruthPoseEstimator`` (the plant's block poses, for tests and comparison). Both output
``estimated_poses`` (an abstract ``EstimatedPoses``)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from .camera_model import CameraModel
from .detection import make_detector
from .estimates import EstimatedPoses, wrap_angle
from .fusion import CameraView, default_view, estimate_frame, fold_frame, tag_fraction

DEFAULT_PERIOD_S = 0.1  # 10 Hz


def _block_dims(block_size_m) -> tuple[float, float]:
    """(face side, height) in metres from a cube side or an (x, y, z) size."""
    if np.ndim(block_size_m) == 0:
        side = float(block_size_m)
        dims = (side, side)
    else:
        size = [float(v) for v in block_size_m]
        if len(size) != 3:
            raise ValueError(f"block_size_m must be a number or (x, y, z), got {block_size_m!r}")
        dims = (min(size[0], size[1]), size[2])
    if not all(math.isfinite(v) and v > 0 for v in dims):
        raise ValueError(f"block_size_m must be positive, got {block_size_m!r}")
    return dims


class AprilTagPoseEstimator(LeafSystem):
    """Block poses from the blocks' AprilTags in one or more camera images.

    .. pydrake_system::

        name: AprilTagPoseEstimator
        input_ports:
        - <camera_name>.rgb_image (one per camera)
        - enabled (optional)
        output_ports:
        - estimated_poses

    ``<camera_name>.rgb_image``: ImageRgba8U from the camera of that name (the same name as the
    station's image output, so ports connect by name; unconnected ones are skipped).
    ``enabled`` (1; unconnected: always): an update at which it is <= 0.5 reads no image and
    changes nothing. Simulated cameras render only when their image is read, so a closed loop
    that needs estimates only between pushes saves the renders of every push
    (:class:`~rearrange_drake.robot.systems.estimation_gate.EstimationGate`).
    ``estimated_poses``: EstimatedPoses (ids in ``block_ids`` order), computed from the state.

    Every ``period_s`` (and at initialization) it detects tag36h11 markers in each image (ArUco,
    corner refinement; a second pass with wider threshold windows for blocks the first missed),
    intersects the corners' rays with the tag plane of each camera's view, fits
    x, y, yaw, fuses cameras, and folds the result into its state: a block not seen keeps its last
    estimate (``seen_now`` False, age growing); a block never seen is NaN and ``last_seen_s`` NaN, so
    the output never waits for every block. Unknown ids, duplicate ids in one image, implausible
    squares and inconsistent cameras are rejected and counted (``EstimatedPoses.rejected``).
    """

    def __init__(self, cameras: Sequence[CameraModel | CameraView], block_ids: Sequence[int], block_size_m, *,
                 period_s: float = DEFAULT_PERIOD_S, corner_refinement: str = "contour",
                 tag_fraction_of_face: float | None = None, side_tolerance: float = 0.15,
                 fusion_tolerance_m: float = 0.005, fusion_tolerance_rad: float = math.radians(5.0),
                 table_z_m: float = 0.0):
        super().__init__()
        if not cameras:
            raise ValueError("AprilTagPoseEstimator needs at least one camera")
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        face_side, height = _block_dims(block_size_m)
        frac = tag_fraction() if tag_fraction_of_face is None else float(tag_fraction_of_face)
        self._tag_side_m = frac * face_side
        self._views: dict[str, CameraView] = {}
        for cam in cameras:
            view = cam if isinstance(cam, CameraView) else default_view(cam, height, table_z_m=table_z_m)
            if view.camera.name in self._views:
                raise ValueError(f"two cameras named {view.camera.name!r}")
            self._views[view.camera.name] = view
        self._ids = [int(b) for b in block_ids]
        if len(set(self._ids)) != len(self._ids):
            raise ValueError("block_ids must be distinct")
        self._detector = make_detector(corner_refinement)
        self._options = dict(side_tolerance=side_tolerance, fusion_tolerance_m=fusion_tolerance_m,
                             fusion_tolerance_rad=fusion_tolerance_rad)
        self._image_ports = {}
        for name in self._views:
            self._image_ports[name] = self.DeclareAbstractInputPort(f"{name}.rgb_image",
                                                                    AbstractValue.Make(ImageRgba8U()))
        self._enabled_port = self.DeclareVectorInputPort("enabled", BasicVector(1))
        initial = EstimatedPoses.never_seen(self._ids)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclareAbstractOutputPort("estimated_poses", lambda: AbstractValue.Make(initial), self._calc_output,
                                       {self.abstract_state_ticket(self._state_index)})

    @property
    def views(self) -> dict:
        """Camera name -> CameraView (camera model, face, plane height)."""
        return dict(self._views)

    @property
    def tag_side_m(self) -> float:
        return self._tag_side_m

    def get_image_input_port(self, camera_name: str):
        return self._image_ports[camera_name]

    def estimate_images(self, images: dict):
        """One frame from ``{camera name: image array}`` (no state change): a ``FrameEstimate``."""
        return estimate_frame(images, self._views, tag_side_m=self._tag_side_m, block_ids=self._ids,
                              detector=self._detector, **self._options)

    def _update(self, context, state):
        previous = context.get_abstract_state(self._state_index).get_value()
        if self._enabled_port.HasValue(context) and not self._enabled_port.Eval(context)[0] > 0.5:
            state.get_mutable_abstract_state(self._state_index).set_value(previous)
            return
        images = {}
        for name, port in self._image_ports.items():
            if not port.HasValue(context):
                continue
            img = port.Eval(context)
            cam = self._views[name].camera
            if img.width() == 0 or img.height() == 0:
                continue
            if img.width() != cam.width or img.height() != cam.height:
                raise ValueError(f"camera {name!r}: image is {img.width()}x{img.height()}, "
                                 f"the camera model says {cam.width}x{cam.height}")
            images[name] = img.data
        frame = self.estimate_images(images)
        state.get_mutable_abstract_state(self._state_index).set_value(
            fold_frame(previous, context.get_time(), frame))

    def _calc_output(self, context, output):
        output.set_value(context.get_abstract_state(self._state_index).get_value())


TIPPED_TILT_DEG = 5.0
"""A block tilted more than this (deg, off lying flat on any face) is tipped: the ground-truth
estimator with ``block_tilts`` does not see it, as the cameras would not read its tag square."""


class GroundTruthPoseEstimator(LeafSystem):
    """The plant's block poses as an estimate (for tests and as a perfect-perception baseline).

    .. pydrake_system::

        name: GroundTruthPoseEstimator
        input_ports:
        - block_poses
        - block_tilts
        output_ports:
        - estimated_poses

    ``block_poses``: 3n vector, x_m, y_m, yaw_rad per block in ``block_ids`` order (the station's
    ``block_poses``). ``estimated_poses``: EstimatedPoses with every block seen now at the
    context time (yaw wrapped to (-pi, pi]). Only with ``max_tilt_deg`` (the station passes
    :data:`TIPPED_TILT_DEG`), input ``block_tilts`` (n, deg: the station's ``block_tilts``): a block
    tilted more is not seen now and keeps the pose and time it had when last seen lying flat,
    remembered every ``period_s``, so that the closed loop treats a tipped block as it does with
    cameras (``max_unseen_s`` later the run fails, naming it).
    """

    def __init__(self, block_ids: Sequence[int], *, max_tilt_deg: float | None = None,
                 period_s: float = DEFAULT_PERIOD_S):
        super().__init__()
        self._ids = [int(b) for b in block_ids]
        n = len(self._ids)
        self._input = self.DeclareVectorInputPort("block_poses", BasicVector(3 * n))
        initial = EstimatedPoses.never_seen(self._ids)
        tickets = {self.time_ticket(), self.input_port_ticket(self._input.get_index())}
        self._tilts = None
        if max_tilt_deg is not None:
            if not (math.isfinite(float(max_tilt_deg)) and float(max_tilt_deg) > 0):
                raise ValueError(f"max_tilt_deg must be a number > 0, got {max_tilt_deg!r}")
            self._max_tilt_deg = float(max_tilt_deg)
            self._tilts = self.DeclareVectorInputPort("block_tilts", BasicVector(n))
            self._memory = self.DeclareAbstractState(AbstractValue.Make(initial))
            self.DeclarePeriodicUnrestrictedUpdateEvent(float(period_s), 0.0, self._remember)
            tickets |= {self.input_port_ticket(self._tilts.get_index()), self.abstract_state_ticket(self._memory)}
        self.DeclareAbstractOutputPort("estimated_poses", lambda: AbstractValue.Make(initial), self._calc_output,
                                       tickets)

    def _estimate(self, context) -> EstimatedPoses:
        t = context.get_time()
        poses = np.array(self._input.Eval(context), dtype=float).reshape(-1, 3)
        poses[:, 2] = wrap_angle(poses[:, 2])
        n = len(self._ids)
        last = np.full(n, t)
        seen = np.ones(n, dtype=bool)
        if self._tilts is not None:
            seen = ~(np.asarray(self._tilts.Eval(context), dtype=float) > self._max_tilt_deg)
            memory = context.get_abstract_state(self._memory).get_value()
            poses[~seen] = memory.poses[~seen]
            last[~seen] = memory.last_seen_s[~seen]
        return EstimatedPoses(ids=np.array(self._ids, dtype=int), poses=poses, last_seen_s=last, seen_now=seen,
                              time_s=t)

    def _remember(self, context, state):
        state.get_mutable_abstract_state(self._memory).set_value(self._estimate(context))

    def _calc_output(self, context, output):
        output.set_value(self._estimate(context))
