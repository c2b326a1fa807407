"""Chunk jobs on worker threads: one standard thread pool per thread count.

numpy releases the GIL in its random fills, ufuncs and ``take``, so jobs that work
on disjoint chunks of a few thousand agents or more run in parallel on threads.
:func:`run_chunks` hands a step's chunk jobs to a process-wide
``concurrent.futures.ThreadPoolExecutor``; the calling thread works on the chunks
too, and which thread runs which chunk never matters (chunks have their own
streams and touch disjoint agents), so results never depend on the thread count.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Generic, TypeVar

__all__ = ["PASS_MIN_CHUNKS", "STEP_MIN_CHUNKS", "default_threads", "run_chunks"]

_T = TypeVar("_T")

#: Fewest chunks for which :meth:`~swarm_envs.core.Swarm.step` hands its chunks to
#: worker threads. Waking a pool thread costs tens of µs, the step of one
#: 16 384-agent chunk ~0.4 ms: below 4 chunks the threads cost more than they
#: save. Results never depend on it: the cut into chunks does not.
STEP_MIN_CHUNKS = 4

#: The same for light per-chunk passes (the envs' action clip), whose chunks cost
#: ~0.1 ms each.
PASS_MIN_CHUNKS = 16

_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def default_threads() -> int:
    """CPU cores this process may run on (``os.sched_getaffinity``, else cpu_count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class _Run(Generic[_T]):
    """One :func:`run_chunks` call: chunk indices handed out from a shared counter."""

    def __init__(self, job: Callable[[int], _T], n: int) -> None:
        self.job, self.n = job, n
        self.results: list[Any] = [None] * n
        self.error: BaseException | None = None
        self.finished = threading.Event()
        self._lock = threading.Lock()
        self._next = 0
        self._left = n

    def work(self) -> None:
        """Take chunks until none is left (each exactly once, by whoever comes)."""
        while True:
            with self._lock:
                j = self._next
                self._next += 1
            if j >= self.n:
                return
            if self.error is None:  # (after an error the chunks left are skipped)
                try:
                    self.results[j] = self.job(j)
                except BaseException as exc:  # re-raised by the caller
                    with self._lock:
                        self.error = self.error or exc
            with self._lock:
                self._left -= 1
                if self._left == 0:
                    self.finished.set()


def _pool(threads: int) -> ThreadPoolExecutor:
    """The process-wide pool of ``threads − 1`` helpers (the caller is the last)."""
    with _POOLS_LOCK:
        pool = _POOLS.get(threads)
        if pool is None:
            pool = _POOLS[threads] = ThreadPoolExecutor(
                threads - 1, thread_name_prefix="swarm-step"
            )
        return pool


def _forget_pools() -> None:
    """After a fork the pools' threads are gone: start new ones when needed."""
    global _POOLS_LOCK
    _POOLS.clear()
    _POOLS_LOCK = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pools)


def run_chunks(
    job: Callable[[int], _T], n_chunks: int, threads: int, min_chunks: int = 1
) -> list[_T]:
    """``[job(j) for j in range(n_chunks)]``, on ``threads`` threads.

    The jobs must touch disjoint data (e.g. their own rows of an array). One
    thread, or fewer than ``min_chunks`` chunks (too little work to pay for
    waking the pool), runs inline, without a pool. Otherwise ``threads − 1``
    helpers of a shared pool and the calling thread take the chunks as they
    come; the call returns once every chunk is done, and re-raises the first
    error of a job (the chunks not yet started are then skipped).

    Args:
        job: Called as ``job(j)`` for each chunk j.
        n_chunks: Number of chunks.
        threads: Threads to run them on, ≥ 1.
        min_chunks: Fewest chunks worth the hand-off to the pool.

    Returns:
        The jobs' results, in chunk order.
    """
    if threads <= 1 or n_chunks < max(2, min_chunks):
        return [job(j) for j in range(n_chunks)]
    run = _Run(job, n_chunks)
    pool = _pool(threads)
    for _ in range(min(threads, n_chunks) - 1):
        pool.submit(run.work)
    run.work()
    run.finished.wait()
    if run.error is not None:
        raise run.error
    return run.results
