"""Which backend steps the engine, and how the fast one uses every core.

Two backends compute the same bits:

* ``"numpy"``, the reference: each model's ``step_reference``, vectorised over all
  agents on the calling thread;
* ``"numba"``, the fast one (the optional ``fast`` extra): each model's compiled
  ``step_fast``, compiled without the GIL and run in parts on the package's
  standard thread pool (:mod:`swarm_envs.core.parallel`, a
  ``concurrent.futures.ThreadPoolExecutor``).

The fast backend is used where numba is installed, unless the environment variable
``SWARM_ENVS_BACKEND=numpy`` is set or :func:`use_backend` says otherwise. Nothing
the envs compute depends on the choice (tests check it bit for bit); only speed
does.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from swarm_envs.core.engine.model import Lookup, StepJob
from swarm_envs.core.parallel import run_chunks

__all__ = [
    "BACKENDS",
    "fast_available",
    "fast_enabled",
    "no_lookup",
    "plan_parts",
    "run_parts",
    "use_backend",
]

#: The backends.
BACKENDS = ("numpy", "numba")

_FAST = importlib.util.find_spec("numba") is not None
_CHOICE = {
    "backend": os.environ.get("SWARM_ENVS_BACKEND", "numba" if _FAST else "numpy")
}


def fast_available() -> bool:
    """Whether numba is installed (the fast backend can run)."""
    return _FAST


_PROBE: dict[str, bool] = {}


def _fast_works() -> bool:
    """Whether the fast backend imports (once per process; else a warning, numpy).

    numba may be installed but unusable (an incompatible numpy), and the streams'
    twins check themselves against the numpy module at import (a stale on-disk
    cache raises ImportError there): either way the reference steps instead, with
    the same results.
    """
    if "ok" not in _PROBE:
        try:
            import swarm_envs.core.engine.kernels
            import swarm_envs.core.engine.streams_numba  # noqa: F401
        except ImportError as exc:
            import warnings

            warnings.warn(
                f"the engine's fast backend (numba) does not import ({exc}); the "
                "numpy reference steps instead (the same results, slower)",
                RuntimeWarning,
                stacklevel=3,
            )
            _PROBE["ok"] = False
        else:
            _PROBE["ok"] = True
    return _PROBE["ok"]


def fast_enabled() -> bool:
    """Whether the fast backend runs the steps now."""
    return _FAST and _CHOICE["backend"] == "numba" and _fast_works()


@contextlib.contextmanager
def use_backend(name: str) -> Iterator[None]:
    """Run the engine on backend ``name`` (``"numpy"`` or ``"numba"``) in a block.

    Raises:
        ValueError: On an unknown name, or ``"numba"`` without numba installed.
    """
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if name == "numba" and not _FAST:
        raise ValueError("backend 'numba' needs numba (pip install swarm-envs[fast])")
    old = _CHOICE["backend"]
    _CHOICE["backend"] = name
    try:
        yield
    finally:
        _CHOICE["backend"] = old


_NO_LOOKUP: dict[int, Lookup] = {}


def no_lookup(dim: int) -> Lookup:
    """A placeholder :class:`Lookup` of the right types, for steps without one."""
    got = _NO_LOOKUP.get(dim)
    if got is None:
        z = np.zeros(dim)
        s = np.ones(dim, dtype=np.int64)
        got = _NO_LOOKUP[dim] = Lookup(
            z, z, s, np.zeros(1, dtype=np.float32), False, z, z, s, 1
        )
    return got


#: Fewest agents worth splitting over threads (waking a pool thread costs ~20 µs).
MIN_PARALLEL = 8192


def plan_parts(total: int, threads: int, chunk_size: int) -> tuple[int, int]:
    """How a step's ``total`` agents are cut into parts: ``(n_parts, part_size)``.

    One part on one thread (a single compiled call); else a multiple of the
    threads of equal parts of at most ``chunk_size`` agents, which the threads
    take as they come. Results never depend on the cut (every random number is
    a function of its agent's counters; the counts are integers).
    """
    if threads <= 1 or total < MIN_PARALLEL:
        return 1, max(1, total)
    per = -(-total // (threads * chunk_size))
    n_parts = threads * per
    size = -(-total // n_parts)
    return -(-total // size), size


def run_parts(
    kernel: Callable[[Any, int, int, int], bool], args: Any, job: StepJob
) -> bool:
    """Run a fast twin's ``kernel(args, i0, i1, part)`` over the step's parts.

    The parts (:func:`plan_parts`) go to ``job.threads`` threads through the
    package's standard pool (:func:`swarm_envs.core.parallel.run_chunks`); the
    kernel runs without the GIL. Returns False if any part found a bad action.
    """
    total = job.x.shape[0]
    size = job.part_size
    if job.parts == 1:
        return bool(kernel(args, 0, total, 0))
    results = run_chunks(
        lambda j: kernel(args, j * size, min((j + 1) * size, total), j),
        job.parts,
        job.threads,
    )
    return all(results)
