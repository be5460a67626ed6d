"""The one runner: same results on every backend and worker count, failures that stop everything and name the job."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import pytest

from oneshot_lerobot.errors import UsageError
from oneshot_lerobot.parallel import JobFailed, RunnerConfig, run_jobs


@dataclass(frozen=True)
class Square:
    n: int
    crash: bool = False
    fail: bool = False
    sleep_s: float = 0.0
    marker_dir: str | None = None


def square(job: Square) -> int:
    if job.marker_dir:
        open(os.path.join(job.marker_dir, f"started_{job.n}"), "w").close()
    time.sleep(job.sleep_s)
    if job.crash:
        os._exit(3)  # a worker that dies without a word (a segfault would look the same)
    if job.fail:
        raise ValueError(f"no square for {job.n}")
    return job.n * job.n


def describe(job: Square) -> str:
    return f"job {job.n}"


RUNNERS = [RunnerConfig("process", 1), RunnerConfig("process", 2), RunnerConfig("ray", 2)]


@pytest.mark.parametrize("runner", RUNNERS, ids=lambda r: r.describe())
def test_results_in_job_order_whatever_the_backend(runner):
    jobs = [Square(n, sleep_s=0.05 * (5 - n)) for n in range(6)]  # later jobs finish first
    assert run_jobs(square, jobs, runner, describe=describe, progress=False) == [n * n for n in range(6)]


@pytest.mark.parametrize("runner", RUNNERS, ids=lambda r: r.describe())
def test_a_failing_job_stops_the_rest_and_is_named(runner, tmp_path):
    jobs = [Square(0, fail=True, marker_dir=str(tmp_path))] + [
        Square(n, sleep_s=0.5, marker_dir=str(tmp_path)) for n in range(1, 8)]
    with pytest.raises(JobFailed, match=r"job 0 failed: ValueError: no square for 0"):
        run_jobs(square, jobs, runner, describe=describe, progress=False)
    time.sleep(1.0)
    started = sorted(p.name for p in tmp_path.iterdir())
    assert len(started) <= runner.workers + 1, f"queued jobs ran on after the failure: {started}"


@pytest.mark.parametrize("runner", RUNNERS[1:], ids=lambda r: r.describe())
def test_a_dying_worker_is_named(runner):
    jobs = [Square(1), Square(2, crash=True), Square(3)]
    with pytest.raises(JobFailed, match=r"job 2 failed: its (worker process died|Ray worker failed)"):
        run_jobs(square, jobs, runner, describe=describe, progress=False)


def test_bad_runner_settings_are_one_line():
    with pytest.raises(UsageError, match="--backend 'dask'"):
        RunnerConfig("dask", 2)
    with pytest.raises(UsageError, match="--workers 0"):
        RunnerConfig("process", 0)
    with pytest.raises(UsageError, match="only with --backend ray"):
        RunnerConfig("process", 2, ray_address="auto")


def test_jobs_must_be_dataclasses():
    with pytest.raises(TypeError, match="dataclasses"):
        run_jobs(square, [(1, 2)], progress=False)
