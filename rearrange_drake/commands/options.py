"""Option types and checks shared by the ``rearrange`` subcommands.

Each option type is an argparse ``type=`` callable: it returns the parsed value or raises
``argparse.ArgumentTypeError`` with a message that names what was expected, which the
command line reports as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Callable

from ..core.errors import InputError


def _number(unit: str, *, zero: bool) -> Callable[[str], float]:
    """An option type: a finite number > 0 (>= 0 with ``zero``), in ``unit`` (named in the error)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number of {unit}, got {text!r}") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and not zero):
            raise argparse.ArgumentTypeError(f"must be {'>=' if zero else '>'} 0 ({unit}), got {text}")
        return v

    return parse


def positive_number(unit: str) -> Callable[[str], float]:
    """An option type: a finite number > 0, in ``unit`` (named in the error)."""
    return _number(unit, zero=False)


def non_negative_number(unit: str) -> Callable[[str], float]:
    """An option type: a finite number >= 0, in ``unit`` (named in the error)."""
    return _number(unit, zero=True)


positive_seconds = positive_number("seconds")
"""An option type: a duration in seconds, > 0 (e.g. ``--time-limit``)."""


def int_at_least(lo: int) -> Callable[[str], int]:
    """An option type: an integer >= ``lo``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo}, got {v}")
        return v

    return parse


def int_list(what: str) -> Callable[[str], list[int]]:
    """An option type: non-negative integers as ``0-19``, ``3,5,8`` or a mix (``0-4,10``),
    each at most once; ``what`` names them in the error."""
    def parse(text: str) -> list[int]:
        out: list[int] = []
        try:
            for part in (p.strip() for p in text.split(",")):
                if not part:
                    continue
                lo, sep, hi = part.partition("-")
                if sep:
                    a, b = int(lo), int(hi)
                    if b < a:
                        raise ValueError
                    out.extend(range(a, b + 1))
                else:
                    out.append(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what} like 0-19 or 1,4,7, got {text!r}") from None
        if not out:
            raise argparse.ArgumentTypeError(f"must list at least one of the {what}")
        if len(set(out)) != len(out):
            raise argparse.ArgumentTypeError(f"lists one of the {what} twice: {text!r}")
        return out

    return parse


def output_path(text: str) -> Path:
    """An option type: a file path to write (not empty)."""
    if not text:
        raise argparse.ArgumentTypeError("must be a file path")
    return Path(text)


def check_writable(path: Path, option: str) -> None:
    """Raise InputError (naming ``option``) unless ``path`` can be written: called before the
    work starts, so that a typo in an output path does not cost a whole planning run."""
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise InputError(str(path), "", f"{option}: is a folder, not a file")
    if not parent.is_dir():
        raise InputError(str(path), "", f"{option}: folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(str(path), "", f"{option}: folder {str(parent)!r} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(str(path), "", f"{option}: file is not writable")
