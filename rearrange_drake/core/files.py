"""Reading and writing files: the file and YAML errors every loader reports, and the one
atomic writer every output file (plans, pictures, reports, problem files, block models) goes
through.

Every YAML read (problem, scenario and camera files) goes through :class:`SafeBudgetLoader`:
a size, node and depth budget that refuses alias bombs at once, and no duplicate keys.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError
from .yaml_nodes import excerpt

MAX_YAML_BYTES = 16 * 2**20
"""Largest YAML file read (16 MiB; a 10,000-pose problem file is about 0.3 MiB)."""

MAX_YAML_NODES = 1_000_000
"""Most nodes a YAML document may hold with every alias expanded (a 10,000-pose file
has about 40,000); a billion-laughs alias bomb is refused while it is composed."""

MAX_YAML_DEPTH = 64
"""Deepest nesting of mappings and lists (problem and scenario files nest about 6 deep)."""

_FLOAT_EXPONENT = re.compile(r"""^(?:[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+
                                 |[-+]?\.[0-9][0-9_]*[eE][-+]?[0-9]+)$""", re.X)


class _RefusedYaml(yaml.MarkedYAMLError):
    """A document that breaks a limit of :class:`SafeBudgetLoader`, or has a duplicate key."""

    def __init__(self, problem: str, mark):
        super().__init__(problem=problem, problem_mark=mark)


class SafeBudgetLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with a resource budget and stricter mappings.

    While composing it refuses a document whose nodes, every alias expanded, exceed
    :data:`MAX_YAML_NODES`, nesting deeper than :data:`MAX_YAML_DEPTH`, an alias inside the
    node it names, and a mapping with the same key twice. Floats with an exponent and no
    dot (``1e-9``, ``2E5``) are floats, as in YAML 1.2 (YAML 1.1 makes them strings).
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._sizes: dict[yaml.Node, int] = {}  # node -> its node count, aliases expanded
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            node = super().compose_node(parent, index)
            if node not in self._sizes:
                raise _RefusedYaml(f"alias *{event.anchor[:40]} is inside the node it names", event.start_mark)
            return node
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            raise _RefusedYaml(f"nested deeper than {MAX_YAML_DEPTH} levels", self.peek_event().start_mark)
        node = super().compose_node(parent, index)
        self._depth -= 1
        if isinstance(node, yaml.SequenceNode):
            size = 1 + sum(self._sizes[v] for v in node.value)
        elif isinstance(node, yaml.MappingNode):
            size = 1 + sum(self._sizes[k] + self._sizes[v] for k, v in node.value)
        else:
            size = 1
        if size > MAX_YAML_NODES:
            what = "aliases expand to" if size > len(self._sizes) + 1 else "document has"
            raise _RefusedYaml(f"{what} more than {MAX_YAML_NODES} nodes", node.start_mark)
        self._sizes[node] = size
        return node

    def compose_mapping_node(self, anchor):
        node = super().compose_mapping_node(anchor)
        first: dict[tuple[str, str], Any] = {}
        for key, _ in node.value:
            if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                mark = first.setdefault((key.tag, key.value), key.start_mark)
                if mark is not key.start_mark:
                    raise _RefusedYaml(f"duplicate key {excerpt(key.value)} (first at line {mark.line + 1})",
                                       key.start_mark)
        return node


SafeBudgetLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_EXPONENT, list("-+.0123456789"))


def _yaml_error(error: type[InputError], source: str, exc: Exception) -> InputError:
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}: " if mark is not None else ""
    problem = getattr(exc, "problem", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
    return error(source, "", f"invalid YAML: {where}{problem}")


def _check_length(text: str, source: str, error: type[InputError]) -> None:
    if len(text) > MAX_YAML_BYTES:
        raise error(source, "", f"invalid YAML: larger than {MAX_YAML_BYTES // 2**20} MiB")


def _new_loader(text: str, source: str, error: type[InputError]) -> SafeBudgetLoader:
    """A loader for ``text``; the reader's own checks (e.g. a NUL character) as ``error``."""
    try:
        return SafeBudgetLoader(text)
    except yaml.YAMLError as exc:
        raise _yaml_error(error, source, exc) from None


def load_yaml_text(text: str, source: str, *, error: type[InputError] = InputError) -> Any:
    """The parsed content of YAML ``text`` (:class:`SafeBudgetLoader`); an ``error``
    (an :class:`InputError`) naming ``source`` for bad YAML: ``invalid YAML: line N: ...``."""
    _check_length(text, source, error)
    loader = _new_loader(text, source, error)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        raise _yaml_error(error, source, exc) from None
    except (ValueError, TypeError, OverflowError) as exc:  # e.g. ``!!int abc``, ``!!timestamp 2020-13-45``
        raise error(source, "", f"invalid YAML: {' '.join(str(exc).split())[:200]}") from None
    finally:
        loader.dispose()


def check_yaml_text(text: str, source: str, *, error: type[InputError] = InputError) -> None:
    """Check YAML ``text`` against the limits of :class:`SafeBudgetLoader` without building
    values (so any tags pass): for files another parser reads, such as Drake's typed loader."""
    _check_length(text, source, error)
    loader = _new_loader(text, source, error)
    try:
        loader.get_single_node()
    except yaml.YAMLError as exc:
        raise _yaml_error(error, source, exc) from None
    finally:
        loader.dispose()


def read_yaml_text(path: str | os.PathLike, *, error: type[InputError] = InputError, what: str = "file") -> str:
    """The text of a YAML file, at most :data:`MAX_YAML_BYTES`; ``error`` naming the file:
    ``<what> not found``, ``cannot read <what>: ...`` or ``invalid YAML: larger than ...``."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_YAML_BYTES + 1)
        if len(raw) > MAX_YAML_BYTES:
            raise error(source, "", f"invalid YAML: larger than {MAX_YAML_BYTES // 2**20} MiB")
        return raw.decode("utf-8")
    except FileNotFoundError:
        raise error(source, "", f"{what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(source, "", f"cannot read {what}: {getattr(exc, 'strerror', None) or exc}") from None


def read_yaml(path: str | os.PathLike, *, error: type[InputError] = InputError, what: str = "file") -> Any:
    """The parsed content of a YAML file (:func:`read_yaml_text`, then :func:`load_yaml_text`:
    safe, within the resource budget, duplicate keys refused).

    Raises ``error`` (an :class:`InputError`) naming the file: ``<what> not found``,
    ``cannot read <what>: ...`` or ``invalid YAML: line N: ...``.
    """
    return load_yaml_text(read_yaml_text(path, error=error, what=what), str(path), error=error)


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
