"""The numba twin of the per-agent parts of :class:`swarm_envs.core.binned.BinnedKDE`.

The same float64 operations in the same order as the numpy reference
(``BinnedKDE._weights_numpy`` and ``_gather_numpy``), so the same bits; the
binning sums are integer-valued (exact in any order).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["bin_agents", "gather"]

#: 1.5·2⁵²: (v + M) − M rounds |v| < 2⁵¹ to the nearest integer (ties to even).
_M = 6755399441055744.0


@numba.njit(cache=True, nogil=True)
def bin_agents(
    x, low, inv_h, cells, strides, size, bits, offsets, unit, idx, phi, counts,
    kernel, mass, mcols, own, mout, bulk, m_bulk,
):  # fmt: skip
    """Corner indices and weights of every agent (B, N, 2^d), added to ``counts``.

    The agent's own kernel weight goes into ``own`` and the first ``mcols`` columns of
    the mass table (rows of width 1 + d) interpolated into ``mout`` (or (M_bulk,
    0) in a bulk cell).
    """
    b, n, d = x.shape
    mw = mout.shape[2]
    nc = bits.shape[0]
    t0 = np.zeros(3)  # 1 − t per axis
    t1 = np.zeros(3)  # t per axis
    inv = 1.0 / unit
    for s in range(b):
        for i in range(n):
            base = s * size
            for a in range(d):
                ua = (np.float64(x[s, i, a]) - low[a]) * inv_h[a]
                fa = math.floor(ua)
                fa = min(max(fa, 0.0), cells[a] - 1.0)
                ta = min(max(ua - fa, 0.0), 1.0)
                t1[a] = ta
                t0[a] = 1.0 - ta
                base += np.int64(fa) * strides[a]
            rest = unit
            for c in range(1, nc):
                p = t1[0] if bits[c, 0] else t0[0]
                for a in range(1, d):
                    p = p * (t1[a] if bits[c, a] else t0[a])
                q = (p * unit + _M) - _M
                phi[s, i, c] = q * inv
                rest -= q
            phi[s, i, 0] = rest * inv
            for c in range(nc):
                j = base + offsets[c]
                idx[s, i, c] = j
                counts[j] += phi[s, i, c]
            tot = 0.0
            for a in range(nc):
                inner = phi[s, i, 0] * kernel[a, 0]
                for c in range(1, nc):
                    inner += phi[s, i, c] * kernel[a, c]
                tot += phi[s, i, a] * inner
            own[s, i] = tot
            for m in range(mw):
                mout[s, i, m] = 0.0
            if bulk[base - s * size]:
                mout[s, i, 0] = m_bulk
                continue
            for c in range(nc):
                pc = phi[s, i, c]
                j = (idx[s, i, c] - s * size) * mw
                for m in range(mcols):
                    mout[s, i, m] += pc * mass[j + m]
    return True


@numba.njit(cache=True, nogil=True)
def gather(table, stride, cstride, idx, phi, shift, out):
    """out[s, i, m] = Σ_c φ_c · table[(idx_c − s·shift)·stride + m·cstride], in order."""
    b, n, nc = idx.shape
    cols = out.shape[2]
    for s in range(b):
        off = s * shift
        for i in range(n):
            for m in range(cols):
                out[s, i, m] = 0.0
            for c in range(nc):
                pc = phi[s, i, c]
                j = (idx[s, i, c] - off) * stride
                for m in range(cols):
                    out[s, i, m] += pc * table[j + m * cstride]
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _weights_2d(x, s, i, low, inv_h, top0, top1, s0, unit):
    """An agent's cell (its first corner) and corner weights, d = 2."""
    inv = 1.0 / unit
    u0 = (np.float64(x[s, i, 0]) - low[0]) * inv_h[0]
    u1 = (np.float64(x[s, i, 1]) - low[1]) * inv_h[1]
    f0 = min(max(math.floor(u0), 0.0), top0)
    f1 = min(max(math.floor(u1), 0.0), top1)
    t0 = min(max(u0 - f0, 0.0), 1.0)
    t1 = min(max(u1 - f1, 0.0), 1.0)
    cell = np.int64(f0) * s0 + np.int64(f1)
    q1 = (((1.0 - t0) * t1) * unit + _M) - _M
    q2 = ((t0 * (1.0 - t1)) * unit + _M) - _M
    q3 = ((t0 * t1) * unit + _M) - _M
    p0 = (((unit - q1) - q2) - q3) * inv
    return cell, p0, q1 * inv, q2 * inv, q3 * inv


@numba.njit(cache=True, nogil=True)
def bin_agents_2d(
    x, low, inv_h, cells, strides, size, unit, counts,
    kernel, mass, mcols, own, mout, bulk, m_bulk,
):  # fmt: skip
    """:func:`bin_agents` for d = 2, unrolled (the same operations).

    It does not store the corners (:func:`gather_2d` recomputes them: less memory
    traffic).
    """
    b, n, _ = x.shape
    s0 = strides[0]
    top0 = cells[0] - 1.0
    top1 = cells[1] - 1.0
    k = kernel
    for s in range(b):
        for i in range(n):
            cell, p0, p1, p2, p3 = _weights_2d(
                x, s, i, low, inv_h, top0, top1, s0, unit
            )
            base = s * size + cell
            counts[base] += p0
            counts[base + 1] += p1
            counts[base + s0] += p2
            counts[base + s0 + 1] += p3
            tot = 0.0
            for a in range(4):
                inner = p0 * k[a, 0]
                inner += p1 * k[a, 1]
                inner += p2 * k[a, 2]
                inner += p3 * k[a, 3]
                pa = p0 if a == 0 else (p1 if a == 1 else (p2 if a == 2 else p3))
                tot += pa * inner
            own[s, i] = tot
            mout[s, i, 0] = 0.0
            mout[s, i, 1] = 0.0
            mout[s, i, 2] = 0.0
            if bulk[cell]:
                mout[s, i, 0] = m_bulk
                continue
            c0 = cell * 3
            c1 = (cell + 1) * 3
            c2 = (cell + s0) * 3
            c3 = (cell + s0 + 1) * 3
            for m in range(mcols):
                v = 0.0
                v += p0 * mass[c0 + m]
                v += p1 * mass[c1 + m]
                v += p2 * mass[c2 + m]
                v += p3 * mass[c3 + m]
                mout[s, i, m] = v
    return True


@numba.njit(cache=True, nogil=True)
def gather_2d(x, low, inv_h, cells, strides, size, unit, table, cstride, out):
    """:func:`gather` for d = 2 from the positions (the corners recomputed)."""
    b, n, _ = x.shape
    cols = out.shape[2]
    s0 = strides[0]
    top0 = cells[0] - 1.0
    top1 = cells[1] - 1.0
    for s in range(b):
        for i in range(n):
            cell, p0, p1, p2, p3 = _weights_2d(
                x, s, i, low, inv_h, top0, top1, s0, unit
            )
            base = s * size + cell
            for m in range(cols):
                j = base + m * cstride
                v = 0.0
                v += p0 * table[j]
                v += p1 * table[j + 1]
                v += p2 * table[j + s0]
                v += p3 * table[j + s0 + 1]
                out[s, i, m] = v
    return True
