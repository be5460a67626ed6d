"""The one runner of jobs: a picklable job (an episode plan, a bag to convert, a trial) in, its result out, on local
processes or on Ray.

Every stage that runs many independent pieces of work goes through `run_jobs`: `convert` (a bag per job), `eval`
(an episode per job), and self-evaluation and coaching (a trial per job). The contract:

- a job is a dataclass and its result is a function of the job alone, so the backend and the number of workers never
  change a number (the callers seed everything from the job);
- results come back in job order, whatever order they finished in;
- results travel back to the driver (pickled): a worker never writes into the driver's folders, so a Ray worker on
  another node works the same as a local process;
- a job that raises, a worker that dies, or a Ctrl-C stops everything at once: jobs not yet started never start,
  running ones are stopped, and `JobFailed` names the job (`describe(job)`: "episode 3 (seed 1003)", "bag a.bag");
- the progress bar counts jobs done, and whatever `postfix(results so far)` says (e.g. successes).

Backends:
- `process` (default): `workers` spawned processes of our own (not a pool's private handles), each given one job at
  a time, so nothing is queued where it could run on after a failure; `workers=1` runs in this process.
- `ray`: `ray.init()` with no address starts a local Ray instance of `workers` CPUs; with `ray_address` (e.g.
  `ray://head:10001` or `auto`) it joins a running cluster, whose nodes need this package installed. At most
  `workers` jobs are in flight (one CPU each); on a failure the rest are cancelled.
"""

from __future__ import annotations

import contextlib
import os
import queue
import shutil
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, is_dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from .errors import OneShotError, UsageError

BACKENDS = ("process", "ray")
DEFAULT_BACKEND = "process"
WORKER_STOP_S = 10.0  # s a stopped worker gets to exit before it is killed
POLL_S = 0.2  # s between checks that every worker is still alive while waiting for a result
RAY_WORKER_INIT_KEY = "_oneshot_worker_initialized"

J = TypeVar("J")
R = TypeVar("R")


class JobFailed(OneShotError, RuntimeError):
    """A job raised or its worker died: the message names the job and the cause, in one line."""

    def __init__(self, description: str, cause: str) -> None:
        super().__init__(f"{description} failed: {cause}")
        self.description = description
        self.cause = cause


@dataclass(frozen=True)
class RunnerConfig:
    """How to run jobs: which backend, how many at once, which Ray cluster (None: a local instance)."""

    backend: str = DEFAULT_BACKEND
    workers: int = 1
    ray_address: str | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise UsageError(f"--backend {self.backend!r}: choose one of {', '.join(BACKENDS)}")
        if self.workers < 1:
            raise UsageError(f"--workers {self.workers}: must be at least 1")
        if self.ray_address is not None and self.backend != "ray":
            raise UsageError(f"--ray-address {self.ray_address}: only with --backend ray")

    def describe(self) -> str:
        where = f" at {self.ray_address}" if self.ray_address else ""
        return f"{self.backend}{where}, {self.workers} worker(s)"


def default_workers() -> int:
    """At most 2 by default: the twin is memory-bandwidth bound beyond that on the CPUs this was measured on."""
    return max(1, min(2, os.cpu_count() or 1))


@dataclass
class _Outcome(Generic[R]):
    index: int
    ok: bool
    value: Any  # the result, or the one-line cause of the failure


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def one_line_reason(exc: BaseException) -> str:
    """Why a job failed, in one line: a user's problem (`OneShotError`) in its own words, anything else (a bug)
    with its type and the place it was raised."""
    if isinstance(exc, OneShotError):
        return " ".join(str(exc).split()) or type(exc).__name__
    where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    at = f" (at {os.path.basename(where.filename)}:{where.lineno})" if where else ""
    return _one_line(exc) + at


def _call(fn: Callable[[Any], Any], job: Any, index: int) -> _Outcome:
    try:
        return _Outcome(index, True, fn(job))
    except Exception as exc:  # noqa: BLE001 - sorted into the user's problems and bugs by one_line_reason
        return _Outcome(index, False, one_line_reason(exc))


# ---------------------------------------------------------------- the process backend
def _process_worker(fn, init, inbox, outbox) -> None:  # pragma: no cover - runs in the child
    import signal

    # Ctrl-C is the driver's to handle (it stops the workers); a stop (SIGTERM) unwinds the job so its `finally`
    # blocks remove what it was writing
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    if init is not None:
        init()
    parent = os.getppid()
    while True:
        try:
            item = inbox.get(timeout=POLL_S)
        except queue.Empty:
            if os.getppid() != parent:  # the driver died without stopping us (killed): nobody waits for results
                return
            continue
        if item is None:
            return
        index, job = item
        outbox.put(_call(fn, job, index))


class _ProcessBackend:
    def __init__(self, fn, init, workers: int) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.outbox = ctx.Queue()
        self.inboxes = [ctx.Queue() for _ in range(workers)]
        self.procs = [ctx.Process(target=_process_worker, args=(fn, init, inbox, self.outbox), daemon=True)
                      for inbox in self.inboxes]
        for p in self.procs:
            p.start()
        self.running: dict[int, int] = {}  # worker -> job index

    def run(self, jobs: Sequence[Any], done: Callable[[_Outcome], None], describe) -> None:
        pending = list(range(len(jobs)))
        idle = list(range(len(self.procs)))
        while pending or self.running:
            while pending and idle:
                w, i = idle.pop(0), pending.pop(0)
                self.running[w] = i
                self.inboxes[w].put((i, jobs[i]))
            try:
                outcome = self.outbox.get(timeout=POLL_S)
            except queue.Empty:
                for w, i in list(self.running.items()):
                    if not self.procs[w].is_alive():
                        code = self.procs[w].exitcode
                        raise JobFailed(describe(jobs[i]), f"its worker process died (exit code {code})")
                continue
            worker = next(w for w, i in self.running.items() if i == outcome.index)
            del self.running[worker]
            idle.append(worker)
            done(outcome)

    def close(self, *, graceful: bool) -> None:
        if graceful:
            for inbox in self.inboxes:
                inbox.put(None)
            for p in self.procs:
                p.join(timeout=WORKER_STOP_S)
        for p in self.procs:
            if p.is_alive():
                p.terminate()
        for p in self.procs:
            p.join(timeout=WORKER_STOP_S)
            if p.is_alive():
                p.kill()
                p.join(timeout=WORKER_STOP_S)
        for q in (*self.inboxes, self.outbox):
            q.close()
            q.cancel_join_thread()


# ---------------------------------------------------------------- the Ray backend
def _ray_task(fn, init, job, index):  # pragma: no cover - runs in a Ray worker
    import builtins

    if init is not None and not getattr(builtins, RAY_WORKER_INIT_KEY, False):
        init()
        setattr(builtins, RAY_WORKER_INIT_KEY, True)
    return _call(fn, job, index)


class _RayBackend:
    def __init__(self, fn, init, workers: int, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise UsageError("--backend ray needs Ray: install it (`pip install 'ray>=2.60,<2.61'`, the README's "
                             "set-up does)") from None
        self.ray = ray
        self.started_here = not ray.is_initialized()
        if self.started_here:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "configure_logging": False}
            if address is None:
                kwargs["num_cpus"] = workers
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise UsageError(f"--ray-address {address}: could not join the Ray cluster ({_one_line(exc)}); "
                                 "start it with `ray start --head` or check the address") from None
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        self.fn_ref = ray.put(fn)
        self.init_ref = ray.put(init)
        self.workers = workers
        self.in_flight: dict[Any, int] = {}

    def run(self, jobs: Sequence[Any], done: Callable[[_Outcome], None], describe) -> None:
        ray = self.ray
        pending = list(range(len(jobs)))
        while pending or self.in_flight:
            while pending and len(self.in_flight) < self.workers:
                i = pending.pop(0)
                self.in_flight[self.remote.remote(self.fn_ref, self.init_ref, jobs[i], i)] = i
            ready, _ = ray.wait(list(self.in_flight), num_returns=1)
            ref = ready[0]
            i = self.in_flight.pop(ref)
            try:
                outcome = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - a worker that died: Ray says so in its own error
                raise JobFailed(describe(jobs[i]), f"its Ray worker failed ({type(exc).__name__})") from None
            done(outcome)

    def close(self, *, graceful: bool) -> None:
        for ref in list(self.in_flight):
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone
                pass
        self.in_flight.clear()
        if self.started_here:
            self.ray.shutdown()


# ---------------------------------------------------------------- files that travel with a result
def pack_folder(folder: Path) -> bytes | None:
    """The files under `folder` as one uncompressed tar (videos and PNGs are compressed already), members in name
    order so the same files give the same bytes; None for an empty folder. A worker returns its outputs this way:
    the driver's folders need not be visible to it (a Ray worker on another node)."""
    import io
    import tarfile

    paths = sorted(Path(folder).rglob("*"))
    if not paths:
        return None
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:") as tar:
        for path in paths:
            tar.add(path, arcname=path.relative_to(folder).as_posix(), recursive=False)
    return buf.getvalue()


@contextlib.contextmanager
def unpacked(blob: bytes, parent: Path) -> Iterator[Path]:
    """`pack_folder`'s bytes extracted into a temporary folder under `parent` (the driver's staging folder, so
    what the caller renames out of it stays on one file system); whatever is left there is removed after."""
    import io
    import tarfile
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix=".unpack-", dir=parent))
    try:
        with tarfile.open(fileobj=io.BytesIO(blob), mode="r:") as tar:
            tar.extractall(tmp, filter="data")
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------- the one entry point
def run_jobs(fn: Callable[[J], R], jobs: Sequence[J], runner: RunnerConfig | None = None, *,
             describe: Callable[[J], str] = lambda job: repr(job), init: Callable[[], None] | None = None,
             progress: bool = True, desc: str = "jobs", unit: str = "job",
             postfix: Callable[[list[R]], str] | None = None,
             on_result: Callable[[int, R], None] | None = None) -> list[R]:
    """Run `fn(job)` for every job and return the results in job order.

    `fn` and `init` must be module-level functions (they are pickled by reference); `init` runs once per worker
    before its first job (thread counts, quiet logging). `describe(job)` names a job in errors. `on_result(index,
    result)` runs in this process as each result arrives (e.g. to move the files it carries out of memory). On the first failure
    everything stops and `JobFailed` is raised; a Ctrl-C stops everything and re-raises KeyboardInterrupt.
    """
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc=desc, unit=unit, disable=not progress, dynamic_ncols=True, file=sys.stderr)
    done_so_far: dict[int, Any] = {}

    def arrived(index: int, result: Any) -> None:
        if on_result is not None:
            on_result(index, result)
        done_so_far[index] = result
        if postfix is not None:
            bar.set_postfix_str(postfix([done_so_far[i] for i in sorted(done_so_far)]))
        bar.update(1)

    try:
        with JobSession(fn, runner, describe=describe, init=init, max_jobs=len(jobs)) as session:
            return session.run(jobs, on_result=arrived)
    finally:
        bar.close()


class JobSession:
    """Workers kept alive across several `run` calls: for learners whose next jobs depend on the last results
    (self-evaluation's batches of trials), so each batch does not pay for starting processes and compiling the twin
    again. Same contract as `run_jobs` (results in job order, the first failure stops everything). Use as a context
    manager; the workers stop at its end."""

    def __init__(self, fn: Callable[[J], R], runner: RunnerConfig | None = None, *,
                 describe: Callable[[J], str] = lambda job: repr(job), init: Callable[[], None] | None = None,
                 max_jobs: int | None = None) -> None:
        self.fn, self.init, self.describe = fn, init, describe
        self.runner = runner or RunnerConfig()
        self.workers = self.runner.workers if max_jobs is None else max(1, min(self.runner.workers, max_jobs))
        self._backend: _ProcessBackend | _RayBackend | None = None
        self._initialized = False

    def __enter__(self) -> JobSession:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._backend is not None:
            self._backend.close(graceful=exc_type is None)
            self._backend = None

    def run(self, jobs: Sequence[J], *, on_result: Callable[[int, R], None] | None = None) -> list[R]:
        """Every job's result in job order; `on_result(index, result)` as each arrives."""
        for job in jobs:
            if not is_dataclass(job):
                raise TypeError(f"run_jobs: jobs are dataclasses, got {type(job).__name__}")
        results: dict[int, Any] = {}

        def done(outcome: _Outcome) -> None:
            if not outcome.ok:
                raise JobFailed(self.describe(jobs[outcome.index]), outcome.value)
            if on_result is not None:
                on_result(outcome.index, outcome.value)
            results[outcome.index] = outcome.value

        if not jobs:
            return []
        if self.runner.backend == "process" and self.workers == 1:
            if self.init is not None and not self._initialized:
                self.init()
                self._initialized = True
            for i, job in enumerate(jobs):
                done(_call(self.fn, job, i))
        else:
            if self._backend is None:
                self._backend = (_ProcessBackend(self.fn, self.init, self.workers) if self.runner.backend == "process"
                                 else _RayBackend(self.fn, self.init, self.workers, self.runner.ray_address))
            self._backend.run(jobs, done, self.describe)
        return [results[i] for i in range(len(jobs))]
