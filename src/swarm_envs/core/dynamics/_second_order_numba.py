"""The numba twin of :meth:`SecondOrder.step_reference` (imported only with numba).

The same operations in the same order as the reference, agent by agent, on a box:
the reference is the specification and ``tests/test_kinematics.py`` checks the
bits.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from swarm_envs.core.dynamics._unicycle_numba import BLOCK
from swarm_envs.core.engine.kernels import (
    any_non_finite,
    clamp_coordinate,
    clip_value,
    fold_is_odd,
    locate_run,
    reflect_coordinate,
)
from swarm_envs.core.engine.model import ActionBounds, BoxWalls, Lookup
from swarm_envs.core.engine.streams_numba import head_blocks, normal

__all__ = ["Args", "run_range"]


class Args(NamedTuple):
    """The twin's arguments (see :class:`~swarm_envs.core.engine.model.StepJob`)."""

    x: np.ndarray
    state: np.ndarray
    x_out: np.ndarray
    state_out: np.ndarray
    active_out: np.ndarray
    actions: np.ndarray
    action_bits: np.ndarray
    bounds: ActionBounds
    col_force: int  # (−1: not a control)
    decay: float  # a = exp(−γ dt)
    gain: float  # b = (1 − a)/γ
    kick: float  # s = σ √((1 − a²)/2γ)
    half_dt: float
    specular: bool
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
    """Agents ``i0 … i1`` (part ``row``); False (nothing done) on NaN/inf actions."""
    act_in = a.actions
    m = act_in.shape[1]
    if any_non_finite(a.action_bits, i0 * m, i1 * m):
        return False
    x, x_out, st, st_out, on_out = a.x, a.x_out, a.state, a.state_out, a.active_out
    low, high = a.bounds.low, a.bounds.high
    scale, offset, normalized = a.bounds.scale, a.bounds.offset, a.bounds.normalized
    cf = a.col_force
    dec, gain, kick, half, specular, n = (
        a.decay,
        a.gain,
        a.kick,
        a.half_dt,
        a.specular,
        a.n_agents,
    )
    key0, key1, step = a.key0, a.key1, a.step
    wlo, whi, wlo32, whi32 = a.walls.low, a.walls.high, a.walls.low32, a.walls.high32
    ki, wi, fi = a.ki, a.wi, a.fi
    lk = a.lookup
    has_lookup, cells, gathered, counts = a.has_lookup, a.cells, a.gathered, a.counts
    t_low, t_inv, t_shape = lk.table_low, lk.table_inv, lk.table_shape
    m_low, m_inv, m_shape = lk.metric_low, lk.metric_inv, lk.metric_shape
    values, gather, n_cells = lk.values, lk.gather, lk.n_cells
    width = counts.shape[1]
    tally = np.zeros((1, width if has_lookup else 1), dtype=np.int64)
    heads = np.empty((4, BLOCK), dtype=np.uint32)
    tcs = np.empty(BLOCK, dtype=np.int64)
    mcs = np.empty(BLOCK, dtype=np.int64)
    d = x.shape[1]
    b = i0 // n
    ia0 = i0 - b * n
    i = i0
    while i < i1:
        cnt = min(BLOCK, i1 - i, n - ia0)
        head_blocks(heads, key0, key1, b, ia0, step, 0)
        for j in range(cnt):
            k = i + j
            contact = False
            for ax in range(d):
                z = np.float64(
                    normal(heads[ax, j], key0, key1, b, ia0 + j, step, ax, ki, wi, fi)
                )
                f = 0.0
                if cf >= 0:
                    c = cf + ax
                    f = np.float64(
                        clip_value(
                            act_in[k, c], low[c], high[c], scale[c], offset[c],
                            normalized,
                        )
                    )  # fmt: skip
                u = np.float64(st[k, ax])
                u1 = dec * u + gain * f + kick * z
                y = np.float64(x[k, ax]) + half * (u + u1)
                lo, hi = wlo[ax], whi[ax]
                hit = y < lo or y > hi
                if specular:
                    if hit and fold_is_odd(y, lo, hi):
                        u1 = -u1
                    x_out[k, ax] = reflect_coordinate(y, lo, hi, wlo32[ax], whi32[ax])
                else:
                    if hit:
                        u1 = 0.0
                    x_out[k, ax] = clamp_coordinate(y, lo, hi, wlo32[ax], whi32[ax])
                contact = contact or hit
                st_out[k, ax] = u1
            st_out[k, d] = 1.0 if contact else 0.0
            on_out[k] = True
        if has_lookup:
            locate_run(
                x_out, i, cnt, b * n_cells, t_low, t_inv, t_shape, m_low, m_inv,
                m_shape, values, gather, tcs, mcs, cells, tally, gathered,
            )  # fmt: skip
        i += cnt
        ia0 += cnt
        if ia0 == n:
            ia0 = 0
            b += 1
    if has_lookup:
        for cc in range(width):
            counts[row, cc] = tally[0, cc]
    return True
