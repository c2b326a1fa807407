"""The engine's random streams: counter-based, owned by the package, numpy only.

A trajectory of the stepping engine depends only on its config, its seed and the
package version: the random numbers come from a generator and transforms written
here, not from numpy's generators' internals, and every operation in them is one
IEEE-754 operation (``+``, ``-``, ``*``, ``/``, comparisons, exact conversions and
power-of-two scalings), so the numpy reference below and the numba twins in
``swarm_envs.core.engine.streams_numba`` give the same bits on every platform.

Generator
---------
Philox4x32-10 (Salmon, Moraes, Dror and Shaw, 2011): a 128-bit counter
``(c0, c1, c2, c3)`` and a 64-bit key ``(k0, k1)`` (uint32 words) go through ten
rounds of ``hi0, lo0 = mulhilo(M0, c0)``, ``hi1, lo1 = mulhilo(M1, c2)``,
``(c0, c1, c2, c3) = (hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0)``, the key bumped by
the Weyl increments ``(W0, W1)`` between rounds; the result is a block of four
32-bit words. It is checked against the generator's published known answers.

The key of a run is :func:`draw_key` of the run's ``numpy.random.Generator``: one
``random_raw`` 64-bit output split into its low and high 32 bits.

Counter layout
--------------
For swarm ``b``, agent ``i`` (its index within its swarm), engine step ``t`` and
variate ``s`` (0, 1, 2, ...: the model's s-th random number of that agent in that
step):

* the variate's *first* 32-bit word is word ``s % 4`` of the *head block*
  ``philox(c0=i, c1=t, c2=s // 4, c3=b)``, so one head block serves four variates
  of an agent (:func:`head_block`);
* the further words a transform may need for that variate (the ziggurat's
  rejections) come, in order, from the variate's *continuation stream*: word ``w``
  (0, 1, 2, ...) is word ``w % 4`` of ``philox(c0=i, c1=t,
  c2=((s + 1) << 24) | (w // 4), c3=b)``. A rejection never consumes another
  variate's words, so each variate's value depends on its own counters only.

All counters are taken modulo 2³²: the step ``t`` wraps at 2³² (a run of more
steps repeats its numbers), agents and swarms index up to 2³² - 1. Variates run
from 0 to 254 (head blocks use ``c2 < 64``, continuation streams
``c2 >= 2**24``: they never meet); a variate's continuation stream has 2²⁶ words,
far beyond any use (one more word is needed with probability about 1 %).

Normal transform
----------------
A 256-layer ziggurat (Marsaglia and Tsang, 2000) at float32 resolution, laid out
like numpy's float32 sampler but with tables computed here and our own ``exp`` and
``log``. From a word ``r``: ``idx = r & 0xff`` (the layer), bit 8 the sign,
``rabs = r >> 9`` (23 bits), ``x = float32(rabs) * ZIG_WI[idx]`` (one float32
product); ``rabs < ZIG_KI[idx]`` (about 99 % of words) returns ``±x`` at once.
Otherwise, in float64, with words taken from the continuation stream:

* layer 0 (the base strip, ``x`` beyond ``ZIG_R``): the tail; from two words
  ``u1, u2`` (:func:`uniform_open`), ``xx = -log_unit(u1) / ZIG_R``,
  ``yy = -log_unit(u2)``, repeated until ``yy + yy > xx * xx``, gives
  ``±float32(ZIG_R + xx)``;
* other layers (the wedge): from one word, ``u = (w >> 8) * 2**-24``;
  ``ZIG_FI[idx] + u * (ZIG_FI[idx - 1] - ZIG_FI[idx]) < exp_neg(-0.5 * x * x)``
  returns ``±x``, otherwise the next word is a new ``r`` and the draw starts over.

The tables come from the layer boundaries of the standard normal ziggurat
(``R = 3.6541528853610088``, layer area ``V = 0.00492867323399``), computed at
import in 40-digit decimal arithmetic (whose ``exp``, ``ln`` and ``sqrt`` are
correctly rounded) and rounded once to float64, float32 or an integer: the same
tables everywhere.

:func:`exp_neg` and :func:`log_unit` are Cody-Waite range reductions with a
polynomial (``exp``) and the ``atanh`` series (``log``), using ``+ - * /``, exact
power-of-two scalings and ``floor`` only: no platform ``libm``, no SIMD loop of
numpy's; within 2 ulp of ``numpy.exp`` and ``numpy.log``.

Uniforms
--------
:func:`uniform_f32` (float32 in [0, 1), 24 bits) and :func:`uniform_open`
(float64 in (0, 1], 24 bits), both exact functions of one word.
"""

from __future__ import annotations

import decimal
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_VARIATE",
    "PHILOX_M0",
    "PHILOX_M1",
    "PHILOX_ROUNDS",
    "PHILOX_W0",
    "PHILOX_W1",
    "ZIG_FI",
    "ZIG_KI",
    "ZIG_R",
    "ZIG_V",
    "ZIG_WI",
    "draw_key",
    "exp_neg",
    "head_block",
    "log_unit",
    "normals",
    "philox4x32",
    "uniform_f32",
    "uniform_open",
]

#: Philox4x32 round multipliers.
PHILOX_M0 = 0xD2511F53
PHILOX_M1 = 0xCD9E8D57
#: Philox4x32 key increments (Weyl sequence) between rounds.
PHILOX_W0 = 0x9E3779B9
PHILOX_W1 = 0xBB67AE85
#: Rounds of the generator.
PHILOX_ROUNDS = 10

#: Largest variate index (the continuation streams' ``c2`` is ``(s + 1) << 24``).
MAX_VARIATE = 254

_MASK = np.uint64(0xFFFFFFFF)
_M0 = np.uint64(PHILOX_M0)
_M1 = np.uint64(PHILOX_M1)
_W0 = np.uint64(PHILOX_W0)
_W1 = np.uint64(PHILOX_W1)
_U32 = np.uint64(32)

#: 2**-24, the weight of the low bit of the 24-bit uniforms.
TWO_M24 = 2.0**-24

# ---------------------------------------------------------------------------
# exp and log: constants shared with the numba twins.
# ---------------------------------------------------------------------------

#: ln 2 split for Cody-Waite reduction: ``LN2_HI`` has 32 trailing zero bits, so
#: ``n * LN2_HI`` is exact for ``|n| < 2**20``; ``LN2_HI + LN2_LO`` is ln 2 to
#: about 2**-85.
LN2_HI = float.fromhex("0x1.62e42fee00000p-1")
LN2_LO = float.fromhex("0x1.a39ef35793c76p-33")
#: 1 / ln 2, rounded.
INV_LN2 = float.fromhex("0x1.71547652b82fep+0")
#: Below this, :func:`exp_neg` returns 0 (exp(-745.5) is under half the smallest
#: subnormal).
EXP_NEG_MIN = -745.5
#: sqrt(1/2), rounded: :func:`log_unit` reduces its argument's mantissa to
#: [sqrt(1/2), sqrt(2)).
SQRT_HALF = float.fromhex("0x1.6a09e667f3bcdp-1")

#: Taylor coefficients 1/k! of exp, k = 13 down to 0 (Horner order); on the reduced
#: range |r| <= ln(2)/2 the truncation error is below 2**-57.
EXP_COEFFS = tuple(1.0 / math.factorial(k) for k in range(13, -1, -1))
#: Coefficients 2/(2k+1) of the atanh series, k = 10 down to 1 (Horner order in
#: z = s**2, |s| <= 0.1716): log(1+f) = f - (f*f/2 - s*(f*f/2 + z*P(z))).
LOG_COEFFS = tuple(2.0 / (2 * k + 1) for k in range(10, 0, -1))


# ---------------------------------------------------------------------------
# Ziggurat tables
# ---------------------------------------------------------------------------

#: Right edge of the base strip of the 256-layer normal ziggurat.
ZIG_R = 3.6541528853610088
#: Area of each layer (the density unnormalised: exp(-x²/2)).
ZIG_V = 0.00492867323399

_ZIG_R_TEXT = "3.6541528853610088"
_ZIG_V_TEXT = "0.00492867323399"


def _decimal_to_f32(d: decimal.Decimal) -> float:
    """``d`` (> 0) rounded once to float32 (to nearest, ties to even), as a float."""
    e = math.frexp(float(d))[1] - 1
    for _ in range(2):
        m = int((d * decimal.Decimal(2) ** (23 - e)).to_integral_value())
        if m >= 2**23:
            break
        e -= 1  # float(d) rounded up to a power of two: one exponent lower
    return math.ldexp(float(m), e - 23)


def _ziggurat_tables() -> tuple[
    NDArray[np.uint32], NDArray[np.float32], NDArray[np.float64]
]:
    """The tables (ki, wi, fi) of the 256-layer float32 normal ziggurat.

    Layer boundaries ``x[255] = R > x[254] > ... > x[1] > x[0] = 0`` with
    ``x[i] * (f(x[i - 1]) - f(x[i])) = V`` for ``f(x) = exp(-x²/2)``, computed
    downwards from ``R``; layer 0 is the base strip of pseudo-width ``q = V / f(R)``
    (the rectangle under ``f(R)`` plus the tail). ``wi[i] = x[i] / 2**23``
    (``wi[0] = q / 2**23``), ``ki[i] = floor(2**23 * x[i - 1] / x[i])``
    (``ki[0] = floor(2**23 * R / q)``, ``ki[1] = 0``), ``fi[i] = f(x[i])``,
    ``fi[0] = 1`` (= f(x[0]), the top layer's upper edge).

    Returns:
        ki (uint32), wi (float32), fi (float64), each of length 256, read-only.
    """
    ctx = decimal.Context(prec=40, rounding=decimal.ROUND_HALF_EVEN)
    with decimal.localcontext(ctx):
        r = decimal.Decimal(_ZIG_R_TEXT)
        v = decimal.Decimal(_ZIG_V_TEXT)
        half = decimal.Decimal("0.5")

        def f(x: decimal.Decimal) -> decimal.Decimal:
            return (-half * x * x).exp()

        x = [decimal.Decimal(0)] * 256
        x[255] = r
        for i in range(254, 0, -1):
            x[i] = (-2 * (v / x[i + 1] + f(x[i + 1])).ln()).sqrt()
        q = v / f(r)
        scale = decimal.Decimal(2**23)
        ki = np.empty(256, dtype=np.uint32)
        wi = np.empty(256, dtype=np.float32)
        fi = np.empty(256, dtype=np.float64)
        ki[0] = int((scale * r / q).to_integral_value(decimal.ROUND_FLOOR))
        wi[0] = _decimal_to_f32(q / scale)
        fi[0] = 1.0
        for i in range(1, 256):
            ki[i] = int(
                (scale * x[i - 1] / x[i]).to_integral_value(decimal.ROUND_FLOOR)
            )
            wi[i] = _decimal_to_f32(x[i] / scale)
            fi[i] = float(f(x[i]))
    for a in (ki, wi, fi):
        a.flags.writeable = False
    return ki, wi, fi


#: ``ki[idx]``: a word's 23-bit magnitude below it is accepted at once.
#: ``wi[idx]``: the float32 width of a magnitude unit in layer ``idx``.
#: ``fi[idx]``: the density (unnormalised) at the layer's outer edge.
ZIG_KI, ZIG_WI, ZIG_FI = _ziggurat_tables()


# ---------------------------------------------------------------------------
# Philox4x32-10
# ---------------------------------------------------------------------------


def _counter(a: ArrayLike) -> NDArray[np.uint64]:
    """An integer array (or int) as uint64 values modulo 2**32."""
    arr = np.asarray(a)
    if arr.dtype.kind not in "iub":
        raise TypeError(f"counters and keys must be integers, got dtype {arr.dtype}")
    return arr.astype(np.uint64) & _MASK


#: Elements per chunk of the numpy Philox (its scratch arrays stay in cache).
_CHUNK = 8192


def _philox_u64(
    x0: NDArray[np.uint64],
    x1: NDArray[np.uint64],
    x2: NDArray[np.uint64],
    x3: NDArray[np.uint64],
    k0: Any,
    k1: Any,
) -> NDArray[np.uint64]:
    """Philox4x32-10 on uint64 arrays holding 32-bit values (broadcasting).

    Returns:
        uint64 array of shape ``(4, *shape)``: the four output words.
    """
    ins = np.broadcast_arrays(x0, x1, x2, x3, k0, k1)
    shape = ins[0].shape
    flat = [np.ascontiguousarray(a).reshape(-1) for a in ins]
    n = flat[0].size
    out = np.empty((4, n), dtype=np.uint64)
    m = min(n, _CHUNK)
    p0 = np.empty(m, dtype=np.uint64)
    p1 = np.empty(m, dtype=np.uint64)
    for lo in range(0, n, _CHUNK):
        hi = min(lo + _CHUNK, n)
        a0, a1, a2, a3 = (out[w, lo:hi] for w in range(4))
        for w in range(4):
            out[w, lo:hi] = flat[w][lo:hi]
        q0, q1 = p0[: hi - lo], p1[: hi - lo]
        key0 = flat[4][lo:hi].copy()
        key1 = flat[5][lo:hi].copy()
        for rnd in range(PHILOX_ROUNDS):
            if rnd:
                key0 += _W0
                key0 &= _MASK
                key1 += _W1
                key1 &= _MASK
            np.multiply(a0, _M0, out=q0)
            np.multiply(a2, _M1, out=q1)
            # (x0, x1, x2, x3) = (hi1 ^ x1 ^ k0, lo1, hi0 ^ x3 ^ k1, lo0)
            np.right_shift(q1, _U32, out=a0)
            a0 ^= a1
            a0 ^= key0
            np.bitwise_and(q1, _MASK, out=a1)
            np.right_shift(q0, _U32, out=a2)
            a2 ^= a3
            a2 ^= key1
            np.bitwise_and(q0, _MASK, out=a3)
    return out.reshape((4, *shape))


def philox4x32(
    c0: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    c3: ArrayLike,
    k0: ArrayLike,
    k1: ArrayLike,
) -> tuple[
    NDArray[np.uint32], NDArray[np.uint32], NDArray[np.uint32], NDArray[np.uint32]
]:
    """Philox4x32-10 of counters ``(c0, c1, c2, c3)`` under keys ``(k0, k1)``.

    Args:
        c0: Counter word 0 (integers, taken modulo 2**32); all arguments broadcast.
        c1: Counter word 1.
        c2: Counter word 2.
        c3: Counter word 3.
        k0: Key word 0.
        k1: Key word 1.

    Returns:
        The four output words, uint32 arrays of the broadcast shape.

    Raises:
        TypeError: If an argument is not of an integer (or bool) dtype.
    """
    out = _philox_u64(*(_counter(a) for a in (c0, c1, c2, c3, k0, k1)))
    return (
        out[0].astype(np.uint32),
        out[1].astype(np.uint32),
        out[2].astype(np.uint32),
        out[3].astype(np.uint32),
    )


def _key_words(key: ArrayLike) -> tuple[np.uint64, np.uint64]:
    """The two words of a key of shape (2,), as uint64 scalars."""
    k = _counter(key)
    if k.shape != (2,):
        raise ValueError(f"a key has shape (2,), got {k.shape}")
    return k[0], k[1]


def head_block(
    key: ArrayLike, swarm: ArrayLike, agent: ArrayLike, step: int, block: int = 0
) -> NDArray[np.uint32]:
    """The head blocks ``philox(c0=agent, c1=step, c2=block, c3=swarm)``.

    Word ``s % 4`` of block ``s // 4`` is the first word of variate ``s``.

    Args:
        key: The run's key, shape (2,) (:func:`draw_key`).
        swarm: Swarm indices (ints or an integer array), broadcast with ``agent``.
        agent: Agent indices within their swarms.
        step: The engine step (modulo 2**32).
        block: The head block index (``variate // 4``).

    Returns:
        uint32 array of shape ``(4, *shape)`` (``shape`` of the broadcast
        ``swarm``, ``agent``): its row ``w`` holds word ``w`` of every block.
    """
    k0, k1 = _key_words(key)
    b, i = np.broadcast_arrays(_counter(swarm), _counter(agent))
    t = _counter(step)
    c = _counter(block)
    return _philox_u64(i, t, c, b, k0, k1).astype(np.uint32)


# ---------------------------------------------------------------------------
# Uniforms, exp, log
# ---------------------------------------------------------------------------


def _sign(r: NDArray[np.uint32]) -> NDArray[np.float32]:
    """+1 or -1 (float32) from bit 8 of each word (a product, not a branch)."""
    return np.float32(1.0) - np.float32(2.0) * (
        (r >> np.uint32(8)) & np.uint32(1)
    ).astype(np.float32)


def uniform_f32(words: ArrayLike) -> NDArray[np.float32]:
    """float32 uniforms in [0, 1): ``(w >> 8) * 2**-24``, exact.

    Args:
        words: uint32 words (any integer dtype, taken modulo 2**32).

    Returns:
        float32 array of the words' shape.
    """
    w = _counter(words)
    return (w >> np.uint64(8)).astype(np.float32) * np.float32(TWO_M24)


def uniform_open(words: ArrayLike) -> NDArray[np.float64]:
    """float64 uniforms in (0, 1]: ``((w >> 8) + 1) * 2**-24``, exact.

    Args:
        words: uint32 words (any integer dtype, taken modulo 2**32).

    Returns:
        float64 array of the words' shape.
    """
    w = _counter(words)
    return ((w >> np.uint64(8)).astype(np.float64) + 1.0) * TWO_M24


def exp_neg(y: ArrayLike) -> NDArray[np.float64]:
    """``exp(y)`` for ``y <= 0``, the same bits on every platform.

    ``n = floor(y / ln 2 + 1/2)``, ``r = (y - n * LN2_HI) - n * LN2_LO`` (|r| <=
    ln(2)/2), a degree-13 Taylor polynomial of ``exp(r)`` in Horner form, scaled
    by ``2**n`` (exactly; rounded once where the result is subnormal). Within
    2 ulp of ``numpy.exp``; 0 for ``y < -745.5`` (and ``-inf``).

    Args:
        y: float64 values <= 0 (larger values are not supported: no overflow
            handling).

    Returns:
        float64 array of ``y``'s shape.
    """
    y = np.asarray(y, dtype=np.float64)
    under = y < EXP_NEG_MIN
    yc = np.where(under, 0.0, y)
    n = np.floor(yc * INV_LN2 + 0.5)
    r = (yc - n * LN2_HI) - n * LN2_LO
    p = np.full_like(r, EXP_COEFFS[0])
    for c in EXP_COEFFS[1:]:
        p = p * r + c
    return np.where(under, 0.0, np.ldexp(p, n.astype(np.int32)))


def log_unit(u: ArrayLike) -> NDArray[np.float64]:
    """``log(u)`` for ``0 < u <= 1``, the same bits on every platform.

    ``u = m * 2**e`` with ``m`` in [sqrt(1/2), sqrt(2)) (``frexp``, one exact
    doubling), ``f = m - 1`` (exact), ``s = f / (2 + f)``, and
    ``log(u) = e * LN2_HI - ((f*f/2 - (s * (f*f/2 + R(s²)) + e * LN2_LO)) - f)``
    with ``R`` the ``atanh`` series to ``s**20``. Within 2 ulp of ``numpy.log``.

    Args:
        u: float64 values in (0, 1] (subnormals included).

    Returns:
        float64 array of ``u``'s shape (0 where ``u == 1``).
    """
    u = np.asarray(u, dtype=np.float64)
    m, e = np.frexp(u)
    low = m < SQRT_HALF
    m = np.where(low, m * 2.0, m)
    k = e.astype(np.float64) - low
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    p = np.full_like(z, LOG_COEFFS[0])
    for c in LOG_COEFFS[1:]:
        p = p * z + c
    rr = p * z
    hfsq = 0.5 * f * f
    out: NDArray[np.float64] = k * LN2_HI - (
        (hfsq - (s * (hfsq + rr) + k * LN2_LO)) - f
    )
    return out


# ---------------------------------------------------------------------------
# Normals
# ---------------------------------------------------------------------------


def _continuation_word(
    w: NDArray[np.int64],
    b: NDArray[np.uint64],
    i: NDArray[np.uint64],
    t: NDArray[np.uint64],
    s: NDArray[np.uint64],
    k0: np.uint64,
    k1: np.uint64,
) -> NDArray[np.uint32]:
    """Word ``w`` of the continuation streams of variates ``s`` (1-d arrays)."""
    wu = w.astype(np.uint64)
    c2 = (((s + np.uint64(1)) << np.uint64(24)) | (wu >> np.uint64(2))) & _MASK
    blk = _philox_u64(i, t, c2, b, k0, k1)
    sel = (wu & np.uint64(3)).astype(np.intp)
    return np.choose(sel, blk).astype(np.uint32)


def _rejections(
    out: NDArray[np.float32],
    pos: NDArray[np.intp],
    r: NDArray[np.uint32],
    b: NDArray[np.uint64],
    i: NDArray[np.uint64],
    t: NDArray[np.uint64],
    s: NDArray[np.uint64],
    k0: np.uint64,
    k1: np.uint64,
) -> None:
    """Finish the draws at ``out[pos]`` whose first words ``r`` were rejected.

    The scalar algorithm on the shrinking set of pending draws: each keeps its
    own word ``r`` (or its tail state) and the index ``w`` of its next
    continuation word, so every draw consumes its own words in order.
    """
    w = np.zeros(pos.size, dtype=np.int64)
    tail = np.zeros(pos.size, dtype=bool)
    sign = _sign(r)
    while pos.size:
        done = np.zeros(pos.size, dtype=bool)
        # draws holding a word r: fast path, tail entry or wedge
        rm = np.flatnonzero(~tail)
        if rm.size:
            rr = r[rm]
            idx = (rr & np.uint32(0xFF)).astype(np.intp)
            rabs = rr >> np.uint32(9)
            x = rabs.astype(np.float32) * ZIG_WI[idx]
            sgn = _sign(rr)
            sign[rm] = sgn
            fast = rabs < ZIG_KI[idx]
            sel = rm[fast]
            out[pos[sel]] = x[fast] * sgn[fast]
            done[sel] = True
            tail[rm[~fast & (idx == 0)]] = True
            wedge = ~fast & (idx != 0)
            we = rm[wedge]
            if we.size:
                xw = x[wedge]
                iw = idx[wedge]
                args = (b[we], i[we], t[we], s[we], k0, k1)
                u = (_continuation_word(w[we], *args) >> np.uint32(8)).astype(
                    np.float64
                ) * TWO_M24
                xd = xw.astype(np.float64)
                acc = ZIG_FI[iw] + u * (ZIG_FI[iw - 1] - ZIG_FI[iw]) < exp_neg(
                    -0.5 * xd * xd
                )
                out[pos[we[acc]]] = xw[acc] * sgn[wedge][acc]
                done[we[acc]] = True
                rej = ~acc
                if rej.any():
                    wr = we[rej]
                    r[wr] = _continuation_word(
                        w[wr] + 1, b[wr], i[wr], t[wr], s[wr], k0, k1
                    )
                w[we] += 2
        # draws in the tail: one try with two words
        tm = np.flatnonzero(tail & ~done)
        if tm.size:
            args = (b[tm], i[tm], t[tm], s[tm], k0, k1)
            u1 = uniform_open(_continuation_word(w[tm], *args))
            u2 = uniform_open(_continuation_word(w[tm] + 1, *args))
            w[tm] += 2
            xx = -log_unit(u1) / ZIG_R
            yy = -log_unit(u2)
            acc = yy + yy > xx * xx
            ta = tm[acc]
            v = (ZIG_R + xx[acc]).astype(np.float32)
            out[pos[ta]] = v * sign[ta]
            done[ta] = True
        keep = ~done
        pos, r, w, tail, sign = pos[keep], r[keep], w[keep], tail[keep], sign[keep]
        b, i, t, s = b[keep], i[keep], t[keep], s[keep]


def normals(
    key: ArrayLike,
    swarm: ArrayLike,
    agent: ArrayLike,
    step: ArrayLike,
    variate: ArrayLike,
    first: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Standard normal float32 numbers of variate ``variate`` (the reference path).

    Args:
        key: The run's key, shape (2,) (:func:`draw_key`).
        swarm: Swarm indices; ``swarm``, ``agent``, ``step``, ``variate`` (and
            ``first``) are integers or integer arrays that broadcast together.
        agent: Agent indices within their swarms.
        step: Engine steps (modulo 2**32).
        variate: Variate indices, 0 to 254.
        first: The variates' first words, if the caller has them (word
            ``variate % 4`` of :func:`head_block`); computed when None.

    Returns:
        float32 array of the broadcast shape: the value of each (swarm, agent,
        step, variate), bit for bit that of ``streams_numba.normal``.

    Raises:
        TypeError: If an index or word is not of an integer (or bool) dtype.
        ValueError: If a variate is outside 0..254 or the key's shape is not (2,).
    """
    k0, k1 = _key_words(key)
    var = np.asarray(variate)
    if var.dtype.kind not in "iub":
        raise TypeError(f"variates must be integers, got dtype {var.dtype}")
    if var.size and (var.min() < 0 or var.max() > MAX_VARIATE):
        raise ValueError(f"variates run from 0 to {MAX_VARIATE}")
    parts = [_counter(swarm), _counter(agent), _counter(step), _counter(var)]
    if first is not None:
        parts.append(_counter(first))
    arrs = np.broadcast_arrays(*parts)
    shape = arrs[0].shape
    b, i, t, s = (a.ravel() for a in arrs[:4])
    if first is None:
        blk = _philox_u64(i, t, s >> np.uint64(2), b, k0, k1)
        r = np.choose((s & np.uint64(3)).astype(np.intp), blk).astype(np.uint32)
    else:
        r = arrs[4].ravel().astype(np.uint32)
    idx = (r & np.uint32(0xFF)).astype(np.intp)
    rabs = r >> np.uint32(9)
    x = rabs.astype(np.float32) * ZIG_WI[idx]
    out = x * _sign(r)
    pos = np.flatnonzero(rabs >= ZIG_KI[idx])
    if pos.size:
        _rejections(out, pos, r[pos], b[pos], i[pos], t[pos], s[pos], k0, k1)
    return out.reshape(shape)


def draw_key(rng: np.random.Generator) -> NDArray[np.uint32]:
    """A run's key from its generator: one ``random_raw`` output, low and high words.

    Args:
        rng: The run's generator (advanced by one raw draw).

    Returns:
        uint32 array ``[low, high]`` of shape (2,).
    """
    raw = int(rng.bit_generator.random_raw())
    return np.array([raw & 0xFFFFFFFF, (raw >> 32) & 0xFFFFFFFF], dtype=np.uint32)
