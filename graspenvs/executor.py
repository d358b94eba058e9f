"""One small interface for every parallel job (evaluation episodes, data generation, behaviour-cloning
data): ``map_unordered(fn, jobs) -> Iterator[dict]``.

It lives in ``graspenvs`` (the lowest layer) so that every package — the data generators of
``grasp_models`` and ``policies`` as well as the evaluation in ``eval`` — runs its workers through the
same executor; :func:`map_workers` is the form the chunked data generators use.

Pattern for simulator work in worker processes:

* ``fn`` is a **top-level** (module-level, picklable) function ``fn(job: Job) -> dict`` that returns
  the finished episode record;
* per-process state (the simulator / environment, the loaded policy) lives in a **module-level
  cache**, built once per process: either by an ``initializer`` passed to
  :class:`LocalProcessExecutor`, or lazily on the first call, e.g.::

      _ENV = None

      def _get_env(cfg):
          global _ENV
          if _ENV is None:
              _ENV = make_env(**cfg)        # once per worker process
          return _ENV

      def run_episode(job: Job) -> dict:
          env = _get_env(job.payload["env_cfg"])
          ...
          return record

* only the main process writes results: it iterates ``map_unordered`` and appends every record to
  the :class:`eval.records.EpisodeLog` as it arrives, so an interrupted run keeps all yielded results.

Workers start with the ``forkserver`` start method (``spawn`` where forkserver is unavailable), never
``fork``: a forked copy of a process holding a GPU / Vulkan context or threads is unsafe.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import multiprocessing as mp
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, final, runtime_checkable

__all__ = ["CtrlCWatch", "Executor", "InProcessExecutor", "Job", "JobError", "LocalProcessExecutor", "RayExecutor", "default_start_method",
           "make_executor", "map_workers"]


@dataclass(frozen=True)
class Job:
    """One unit of work: ``key`` (the episode key) and a picklable ``payload``."""

    key: str
    payload: dict = field(default_factory=dict)


class JobError(RuntimeError):
    """A job raised; the message names the job key, ``__cause__`` is the original exception."""

    def __init__(self, key: str, cause: BaseException, note: str = ""):
        msg = f"job {key!r} failed: {type(cause).__name__}: {cause}"
        super().__init__(f"{msg} ({note})" if note else msg)
        self.key = key


@runtime_checkable
class Executor(Protocol):
    def map_unordered(self, fn: Callable[[Job], dict], jobs: Sequence[Job]) -> Iterator[dict]:
        """Run ``fn`` on every job, yielding the results as they finish (in any order).

        A job's exception is raised as :class:`JobError` naming the job key."""
        ...


@final
class CtrlCWatch:
    """While active, remembers whether Ctrl-C (SIGINT) arrived, and raises ``KeyboardInterrupt`` as usual.

    A Ctrl-C that lands inside a simulator or torch call can surface as another exception (wrapped in
    :class:`JobError`); ``seen`` tells the caller the run was interrupted all the same. Outside the
    main thread (where signal handlers cannot be set) it watches nothing.
    """

    def __init__(self) -> None:
        self.seen = False
        self._previous = None

    def _handler(self, signum, frame) -> None:
        self.seen = True
        signal.default_int_handler(signum, frame)

    def __enter__(self) -> CtrlCWatch:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


class InProcessExecutor:
    """Runs the jobs one after another in this process, in order (debugging, single env)."""

    def map_unordered(self, fn: Callable[[Job], dict], jobs: Sequence[Job]) -> Iterator[dict]:
        for job in jobs:
            try:
                result = fn(job)
            except Exception as exc:
                raise JobError(job.key, exc) from exc
            yield result


def default_start_method() -> str:
    """``"forkserver"`` where available (POSIX), else ``"spawn"``."""
    return "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"


class LocalProcessExecutor:
    """A ``concurrent.futures.ProcessPoolExecutor`` with ``workers`` processes.

    ``initializer(*initargs)`` runs once in every worker (build the simulator into a module-level
    cache there). Results are yielded as they finish. On a job error or ``KeyboardInterrupt`` (or
    when the consumer stops iterating) pending jobs are cancelled and the pool is shut down; results
    already yielded are the caller's to keep.
    """

    def __init__(
        self,
        workers: int,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
        start_method: str | None = None,
        max_tasks_per_child: int | None = None,
    ):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.initializer = initializer
        self.initargs = tuple(initargs)
        self.start_method = start_method or default_start_method()
        self.max_tasks_per_child = max_tasks_per_child
        self._kept: cf.ProcessPoolExecutor | None = None  # the pool kept between calls (kept_open)
        self._keep = False

    @contextlib.contextmanager
    def kept_open(self) -> Iterator[LocalProcessExecutor]:
        """Within the block, successive :meth:`map_unordered` calls share one pool of ``workers``
        processes, so the workers' per-process state (imports, the renderer's first-frame set-up, loaded
        checkpoints) is built once rather than once per call — e.g. the cells of a matrix. A call that
        fails or is interrupted still stops its workers; the next call starts a new pool."""
        self._keep = True
        try:
            yield self
        finally:
            self._keep = False
            if self._kept is not None:
                self._kept.shutdown(wait=True)
                self._kept = None

    def _pool(self, n_jobs: int) -> cf.ProcessPoolExecutor:
        if self._kept is not None:
            return self._kept
        kwargs: dict[str, Any] = {}
        if self.max_tasks_per_child is not None:
            kwargs["max_tasks_per_child"] = self.max_tasks_per_child
        pool = cf.ProcessPoolExecutor(
            max_workers=self.workers if self._keep else min(self.workers, n_jobs),
            mp_context=mp.get_context(self.start_method),
            initializer=self.initializer,
            initargs=self.initargs,
            **kwargs,
        )
        if self._keep:
            self._kept = pool
        return pool

    def map_unordered(self, fn: Callable[[Job], dict], jobs: Sequence[Job]) -> Iterator[dict]:
        jobs = list(jobs)
        if not jobs:
            return
        pool = self._pool(len(jobs))
        clean = False
        try:
            futures = {pool.submit(fn, job): job for job in jobs}
            for fut in cf.as_completed(futures):
                job = futures[fut]
                try:
                    result = fut.result()
                except cf.process.BrokenProcessPool as exc:
                    # a worker died (segfault, os._exit, OOM kill); the pool cannot tell which job
                    note = "a worker process died; the crashing job may be another one in flight"
                    raise JobError(job.key, exc, note=note) from exc
                except Exception as exc:
                    raise JobError(job.key, exc) from exc
                yield result
            clean = True
        finally:
            if clean:
                if pool is not self._kept:
                    pool.shutdown(wait=True)
            else:
                # error / interrupt / abandoned generator: cancel what has not started and stop the
                # workers now rather than let them finish episodes nobody will record (a kept pool
                # too: the next call starts a fresh one)
                if pool is self._kept:
                    self._kept = None
                procs = list((getattr(pool, "_processes", None) or {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                for p in procs:
                    if p.is_alive():
                        p.terminate()
                for p in procs:
                    p.join(timeout=5)


class RayExecutor:
    """The same interface on a Ray cluster (``pip install "graspenvs[ray]"``): one Ray task per job.

    ``address`` None starts a local Ray instance with ``workers`` CPUs (one simulator per task slot);
    ``"auto"`` or ``"ray://host:10001"`` joins a running cluster, whose nodes must have graspenvs
    installed (the same version: a job carries only its payload, no code). Ray worker processes live
    across tasks, so the module-level caches above (the env, the loaded policy) are built once per
    Ray worker, as in :class:`LocalProcessExecutor`. Every job is submitted at once and Ray schedules
    them (``num_cpus=1`` each); results are yielded as they finish. A job's exception is re-raised as
    :class:`JobError` naming the job; on an error, ``KeyboardInterrupt`` or an abandoned generator
    the jobs still pending are cancelled. ``initializer`` is not offered: build state lazily.
    """

    def __init__(self, workers: int | None = None, address: str | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.address = workers, address

    def _init(self):
        try:
            import ray
        except ModuleNotFoundError as exc:
            raise ModuleNotFoundError("the Ray executor needs the `ray` package: pip install \"graspenvs[ray]\" "
                                      "(or pip install ray)") from exc
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
            if self.address is None:
                kwargs["num_cpus"] = self.workers
            ray.init(address=self.address, **kwargs)
        return ray

    def map_unordered(self, fn: Callable[[Job], dict], jobs: Sequence[Job]) -> Iterator[dict]:
        jobs = list(jobs)
        if not jobs:
            return
        ray = self._init()
        task = ray.remote(num_cpus=1, max_retries=0)(_call_job)
        pending = {task.remote(fn, job): job for job in jobs}
        try:
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                job = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc
                    raise JobError(job.key, cause) from exc
                except ray.exceptions.RayError as exc:  # worker died, node lost, object lost
                    raise JobError(job.key, exc, note="a Ray worker or node failed") from exc
                yield result
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


def _call_job(fn: Callable[[Job], dict], job: Job) -> dict:
    return fn(job)


def make_executor(kind: str = "local", workers: int = 1, address: str | None = None) -> Executor:
    """``"local"``: :class:`LocalProcessExecutor` with ``workers`` processes (in-process for 1);
    ``"ray"``: :class:`RayExecutor` (``address`` None = a local Ray with ``workers`` CPUs)."""
    if kind == "ray":
        return RayExecutor(workers, address)
    if kind != "local":
        raise ValueError(f"executor must be 'local' or 'ray', got {kind!r}")
    if address is not None:
        raise ValueError("address is for the Ray executor (executor='ray')")
    return LocalProcessExecutor(workers) if workers > 1 else InProcessExecutor()


def map_workers(worker: Callable[[Any], list], jobs: list, processes: int | None = None) -> list:
    """``worker`` (a top-level function of one job tuple → list of rows) over ``jobs``, flattened: in this
    process for one job, else ``processes`` (default: one per job) worker processes through
    :class:`LocalProcessExecutor` (a failing job raises :class:`JobError` naming its worker, Ctrl-C
    cancels the rest; what the workers already wrote to disk stays)."""
    if len(jobs) == 1:
        return list(worker(jobs[0]))
    todo = [Job(f"job {i} (worker {j[0]})", {"args": j}) for i, j in enumerate(jobs)]
    parts = LocalProcessExecutor(processes or len(jobs)).map_unordered(functools.partial(_run_worker, worker), todo)
    return [row for part in parts for row in part["rows"]]


def _run_worker(worker: Callable[[Any], list], job: Job) -> dict:
    return {"rows": list(worker(job.payload["args"]))}
