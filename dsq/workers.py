"""Running independent jobs over workers, results in job order, on one of two backends.

``local`` (the default): a pool of spawned worker processes on this machine. Every pool made
here (:func:`process_pool`) has its workers die with the process that made it
(:func:`die_with_parent`): a stage killed with ``kill -9`` leaves no workers behind.

``ray``: Ray tasks on a Ray cluster (:mod:`dsq.workers_ray`, the optional extra
``pip install -e ".[cluster]"``). :func:`run_in_workers` is the one place that chooses;
the stages pass it a :class:`Backend` read from the params' ``cluster`` section.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

from dsq import params_schema
from dsq.params_schema import BACKENDS
from dsq.workers_ray import WorkerBackendError, import_ray, run_on_ray

__all__ = ["Backend", "WorkerBackendError", "die_with_parent", "process_pool", "run_in_workers"]

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


@dataclass(frozen=True)
class _ClusterSection:
    backend: str
    address: str


@dataclass(frozen=True)
class Backend:
    """Where :func:`run_in_workers` runs its jobs: ``local`` (spawned processes here) or
    ``ray`` (tasks on the Ray cluster at ``address``; ``""``: ``$RAY_ADDRESS``, else a local
    Ray instance). The choice never changes a result, only where and how fast it is computed."""

    name: str = "local"
    address: str = ""

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> "Backend":
        """The params' ``cluster`` section (``backend``, ``address``; validated by the stages)."""
        section = params_schema.build_settings(_ClusterSection, params, "cluster")
        return cls(section.backend, section.address)

    def check(self) -> "Backend":
        """Raise :class:`WorkerBackendError` now, before any work, when this backend cannot
        run here (``ray`` without Ray installed); returns itself."""
        if self.name not in BACKENDS:
            raise WorkerBackendError(f"unknown workers backend {self.name!r}; choose one of {list(BACKENDS)}")
        if self.name == "ray":
            import_ray()
        return self


def _set_pdeathsig() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; False where that is unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        ok = libc.prctl(_PR_SET_PDEATHSIG, ctypes.c_ulong(signal.SIGKILL), ctypes.c_ulong(0),
                        ctypes.c_ulong(0), ctypes.c_ulong(0)) == 0
    except (OSError, AttributeError):
        return False
    return ok


def _watch_parent(parent_pid: int, interval: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(interval)
    os._exit(1)


def die_with_parent(parent_pid: int, poll_interval: float = 1.0) -> None:
    """Make this (worker) process end as soon as its parent ``parent_pid`` does.

    On Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; elsewhere (or should that fail) a daemon
    thread that polls ``os.getppid()`` every ``poll_interval`` seconds. Either way, when the
    parent is already gone (it died before this ran: the worker was re-parented) the process
    exits at once. Linux sends the signal when the *thread* that started the worker ends, so
    a pool must be created and used by one thread that outlives it (as every pool here is).
    """
    armed = _set_pdeathsig()
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent_pid, poll_interval), daemon=True,
                         name="die-with-parent").start()


def _init_worker(parent_pid: int, initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    die_with_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


def process_pool(max_workers: int, context: str = "spawn", initializer: Callable[..., None] | None = None,
                 initargs: tuple[Any, ...] = ()) -> ProcessPoolExecutor:
    """A :class:`ProcessPoolExecutor` of ``max_workers`` processes started by ``context``
    ("spawn" or "fork") whose workers die with this process; each first runs
    :func:`die_with_parent`, then ``initializer(*initargs)``."""
    if context not in ("spawn", "fork"):  # a forkserver's workers are not this process's children
        raise ValueError(f"process_pool: context must be 'spawn' or 'fork', got {context!r}")
    return ProcessPoolExecutor(max_workers, mp_context=multiprocessing.get_context(context),
                               initializer=_init_worker, initargs=(os.getpid(), initializer, tuple(initargs)))


def _progress(items: Sequence[Any], enabled: bool, desc: str) -> Iterable[Any]:
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="job")


def run_in_workers(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int,
                   initializer: Callable[..., None], initargs: tuple[Any, ...],
                   progress: bool = False, desc: str = "", backend: Backend = Backend()) -> list[Any]:
    """``[fn(job) for job in jobs]``, in job order, over ``workers`` workers of ``backend``.

    ``local``: ``workers`` spawned processes; each first runs ``initializer(*initargs, 1)``
    (one torch thread); with a single worker the jobs run in this process, after
    ``initializer(*initargs, cores)``. Spawn, not fork: open3d's ray caster and torch's thread
    pools do not survive a fork. The workers die with this process (:func:`process_pool`).

    ``ray``: at most ``workers`` Ray tasks at a time, one CPU and one torch thread each; each
    Ray worker process runs ``initializer(*initargs, 1)`` once; a job whose worker dies is run
    again (:func:`dsq.workers_ray.run_on_ray`). ``fn``, ``initializer`` and the jobs must
    pickle, as for the local pool.
    """
    if backend.check().name == "ray":
        return run_on_ray(fn, jobs, workers, initializer, initargs, backend.address, progress, desc)
    workers = min(workers, len(jobs))
    if workers <= 1:
        from dsq.hardware import cores

        initializer(*initargs, cores())
        return [fn(job) for job in _progress(jobs, progress, desc)]
    with process_pool(workers, "spawn", initializer, (*initargs, 1)) as pool:
        futures = [pool.submit(fn, job) for job in jobs]
        return [f.result() for f in _progress(futures, progress, desc)]
