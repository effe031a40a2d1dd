"""Where independent episodes run: processes on this machine, or a Ray cluster.

An episode's seed alone decides it, and a pool's `map` gives results back in the order
asked, so neither the back end nor the number of workers changes a dataset or a figure.
Both pools are `concurrent.futures.Executor`s with a `workers` count (the jobs are cut to
keep every worker busy); a worker keeps what it loads (a kitchen, a library) between jobs.

    with Backend("ray", address="auto").pool() as pool:   # or Backend() for local processes
        episodes = list(pool.map(record, jobs))

The Ray back end is an optional extra (`pip install "loki-gym[ray]"`); it runs the jobs on
`ray.util.multiprocessing.Pool`'s actors, on a cluster given by `address` or `RAY_ADDRESS`,
else on a Ray instance it starts on this machine.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import partial

from loki_gym.checks import check_counts
from loki_gym.worker import start_worker

BACKENDS = ("local", "ray")


class BackendError(RuntimeError):
    """A back end that cannot start; the message says what to do."""


class WorkerDied(BackendError):
    """A worker process was lost mid-run (killed, out of memory); its results with it."""


#: What a lost worker means for the command that used it.
LOST = "the results of the run were not written; run the command again"


class LocalPool(ProcessPoolExecutor):
    """`workers` fresh (spawned) processes on this machine."""

    def __init__(self, workers: int):
        super().__init__(workers, mp_context=multiprocessing.get_context("spawn"), initializer=start_worker)
        self.workers = workers

    def map(self, fn: Callable, *iterables, timeout=None, chunksize: int = 1):
        def checked():
            done = 0
            workers = dict(self._processes or {})  # the pool forgets them as it breaks
            try:  # a worker lost before the jobs are handed out breaks the pool at `map` already
                results = super(LocalPool, self).map(fn, *iterables, timeout=timeout, chunksize=chunksize)
                workers.update(self._processes or {})  # those started for these jobs
                for result in results:
                    yield result
                    done += 1
            except BrokenProcessPool:
                raise WorkerDied(
                    f"{_lost_worker(workers)} of the local back end died after {done} jobs had finished "
                    f"(killed, or out of memory); {LOST}"
                ) from None

        return checked()


def _lost_worker(processes: dict) -> str:
    """The worker of `processes` (pid -> process) that was lost, as "worker process PID
    (SIGNAL)": the one that did not end by the SIGTERM the pool sends the others."""
    deadline = time.monotonic() + 2
    for process in processes.values():  # the pool ends the others as it breaks
        process.join(timeout=max(0.0, deadline - time.monotonic()))
    while any(p.exitcode is None for p in processes.values()) and time.monotonic() < deadline:
        time.sleep(0.05)  # the pool's thread reaped it and has yet to record its exit code
    ended = {pid: p.exitcode for pid, p in processes.items() if p.exitcode}
    lost = [pid for pid, code in ended.items() if code != -signal.SIGTERM] or list(ended)
    if not lost:
        return "a worker process"
    code = ended[lost[0]]
    how = f"exit status {code}"
    if code < 0:
        how = signal.Signals(-code).name if -code in signal.valid_signals() else f"signal {-code}"
    return f"worker process {lost[0]} ({how})"


class RayPool(Executor):
    """`ray.util.multiprocessing.Pool` as an Executor: `map` is lazy and in order."""

    def __init__(self, workers: int | None, address: str | None):
        try:
            import ray
            from ray.util.multiprocessing import Pool
        except ImportError:
            raise BackendError(
                'the ray back end needs Ray, which is not installed: pip install "loki-gym[ray]" '
                "(or use the local back end, the default)"
            ) from None
        self._started_here = not ray.is_initialized()
        where = address or os.environ.get("RAY_ADDRESS") or "a Ray instance on this machine"
        _check_reachable(address or os.environ.get("RAY_ADDRESS"))
        own = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
        try:
            if self._started_here:
                # An address (or RAY_ADDRESS) joins that cluster; none starts an instance here.
                local = address is None and "RAY_ADDRESS" not in os.environ
                ray.init(
                    address=address,
                    num_cpus=workers if local else None,
                    include_dashboard=False,
                    logging_level="WARNING",
                    log_to_driver=False,
                )
            self.workers = workers or int(ray.cluster_resources().get("CPU", 1))
            self._pool = Pool(processes=self.workers, initializer=start_worker)
            if threading.current_thread() is threading.main_thread():
                for sig, handler in own.items():  # ray.init takes SIGTERM over: the command's stop is ours
                    signal.signal(sig, handler)
        except (ConnectionError, TimeoutError, ValueError, RuntimeError) as problem:
            if self._started_here and ray.is_initialized():
                ray.shutdown()
            raise BackendError(
                f"cannot start the ray back end on {where}: {problem}; start a cluster with "
                "`ray start --head` and give its address (--address HOST:6379), or give no address "
                "for a Ray instance on this machine"
            ) from None

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        future: Future = Future()
        self._pool.apply_async(
            fn, args, kwargs, callback=future.set_result, error_callback=future.set_exception
        )
        return future

    def map(self, fn: Callable, *iterables, timeout=None, chunksize: int = 1):
        from ray.exceptions import RayError

        results = self._pool.imap(partial(_star, fn), zip(*iterables, strict=True), chunksize=chunksize)

        def checked():
            try:
                for result in results:
                    if isinstance(result, RayError):  # Ray's pool hands a lost actor back as a result
                        raise result
                    yield result
            except RayError as problem:
                raise WorkerDied(f"a Ray worker died ({type(problem).__name__}); {LOST}") from None

        return checked()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if wait:
            self._pool.close()
            self._pool.join()
        else:
            self._pool.terminate()
        if self._started_here:
            import ray

            ray.shutdown()


def _check_reachable(address: str | None) -> None:
    """Fail at once on a cluster address nothing listens at (Ray itself retries for minutes)."""
    if address in (None, "auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host or "localhost", int(port)), timeout=5).close()
    except ValueError:
        raise BackendError(
            f"the Ray address {address!r} is not HOST:PORT (e.g. 10.0.0.1:6379) or auto"
        ) from None
    except OSError as problem:
        raise BackendError(
            f"no Ray cluster answers at {address}: {problem.strerror or problem}; start one there with "
            "`ray start --head`, or give no address for a Ray instance on this machine"
        ) from None


def _star(fn: Callable, args: tuple):
    return fn(*args)


@dataclass(frozen=True)
class Backend:
    """Where a pool's workers run: "local" processes (the default) or "ray"."""

    name: str = "local"
    workers: int | None = None
    """Worker processes (default: one per core here; on Ray, every CPU of the cluster)."""
    address: str | None = None
    """An existing Ray cluster (default `RAY_ADDRESS`, else a Ray instance on this machine)."""

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.name!r}")
        if self.workers is not None:
            check_counts("worker processes", workers=(self.workers, 1))
        if self.address is not None and self.name != "ray":
            raise ValueError(f"an address is for the ray back end, not the {self.name} one")

    @contextlib.contextmanager
    def pool(self) -> Iterator[LocalPool | RayPool]:
        """A pool of this back end's workers, shut down on exit."""
        if self.name == "local":
            with LocalPool(self.workers or os.cpu_count() or 1) as pool:
                yield pool
            return
        pool = RayPool(self.workers, self.address)
        try:
            yield pool
        except BaseException:  # stopped or failed: the workers' jobs are not waited for
            pool.shutdown(wait=False)
            raise
        pool.shutdown()


def pool_workers(pool: Executor) -> int:
    """How many jobs `pool` runs at once (any Executor: one per core if it does not say)."""
    return getattr(pool, "workers", None) or os.cpu_count() or 1
