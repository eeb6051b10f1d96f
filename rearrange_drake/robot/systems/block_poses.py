"""BlockPoses: the blocks' planar poses (x, y, yaw) picked out of a MultibodyPlant's body poses.

The station exports it as ``block_poses``, the ground truth that the planner's state, the
ground-truth estimator and the benchmarks read, and ``block_tilts``, which the ground-truth
estimator reads to treat a tipped block as the cameras would (not seen).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem


class BlockPoses(LeafSystem):
    """Planar poses of the given bodies, in the order given.

    .. pydrake_system::

        name: BlockPoses
        input_ports:
        - body_poses
        output_ports:
        - block_poses
        - block_tilts

    ``body_poses``: a MultibodyPlant's ``body_poses`` output (list of RigidTransform, indexed
    by BodyIndex). ``block_poses``: 3n vector, for body k of ``body_indices`` the world x (m),
    y (m) and yaw (rad, about world z, in (-pi, pi]) of its frame. ``block_tilts``: n vector,
    the tilt (deg) of each block, the angle between world z and the nearest of its axes (0 when
    it lies flat on any face, so a cube rolled onto a side is not tilted).
    """

    def __init__(self, body_indices: Sequence[int]):
        super().__init__()
        self._indices = [int(i) for i in body_indices]
        self._body_poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("block_poses", BasicVector(3 * len(self._indices)), self._calc_block_poses,
                                     {self.input_port_ticket(self._body_poses.get_index())})
        self.DeclareVectorOutputPort("block_tilts", BasicVector(len(self._indices)), self._calc_block_tilts,
                                     {self.input_port_ticket(self._body_poses.get_index())})

    def _calc_block_poses(self, context, output):
        poses = self._body_poses.Eval(context)
        out = np.empty(3 * len(self._indices))
        for k, i in enumerate(self._indices):
            X = poses[i]
            R = X.rotation().matrix()
            p = X.translation()
            out[3 * k:3 * k + 3] = (p[0], p[1], np.arctan2(R[1, 0], R[0, 0]))
        output.SetFromVector(out)

    def _calc_block_tilts(self, context, output):
        output.SetFromVector(self.heights_and_tilts(context)[:, 1])

    def heights_and_tilts(self, context) -> np.ndarray:
        """(n, 3): for each block its frame's height above the world origin (m), its tilt (deg):
        the angle between world z and the nearest of its axes (0 when lying flat on a face; a
        block resting on another's edge or tipped shows here, not in ``block_poses``), and its
        roll (deg): the angle between world z and its own z axis (0 on its bottom face, 90 rolled
        onto a side, 180 upside down; a cube rolled onto a side has tilt 0)."""
        poses = self._body_poses.Eval(context)
        out = np.empty((len(self._indices), 3))
        for k, i in enumerate(self._indices):
            X = poses[i]
            R = X.rotation().matrix()
            out[k, 0] = X.translation()[2]
            out[k, 1] = np.degrees(np.arccos(np.clip(np.max(np.abs(R[2, :])), -1.0, 1.0)))
            out[k, 2] = np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
        return out

    def transforms(self, context) -> np.ndarray:
        """(n, 7): for each block its frame's world position x, y, z (m) and orientation as a
        unit quaternion w, x, y, z (the full pose, tipped or not)."""
        poses = self._body_poses.Eval(context)
        out = np.empty((len(self._indices), 7))
        for k, i in enumerate(self._indices):
            X = poses[i]
            q = X.rotation().ToQuaternion()
            out[k, :3] = X.translation()
            out[k, 3:] = (q.w(), q.x(), q.y(), q.z())
        return out


__all__ = ["BlockPoses"]
