"""Independent trainings side by side: `fit_all`.

Stage 3 trains beta and several policies that share their data and nothing else. A small
MLP's training step does not keep two cores busy, so such trainings side by side, one
thread each, finish sooner than one after the other (`benchmarks/parallel_fits.py` measures
it, worker start-up included). With `n_jobs` > 1 the fits run in joblib's worker
processes, each with its share of the cores as torch threads; every fit seeds itself, so
the result does not depend on where it ran. `n_jobs=-1` starts every fit at once, sharing
the cores: three equal fits on two cores then end together, sooner than two at a time,
which leaves one core idle while the third runs (`benchmarks/parallel_fits.py --fits 3`).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from typing import TypeVar

from joblib import Parallel, delayed, parallel_config
from tqdm.auto import tqdm

T = TypeVar("T")


def fit_all(
    fits: Mapping[str, Callable[[], T]],
    n_jobs: int | None = None,
    desc: str = "training",
    progress: bool = False,
) -> dict[str, T]:
    """Call every (picklable, argument-free) fit, `n_jobs` at a time (None or 1: here, one
    after the other; -1: all at once, the cores shared among them); returns each one's
    result under its name. Give the longest first: joblib hands them out in order."""
    n_jobs = len(fits) if n_jobs == -1 else _check_n_jobs(n_jobs)
    bar = tqdm(total=len(fits), desc=desc, unit="fit", disable=not progress)
    out: dict[str, T] = {}
    if n_jobs == 1 or len(fits) < 2:
        for name, fit in fits.items():
            bar.set_postfix_str(name)
            out[name] = fit()
            bar.update()
    else:
        threads = max(1, (os.cpu_count() or 1) // n_jobs)
        calls = (delayed(_in_worker)(name, fit, threads) for name, fit in fits.items())
        with parallel_config(backend="loky", initializer=exit_with_parent):
            for name, result in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(calls):
                out[name] = result
                bar.set_postfix_str(name)
                bar.update()
    bar.close()
    return {name: out[name] for name in fits}


def _in_worker(name: str, fit: Callable[[], T], threads: int) -> tuple[str, T]:
    import torch

    torch.set_num_threads(threads)  # a worker process of its own: nothing outside it changes
    return name, fit()


_watched: set[int] = set()


def exit_with_parent(every: float = 1.0) -> None:
    """In a worker process: end it within `every` seconds of its parent's death.

    A parent killed by SIGKILL runs no clean-up, and its workers (blocked on a queue, or
    mid-training) would otherwise run on for minutes, holding cores and memory. A daemon
    thread polls the parent's pid; once per process, whatever calls it again."""
    if os.getpid() in _watched:
        return
    _watched.add(os.getpid())
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _check_n_jobs(n_jobs: int | None) -> int:
    if n_jobs is None:
        return 1
    if not isinstance(n_jobs, int) or n_jobs < 1:
        raise ValueError(f"n_jobs must be None, -1 (all at once) or a positive int, got {n_jobs!r}")
    return n_jobs
