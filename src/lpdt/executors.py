"""Run independent jobs in this process, in a local process pool, or on a Ray cluster.

One module serves collection (``collect.executor``) and sweeps (``sweep.executor``). A job is a
plain function of picklable arguments, called as ``fn(*args, progress=callback)``:

- ``serial``: one after another in this process; ``callback`` is the caller's ``on_progress``;
- ``process``: a spawned :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes (each runs ``initializer`` first); progress travels back through a queue each worker gets as
  it starts (no manager process);
- ``ray``: one ``ray.remote`` task per job (``num_cpus`` each) on the cluster at ``ray_address``
  (``None`` starts or joins a local one, as ``ray.init()`` does); ``initializer`` runs inside
  each task, progress is reported per finished job only (``callback`` is None).

Results come back in job order; ``on_result(index, result)`` is called as each job finishes.
A failing job cancels the jobs not yet started and re-raises its error.

Pool workers never outlive their parent: an interrupt in the parent (Ctrl-C, SystemExit)
terminates the running workers instead of waiting for their jobs to end, and each worker
exits by itself within a second when its parent is gone (killed with SIGTERM/SIGKILL, which
leaves no chance to clean up). Without this, a killed ``lpdt collect`` left its SAC worker
training on for hours, taking the cores of whatever ran next.
"""

from __future__ import annotations

import os
import queue as queue_mod
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from lpdt.errors import ConfigError, MissingDependency

EXECUTORS = ("serial", "process", "ray")
Progress = Callable[[str, int], None]


_WORKER_QUEUE: Any = None
"""In a pool worker: the progress queue its parent handed it at start (:func:`_pool_worker_init`)."""


class QueueProgress:
    """Picklable progress callback for pool workers: puts ``(kind, n)`` on a queue (``q``, or the worker's own
    :data:`_WORKER_QUEUE`, which travels to the worker when it starts and so needs no manager process)."""

    def __init__(self, q: Any = None) -> None:
        self.q = q

    def __call__(self, kind: str, n: int) -> None:
        (self.q if self.q is not None else _WORKER_QUEUE).put((kind, int(n)))


def _drain(q: Any, on_progress: Progress | None) -> None:
    while True:
        try:
            kind, n = q.get_nowait()
        except queue_mod.Empty:
            return
        if on_progress is not None:
            on_progress(kind, n)


def _exit_with_parent(parent_pid: int, interval: float) -> None:
    """Watchdog body: end this process as soon as ``parent_pid`` is no longer its parent."""
    while os.getppid() == parent_pid:
        time.sleep(interval)
    os._exit(1)  # the parent died: nobody wants this job's result; no cleanup that could block


def _pool_worker_init(parent_pid: int, initializer: Callable[[], None] | None, interval: float = 1.0,
                      progress_queue: Any = None) -> None:
    """First thing in every pool worker: the parent watchdog (a daemon thread), the progress queue, then
    ``initializer``."""
    global _WORKER_QUEUE
    _WORKER_QUEUE = progress_queue
    threading.Thread(target=_exit_with_parent, args=(parent_pid, interval), daemon=True,
                     name="lpdt-parent-watchdog").start()
    if initializer is not None:
        initializer()


def _terminate_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel queued jobs and terminate the workers still running one."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # CPython's pid -> Process map
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join(timeout=5)


def _with_initializer(fn: Callable[..., Any], initializer: Callable[[], None] | None, args: tuple) -> Any:
    """Body of a Ray task: the worker set-up, then the job."""
    if initializer is not None:
        initializer()
    return fn(*args, progress=None)


def init_ray(address: str | None = None) -> Any:
    """Import Ray and connect (``address``: a cluster, ``auto``, or None for a local one)."""
    try:
        import ray
    except ImportError as e:
        raise MissingDependency("executor=ray needs Ray: pip install 'lpdt[ray]'") from e
    if not ray.is_initialized():
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False, include_dashboard=False)
    return ray


def run_jobs(
    fn: Callable[..., Any], jobs: Sequence[tuple], executor: str = "process", workers: int = 1, *,
    on_progress: Progress | None = None, on_result: Callable[[int, Any], None] | None = None,
    initializer: Callable[[], None] | None = None, ray_address: str | None = None, ray_num_cpus: float = 1,
) -> list[Any]:
    """Run ``fn(*job, progress=...)`` for every job; returns the results in job order."""
    if executor not in EXECUTORS:
        raise ConfigError(f"executor {executor!r} is not one of {', '.join(EXECUTORS)}")
    results: list[Any] = [None] * len(jobs)

    def done(i: int, res: Any) -> None:
        results[i] = res
        if on_result is not None:
            on_result(i, res)

    if not jobs:
        return results
    if executor == "serial":
        for i, args in enumerate(jobs):
            done(i, fn(*args, progress=on_progress))
    elif executor == "process":
        _run_pool(fn, jobs, max(1, int(workers)), on_progress, done, initializer)
    else:
        ray = init_ray(ray_address)
        remote = ray.remote(num_cpus=ray_num_cpus)(_with_initializer)
        refs = {remote.remote(fn, initializer, tuple(args)): i for i, args in enumerate(jobs)}
        try:
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for ref in ready:
                    done(refs.pop(ref), ray.get(ref))
        except BaseException:
            for ref in refs:
                ray.cancel(ref)
            raise
    return results


def _run_pool(fn: Callable[..., Any], jobs: Sequence[tuple], workers: int, on_progress: Progress | None,
              done: Callable[[int, Any], None], initializer: Callable[[], None] | None) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    # a plain queue handed to each worker as it starts, not a Manager's: a manager is a server process of its
    # own, which nothing ends when this process is killed (it and its resource tracker outlived every kill)
    q = ctx.Queue()
    try:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                                   initializer=_pool_worker_init, initargs=(os.getpid(), initializer, 1.0, q))
        try:
            futures: dict[Future, int] = {pool.submit(fn, *args, progress=QueueProgress()): i
                                          for i, args in enumerate(jobs)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(q, on_progress)
                for f in finished:
                    done(futures[f], f.result())
        except Exception:
            # a job failed: the jobs not yet started are dropped, the running ones may finish
            # (collection jobs write their own datasets, which a resumed run then keeps)
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        except BaseException:
            # Ctrl-C / SystemExit: stop now; not `with pool:`, whose exit would wait for the running
            # jobs (hours of SAC) to end
            _terminate_pool(pool)
            raise
        pool.shutdown(wait=True)
        _drain(q, on_progress)
    finally:
        q.close()
        q.cancel_join_thread()  # nothing of ours is left to put on it; never block the exit on it
