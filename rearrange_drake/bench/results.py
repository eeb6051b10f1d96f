"""A campaign folder: ``campaign.json`` (the settings every trial shares) and
``trials.jsonl`` (one JSON line per finished trial, appended, flushed and fsynced as
each trial ends).

Reopening a folder resumes it: finished trials are kept and skipped, a trailing partial
line left by a crash is cut off, and settings that differ from the folder's are refused
(they would mix incomparable trials).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable

from ..core.errors import InputError
from ..core.files import write_json_atomic

CAMPAIGN_FILE = "campaign.json"
TRIALS_FILE = "trials.jsonl"
CAMPAIGN_FORMAT = "rearrange-bench"
CAMPAIGN_VERSION = 1


def read_trials(path: str | Path, *, repair: bool = False) -> list[dict[str, Any]]:
    """The records of a ``trials.jsonl`` file, in file order.

    A last line without its newline (a write cut short) is ignored, and with
    ``repair`` cut from the file; any other unreadable line is an error naming the
    file and line.
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    good_end = data.rfind(b"\n") + 1
    if good_end < len(data) and repair:
        with open(path, "r+b") as f:
            f.truncate(good_end)
    records = []
    for i, line in enumerate(data[:good_end].split(b"\n")[:-1], start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InputError(str(path), f"line {i}", f"not valid JSON ({exc.msg})") from None
        if not isinstance(rec, dict) or "key" not in rec:
            raise InputError(str(path), f"line {i}", "not a trial record (no 'key')")
        records.append(rec)
    return records


class CampaignFolder:
    """The results folder of one campaign."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.campaign_path = self.folder / CAMPAIGN_FILE
        self.trials_path = self.folder / TRIALS_FILE

    def open(self, settings: dict[str, Any], meta: dict[str, Any]) -> dict[str, dict[str, Any]]:
        """Create the folder or resume it; returns the finished trials by key.

        Raises :class:`InputError` if the folder was started with other settings."""
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(str(self.folder), "", "output folder is a file")
        self.folder.mkdir(parents=True, exist_ok=True)
        if self.campaign_path.exists():
            try:
                old = json.loads(self.campaign_path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise InputError(str(self.campaign_path), "", f"unreadable campaign file: {exc}") from None
            if old.get("format") != CAMPAIGN_FORMAT:
                raise InputError(str(self.campaign_path), "format", f"expected {CAMPAIGN_FORMAT!r}")
            old_settings = old.get("settings", {})
            for k in sorted(set(old_settings) | set(settings)):
                if old_settings.get(k) != settings.get(k):
                    raise InputError(str(self.campaign_path), f"settings.{k}",
                                     f"this folder was run with {old_settings.get(k)!r}, not {settings.get(k)!r}; "
                                     "use another --out folder")
        else:
            write_json_atomic({"format": CAMPAIGN_FORMAT, "version": CAMPAIGN_VERSION, "settings": settings,
                               **meta}, self.campaign_path)
        finished: dict[str, dict[str, Any]] = {}
        for rec in read_trials(self.trials_path, repair=True):
            finished.setdefault(rec["key"], rec)
        return finished

    def append(self, record: dict[str, Any]) -> None:
        """Append one record durably (one write, flush, fsync)."""
        line = json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n"
        with open(self.trials_path, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


def load_campaign(folder: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(campaign metadata, unique trial records) of a results folder, for reports."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(str(folder), "", "no such results folder")
    cpath = folder / CAMPAIGN_FILE
    meta: dict[str, Any] = {}
    if cpath.exists():
        try:
            meta = json.loads(cpath.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(str(cpath), "", f"not valid JSON ({exc.msg})") from None
    tpath = folder / TRIALS_FILE
    if not tpath.exists():
        raise InputError(str(tpath), "", "no trials file (run `rearrange bench --out FOLDER` first)")
    seen: dict[str, dict[str, Any]] = {}
    for rec in read_trials(tpath):
        seen.setdefault(rec["key"], rec)
    return meta, list(seen.values())


def pending(specs: Iterable[Any], finished: dict[str, Any]) -> list[Any]:
    """The specs whose key has no finished record."""
    return [s for s in specs if s.key not in finished]
