"""numba twins of :mod:`swarm_envs.core.engine.streams`: scalar, compiled, same bits.

Import this module only where numba is installed (the ``fast`` extra); the numpy
module never imports it. The functions are ``numba.njit`` dispatchers, callable
from Python and from compiled code (for example once per agent inside a
``prange`` loop):

========================  ==========================================================
function                  signature (compiled at import, cached on disk)
========================  ==========================================================
``philox4x32``            ``(uint32 c0, c1, c2, c3, uint32 k0, k1)
                          -> UniTuple(uint32, 4)``
``normal``                ``(uint32 first, uint32 k0, uint32 k1, int64 swarm,
                          int64 agent, int64 step, int64 variate,
                          uint32[::1] ki, float32[::1] wi, float64[::1] fi)
                          -> float32``
``uniform_f32``           ``(uint32 w) -> float32``
``uniform_open``          ``(uint32 w) -> float64``
``exp_neg``               ``(float64 y) -> float64``
``log_unit``              ``(float64 u) -> float64``
``head_blocks``           ``(uint32[:, ::1] out, uint32 k0, uint32 k1, int64 swarm,
                          int64 agent0, int64 step, int64 block) -> none``
========================  ==========================================================

Calls from Python convert their arguments to these types (the arrays are typed
read-only: ``streams.ZIG_KI``, ``ZIG_WI`` and ``ZIG_FI`` are, and writable
C-contiguous arrays convert). From compiled code, all but ``head_blocks`` are
*inlined* (numba's ``inline="always"``): a call between separately compiled
functions costs more than Philox itself, and inlined rounds interleave (or
vectorise) across agents. An inlined function is typed with the caller's
argument types, but takes its integers modulo 2**32 and converts its floats, so
any integer or float types give the same bits. The only functions a kernel
actually calls are ``head_blocks`` and the rejection path of ``normal`` (about
1 % of draws), each compiled for exactly one signature: numba's on-disk cache
index is not safe against two processes saving two versions of one function at
once. The kernel's own cache holds the inlined code: after editing this module
or the numpy one, clear the kernels' numba caches too.

``normal`` is the ziggurat of :func:`streams.normals` for one variate: the caller
passes the variate's first word (word ``variate % 4`` of the head block
``philox4x32(agent, step, variate // 4, swarm, k0, k1)``, or row ``variate % 4``
of ``head_blocks``); the fast path is an integer compare and one float32 product
(the sign a multiplication by ±1, not a branch), the rejections draw their
continuation words inside. ``ki``, ``wi``, ``fi`` must be ``streams.ZIG_KI``,
``ZIG_WI``, ``ZIG_FI``: the fast path reads the arguments, the rejection path
the same tables frozen into its code (passing arrays to a compiled call would
cost reference counting on every draw).

Every formula is written in the numpy module's operation order, in IEEE float64
or float32 without fast-math (no fused multiply-adds, no reassociation), with the
numpy module's constants. numba keys its cache on this file only, so a constant
changed in the numpy module could leave stale machine code: the import checks
these functions against the numpy module (known answers, draws through the fast
path, the wedge and the tail, uniforms, ``exp_neg``, ``log_unit``) and raises
ImportError on any difference.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np
from numba import types
from numpy.typing import NDArray

from swarm_envs.core.engine import streams as _np_streams
from swarm_envs.core.engine.streams import (
    EXP_COEFFS,
    EXP_NEG_MIN,
    INV_LN2,
    LN2_HI,
    LN2_LO,
    LOG_COEFFS,
    PHILOX_M0,
    PHILOX_M1,
    PHILOX_W0,
    PHILOX_W1,
    SQRT_HALF,
    TWO_M24,
    ZIG_FI,
    ZIG_KI,
    ZIG_R,
    ZIG_WI,
)

__all__ = [
    "exp_neg",
    "head_blocks",
    "log_unit",
    "normal",
    "philox4x32",
    "uniform_f32",
    "uniform_open",
]

_jit = functools.partial(
    numba.njit,
    cache=True,
    nogil=True,
    fastmath=False,
    error_model="numpy",
    boundscheck=False,
)
_inline = functools.partial(_jit, inline="always")

#: Integer arguments (annotations only: the compiled signatures fix the types).
_Int = int | np.integer[Any]

_u32 = types.uint32
_i64 = types.int64
_f32 = types.float32
_f64 = types.float64


def _ro(dtype: Any) -> Any:
    """A read-only C-contiguous 1-d array type of ``dtype``."""
    return types.Array(dtype, 1, "C", readonly=True)


_SIG_PHILOX = types.UniTuple(_u32, 4)(_u32, _u32, _u32, _u32, _u32, _u32)
_SIG_NORMAL = _f32(
    _u32, _u32, _u32, _i64, _i64, _i64, _i64, _ro(_u32), _ro(_f32), _ro(_f64)
)
_SIG_SLOW = _f32(_u32, _u32, _u32, _i64, _i64, _i64, _i64)
_SIG_WORD = _u32(_u32, _u32, _i64, _u32, _u32, _u32, _i64)
_SIG_BLOCKS = types.void(types.Array(_u32, 2, "C"), _u32, _u32, _i64, _i64, _i64, _i64)

_MASK = np.uint64(0xFFFFFFFF)
_M0 = np.uint64(PHILOX_M0)
_M1 = np.uint64(PHILOX_M1)
_W0 = np.uint64(PHILOX_W0)
_W1 = np.uint64(PHILOX_W1)
_SH32 = np.uint64(32)
_SH8 = np.uint32(8)
_SH9 = np.uint32(9)
_ONE = np.uint32(1)
_LAYER = np.uint32(0xFF)
_F32_ONE = np.float32(1.0)
_F32_TWO = np.float32(2.0)
_F32_TWO_M24 = np.float32(TWO_M24)
_EXP_C0 = EXP_COEFFS[0]
_EXP_REST = EXP_COEFFS[1:]
_LOG_C0 = LOG_COEFFS[0]
_LOG_REST = LOG_COEFFS[1:]


@_inline(_SIG_PHILOX)
def philox4x32(
    c0: _Int,
    c1: _Int,
    c2: _Int,
    c3: _Int,
    k0: _Int,
    k1: _Int,
) -> tuple[np.uint32, np.uint32, np.uint32, np.uint32]:
    """Philox4x32-10 of counter ``(c0, c1, c2, c3)`` under key ``(k0, k1)``.

    Args:
        c0: Counter word 0 (uint32; inlined: any integer, modulo 2**32).
        c1: Counter word 1.
        c2: Counter word 2.
        c3: Counter word 3.
        k0: Key word 0.
        k1: Key word 1.

    Returns:
        The four output words (uint32).
    """
    x0 = np.uint64(c0) & _MASK
    x1 = np.uint64(c1) & _MASK
    x2 = np.uint64(c2) & _MASK
    x3 = np.uint64(c3) & _MASK
    key0 = np.uint64(k0) & _MASK
    key1 = np.uint64(k1) & _MASK
    for rnd in range(10):
        if rnd:
            key0 = (key0 + _W0) & _MASK
            key1 = (key1 + _W1) & _MASK
        p0 = _M0 * x0
        p1 = _M1 * x2
        x0, x1, x2, x3 = (
            (p1 >> _SH32) ^ x1 ^ key0,
            p1 & _MASK,
            (p0 >> _SH32) ^ x3 ^ key1,
            p0 & _MASK,
        )
    return np.uint32(x0), np.uint32(x1), np.uint32(x2), np.uint32(x3)


@_jit(_SIG_BLOCKS)
def head_blocks(
    out: NDArray[np.uint32],
    k0: _Int,
    k1: _Int,
    swarm: _Int,
    agent0: _Int,
    step: _Int,
    block: _Int,
) -> None:
    """Head blocks of agents ``agent0 .. agent0 + n - 1``, one row per word.

    ``out[w, j]`` = word ``w`` of ``philox4x32(agent0 + j, step, block, swarm, k0,
    k1)``, as :func:`streams.head_block`: a branch-free loop that LLVM vectorises
    (a few times faster per block than Philox inside a loop with other work).

    Args:
        out: uint32 array of shape (4, n), C-contiguous, written.
        k0: Key word 0 (uint32).
        k1: Key word 1 (uint32).
        swarm: Swarm index (int64, modulo 2**32).
        agent0: First agent's index (int64; agents modulo 2**32).
        step: Engine step (int64, modulo 2**32).
        block: Head block index, ``variate // 4`` (int64).
    """
    for j in range(out.shape[1]):
        a, b, c, d = philox4x32(agent0 + j, step, block, swarm, k0, k1)
        out[0, j] = a
        out[1, j] = b
        out[2, j] = c
        out[3, j] = d


@_inline(_f32(_u32))
def uniform_f32(w: _Int) -> np.float32:
    """float32 uniform in [0, 1) of word ``w``: ``(w >> 8) * 2**-24``, exact.

    Args:
        w: The word (uint32).

    Returns:
        The uniform (float32).
    """
    return np.float32(np.uint32(w) >> _SH8) * _F32_TWO_M24


@_inline(_f64(_u32))
def uniform_open(w: _Int) -> float:
    """float64 uniform in (0, 1] of word ``w``: ``((w >> 8) + 1) * 2**-24``, exact.

    Args:
        w: The word (uint32).

    Returns:
        The uniform (float64).
    """
    return (np.float64(np.uint32(w) >> _SH8) + 1.0) * TWO_M24


@_inline(_f64(_f64))
def exp_neg(y: float) -> float:
    """``exp(y)`` for ``y <= 0``, bit for bit :func:`streams.exp_neg`.

    Args:
        y: The exponent (float64, <= 0).

    Returns:
        exp(y) (float64); 0 for ``y < -745.5``.
    """
    yd = np.float64(y)
    if yd < EXP_NEG_MIN:
        return 0.0
    n = math.floor(yd * INV_LN2 + 0.5)
    r = (yd - n * LN2_HI) - n * LN2_LO
    p = _EXP_C0
    for c in _EXP_REST:
        p = p * r + c
    return math.ldexp(p, n)


@_inline(_f64(_f64))
def log_unit(u: float) -> float:
    """``log(u)`` for ``0 < u <= 1``, bit for bit :func:`streams.log_unit`.

    Args:
        u: The argument (float64 in (0, 1]).

    Returns:
        log(u) (float64).
    """
    m, e = math.frexp(np.float64(u))
    if m < SQRT_HALF:
        m = m * 2.0
        e = e - 1
    k = np.float64(e)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    p = _LOG_C0
    for c in _LOG_REST:
        p = p * z + c
    rr = p * z
    hfsq = 0.5 * f * f
    return k * LN2_HI - ((hfsq - (s * (hfsq + rr) + k * LN2_LO)) - f)


@_inline(_SIG_WORD)
def _word(
    c0: _Int,
    c1: _Int,
    base: _Int,
    c3: _Int,
    k0: _Int,
    k1: _Int,
    w: _Int,
) -> np.uint32:
    """Word ``w`` of a continuation stream (``base = (variate + 1) << 24``)."""
    c2 = np.uint32((base | (w >> 2)) & 0xFFFFFFFF)
    x0, x1, x2, x3 = philox4x32(c0, c1, c2, c3, k0, k1)
    j = w & 3
    if j == 0:
        return x0
    if j == 1:
        return x1
    if j == 2:
        return x2
    return x3


@_inline(_f32(_u32))
def _sign(r: _Int) -> np.float32:
    """+1 or -1 (float32) from bit 8 of word ``r``."""
    return _F32_ONE - _F32_TWO * np.float32((np.uint32(r) >> _SH8) & _ONE)


@_jit(_SIG_SLOW)
def _normal_slow(
    r: _Int,
    k0: _Int,
    k1: _Int,
    swarm: _Int,
    agent: _Int,
    step: _Int,
    variate: _Int,
) -> np.float32:
    """:func:`normal` from its first word ``r`` on, rejections included."""
    c0 = np.uint32(agent & 0xFFFFFFFF)
    c1 = np.uint32(step & 0xFFFFFFFF)
    c3 = np.uint32(swarm & 0xFFFFFFFF)
    base = ((variate + 1) << 24) & 0xFFFFFFFF
    w = 0
    while True:
        idx = r & _LAYER
        rabs = r >> _SH9
        x = np.float32(rabs) * ZIG_WI[idx]
        if rabs < ZIG_KI[idx]:
            return x * _sign(r)
        if idx == 0:  # the tail, beyond ZIG_R
            while True:
                u1 = uniform_open(_word(c0, c1, base, c3, k0, k1, w))
                u2 = uniform_open(_word(c0, c1, base, c3, k0, k1, w + 1))
                w += 2
                xx = -log_unit(u1) / ZIG_R
                yy = -log_unit(u2)
                if yy + yy > xx * xx:
                    return np.float32(ZIG_R + xx) * _sign(r)
        # the wedge of layer idx
        u = np.float64(_word(c0, c1, base, c3, k0, k1, w) >> _SH8) * TWO_M24
        xd = np.float64(x)
        if ZIG_FI[idx] + u * (ZIG_FI[idx - 1] - ZIG_FI[idx]) < exp_neg(-0.5 * xd * xd):
            return x * _sign(r)
        r = _word(c0, c1, base, c3, k0, k1, w + 1)
        w += 2


@_inline(_SIG_NORMAL)
def normal(
    first: _Int,
    k0: _Int,
    k1: _Int,
    swarm: _Int,
    agent: _Int,
    step: _Int,
    variate: _Int,
    ki: NDArray[np.uint32],
    wi: NDArray[np.float32],
    fi: NDArray[np.float64],
) -> np.float32:
    """The standard normal (float32) of one variate, bit for bit ``streams.normals``.

    Args:
        first: The variate's first word (uint32): word ``variate % 4`` of
            ``philox4x32(agent, step, variate // 4, swarm, k0, k1)``.
        k0: Key word 0 (uint32).
        k1: Key word 1 (uint32).
        swarm: Swarm index (int64, modulo 2**32).
        agent: Agent index within its swarm (int64, modulo 2**32).
        step: Engine step (int64, modulo 2**32).
        variate: Variate index (int64, 0 to 254; not checked).
        ki: ``streams.ZIG_KI``.
        wi: ``streams.ZIG_WI``.
        fi: ``streams.ZIG_FI`` (unused by the fast path; see the module notes).

    Returns:
        The normal number (float32).
    """
    r = np.uint32(first)
    idx = r & _LAYER
    rabs = r >> _SH9
    x = np.float32(rabs) * np.float32(wi[idx])
    if rabs < np.uint32(ki[idx]):
        return x * _sign(r)
    return _normal_slow(r, k0, k1, swarm, agent, step, variate)


def _self_check() -> None:
    """Compare these functions with the numpy module; ImportError on a difference.

    Covers a known answer, the fast path, the wedge and the tail (first words
    built to reach them), the uniforms, ``exp_neg`` and ``log_unit``: a stale
    on-disk cache (compiled against other constants) fails here.
    """
    s = _np_streams
    key = np.array([0x243F6A88, 0x85A308D3], dtype=np.uint32)
    ok = philox4x32(
        np.uint32(0x243F6A88),
        np.uint32(0x85A308D3),
        np.uint32(0x13198A2E),
        np.uint32(0x03707344),
        np.uint32(0xA4093822),
        np.uint32(0x299F31D0),
    ) == (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)
    layers = np.arange(64, dtype=np.uint32) * np.uint32(4)
    rabs = np.minimum(s.ZIG_KI[layers], np.uint32(2**23 - 1))
    signs = (np.arange(64, dtype=np.uint32) & _ONE) << _SH8
    firsts = np.concatenate(
        [
            (rabs << _SH9) | signs | layers,
            np.arange(64, dtype=np.uint32) * np.uint32(0x9E3779B9),
        ]
    ).astype(np.uint32)
    agents = np.arange(firsts.size, dtype=np.int64)
    ref = s.normals(key, 3, agents, 7, 5, first=firsts)
    got = np.array(
        [
            normal(f, key[0], key[1], 3, a, 7, 5, ZIG_KI, ZIG_WI, ZIG_FI)
            for f, a in zip(firsts, agents)
        ],
        dtype=np.float32,
    )
    ok = ok and bool(np.array_equal(ref.view(np.uint32), got.view(np.uint32)))
    blocks = np.empty((4, 8), dtype=np.uint32)
    head_blocks(blocks, key[0], key[1], 3, 5, 7, 1)
    ok = ok and bool(
        np.array_equal(blocks, s.head_block(key, 3, np.arange(5, 13), 7, 1))
    )
    ys = -np.linspace(0.0, 746.0, 97)
    us = np.ldexp(np.linspace(0.5, 1.0, 97), -np.arange(97))
    ok = ok and bool(
        np.array_equal(s.exp_neg(ys), np.array([exp_neg(y) for y in ys]))
        and np.array_equal(s.log_unit(us), np.array([log_unit(u) for u in us]))
        and np.array_equal(
            s.uniform_f32(firsts), np.array([uniform_f32(w) for w in firsts])
        )
        and np.array_equal(
            s.uniform_open(firsts), np.array([uniform_open(w) for w in firsts])
        )
    )
    if not ok:
        raise ImportError(
            "swarm_envs.core.engine.streams_numba disagrees with the numpy streams "
            "(a stale numba cache? remove the package's __pycache__ folders)"
        )


_self_check()
