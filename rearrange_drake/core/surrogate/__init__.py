"""Planar push simulation: the engine interface (:mod:`.base`), the fast quasi-static
surrogate (:mod:`.engine`, :mod:`.kernels`), the optional Box2D engine
(:mod:`.box2d_engine`) and the engines by name (:mod:`.registry`)."""

from .base import BatchResult, PushEngine, PushResult, RolloutStatus
from .engine import QuasiStaticEngine
from .registry import ENGINES, make_engine

__all__ = ["BatchResult", "ENGINES", "PushEngine", "PushResult", "RolloutStatus", "QuasiStaticEngine", "make_engine"]
