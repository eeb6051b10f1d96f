"""numba's ``njit`` with an on-disk cache that goes stale with any kernel source, not only its own.

numba caches a compiled function next to its source file and reuses it while that one file is
unchanged. Our kernels inline functions from other modules (the rollout kernels in
:mod:`.surrogate.kernels` inline the cost code of :mod:`.goals`, which inlines
:mod:`.geometry`), so an edit to :mod:`.goals` alone left the rollout kernels cached with the old
cost code: same argument types, silently wrong results. :func:`install` registers a cache
locator for the files of the planar core whose stamp is a digest of *every* core module that
defines kernels or that they import (:func:`kernel_sources`), so editing any of them recompiles
all of them once (about 40 s for the rollout kernels).

The kernel modules import ``njit`` from here, which installs the locator first. Functions
outside the core keep numba's own caching.
"""

from __future__ import annotations

import ast
import hashlib
import os
import warnings
from pathlib import Path

import numba
from numba.core import caching

__all__ = ["njit", "install", "kernel_sources", "sources_stamp"]

CORE_DIR = Path(__file__).resolve().parent
_MARKER = b"njit"


def kernel_sources(root: Path = CORE_DIR) -> list[Path]:
    """The files a stamp covers, sorted: the ``.py`` files under ``root`` that use ``njit``, and
    the modules under ``root`` they import from, transitively (kernels freeze the constants they
    read from those, such as push statuses, at compile time)."""
    todo = [p for p in root.rglob("*.py") if "__pycache__" not in p.parts and _MARKER in p.read_bytes()]
    found: set[Path] = set()
    while todo:
        path = todo.pop().resolve()
        if path in found:
            continue
        found.add(path)
        todo.extend(q for q in _local_imports(path) if q.is_relative_to(root))
    return sorted(found)


def _local_imports(path: Path) -> list[Path]:
    """The existing module files that ``path``'s relative imports name."""
    out = []
    for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
        if not isinstance(node, ast.ImportFrom) or node.level == 0:
            continue
        base = path.parent
        for _ in range(node.level - 1):
            base = base.parent
        stem = base.joinpath(*node.module.split(".")) if node.module else base
        names = [stem] + [stem / alias.name for alias in node.names]
        for name in names:
            for candidate in (name.with_suffix(".py"), name / "__init__.py"):
                if candidate.is_file():
                    out.append(candidate)
    return out


_stamps: dict[tuple, str] = {}


def sources_stamp(files: list[Path]) -> str:
    """A SHA-256 digest of the files' names and contents, memoised on their sizes and mtimes."""
    key = tuple((str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in files)
    if key not in _stamps:
        digest = hashlib.sha256()
        for p in files:
            digest.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
        _stamps[key] = digest.hexdigest()
    return _stamps[key]


def _impl_class():
    return getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)


def _make_locator_class(root: Path):
    """A locator class for functions defined under ``root``; it wraps numba's own locators."""
    base = caching._CacheLocator

    class GroupStampLocator(base):
        _root = root
        _files: list[Path] | None = None

        def __init__(self, inner, py_file):
            self._inner = inner
            self._py_file = py_file  # numba names it in its can't-cache warnings

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = Path(py_file).resolve().is_relative_to(cls._root)
            except (OSError, ValueError):
                inside = False
            if not inside:
                return None
            for other in _impl_class()._locator_classes:
                if other is cls:
                    continue
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner, py_file)
            return None

        def ensure_cache_path(self):
            self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        def get_source_stamp(self):
            cls = type(self)
            if cls._files is None:
                cls._files = kernel_sources(cls._root)
            return ("rearrange-drake group stamp", sources_stamp(cls._files))

    return GroupStampLocator


_installed: dict[Path, type] = {}


def install(root: Path = CORE_DIR) -> bool:
    """Make numba's cache for functions under ``root`` depend on all of its kernel sources.

    Idempotent. Returns False (with a warning) where this numba has no cache-locator hook, in
    which case caching works as numba's own: after editing a module that others inline, delete
    the ``__pycache__/*.nbi`` files.
    """
    root = Path(root).resolve()
    if root in _installed:
        return True
    impl = _impl_class()
    if impl is None or not hasattr(caching, "_CacheLocator") or not hasattr(impl, "_locator_classes"):
        warnings.warn(
            f"numba {numba.__version__} has no cache-locator hook: cached kernels under {root} are "
            "not recompiled when a module they inline changes",
            stacklevel=2,
        )
        return False
    locator = _make_locator_class(root)
    impl._locator_classes.insert(0, locator)
    _installed[root] = locator
    return True


if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES") is None:
    install()

njit = numba.njit
