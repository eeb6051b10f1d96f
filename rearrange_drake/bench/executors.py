"""Where trials run: a local process pool (default) or a Ray cluster.

Both take trial specs and call ``on_record(record)`` in the calling process as each
trial finishes, so only that process writes the results file. Ctrl-C stops the workers;
trials that were running are simply not recorded and run again on resume.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable

from .spec import TrialSpec
from .trial import run_trial

OnRecord = Callable[[TrialSpec, dict[str, Any]], None]
OnError = Callable[[TrialSpec, BaseException], None]


def _worker_init() -> None:  # workers leave Ctrl-C to the parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_dict(spec: dict[str, Any]) -> dict[str, Any]:
    return run_trial(TrialSpec.from_dict(spec))


class LocalExecutor:
    """``workers`` processes on this machine (default: all cores), one trial each at a time."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1

    def run(self, specs: list[TrialSpec], on_record: OnRecord, on_error: OnError) -> None:
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_worker_init)
        try:
            futures = {pool.submit(_run_dict, s.to_dict()): s for s in specs}
            todo = set(futures)
            while todo:
                done, todo = wait(todo, return_when=FIRST_COMPLETED)
                for f in done:
                    exc = f.exception()
                    if exc is None:
                        on_record(futures[f], f.result())
                    else:
                        on_error(futures[f], exc)
        except BaseException:
            for p in list(getattr(pool, "_processes", {}).values()):
                p.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def _ray_trial(spec: dict[str, Any]) -> dict[str, Any]:
    return run_trial(TrialSpec.from_dict(spec))


class RayExecutor:
    """Trials as Ray tasks (one CPU each). ``address``: an existing cluster
    (``ray://host:10001``, ``host:6379`` or ``auto``); None starts a local Ray with
    ``num_cpus`` CPUs. Every node needs ``rearrange-drake`` installed (the same
    version), since the tasks import it."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        self.address = address
        self.num_cpus = num_cpus

    def run(self, specs: list[TrialSpec], on_record: OnRecord, on_error: OnError) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError("the Ray executor needs Ray: pip install 'rearrange-drake[cluster]'") from None
        started_here = not ray.is_initialized()
        if started_here:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                kwargs["num_cpus"] = self.num_cpus or os.cpu_count() or 1
            ray.init(address=self.address, **kwargs)
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_trial)
        refs = {remote.remote(s.to_dict()): s for s in specs}
        try:
            todo = list(refs)
            while todo:
                done, todo = ray.wait(todo, num_returns=1)
                for ref in done:
                    try:
                        rec = ray.get(ref)
                    except Exception as exc:  # a task's error, re-raised by Ray
                        on_error(refs[ref], exc)
                    else:
                        on_record(refs[ref], rec)
        except BaseException:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
        finally:
            if started_here:
                ray.shutdown()
