"""Reading user files: one place for the file and YAML errors every loader reports."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError


def read_yaml(path: str | os.PathLike, *, error: type[InputError] = InputError, what: str = "file") -> Any:
    """The parsed content of a YAML file (``yaml.safe_load``).

    Raises ``error`` (an :class:`InputError`) naming the file: ``<what> not found``,
    ``cannot read <what>: ...`` or ``invalid YAML: line N: ...``.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(source, "", f"{what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(source, "", f"cannot read {what}: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(source, "", f"invalid YAML: {where}{problem}") from None
