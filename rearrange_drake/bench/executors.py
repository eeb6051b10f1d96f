"""Where trials run: a local process pool (default) or a Ray cluster.

Both take trial specs and call ``on_record(record)`` in the calling process as each
trial finishes, so only that process writes the results file. A trial that raises comes
back as its error record (:func:`~rearrange_drake.bench.trial.trial_outcome`), so it
never breaks the pool. Ctrl-C or SIGTERM (inside :func:`sigterm_raises`) stops the
workers; trials that were running are simply not recorded and run again on resume.

The local workers end with their parent however it dies (SIGKILL included): see
:func:`worker_init`. The helpers here (:func:`start_pool`, :func:`stop_pool`,
:func:`sigterm_raises`, :func:`call_picklable`) serve any process pool of this project.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterator

from .spec import TrialSpec
from .trial import trial_outcome

OnRecord = Callable[[TrialSpec, dict[str, Any]], None]
OnError = Callable[[TrialSpec, BaseException], None]

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 1.0  # how often a worker's watchdog checks that its parent is alive


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM inside :func:`sigterm_raises` (a
    BaseException, like KeyboardInterrupt, so that no ``except Exception`` swallows it)."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread (once; a
    second SIGTERM kills as usual), so that pools are shut down on the way out. Does
    nothing outside the main thread."""
    def handler(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        raise Terminated(signum)

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _exit_with_parent(signum: int) -> bool:
    """Linux: ask the kernel to send ``signum`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(PARENT_POLL_S)


def worker_init(parent_pid: int) -> None:
    """A pool worker's initializer: leave Ctrl-C to the parent and end when the parent
    (process ``parent_pid``) dies: SIGKILL from the kernel on Linux, and a watchdog thread
    that exits once the parent pid changes (the parent died before this ran, or no
    prctl)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(signal.SIGKILL)
    if os.getppid() != parent_pid:  # already orphaned
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="watch-parent", daemon=True).start()


def start_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes that end with this one (:func:`worker_init`).
    Use it from one thread that outlives it (e.g. the main thread): on Linux a worker
    gets its SIGKILL when the thread that started it ends."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=worker_init, initargs=(os.getpid(),))


def stop_pool(pool: ProcessPoolExecutor, timeout_s: float = 5.0) -> None:
    """Cancel the pending work and terminate the workers now (waiting up to ``timeout_s``
    for them to go)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()


def call_picklable(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, but an exception that would not survive the trip back to the parent
    (one that does not unpickle breaks the whole pool) is raised as a RuntimeError with
    its type and message. For pool workers that may raise."""
    try:
        return fn(*args)
    except Exception as exc:
        try:
            pickle.loads(pickle.dumps(exc))
        except Exception:
            raise RuntimeError(f"{type(exc).__name__}: {exc}") from None
        raise


def _run_dict(spec: dict[str, Any]) -> dict[str, Any]:
    return trial_outcome(TrialSpec.from_dict(spec))


class LocalExecutor:
    """``workers`` processes on this machine (default: all cores), one trial each at a time."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1

    def run(self, specs: list[TrialSpec], on_record: OnRecord, on_error: OnError) -> None:
        pool = start_pool(self.workers)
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
            stop_pool(pool)
            raise
        pool.shutdown(wait=True)


def _ray_trial(spec: dict[str, Any]) -> dict[str, Any]:
    return trial_outcome(TrialSpec.from_dict(spec))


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
