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
        with open(os.path.join(job.marker_dir, f"started_{job.n}"), "w") as f:
            f.write(str(os.getpid()))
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


def _alive(pid: int) -> bool:
    """A process that runs (a zombie waiting for a reaper counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_workers_of_a_killed_driver_exit_on_their_own(tmp_path):
    """A driver killed outright (SIGKILL: no Ctrl-C handling, no cleanup) must not leave its worker processes
    running: they notice they were orphaned and exit once their job is done."""
    import signal
    import subprocess
    import sys

    from tests.conftest import REPO_ROOT

    code = ("from tests.test_parallel import Square, square\n"
            "from oneshot_lerobot.parallel import RunnerConfig, run_jobs\n"
            f"run_jobs(square, [Square(n, sleep_s=0.5, marker_dir={str(tmp_path)!r}) for n in range(40)], "
            "RunnerConfig('process', 2), progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO_ROOT)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(tmp_path.glob("started_*"))) < 2:
        time.sleep(0.1)
    pids = {int(p.read_text() or 0) for p in tmp_path.glob("started_*")} - {0}
    assert len(pids) == 2, "the two workers never started"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    assert not any(_alive(p) for p in pids), "a worker outlived its killed driver"
