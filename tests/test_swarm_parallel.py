"""The chunked step's thread pool (``core.parallel.run_chunks``) and the swarm's
float32 resolution check."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from swarm_envs.core import Box, Swarm, parallel


def test_every_chunk_runs_once_in_order_on_both_threads():
    names: list[str] = []

    def job(j):
        names.append(threading.current_thread().name)
        time.sleep(0.01)  # long enough for the helper to wake and take chunks
        return j * j

    assert parallel.run_chunks(job, 12, 2) == [j * j for j in range(12)]
    assert len(names) == 12
    assert any(n.startswith("swarm-step") for n in names)
    assert threading.current_thread().name in names


def test_one_thread_or_few_chunks_run_inline_without_a_pool(monkeypatch):
    def no_pool(threads):  # pragma: no cover - must not run
        raise AssertionError("a pool was asked for")

    monkeypatch.setattr(parallel, "_pool", no_pool)
    me = threading.current_thread().name
    assert parallel.run_chunks(
        lambda j: (j, threading.current_thread().name), 5, 1
    ) == [(j, me) for j in range(5)]
    assert parallel.run_chunks(lambda j: j, 3, 2, min_chunks=4) == [0, 1, 2]
    assert parallel.run_chunks(lambda j: j, 1, 8) == [0]


def test_a_job_error_is_reraised_and_the_pool_stays_usable():
    def job(j):
        if j == 3:
            raise KeyError("chunk 3")
        return j

    with pytest.raises(KeyError, match="chunk 3"):
        parallel.run_chunks(job, 8, 2)
    assert parallel.run_chunks(lambda j: -j, 5, 2) == [0, -1, -2, -3, -4]


def test_calls_from_two_threads_at_once():
    """Two callers share the pool: both results are complete and right."""
    results: dict[int, list[int]] = {}

    def caller(k):
        results[k] = parallel.run_chunks(lambda j: (time.sleep(0.002), j + k)[1], 10, 2)

    threads = [threading.Thread(target=caller, args=(k,)) for k in (100, 200)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == {k: [j + k for j in range(10)] for k in (100, 200)}


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_a_forked_child_starts_its_own_pool():
    parallel.run_chunks(lambda j: j, 4, 2)  # (the parent's pool exists)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child's result is its exit status
        ok = parallel.run_chunks(lambda j: j + 1, 6, 2) == list(range(1, 7))
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    assert os.WEXITSTATUS(status) == 0


def test_default_threads_is_the_machine():
    assert parallel.default_threads() >= 1
    s = Swarm(Box.unit(1), np.full((3, 1), 0.5))
    assert s.threads == parallel.default_threads()


# ------------------------------------------------------ float32 resolution
def test_a_float32_swarm_far_from_the_origin_is_refused():
    """float32 positions near 1e6 are 0.0625 apart: on a unit box there agents
    would freeze on that grid, so the swarm refuses, naming box and spacing."""
    box = Box([1e6, 1e6], [1e6 + 1, 1e6 + 1])
    x0 = np.full((10, 2), 1e6 + 0.5)
    with pytest.raises(ValueError, match=r"too far from the origin.*0\.0625 apart"):
        Swarm(box, x0, dtype=np.float32)
    with pytest.raises(ValueError, match=r"Box"):
        Swarm(box, x0, dtype=np.float32, streams="chunked")
    s = Swarm(box, x0)  # float64 resolves it
    s.step(np.random.default_rng(0), 1e-4, 1.0)
    assert np.all(s.positions != x0)


def test_float32_swarms_near_the_origin_are_accepted():
    for box in (Box.unit(2), Box([-1.0, 0.5], [2.0, 3.0]), Box([1e3], [1e3 + 1])):
        Swarm(box, box.sample_uniform(np.random.default_rng(0), (4,)), dtype=np.float32)
