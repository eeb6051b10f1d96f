"""Reading and writing files: the file and YAML errors every loader reports, and the one
atomic writer every output file (plans, pictures, reports, problem files, block models) goes
through.
"""

from __future__ import annotations

import json
import os
import tempfile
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


# --------------------------------------------------------------------------- writing
def _new_file_mode(path: Path) -> int:
    """The mode a plainly created file would get (or the existing file's mode):
    ``mkstemp`` makes 0600 files, which other users and tools could not read."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def write_bytes_atomic(data: bytes, path: str | os.PathLike) -> Path:
    """Write ``data`` to ``path`` atomically: a temp file in the same folder, fsync'd,
    then ``os.replace``; readers see the old file or the new one, never half of one.

    A new file gets the mode the umask gives (an existing file keeps its mode). Raises
    InputError (naming the path) if the folder does not exist or is not writable.
    Returns the path.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.",
                                   suffix=".tmp")
    except OSError as exc:
        raise InputError(str(path), "", f"cannot write: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _new_file_mode(path))
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(str(path), "", f"cannot write: {exc.strerror or exc}") from None
        raise
    return path


def write_text_atomic(text: str, path: str | os.PathLike) -> Path:
    """Write ``text`` as UTF-8 to ``path`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(text.encode("utf-8"), path)


def dumps_json(data: Any) -> str:
    """JSON text, compact but readable: a top-level object gets one key per line and its
    lists (states, pushes, trace) one item per line. NaN/inf are refused (ValueError)."""
    if not isinstance(data, dict):
        return json.dumps(data, allow_nan=False) + "\n"
    lines = []
    for key, value in data.items():
        head = f" {json.dumps(key)}: "
        if isinstance(value, list) and value and all(isinstance(v, (list, dict)) for v in value):
            items = ",\n  ".join(json.dumps(v, allow_nan=False) for v in value)
            lines.append(f"{head}[\n  {items}\n ]")
        else:
            lines.append(head + json.dumps(value, allow_nan=False))
    return "{\n" + ",\n".join(lines) + "\n}\n"


def write_json_atomic(data: Any, path: str | os.PathLike) -> Path:
    """Write ``data`` as JSON (:func:`dumps_json`) to ``path`` atomically. The text is made
    first, so unserialisable data (NaN, inf) leaves ``path`` untouched."""
    return write_text_atomic(dumps_json(data), path)
