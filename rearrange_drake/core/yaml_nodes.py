"""Reading validated values out of parsed YAML: a node that knows its file and key path.

Every error a problem-file parser raises goes through :meth:`YamlNode.fail`, so each message
names the file, the dotted key and what is wrong (``x.yaml: goals[0].tolerance: must be > 0``).
Offending values are echoed as a short :func:`excerpt`, never in full.
"""

from __future__ import annotations

import math
import reprlib
from typing import Any

import numpy as np

from .errors import ProblemError


_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxdict, _SHORT.maxlist, _SHORT.maxtuple, _SHORT.maxset = 3, 4, 4, 4, 4
_SHORT.maxstring = _SHORT.maxother = _SHORT.maxlong = 50

EXCERPT_CHARS = 60
"""Longest echo of an offending value in an error message (characters)."""


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A short ``repr`` of ``value`` for an error message: at most ``limit`` characters,
    ending in ``...`` when cut. Bounded work whatever the size of ``value`` (a list
    built from YAML aliases may stand for billions of items)."""
    text = _SHORT.repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


class YamlNode:
    """Typed access to a YAML mapping with key paths for error messages."""

    def __init__(self, data: Any, source: str, path: str):
        self.data = data
        self.source = source
        self.path = path

    def fail(self, key: str, message: str) -> ProblemError:
        return ProblemError(self.source, self._join(key), message)

    def _join(self, key: str) -> str:
        if not key:
            return self.path or "(top level)"
        if key.startswith("["):
            return f"{self.path}{key}"
        return f"{self.path}.{key}" if self.path else key

    def require_mapping(self) -> "YamlNode":
        if not isinstance(self.data, dict):
            raise ProblemError(self.source, self.path or "(top level)",
                               f"must be a mapping, got {typename(self.data)}")
        return self

    def check_keys(self, allowed: set[str], required: set[str] = frozenset()) -> None:
        self.require_mapping()
        for k in self.data:
            if not isinstance(k, str) or k not in allowed:
                raise self.fail(k if isinstance(k, str) and len(k) <= EXCERPT_CHARS else excerpt(k),
                                f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in sorted(required):
            if k not in self.data:
                raise self.fail(k, "missing required key")

    def has(self, key: str) -> bool:
        return isinstance(self.data, dict) and key in self.data

    def child(self, key: str) -> "YamlNode":
        return YamlNode(self.data.get(key), self.source, self._join(key))

    def items(self) -> list["YamlNode"]:
        if not isinstance(self.data, list):
            raise ProblemError(self.source, self.path, f"must be a list, got {typename(self.data)}")
        return [YamlNode(v, self.source, f"{self.path}[{i}]") for i, v in enumerate(self.data)]

    def number(self, key: str, default: Any = ..., *, positive: bool = False, nonneg: bool = False,
               lo: float | None = None, hi: float | None = None) -> float:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, f"must be a finite number, got {excerpt(v)}")
        v = float(v)
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, got {v:g}")
        if nonneg and v < 0:
            raise self.fail(key, f"must be >= 0, got {v:g}")
        if lo is not None and v < lo:
            raise self.fail(key, f"must be >= {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise self.fail(key, f"must be <= {hi:g}, got {v:g}")
        return v

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None) -> int:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be an integer, got {excerpt(v)}")
        if lo is not None and v < lo:
            raise self.fail(key, f"must be >= {lo}, got {v}")
        return v

    def string(self, key: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {excerpt(v)}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}, got {excerpt(v)}")
        return v

    def vector(self, key: str, length: int, default: Any = ...) -> tuple[float, ...]:
        if not self.has(key):
            if default is ...:
                raise self.fail(key, "missing required key")
            return default
        v = self.data[key]
        if (not isinstance(v, list) or len(v) != length
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)):
            raise self.fail(key, f"must be a list of {length} numbers, got {excerpt(v)}")
        return tuple(float(x) for x in v)


def typename(v: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", type(None): "nothing"}.get(type(v), type(v).__name__)


def pose_array(node: YamlNode, key: str, rows: int, angle_scale: float) -> np.ndarray:
    items = node.child(key).items()
    if rows >= 0 and len(items) != rows:
        raise node.fail(key, f"must have {rows} poses, got {len(items)}")
    out = np.zeros((len(items), 3))
    for i, item in enumerate(items):
        v = item.data
        if (not isinstance(v, list) or len(v) not in (2, 3)
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)):
            raise ProblemError(item.source, item.path, f"must be [x, y] or [x, y, theta], got {excerpt(v)}")
        out[i, :len(v)] = v
    out[:, 2] *= angle_scale
    return out


# --------------------------------------------------------------------------- loading


__all__ = ["EXCERPT_CHARS", "YamlNode", "excerpt", "pose_array", "typename"]
