"""The ``ray`` backend of :func:`dsq.workers.run_in_workers`: independent jobs as Ray tasks.

Install with ``pip install -e ".[cluster]"``; without Ray, :func:`run_on_ray` raises
:class:`WorkerBackendError` (one line, naming that command). Ray is imported only
here, and only when the backend is used.

Design: one Ray *task* per job (not an actor pool).

- **Initialisation once per Ray worker process.** :func:`_call`, the task, runs
  ``initializer(*initargs, 1)`` only when its process has not yet run that initializer with
  those arguments (a module-level record, :data:`_INITIALISED`): Ray keeps its worker
  processes and gives them task after task, so the models load once per process, as in a
  local pool; a process Ray starts afresh (after a crash, on a new node) loads them once too.
- **A lost worker's job runs again, and counts once.** A task whose worker process or node
  dies is resubmitted by Ray itself (``max_retries`` = :data:`RETRIES`) on any live worker;
  an exception raised by the job is not retried (it is a result, and re-raised here). Each job
  has exactly one object reference; its result is taken once, by job index, when that
  reference resolves, so a retry can never add a second row.
- **Why not actors.** A pool of ``workers`` actors would pin its slots for the whole run and,
  when one dies, need an actor restart and a resubmission of its calls; tasks go to any free
  CPU of the cluster, and their retry is Ray's.

The results are in job order whatever order the tasks finish in; every job is seeded by its
own id (the callers' jobs carry their seeds), so they equal the local backend's.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Sequence

from dsq.errors import DsqError


class WorkerBackendError(DsqError):
    """A backend cannot run: an unknown name, ``ray`` without its extra installed or with its
    cluster unreachable, or a job that lost its worker more often than it is retried; the
    message is one line that says what to do."""


#: How often a job whose worker dies is run again before the run fails.
RETRIES = 3
#: The install command named by the error raised without Ray.
INSTALL = 'pip install -e ".[cluster]"'

#: The initializer (by name) and initargs this process last ran: :func:`_call`'s record.
_INITIALISED: tuple[str, str, tuple[Any, ...]] | None = None


def import_ray() -> Any:
    """The ``ray`` module; :class:`WorkerBackendError` naming :data:`INSTALL` when missing."""
    try:
        import ray
    except ImportError:
        raise WorkerBackendError(f"the ray backend needs Ray, which is not installed: run {INSTALL}") from None
    return ray


def connect(address: str = "") -> bool:
    """Connect this process to Ray, unless it already is (that connection is used as is).

    ``address``: a cluster's address, as ``ray.init(address=…)`` takes it (``auto``: the
    cluster ``ray start`` started on this machine); ``""``: ``$RAY_ADDRESS``, else a new local
    Ray instance of this machine's cores, even where a cluster runs here or an old one left
    its address behind (Ray's own default would connect to that). Returns whether this call
    connected (the caller then disconnects, :func:`run_on_ray`)."""
    ray = import_ray()
    if ray.is_initialized():
        return False
    target = address or os.environ.get("RAY_ADDRESS", "")
    try:
        if target:
            ray.init(address=target, logging_level="WARNING")
        else:
            ray.init(address="local", include_dashboard=False, logging_level="WARNING")
    except ConnectionError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise WorkerBackendError(f"ray: cannot connect to the cluster at {target!r}: {first}") from None
    return True


def _call(fn: Callable[[Any], Any], initializer: Callable[..., None], initargs: tuple[Any, ...], job: Any) -> Any:
    """The Ray task: this process's one-off ``initializer(*initargs, 1)``, then ``fn(job)``."""
    global _INITIALISED
    key = (getattr(initializer, "__module__", ""), getattr(initializer, "__qualname__", repr(initializer)), initargs)
    if _INITIALISED != key:  # by name: a function pickled by value is a new object each time
        initializer(*initargs, 1)
        _INITIALISED = key
    return fn(job)


def _progress(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="job")


def run_on_ray(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int,
               initializer: Callable[..., None], initargs: tuple[Any, ...], address: str = "",
               progress: bool = False, desc: str = "") -> list[Any]:
    """``[fn(job) for job in jobs]``, in job order, as Ray tasks, at most ``workers`` at a time
    (one CPU each). Connects first (:func:`connect`) and, if that connected, disconnects at
    the end (a local instance it started stops with it).

    A job raising an exception stops the run: the jobs still running are cancelled and the
    exception is re-raised (a :class:`dsq.errors.DsqError` as itself, with its one line;
    anything else as Ray's error, an instance of the job's exception class with the worker's
    traceback). A job whose worker died :data:`RETRIES` + 1 times
    raises :class:`WorkerBackendError`.
    """
    ray = import_ray()
    if not jobs:
        return []
    connected = connect(address)
    try:
        task = ray.remote(_call).options(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)
        shared = (ray.put(fn), ray.put(initializer), ray.put(tuple(initargs)))
        results: dict[int, Any] = {}
        index: dict[Any, int] = {}  # object reference → job index, while it is pending
        todo = iter(range(len(jobs)))
        bar = _progress(len(jobs), progress, desc)

        def submit() -> None:
            i = next(todo, None)
            if i is not None:
                index[task.remote(*shared, jobs[i])] = i

        for _ in range(max(1, min(workers, len(jobs)))):
            submit()
        try:
            while index:
                done, _ = ray.wait(list(index), num_returns=1)
                for ref in done:
                    i = index.pop(ref)
                    try:
                        value = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:  # the job raised
                        if isinstance(getattr(exc, "cause", None), DsqError):
                            raise exc.cause from None  # bad input: its one line, not Ray's traceback
                        raise
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                            ray.exceptions.LocalRayletDiedError) as exc:
                        raise WorkerBackendError(f"ray: job {i} ({desc or 'jobs'}) lost its worker {RETRIES + 1} "
                                                 f"times; last: {type(exc).__name__}") from None
                    if i in results:  # pragma: no cover - one reference per job: cannot happen
                        raise RuntimeError(f"ray: job {i} returned twice")
                    results[i] = value
                    if bar is not None:
                        bar.update(1)
                    submit()
        except BaseException:
            for ref in index:
                ray.cancel(ref, force=True)
            raise
        finally:
            if bar is not None:
                bar.close()
        return [results[i] for i in range(len(jobs))]
    finally:
        if connected:
            ray.shutdown()
