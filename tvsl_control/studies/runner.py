"""Run one function over many keyword sets: in this process, on the local cores, or on Dask.

    results = run_many(fn, [dict(T=0.002), dict(T=0.004), ...])            # both cores
    results = run_many(fn, kwargs_list, workers=1)                          # serial, here
    results = run_many(fn, kwargs_list, scheduler='tcp://10.0.0.5:8786')    # a Dask cluster

``fn`` must be a module-level function (it is pickled by reference) taking only keyword
arguments and returning something small and picklable (the studies return dicts of numbers and
short arrays, never a whole `SimResult`). Results come back in the order of `kwargs_list`,
whatever order the workers finish in, so a study's output does not depend on where it ran.
Nothing random happens in the workers: a study draws its samples up front from one seed
(`sample_seeds` gives per-task seeds when a task needs its own generator), so the serial, the
process-pool and the Dask run of a study give the same numbers bit for bit.
"""
from __future__ import annotations

import multiprocessing
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, Sequence

import numpy as np


def default_workers() -> int:
    """The cores this process may run on (both of this machine's, by default)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def sample_seeds(seed: int, n: int) -> list[int]:
    """n independent, reproducible 63-bit seeds derived from one study seed (SeedSequence)."""
    children = np.random.SeedSequence(int(seed)).spawn(int(n))
    return [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]


def _start_method() -> str:
    """'fork' when this process has no other thread (fast, and scripts need no main guard);
    'spawn' otherwise, since a fork copies locks other threads may hold (e.g. after a Dask
    client ran here), and where fork does not exist."""
    methods = multiprocessing.get_all_start_methods()
    if 'fork' in methods and threading.active_count() == 1:
        return 'fork'
    return 'spawn'


def _call(fn: Callable, kwargs: dict):
    return fn(**kwargs)


def run_many(fn: Callable, kwargs_list: Iterable[dict], workers: int | None = None,
             scheduler: str | None = None, progress: Callable[[int, int], None] | None = None
             ) -> list:
    """``[fn(**kw) for kw in kwargs_list]``, possibly in parallel; results in input order.

    Parameters
    ----------
    fn : callable
        Module-level function of keyword arguments.
    kwargs_list : iterable of dict
        One keyword set per task.
    workers : int, optional
        Local processes (a ``ProcessPoolExecutor``); None: every core this process may use;
        1: run serially in this process (no pool). Ignored when `scheduler` is given.
    scheduler : str, optional
        Address of a Dask distributed scheduler (e.g. ``tcp://127.0.0.1:8786``): the tasks
        are sent with ``Client(address).map`` and collected with ``gather``. The workers must be
        able to import ``tvsl_control``.
    progress : callable, optional
        Called as ``progress(done, total)`` after each finished task (local runs only).

    Raises
    ------
    Whatever `fn` raised for the first failing task (the other tasks are cancelled).
    """
    tasks: Sequence[dict] = list(kwargs_list)
    total = len(tasks)
    if total == 0:
        return []
    if scheduler:
        return _run_dask(fn, tasks, scheduler)
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f'workers = {workers!r} must be >= 1')
    if n == 1 or total == 1:
        out = []
        for i, kw in enumerate(tasks):
            out.append(fn(**kw))
            if progress:
                progress(i + 1, total)
        return out
    ctx = multiprocessing.get_context(_start_method())
    with ProcessPoolExecutor(max_workers=min(n, total), mp_context=ctx) as pool:
        futures = [pool.submit(_call, fn, kw) for kw in tasks]
        try:
            if progress:
                from concurrent.futures import as_completed
                for done, _ in enumerate(as_completed(futures), 1):
                    progress(done, total)
            return [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _run_dask(fn: Callable, tasks: Sequence[dict], address: str) -> list:
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - pinned in requirements.txt
        raise RuntimeError('--scheduler needs the distributed package '
                           '(pip install -r requirements.txt -c constraints.txt)') from exc
    with Client(address, set_as_default=False) as client:
        # pure=False: every task runs (no key dedup); gather keeps the order of `futures`
        futures = client.map(_call, [fn] * len(tasks), tasks, pure=False)
        try:
            return client.gather(futures)
        finally:
            client.cancel(futures)
