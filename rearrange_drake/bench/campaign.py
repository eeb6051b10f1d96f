"""Run a campaign into a results folder, resuming whatever it already holds.

A trial that raised is recorded as failed (its record has ``error``; see
:mod:`~rearrange_drake.bench.trial`): it counts as a trial not solved and is kept on
resume like any finished trial (drawing and planning are deterministic for a seed). A
record marked ``bad_input`` is not kept: it stops the campaign with an
:class:`InputError`. A trial lost to the executor itself (e.g. a worker process killed)
is reported, not recorded, and runs again on resume.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from ..core.errors import InputError
from .results import CampaignFolder, pending
from .spec import TrialSpec


@dataclass
class CampaignSummary:
    """What one ``run_campaign`` call did."""

    total: int
    skipped: int  # finished before this call
    finished: int  # finished in this call
    solved: int  # of all finished trials, old and new
    errors: list[tuple[str, str]] = field(default_factory=list)  # (trial key, error): lost, not recorded
    failed: list[tuple[str, str]] = field(default_factory=list)  # (trial key, error): recorded as failed, old and new


class _ProgressBar:
    """One status line on a terminal (or a line every 30 s otherwise): trials done,
    solved so far, elapsed time and the estimated time left."""

    def __init__(self, stream: TextIO | None, total: int, done: int, solved: int, workers: int):
        self.stream = stream
        self.total, self.done, self.solved = total, done, solved
        self.new = 0
        self.workers = max(1, workers)
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self._last = -1e9

    @staticmethod
    def _hms(s: float) -> str:
        s = int(round(s))
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"

    def update(self, solved: bool | None = None, force: bool = False) -> None:
        if solved is not None:
            self.done += 1
            self.new += 1
            self.solved += int(solved)
        if self.stream is None:
            return
        now = time.monotonic()
        if not force and not self.tty and now - self._last < 30.0:
            return
        self._last = now
        elapsed = now - self.t0
        left = self.total - self.done
        eta = self._hms(elapsed / self.new * left) if self.new else "?"
        width = 24
        filled = int(width * self.done / self.total) if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        line = (f"bench [{bar}] {self.done}/{self.total} trials | solved {self.solved}/{self.done} | "
                f"elapsed {self._hms(elapsed)} | left ~{eta}")
        self.stream.write(("\r" + line + " " * 4) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def run_campaign(folder: str, specs: list[TrialSpec], executor: Any, *, settings: dict[str, Any],
                 meta: dict[str, Any], progress: TextIO | None = sys.stderr) -> CampaignSummary:
    """Run every trial in ``specs`` that ``folder`` has not finished, appending each
    record as it arrives. A trial that raised is recorded as failed and reported; the
    others go on. Raises :class:`InputError` (after stopping the executor) for a trial
    whose input is bad (see the module docstring)."""
    store = CampaignFolder(folder)
    finished = store.open(settings, meta)
    keys = {s.key for s in specs}
    done_here = {k: r for k, r in finished.items() if k in keys}
    todo = pending(specs, finished)
    bar = _ProgressBar(progress, len(specs), len(done_here), sum(bool(r.get("solved")) for r in done_here.values()),
                       getattr(executor, "workers", 1))
    summary = CampaignSummary(total=len(specs), skipped=len(done_here), finished=0, solved=0,
                              failed=[(k, error_text(r)) for k, r in done_here.items() if r.get("error") is not None])

    def on_record(spec: TrialSpec, record: dict[str, Any]) -> None:
        if record.get("error") is not None and record.get("bad_input"):
            raise InputError("", "", record["error"])
        store.append(record)
        summary.finished += 1
        bar.update(bool(record["solved"]))
        if record.get("error") is not None:
            summary.failed.append((spec.key, error_text(record)))
            if progress is not None:
                progress.write(f"\ntrial {spec.key} failed: {error_text(record)}\n")

    def on_error(spec: TrialSpec, exc: BaseException) -> None:
        summary.errors.append((spec.key, f"{type(exc).__name__}: {exc}"))
        if progress is not None:
            progress.write(f"\ntrial {spec.key} failed: {type(exc).__name__}: {exc}\n")

    bar.update(force=True)
    try:
        if todo:
            executor.run(todo, on_record, on_error)
    finally:
        bar.update(force=True)
        bar.close()
    summary.solved = bar.solved
    return summary


def error_text(record: dict[str, Any]) -> str:
    """``Type: message`` of a failed trial's record."""
    return f"{record.get('error_type') or 'Error'}: {record.get('error')}"
