"""The chunked streams' step: per-chunk generators and the numpy step of one chunk.

``Swarm(streams="chunked")`` cuts its B·N agents into chunks of ``chunk_size``
consecutive agents. Each step draws three 64-bit words per chunk from the step's
generator and seeds chunk j's SFC64 generator with them (:func:`seed_chunks`);
:class:`ChunkStep` then moves chunk j with its own generator, so the chunks can
run on any threads (:func:`~swarm_envs.core.parallel.run_chunks`) in any order
with the same result.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.reflect import Walls, move_starts, reflect_moves

__all__ = ["ChunkStep", "axis_major", "seed_chunks"]

_SCRATCH = threading.local()


def axis_major(x: NDArray) -> NDArray:
    """A (B, N, d) copy of ``x`` stored axis by axis: each axis one contiguous block.

    The chunked step works on contiguous per-axis runs of agents.
    """
    return np.ascontiguousarray(x.transpose(2, 0, 1)).transpose(1, 2, 0)


def seed_chunks(
    rng: np.random.Generator, gens: list[np.random.Generator], n: int
) -> list[np.random.Generator]:
    """The n chunk generators of a step, seeded from ``rng`` (``rng`` for one chunk).

    ``gens`` keeps the SFC64 generators from step to step (it grows to n). Each is
    seeded the way numpy seeds SFC64 (three 64-bit words, counter 1, 12 discarded
    outputs), with the words drawn from ``rng``: about 2 µs per chunk, where
    building a generator from a SeedSequence costs 30–90 µs.
    """
    if n == 1:
        return [rng]
    while len(gens) < n:
        gens.append(np.random.Generator(np.random.SFC64(0)))
    words = rng.bit_generator.random_raw(3 * n).reshape(n, 3)
    for w, g in zip(words, gens):
        bg = g.bit_generator
        bg.state = {
            "bit_generator": "SFC64",
            "state": {"state": np.array([w[0], w[1], w[2], 1], dtype=np.uint64)},
            "has_uint32": 0,
            "uinteger": 0,
        }
        bg.random_raw(12)
    return gens[:n]


def _scratch(dtype: np.dtype, dim: int, size: int) -> tuple[NDArray, ...]:
    """Per-thread work buffers (reused chunk after chunk, so they stay in cache)."""
    key = (dtype, dim, size)
    bufs = getattr(_SCRATCH, "bufs", None)
    if bufs is None:
        bufs = _SCRATCH.bufs = {}
    if key not in bufs:
        bufs[key] = (
            np.empty(dim * size, dtype=dtype),  # noise, axis-major
            np.empty(size, dtype=dtype),  # step scale
            np.empty(size, dtype=dtype),  # drift / switch times
            np.empty(size, dtype=bool),  # flips
            np.empty(size, dtype=dtype),  # rates
            np.empty(size, dtype=dtype),  # active share of the step
        )
    return bufs[key]


def _log_uniforms(gen: np.random.Generator, e: NDArray) -> None:
    """``e`` ← log(1 − U) of the switching uniforms U."""
    gen.random(dtype=e.dtype, out=e)
    np.subtract(e.dtype.type(1), e, out=e)
    np.log(e, out=e)


class ChunkStep:
    """The step of one chunk of agents: draws, move, reflection, switching.

    A callable object rather than a closure so that worker threads share nothing
    mutable but their own agents of the state.

    Args:
        walls: The domain's :class:`~swarm_envs.core.reflect.Walls`.
        x: All positions, axis-major (d, B·N).
        act: All active flags (B·N,).
        diffusion: D, a scalar or (B·N,) array in the state's dtype.
        drift: a as (B·N, d) in the state's dtype, or None.
        switching: H, a scalar or (B·N,) array in the state's dtype, or None.
        k: Passive → active rate.
        dt: The control period.
        substeps: Substeps per period.
        size: Agents per chunk.
        gens: Chunk j's generator at index j.
    """

    def __init__(
        self,
        walls: Walls,
        x: NDArray,
        act: NDArray,
        diffusion: NDArray,
        drift: NDArray | None,
        switching: NDArray | None,
        k: float,
        dt: float,
        substeps: int,
        size: int,
        gens: list[np.random.Generator],
    ) -> None:
        self.walls, self.x, self.act = walls, x, act
        self.diffusion, self.drift, self.switching = diffusion, drift, switching
        self.k, self.size, self.gens = k, size, gens
        self.h = dt / substeps
        self.substeps = substeps

    def __call__(self, j: int) -> None:
        """Draws, move, reflection and switching of chunk j (all substeps)."""
        i0 = j * self.size
        i1 = min(i0 + self.size, self.x.shape[1])
        m = i1 - i0
        x = self.x[:, i0:i1]  # (d, m), each axis contiguous
        act = self.act[i0:i1]
        d = x.shape[0]
        dtype = x.dtype
        zbuf, sbuf, ebuf, fbuf, rbuf, wbuf = _scratch(dtype, d, self.size)
        z = zbuf[: d * m].reshape(d, m)
        s, e, flip, rate, wbuf = sbuf[:m], ebuf[:m], fbuf[:m], rbuf[:m], wbuf[:m]
        gen = self.gens[j]
        diff: Any = self.diffusion
        if diff.ndim:
            diff = diff[i0:i1]
        sw = self.switching
        if sw is not None and sw.ndim:
            sw = sw[i0:i1]
        drift = None if self.drift is None else self.drift[i0:i1]
        if drift is not None and not drift.any():  # e.g. a law without drift
            drift = None
        h = self.h
        walls = self.walls
        c = dtype.type(math.sqrt(2.0 * h))
        for _ in range(self.substeps):
            all_active = bool(act.all())
            # Switching first: the rate at the start (H if active, k if passive).
            if sw is None and all_active:
                r = None
            elif all_active:
                r = sw
            else:
                r = rate
                np.copyto(r, dtype.type(self.k))
                np.copyto(r, 0 if sw is None else sw, where=act)
            if r is not None and not r.any():  # no agent can switch: draw nothing
                r = None
            w = None
            if r is not None:
                # The switch time τ = −log(1 − U)/rate: a switch within the step
                # when log(1 − U) > −rate·h, probability 1 − exp(−rate h). The agent
                # then moves for the part of the step it is active (τ if it switches
                # off, h − τ if it switches on), not for the whole step.
                _log_uniforms(gen, e)
                q = np.multiply(r, dtype.type(-h), out=s)
                np.greater(e, q, out=flip)
                w = wbuf
                if all_active:
                    w.fill(1)
                else:
                    np.copyto(w, act)
                if flip.any():
                    np.divide(e, q, out=e, where=flip)  # τ / h where switching
                    if all_active:
                        np.copyto(w, e, where=flip)
                    else:
                        np.copyto(w, e, where=flip & act)
                        np.subtract(1, e, out=w, where=flip & ~act)
                np.sqrt(w, out=q)
            moving_all = all_active and w is None
            gen.standard_normal(dtype=dtype, out=z)
            if diff.ndim == 0 and moving_all:
                z *= diff * c
            else:
                if w is None:
                    np.multiply(diff, c, out=s)
                    if not all_active:
                        s *= act
                else:
                    s *= diff  # s holds sqrt(w)
                    s *= c
                z *= s
            if drift is not None:
                for a in range(d):
                    np.multiply(drift[:, a], dtype.type(h), out=e)
                    if w is not None:
                        e *= w
                    elif not all_active:
                        e *= act
                    z[a] += e
            if walls.segments:
                moved = act if w is None else (act | flip)
                start = move_starts(x.T, moved, moving_all)
            x += z
            if walls.segments:
                reflect_moves(walls.domain, x.T, start, moved, moving_all)
            elif walls.box:
                walls.reflect(x, zbuf[:m])
            else:
                walls.domain.reflect(x.T, out=x.T)
            if w is not None:
                act ^= flip
