"""numba twins of the engine's reference helpers, for the models' fast steps.

Imported only where numba is installed (:func:`swarm_envs.core.engine.backend.
fast_available`). Each function is the scalar form of a reference in numpy with the
same operations in the same order (no fastmath: nothing is contracted or
reassociated), so a model's fast twin built on them gives the reference's bits:

* :func:`clip_value`: one action value through the clip of
  :class:`~swarm_envs.core.engine.model.ActionBounds` (``clip_actions``);
* :func:`reflect_coordinate`: one unfolded float64 coordinate into the box, then
  float32 (``walls.reflect_box``);
* :func:`cell_axis`: one axis of a run of agents' flat cells (``lookup.locate``);
* :func:`fold_is_odd` and :func:`clamp_coordinate`: the kinematic walls of one
  coordinate (whether the fold reflects the heading or velocity; a slide wall's
  stop, then float32);
* :func:`locate_run`: a run of one swarm's agents through the whole lookup (both
  cells, the counts, the gathered values), the tail of the kinematic twins' blocks;
* :func:`any_non_finite`: whether a run of action values holds NaN or inf.

They take numbers and arrays, not the named tuples: a kernel unpacks its
arguments' fields once, before its loop over agents (a named tuple of arrays
handed to a call in the loop costs reference counting per agent). All but
``any_non_finite`` are inlined into their callers (numba's ``inline="always"``).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "any_non_finite",
    "cell_axis",
    "clamp_coordinate",
    "clip_value",
    "fold_is_odd",
    "locate_run",
    "reflect_coordinate",
]


@numba.njit(cache=True, inline="always")
def clip_value(
    v: np.float32,
    low: np.float32,
    high: np.float32,
    scale: np.float32,
    offset: np.float32,
    normalized: bool,
) -> np.float32:
    """An action value as a physical control (float32): clip (and map)."""
    if normalized:
        if v < np.float32(-1.0):
            v = np.float32(-1.0)
        if v > np.float32(1.0):
            v = np.float32(1.0)
        v = v * scale
        return v + offset
    if v < low:
        v = low
    if v > high:
        v = high
    return v


@numba.njit(cache=True, inline="always")
def reflect_coordinate(
    y: float, lo: float, hi: float, lo32: np.float32, hi32: np.float32
) -> np.float32:
    """An unfolded coordinate ``y`` (float64) reflected into [lo, hi], as float32."""
    if y < lo:
        y = (lo + lo) - y
    if y > hi:
        y = (hi + hi) - y
    if y < lo or y > hi:
        span = hi - lo
        period = span + span
        t = y - lo
        t = t - np.floor(t / period) * period
        if t > span:
            t = period - t
        y = lo + t
    r = np.float32(y)
    if r < lo32:
        r = lo32
    if r > hi32:
        r = hi32
    return r


@numba.njit(cache=True, inline="always")
def cell_axis(
    x: np.ndarray,
    i0: int,
    cnt: int,
    a: int,
    low: float,
    inv: float,
    shape: int,
    flat: np.ndarray,
) -> None:
    """Axis ``a`` of the flat (C-ordered) cells of rows ``i0 … i0 + cnt`` of ``x``.

    ``flat[j]`` ← ``flat[j] · shape + c`` with ``c = int((x − low) · inv)``
    (truncation) clipped to ``[0, shape − 1]``: after the clip the same integer as
    the floor, since both are 0 below 0. Called axis by axis from ``flat = 0``.
    """
    top = shape - 1
    for j in range(cnt):
        c = int((np.float64(x[i0 + j, a]) - low) * inv)
        c = max(c, 0)
        c = min(c, top)
        flat[j] = flat[j] * shape + c


@numba.njit(cache=True, nogil=True)
def any_non_finite(bits: np.ndarray, j0: int, j1: int) -> bool:
    """Whether values ``j0 … j1`` of flat float32 actions (as uint32) hold NaN/inf.

    An exponent of all ones is NaN or inf: one integer max over the values, a
    loop the compiler vectorises.
    """
    exp = np.uint32(0x7F800000)
    top = np.uint32(0)
    for j in range(j0, j1):
        top = max(top, bits[j] & exp)
    return top == exp


@numba.njit(cache=True, inline="always")
def locate_run(
    x_out: np.ndarray,
    i: int,
    cnt: int,
    base: int,
    t_low: np.ndarray,
    t_inv: np.ndarray,
    t_shape: np.ndarray,
    m_low: np.ndarray,
    m_inv: np.ndarray,
    m_shape: np.ndarray,
    values: np.ndarray,
    gather: bool,
    tcs: np.ndarray,
    mcs: np.ndarray,
    cells: np.ndarray,
    tally: np.ndarray,
    gathered: np.ndarray,
) -> None:
    """Agents ``i … i + cnt`` of one swarm (its cells from ``base``) through the lookup.

    Writes their table and metric cells (``cells``), adds them to ``tally[0]`` and,
    with ``gather``, writes the table's values there: ``lookup.locate`` for a run.
    ``tcs``/``mcs`` are scratch of at least ``cnt`` cells.
    """
    tcs[:cnt] = 0
    mcs[:cnt] = 0
    for ax in range(x_out.shape[1]):
        cell_axis(x_out, i, cnt, ax, t_low[ax], t_inv[ax], t_shape[ax], tcs)
        cell_axis(x_out, i, cnt, ax, m_low[ax], m_inv[ax], m_shape[ax], mcs)
    for j in range(cnt):
        cells[0, i + j] = tcs[j]
        cells[1, i + j] = base + mcs[j]
        tally[0, base + mcs[j]] += 1
    if gather:
        for j in range(cnt):
            gathered[i + j] = values[tcs[j]]


@numba.njit(cache=True, inline="always")
def fold_is_odd(y: float, lo: float, hi: float) -> bool:
    """Whether folding ``y`` into [lo, hi] reflects it an odd number of times.

    A specular wall then turns the heading's or velocity's component around.
    """
    kk = np.floor((y - lo) / (hi - lo))
    return (kk - 2.0 * np.floor(kk * 0.5)) != 0.0


@numba.njit(cache=True, inline="always")
def clamp_coordinate(
    y: float, lo: float, hi: float, lo32: np.float32, hi32: np.float32
) -> np.float32:
    """A slide wall: ``y`` stopped at [lo, hi], as float32 inside the box."""
    r32 = np.float32(min(max(y, lo), hi))
    if r32 < lo32:
        r32 = lo32
    if r32 > hi32:
        r32 = hi32
    return r32
