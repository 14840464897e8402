"""lpdt.executors: serial, process pool and a real local Ray cluster run the same jobs alike."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from lpdt.errors import ConfigError
from lpdt.executors import run_jobs


def square(x: int, offset: int = 0, progress=None) -> int:
    """A job: reports progress when it can, returns x² + offset."""
    if progress is not None:
        progress("done", 1)
    if x < 0:
        raise ValueError(f"negative {x}")
    return x * x + offset


@pytest.mark.parametrize("executor", ["serial", "process", "ray"])
def test_results_in_job_order_and_progress(executor):
    if executor == "ray":
        pytest.importorskip("ray")
    seen, finished = [], []
    jobs = [(3,), (1, 10), (2,)]
    out = run_jobs(square, jobs, executor, workers=2, on_progress=lambda k, n: seen.append((k, n)),
                   on_result=lambda i, r: finished.append(i))
    assert out == [9, 11, 4]
    assert sorted(finished) == [0, 1, 2]
    if executor != "ray":  # Ray tasks report only when they finish
        assert seen == [("done", 1)] * 3


@pytest.mark.parametrize("executor", ["serial", "process", "ray"])
def test_a_failing_job_raises(executor):
    if executor == "ray":
        pytest.importorskip("ray")
    with pytest.raises(Exception, match="negative -1"):
        run_jobs(square, [(2,), (-1,)], executor, workers=2)


def pid_after_rendezvous(folder: str, n: int, progress=None) -> int:
    """A job: marks itself started in ``folder``, waits (up to 120 s) until ``n`` jobs have, returns its pid.

    Jobs run one after another in a single process would each wait out the 120 s alone and
    return the same pid; ``n`` concurrent workers each return their own. The wait is long because
    each worker is a fresh interpreter (a spawned pool process, a Ray worker) that imports this
    module before it takes a job: on a loaded 2-core machine the second can start many seconds
    after the first, and a first worker that gave up by then would take the second job too (a
    false failure). A passing run waits only until both have started.
    """
    import pathlib

    mine = pathlib.Path(folder) / f"{os.getpid()}-{time.monotonic_ns()}"
    mine.touch()
    deadline = time.time() + 120
    while len(list(pathlib.Path(folder).iterdir())) < n and time.time() < deadline:
        time.sleep(0.05)
    return os.getpid()


@pytest.mark.parametrize("executor", ["process", "ray"])
def test_jobs_run_in_that_many_worker_processes(executor, tmp_path):
    """process / ray: the jobs run outside this process, two at once on two workers (two distinct pids)."""
    if executor == "ray":
        pytest.importorskip("ray")
    pids = run_jobs(pid_after_rendezvous, [(str(tmp_path), 2)] * 2, executor, workers=2)
    assert os.getpid() not in pids, f"{executor}: a job ran in the parent process {os.getpid()}"
    assert len(set(pids)) == 2, f"{executor}: two jobs on two workers ran in one process: pids {pids}"


def test_serial_runs_in_this_process(tmp_path):
    """serial: the jobs run here, one after another (the counterpart of the pool's check above)."""
    assert run_jobs(pid_after_rendezvous, [(str(tmp_path), 1)] * 2, "serial") == [os.getpid()] * 2


def test_unknown_executor():
    with pytest.raises(ConfigError, match="not one of"):
        run_jobs(square, [(1,)], "threads")


# ---------------------------------------------------------------- pool workers never outlive their parent

_PARENT = """
import signal, sys
# a shell's background job starts with SIGINT ignored, so Python would not turn it into
# KeyboardInterrupt; a terminal's Ctrl-C always does
signal.signal(signal.SIGINT, signal.default_int_handler)
from lpdt.executors import run_jobs
from slow_job import write_pid_and_sleep
run_jobs(write_pid_and_sleep, [(sys.argv[1],)], "process", workers=1)
"""

_JOB = """
import os, time

def write_pid_and_sleep(path, progress=None):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(str(os.getpid()))
    os.replace(tmp, path)
    time.sleep(600)  # a long job (SAC) the parent is stopped in the middle of
"""


LINUX_ONLY = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc and POSIX signals")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its new parent) counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return True


def _start_parent(tmp_path):
    (tmp_path / "slow_job.py").write_text(_JOB)
    pidfile = tmp_path / "worker.pid"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, str(pidfile)], env=env)
    deadline = time.time() + 120
    while not pidfile.exists():
        assert parent.poll() is None, "the parent exited before its worker started"
        assert time.time() < deadline, "the pool worker did not start within 120 s"
        time.sleep(0.1)
    worker = int(pidfile.read_text())
    if worker == parent.pid:  # run in the parent itself, killing the parent would end the job trivially
        parent.kill()
        parent.wait()
        pytest.fail("the job ran in the parent process, not in a pool worker")
    return parent, worker


def _wait_gone(pid: int, seconds: float) -> bool:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.1)
    return False


@LINUX_ONLY
@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGTERM"])
def test_a_killed_parent_leaves_no_worker_running(tmp_path, signal_name):
    """A parent killed with no chance to clean up: its pool worker ends itself (the watchdog)."""
    parent, worker = _start_parent(tmp_path)
    try:
        assert _alive(worker)
        os.kill(parent.pid, getattr(signal, signal_name))
        parent.wait(timeout=30)
        assert _wait_gone(worker, 15), f"pool worker {worker} still runs after its parent got {signal_name}"
    finally:
        parent.kill()
        if _alive(worker):
            os.kill(worker, signal.SIGKILL)


@LINUX_ONLY
def test_ctrl_c_stops_the_running_job_at_once(tmp_path):
    """Ctrl-C in the parent: it exits promptly (it does not wait the job's 600 s) and the worker is gone."""
    parent, worker = _start_parent(tmp_path)
    try:
        os.kill(parent.pid, signal.SIGINT)  # the parent only, as when a supervisor interrupts it
        try:
            parent.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail("after Ctrl-C the parent still waits for its running job")
        assert parent.returncode != 0
        assert _wait_gone(worker, 15), f"pool worker {worker} still runs after Ctrl-C in its parent"
    finally:
        parent.kill()
        if _alive(worker):
            os.kill(worker, signal.SIGKILL)


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (its pool workers, a manager process, the resource tracker ...)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(") ", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


@LINUX_ONLY
@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGTERM"])
def test_nothing_of_a_killed_parent_outlives_it(tmp_path, signal_name):
    """Not the pool worker, nor any helper process of the pool (a multiprocessing Manager's server lived on for
    ever after a kill, and with it the resource tracker)."""
    parent, worker = _start_parent(tmp_path)
    procs = _descendants(parent.pid)
    try:
        assert worker in procs
        os.kill(parent.pid, getattr(signal, signal_name))
        parent.wait(timeout=30)
        left = [p for p in procs if not _wait_gone(p, 15)]
        assert not left, f"{left} of {sorted(procs)} still run after their parent got {signal_name}"
    finally:
        parent.kill()
        for p in procs:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
