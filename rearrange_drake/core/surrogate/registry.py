"""The push engines by name, for the planner and the command line.

:data:`ENGINES` maps each name to a factory ``(task, params=None, *, block_region="inner")
-> PushEngine``; :func:`make_engine` builds one. The Box2D engine is imported only when it
is made, so the optional ``Box2D`` package is needed only for ``box2d``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from ..problem import SurrogateParams, Task
    from .base import PushEngine


def _quasistatic(task: Task, params: SurrogateParams | None = None, *, block_region: str = "inner") -> PushEngine:
    from .engine import QuasiStaticEngine

    return QuasiStaticEngine(task, params, block_region=block_region)


def _box2d(task: Task, params: SurrogateParams | None = None, *, block_region: str = "inner") -> PushEngine:
    from .box2d_engine import Box2DEngine

    return Box2DEngine(task, params, block_region=block_region)


ENGINES: dict[str, Callable[..., PushEngine]] = {"quasistatic": _quasistatic, "box2d": _box2d}
"""Engine name -> factory: ``quasistatic`` (the compiled surrogate, the default) and
``box2d`` (the paper's simulator; needs ``pip install 'rearrange-drake[box2d]'``)."""


def make_engine(name: str, task: Task, params: SurrogateParams | None = None, *,
                block_region: str = "inner") -> PushEngine:
    """The engine ``name`` (one of :data:`ENGINES`) for ``task``. ``params`` overrides the
    problem's surrogate settings; ``block_region`` is where pushed blocks must stay (see
    :func:`~.base.block_bounds`). Raises ValueError for an unknown name and ImportError
    when the engine's package is missing."""
    try:
        factory = ENGINES[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r} (choose from {', '.join(ENGINES)})") from None
    return factory(task, params, block_region=block_region)
