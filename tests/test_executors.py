"""lpdt.executors: serial, process pool and a real local Ray cluster run the same jobs alike."""

from __future__ import annotations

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


def test_unknown_executor():
    with pytest.raises(ConfigError, match="not one of"):
        run_jobs(square, [(1,)], "threads")
