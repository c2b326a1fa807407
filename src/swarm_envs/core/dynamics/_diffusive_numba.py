"""The numba twin of :meth:`Diffusive.step_reference` (imported only with numba).

The same operations in the same order as the reference, agent by agent: the
reference is the specification and ``tests/test_engine.py`` checks the bits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from swarm_envs.core.engine.kernels import (
    any_non_finite,
    cell_axis,
    clip_value,
    reflect_coordinate,
)
from swarm_envs.core.engine.model import ActionBounds, BoxWalls, Lookup
from swarm_envs.core.engine.streams_numba import (
    head_blocks,
    log_unit,
    normal,
    uniform_open,
)

__all__ = ["Args", "run_range"]

#: Agents whose head blocks are computed in one vectorised pass (4 kB, in L1).
BLOCK = 256


class Args(NamedTuple):
    """The twin's arguments (see :class:`~swarm_envs.core.engine.model.StepJob`)."""

    x: np.ndarray
    active: np.ndarray
    x_out: np.ndarray
    active_out: np.ndarray
    actions: np.ndarray
    action_bits: np.ndarray  # (the actions as flat uint32: the finite check)
    bounds: ActionBounds
    col_diffusion: int  # (−1: not a control)
    col_drift: int
    col_switching: int
    k: float
    dt: float
    amp: float  # sqrt(2 dt)
    key0: np.uint32
    key1: np.uint32
    step: np.uint32
    n_agents: int
    walls: BoxWalls
    lookup: Lookup
    has_lookup: bool
    cells: np.ndarray
    gathered: np.ndarray
    counts: np.ndarray
    ki: np.ndarray
    wi: np.ndarray
    fi: np.ndarray


@numba.njit(cache=True, nogil=True, error_model="numpy")
def run_range(a: Args, i0: int, i1: int, row: int) -> bool:
    """Agents ``i0 … i1`` (part ``row`` of the step); False (nothing done) on NaN/inf.

    Runs without the GIL: the engine runs the parts of a step on threads.
    """
    act_in = a.actions
    m = act_in.shape[1]
    if any_non_finite(a.action_bits, i0 * m, i1 * m):
        return False
    # (the fields once, before the loop: see core.engine.kernels)
    x, x_out, on_in, on_out = a.x, a.x_out, a.active, a.active_out
    low, high = a.bounds.low, a.bounds.high
    scale, offset, normalized = a.bounds.scale, a.bounds.offset, a.bounds.normalized
    cd, ca, ch = a.col_diffusion, a.col_drift, a.col_switching
    k, dt, amp0, n = a.k, a.dt, a.amp, a.n_agents
    key0, key1, step = a.key0, a.key1, a.step
    wlo, whi, wlo32, whi32 = a.walls.low, a.walls.high, a.walls.low32, a.walls.high32
    ki, wi, fi = a.ki, a.wi, a.fi
    lk = a.lookup
    has_lookup, cells, gathered, counts = a.has_lookup, a.cells, a.gathered, a.counts
    t_low, t_inv, t_shape = lk.table_low, lk.table_inv, lk.table_shape
    m_low, m_inv, m_shape = lk.metric_low, lk.metric_inv, lk.metric_shape
    values, gather, n_cells = lk.values, lk.gather, lk.n_cells
    # Counts in four interleaved rows (consecutive agents often share a cell:
    # one row would chain every increment through memory), summed at the end.
    width = counts.shape[1]
    lanes = 4 if width <= 1 << 14 else 1
    tally = np.zeros((lanes, width if has_lookup else 1), dtype=np.int64)
    d = x.shape[1]
    # Blocks of agents of one swarm, each in three passes with few live values
    # (one pass per job keeps the loops' state in registers): the controls and
    # switches, the move of each axis, the flags and the lookup.
    heads = np.empty((4, BLOCK), dtype=np.uint32)
    amps = np.empty(BLOCK)
    dtws = np.empty(BLOCK)
    ws = np.empty(BLOCK)
    flips = np.empty(BLOCK, dtype=np.bool_)
    tcs = np.empty(BLOCK, dtype=np.int64)
    zs = np.empty(BLOCK, dtype=np.float32)
    mcs = np.empty(BLOCK, dtype=np.int64)
    b = i0 // n
    ia0 = i0 - b * n
    i = i0
    while i < i1:
        cnt = min(BLOCK, i1 - i, n - ia0)
        head_blocks(heads, key0, key1, b, ia0, step, 0)
        for j in range(cnt):  # the controls, the switch and the active fraction
            on = on_in[i + j]
            diff = 0.0
            if cd >= 0:
                v = clip_value(
                    act_in[i + j, cd], low[cd], high[cd], scale[cd], offset[cd],
                    normalized,
                )  # fmt: skip
                diff = np.float64(v)
            rate = k
            if on:
                rate = 0.0
                if ch >= 0:
                    v = clip_value(
                        act_in[i + j, ch], low[ch], high[ch], scale[ch], offset[ch],
                        normalized,
                    )  # fmt: skip
                    rate = np.float64(v)
            w = 1.0 if on else 0.0
            flip = False
            if rate > 0.0:
                e = log_unit(uniform_open(heads[d, j]))
                q = -rate * dt
                if e > q:
                    flip = True
                    f = e / q
                    w = f if on else 1.0 - f
            amp = amp0 * diff
            if w != 1.0:
                amp = amp * math.sqrt(w)
            amps[j] = amp
            dtws[j] = dt * w
            ws[j] = w
            flips[j] = flip
        for ax in range(d):  # the normals, then the move and the reflection
            lo, hi, lo32, hi32 = wlo[ax], whi[ax], wlo32[ax], whi32[ax]
            for j in range(cnt):  # (every agent's: each a function of its counters)
                zs[j] = normal(
                    heads[ax, j], key0, key1, b, ia0 + j, step, ax, ki, wi, fi
                )
            for j in range(cnt):
                if ws[j] > 0.0:
                    z = np.float64(zs[j])
                    y = np.float64(x[i + j, ax])
                    if ca >= 0:
                        c = ca + ax
                        v = clip_value(
                            act_in[i + j, c], low[c], high[c], scale[c], offset[c],
                            normalized,
                        )  # fmt: skip
                        y = y + (amps[j] * z + np.float64(v) * dtws[j])
                    else:
                        y = y + amps[j] * z
                    x_out[i + j, ax] = reflect_coordinate(y, lo, hi, lo32, hi32)
                else:
                    x_out[i + j, ax] = x[i + j, ax]
        for j in range(cnt):  # the flags and the lookup
            on_out[i + j] = on_in[i + j] != flips[j]
        if has_lookup:  # both cells axis by axis (a simple loop), then the counts
            base = b * n_cells
            tcs[:cnt] = 0
            mcs[:cnt] = 0
            for ax in range(d):
                cell_axis(x_out, i, cnt, ax, t_low[ax], t_inv[ax], t_shape[ax], tcs)
                cell_axis(x_out, i, cnt, ax, m_low[ax], m_inv[ax], m_shape[ax], mcs)
            for j in range(cnt):
                cells[0, i + j] = tcs[j]
                cells[1, i + j] = base + mcs[j]
            for j in range(cnt):
                tally[j & (lanes - 1), base + mcs[j]] += 1
            if gather:
                for j in range(cnt):
                    gathered[i + j] = values[tcs[j]]
        i += cnt
        ia0 += cnt
        if ia0 == n:
            ia0 = 0
            b += 1
    if has_lookup:
        for c in range(width):
            total = 0
            for lane in range(lanes):
                total += tally[lane, c]
            counts[row, c] = total
    return True
