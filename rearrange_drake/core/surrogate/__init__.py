"""Planar push simulation: the fast quasi-static surrogate and the optional Box2D engine."""

from .engine import BatchResult, PushEngine, PushResult, QuasiStaticEngine, make_engine

__all__ = ["BatchResult", "PushEngine", "PushResult", "QuasiStaticEngine", "make_engine"]
