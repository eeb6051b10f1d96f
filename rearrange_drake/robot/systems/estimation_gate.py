"""``EstimationGate``: estimate only while no push is executing (simulation).

The planner system acts only at push boundaries, on estimates newer than the end of the push
(``ClosedLoopConfig.settle_s``), so the estimates made while the arm pushes are never used.
A simulated camera renders only when its image is read, and with the AprilTag estimator those
frames (a 640 x 480 VTK render and a detection every 0.1 s, ``benchmarks/perception.md``) were
over a third of the CPU of ``rearrange run smoke`` (41.7 against 26.8 CPU s for the same pushes,
``benchmarks/closed_loop.md``). The gate turns the estimator's ``enabled`` input off while the
controller reports a push ``busy`` and on otherwise.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from .push_controller import PushStatus


class EstimationGate(LeafSystem):
    """``push_status`` (abstract PushStatus) -> ``estimation_enabled`` (1: 0.0 while the
    status's mode is ``busy``, else 1.0; 1.0 while the input is unconnected)."""

    def __init__(self):
        super().__init__()
        self._status = self.DeclareAbstractInputPort("push_status", AbstractValue.Make(PushStatus()))
        self.DeclareVectorOutputPort("estimation_enabled", BasicVector(1), self._calc)

    def _calc(self, context, output):
        busy = self._status.HasValue(context) and self._status.Eval(context).mode == "busy"
        output.SetAtIndex(0, 0.0 if busy else 1.0)


__all__ = ["EstimationGate"]
