"""The engine's random streams: Philox4x32-10, the ziggurat, exp/log, numpy vs numba."""

import functools
import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from swarm_envs.core.engine import streams as S

# Random123's known answers (tests/kat_vectors, "philox4x32 10" lines):
# counter (4 words), key (2 words), output (4 words).
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    (
        (0xFFFFFFFF,) * 4,
        (0xFFFFFFFF,) * 2,
        (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD),
    ),
    (
        (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344),
        (0xA4093822, 0x299F31D0),
        (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1),
    ),
]

KEY = np.array([0x12345678, 0x9ABCDEF0], dtype=np.uint32)
TABLES = (S.ZIG_KI, S.ZIG_WI, S.ZIG_FI)


# ---------------------------------------------------------------------------
# numba helpers (compiled once per session, only where numba is installed)
# ---------------------------------------------------------------------------


@functools.cache
def _compiled():
    numba = pytest.importorskip("numba")
    from swarm_envs.core.engine import streams_numba as N

    ph, nor = N.philox4x32, N.normal

    @numba.njit
    def pick(a, b, c, d, j):
        if j == 0:
            return a
        if j == 1:
            return b
        if j == 2:
            return c
        return d

    @numba.njit
    def philox_many(c, k, out):
        for j in range(c.shape[1]):
            a, b, cc, d = ph(c[0, j], c[1, j], c[2, j], c[3, j], k[0, j], k[1, j])
            out[0, j] = a
            out[1, j] = b
            out[2, j] = cc
            out[3, j] = d

    @numba.njit
    def normals_many(
        key, swarm, agent, step, variate, first, use_first, out, ki, wi, fi
    ):
        k0, k1 = key[0], key[1]
        for j in range(out.size):
            if use_first:
                w = first[j]
            else:
                a, b, c, d = ph(agent[j], step[j], variate[j] // 4, swarm[j], k0, k1)
                w = pick(a, b, c, d, variate[j] % 4)
            out[j] = nor(w, k0, k1, swarm[j], agent[j], step[j], variate[j], ki, wi, fi)

    @numba.njit
    def fill(key, swarm, step, n_agents, out, blocks, ki, wi, fi):
        # 4 variates per agent from one head block (the engine's use)
        k0, k1 = key[0], key[1]
        N.head_blocks(blocks, k0, k1, swarm, 0, step, 0)
        for i in range(n_agents):
            for v in range(4):
                out[4 * i + v] = nor(
                    blocks[v, i], k0, k1, swarm, i, step, v, ki, wi, fi
                )

    @numba.njit
    def unary(x, which, out):
        for j in range(x.size):
            if which == 0:
                out[j] = N.exp_neg(x[j])
            else:
                out[j] = N.log_unit(x[j])

    @numba.njit
    def uniforms(w, out32, out64):
        for j in range(w.size):
            out32[j] = N.uniform_f32(w[j])
            out64[j] = N.uniform_open(w[j])

    @numba.njit
    def odd_types(n, k0, k1):
        # int64 counters beyond 2**32 and int32 keys: taken modulo 2**32 when inlined
        out = np.empty((4, n), dtype=np.uint32)
        for j in range(n):
            big = np.int64(j) + (np.int64(1) << 33) * 3
            a, b, c, d = ph(big, -j, np.int32(7), np.uint64(j), k0, k1)
            out[0, j] = a
            out[1, j] = b
            out[2, j] = c
            out[3, j] = d
        return out

    @numba.njit(parallel=True)
    def prange_normals(key, swarm, step, n_agents, out, ki, wi, fi):
        # the engine's use: per agent inside prange, 2 variates of one head block
        k0, k1 = key[0], key[1]
        for i in numba.prange(n_agents):
            w0, w1, _w2, _w3 = ph(i, step, 0, swarm, k0, k1)
            out[i, 0] = nor(w0, k0, k1, swarm, i, step, 0, ki, wi, fi)
            out[i, 1] = nor(w1, k0, k1, swarm, i, step, 1, ki, wi, fi)

    return {
        "N": N,
        "prange_normals": prange_normals,
        "philox_many": philox_many,
        "normals_many": normals_many,
        "fill": fill,
        "unary": unary,
        "uniforms": uniforms,
        "odd_types": odd_types,
    }


def _have_numba():
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _normals_of(key, swarm, agent, step, variate, first=None):
    """Normals of broadcast index arrays: numba where installed, else numpy."""
    b, i, t, s = (
        np.ascontiguousarray(a, dtype=np.int64).ravel()
        for a in np.broadcast_arrays(swarm, agent, step, variate)
    )
    if not _have_numba():
        out = np.empty(b.size, dtype=np.float32)
        for lo in range(0, b.size, 1 << 20):
            sl = slice(lo, lo + (1 << 20))
            f = None if first is None else first[sl]
            out[sl] = S.normals(key, b[sl], i[sl], t[sl], s[sl], first=f)
        return out
    k = _compiled()
    out = np.empty(b.size, dtype=np.float32)
    f = np.zeros(b.size, np.uint32) if first is None else first
    k["normals_many"](key, b, i, t, s, f, first is not None, out, *TABLES)
    return out


def _many_normals(n, key=KEY, swarm=0, step=0):
    """``n`` normals (n % 4 == 0): agents 0..n/4-1, variates 0..3 of each."""
    n_agents = n // 4
    if not _have_numba():
        agents = np.repeat(np.arange(n_agents), 4)
        variates = np.tile(np.arange(4), n_agents)
        return _normals_of(key, swarm, agents, step, variates)
    k = _compiled()
    out = np.empty(n, dtype=np.float32)
    blocks = np.empty((4, n_agents), dtype=np.uint32)
    k["fill"](key, swarm, step, n_agents, out, blocks, *TABLES)
    return out


def _forced_first_words(rng, n_tail, n_wedge):
    """First words that miss the fast path: tail (layer 0) and wedge words."""
    ki = S.ZIG_KI.astype(np.int64)
    tail = rng.integers(ki[0], 2**23, n_tail)
    tail_words = (tail << 9) | (rng.integers(0, 2, n_tail) << 8)
    idx = rng.integers(1, 256, n_wedge)
    rabs = rng.integers(ki[idx], 2**23)
    wedge_words = (rabs << 9) | (rng.integers(0, 2, n_wedge) << 8) | idx
    return np.concatenate([tail_words, wedge_words]).astype(np.uint32)


# ---------------------------------------------------------------------------
# Philox4x32-10
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("counter", "key", "expected"), KAT)
def test_philox_known_answers_numpy(counter, key, expected):
    out = S.philox4x32(*counter, *key)
    assert tuple(int(w) for w in out) == expected
    assert all(w.dtype == np.uint32 for w in out)


def test_philox_known_answers_numpy_vectorised_and_broadcast():
    c = np.array([k[0] for k in KAT], dtype=np.uint32).T
    k = np.array([k[1] for k in KAT], dtype=np.uint32).T
    out = np.array(S.philox4x32(*c, *k))
    assert np.array_equal(out, np.array([k[2] for k in KAT], dtype=np.uint32).T)
    # broadcasting a scalar counter word against arrays
    many = S.philox4x32(np.arange(5), 0, 0, 0, 0, 0)
    assert many[0].shape == (5,)
    assert int(many[0][0]) == KAT[0][2][0]


@pytest.mark.parametrize(("counter", "key", "expected"), KAT)
def test_philox_known_answers_numba(counter, key, expected):
    k = _compiled()
    # from Python (the compiled uint32 signature)
    assert tuple(int(w) for w in k["N"].philox4x32(*counter, *key)) == expected
    # inlined in compiled code
    c = np.array(counter, dtype=np.uint32).reshape(4, 1)
    kk = np.array(key, dtype=np.uint32).reshape(2, 1)
    out = np.empty((4, 1), dtype=np.uint32)
    k["philox_many"](c, kk, out)
    assert tuple(int(w) for w in out[:, 0]) == expected


def test_philox_numpy_and_numba_agree_on_random_counters():
    k = _compiled()
    rng = np.random.default_rng(1)
    n = 100_000
    words = rng.integers(0, 2**32, (6, n), dtype=np.uint32)
    words[:, :8] = [[0], [0xFFFFFFFF], [1], [0x80000000], [0], [0xFFFFFFFF]]
    ref = np.array(S.philox4x32(*words))
    out = np.empty((4, n), dtype=np.uint32)
    k["philox_many"](words[:4], words[4:], out)
    assert np.array_equal(ref, out)
    # counters of other integer types inside compiled code: modulo 2**32
    j = np.arange(1000, dtype=np.int64)
    odd = k["odd_types"](1000, np.int32(-5), np.uint32(9))
    ref = S.philox4x32(j + 3 * 2**33, -j, 7, j, -5, 9)
    assert np.array_equal(odd, np.array(ref))


def test_philox_counters_are_taken_modulo_2_32_and_checked():
    a = S.philox4x32(5, 2**32 + 7, -1, 0, 1, 2)
    b = S.philox4x32(5, 7, 2**32 - 1, 0, 1, 2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    with pytest.raises(TypeError):
        S.philox4x32(0.5, 0, 0, 0, 0, 0)


def test_head_block_layout():
    agents = np.arange(10)
    hb = S.head_block(KEY, 3, agents, 11, block=2)
    assert hb.shape == (4, 10) and hb.dtype == np.uint32
    ref = np.array(S.philox4x32(agents, 11, 2, 3, KEY[0], KEY[1]))
    assert np.array_equal(hb, ref)
    # per-agent swarms broadcast
    hb2 = S.head_block(KEY, np.array([3, 4]), np.array([1, 1]), 11, 2)
    assert np.array_equal(hb2[:, 0], hb[:, 1])
    assert not np.array_equal(hb2[:, 1], hb[:, 1])


def test_numba_head_blocks_match_numpy():
    k = _compiled()
    out = np.empty((4, 5000), dtype=np.uint32)
    k["N"].head_blocks(out, KEY[0], KEY[1], 2, 100, 2**32 + 9, 3)
    assert np.array_equal(out, S.head_block(KEY, 2, np.arange(100, 5100), 9, 3))


# ---------------------------------------------------------------------------
# exp, log, uniforms
# ---------------------------------------------------------------------------


def _ulps(a, b):
    """Distance in ulps of float64 arrays of one sign."""
    return np.abs(a.view(np.int64) - b.view(np.int64))


def _exp_inputs(rng):
    return np.concatenate(
        [
            -rng.random(400_000) * 746.0,
            -rng.random(300_000) * 8.0,
            -rng.random(100_000) * 1e-6,
            -np.ldexp(rng.random(100_000), -rng.integers(20, 1070, 100_000)),
            -708.4 - rng.random(99_000) * 37.0,
            [0.0, -0.0, -5e-324, -1e-300, -1e-16, -0.5 * math.log(2)],
            [-0.5 * math.log(2) * (1 + 1e-15), -745.0, -745.13, -745.2, -745.5],
            [-745.6, -800.0, -1e300, -np.inf, -708.3964, -708.4, -709.0],
        ]
    )


def _log_inputs(rng):
    u = np.concatenate(
        [
            rng.random(400_000),
            np.ldexp(rng.random(200_000) + 0.5, -rng.integers(0, 1075, 200_000)),
            1.0 - rng.random(100_000) * 1e-6,
            (np.arange(1, 2**17) * 2.0**-24),
            1.0 - np.arange(1, 200_000) * 2.0**-53,
            [1.0, 0.5, 2.0**-24, 5e-324, 1e-310, 2.0**-1022, 1 - 2**-53],
            [S.SQRT_HALF, np.nextafter(S.SQRT_HALF, 0), np.nextafter(S.SQRT_HALF, 1)],
        ]
    )
    return u[u > 0]


def test_exp_neg_within_2_ulp_of_numpy():
    y = _exp_inputs(np.random.default_rng(2))
    got = S.exp_neg(y)
    ref = np.exp(y)
    assert _ulps(got, ref).max() <= 2
    assert S.exp_neg(0.0) == 1.0 and S.exp_neg(-0.0) == 1.0
    assert S.exp_neg(-np.inf) == 0.0 and S.exp_neg(-746.0) == 0.0
    assert S.exp_neg(y).dtype == np.float64 and S.exp_neg(
        y[:1000].reshape(-1, 5)
    ).shape == (200, 5)


def test_log_unit_within_2_ulp_of_numpy():
    u = _log_inputs(np.random.default_rng(3))
    got = S.log_unit(u)
    ref = np.log(u)
    assert _ulps(got, ref).max() <= 2
    assert S.log_unit(1.0) == 0.0
    assert S.log_unit(2.0**-24) == -24 * math.log(2)


def test_exp_log_numpy_and_numba_agree():
    k = _compiled()
    rng = np.random.default_rng(4)
    for which, x in ((0, _exp_inputs(rng)), (1, _log_inputs(rng))):
        out = np.empty_like(x)
        k["unary"](x, which, out)
        ref = S.exp_neg(x) if which == 0 else S.log_unit(x)
        assert np.array_equal(out.view(np.int64), ref.view(np.int64))
    # the compiled signatures from Python
    for y in (0.0, -1e-300, -0.3, -745.2, -745.6, -np.inf):
        assert k["N"].exp_neg(y) == S.exp_neg(y)
    for u in (1.0, 2.0**-24, 5e-324, 0.75):
        assert k["N"].log_unit(u) == S.log_unit(u)


def test_uniforms():
    w = np.array([0, 255, 256, 0xFFFFFF00, 0xFFFFFFFF], dtype=np.uint32)
    u32 = S.uniform_f32(w)
    u64 = S.uniform_open(w)
    assert u32.dtype == np.float32 and u64.dtype == np.float64
    assert list(u32) == [0.0, 0.0, 2.0**-24, 1 - 2.0**-24, 1 - 2.0**-24]
    assert list(u64) == [2.0**-24, 2.0**-24, 2.0**-23, 1.0, 1.0]


def test_uniforms_numpy_and_numba_agree():
    k = _compiled()
    w = np.random.default_rng(5).integers(0, 2**32, 1_000_000, dtype=np.uint32)
    w[:4] = [0, 255, 256, 0xFFFFFFFF]
    o32 = np.empty(w.size, np.float32)
    o64 = np.empty(w.size, np.float64)
    k["uniforms"](w, o32, o64)
    assert np.array_equal(o32.view(np.uint32), S.uniform_f32(w).view(np.uint32))
    assert np.array_equal(o64.view(np.uint64), S.uniform_open(w).view(np.uint64))
    assert k["N"].uniform_f32(np.uint32(0xFFFFFFFF)) == np.float32(1 - 2.0**-24)
    assert k["N"].uniform_open(np.uint32(0)) == 2.0**-24


# ---------------------------------------------------------------------------
# Tables and the normal transform
# ---------------------------------------------------------------------------


def test_ziggurat_tables():
    ki, wi, fi = TABLES
    assert (ki.dtype, wi.dtype, fi.dtype) == (np.uint32, np.float32, np.float64)
    assert not (ki.flags.writeable or wi.flags.writeable or fi.flags.writeable)
    x = wi.astype(np.float64) * 2.0**23  # x[i] for i >= 1
    assert ki[1] == 0 and fi[0] == 1.0
    assert np.all(np.diff(x[1:]) > 0) and np.all(np.diff(fi) < 0)
    assert abs(x[255] - S.ZIG_R) < 1e-6
    assert np.allclose(fi[1:], np.exp(-0.5 * x[1:] ** 2), rtol=1e-6)
    # every layer (top one included) and the base strip have area V
    areas = x[1:] * (fi[:-1] - fi[1:])
    assert np.allclose(areas, S.ZIG_V, rtol=1e-6)
    assert math.isclose(x[0] * fi[255], S.ZIG_V, rel_tol=1e-6)
    # fast-path thresholds: floor(2**23 x[i-1] / x[i]) (here from the float32
    # widths, so within 1), so an accepted x lies below x[i-1]
    assert np.abs(ki[2:] - np.floor(2.0**23 * x[1:-1] / x[2:])).max() <= 1
    assert abs(int(ki[0]) - math.floor(2.0**23 * S.ZIG_R / x[0])) <= 1
    assert np.all((ki[2:] - 1.0) * x[2:] / 2.0**23 <= x[1:-1] * (1 + 1e-7))
    fast = ki.astype(np.float64).sum() / 2.0**31
    assert 0.985 < fast < 0.995


def test_tables_and_stream_are_pinned():
    # A trajectory depends on config + seed + package version only: any change
    # to the tables or the streams changes these digests (and needs a version
    # note). Recorded when the streams were written.
    h = hashlib.sha256()
    for t in TABLES:
        h.update(t.tobytes())
    assert h.hexdigest() == TABLES_DIGEST
    z = S.normals(
        np.array([1, 2], np.uint32),
        np.arange(2)[:, None, None, None],
        np.arange(500)[None, :, None, None],
        np.arange(3)[None, None, :, None],
        np.arange(6)[None, None, None, :],
    )
    assert z.shape == (2, 500, 3, 6)
    assert hashlib.sha256(z.tobytes()).hexdigest() == NORMALS_DIGEST


TABLES_DIGEST = "9bc20a3634c57fce58fdcb35beff3905f780c05eda218a87f42fb14971f8b484"
NORMALS_DIGEST = "066f333733db62e529c1ff9c25ffa6b594eafeef392a9533f55e1554d69b713f"


def _reference_normal(key, b, i, t, s, first=None):
    """The normal transform as specified, one draw, in plain Python."""
    k0, k1 = int(key[0]), int(key[1])

    def block(c2):
        return [int(w) for w in S.philox4x32(i, t, c2, b, k0, k1)]

    def word(w):
        return block(((s + 1) << 24) | (w // 4))[w % 4]

    r = block(s // 4)[s % 4] if first is None else int(first)
    ki, wi, fi = TABLES
    w = 0
    while True:
        idx, neg, rabs = r & 0xFF, bool(r & 0x100), r >> 9
        x = np.float32(rabs) * wi[idx]
        if rabs < ki[idx]:
            return -x if neg else x
        if idx == 0:
            while True:
                u1 = ((word(w) >> 8) + 1) * 2.0**-24
                u2 = ((word(w + 1) >> 8) + 1) * 2.0**-24
                w += 2
                xx = -float(S.log_unit(u1)) / S.ZIG_R
                yy = -float(S.log_unit(u2))
                if yy + yy > xx * xx:
                    v = np.float32(S.ZIG_R + xx)
                    return -v if neg else v
        u = (word(w) >> 8) * 2.0**-24
        xd = float(x)
        if fi[idx] + u * (fi[idx - 1] - fi[idx]) < float(S.exp_neg(-0.5 * xd * xd)):
            return -x if neg else x
        r = word(w + 1)
        w += 2


def test_normals_follow_the_specified_word_sequence():
    rng = np.random.default_rng(6)
    first = _forced_first_words(rng, 150, 450)
    n = first.size
    b = rng.integers(0, 5, n)
    i = rng.integers(0, 2**32, n)
    t = rng.integers(0, 2**32, n)
    s = rng.integers(0, 255, n)
    got = S.normals(KEY, b, i, t, s, first=first)
    ref = [_reference_normal(KEY, *map(int, a)) for a in zip(b, i, t, s, first)]
    assert np.array_equal(
        got.view(np.uint32), np.array(ref, np.float32).view(np.uint32)
    )
    # without first words (mostly the fast path), head blocks computed inside
    got = S.normals(KEY, b[:300], i[:300], t[:300], s[:300])
    ref = [_reference_normal(KEY, *map(int, a)) for a in zip(b, i, t, s)][:300]
    assert np.array_equal(
        got.view(np.uint32), np.array(ref, np.float32).view(np.uint32)
    )


def test_normals_api():
    agents = np.arange(1000)
    z = S.normals(KEY, 1, agents, 5, 6)
    assert z.shape == (1000,) and z.dtype == np.float32
    hb = S.head_block(KEY, 1, agents, 5, block=1)
    assert np.array_equal(S.normals(KEY, 1, agents, 5, 6, first=hb[2]), z)
    # the step wraps at 2**32
    assert np.array_equal(S.normals(KEY, 1, agents, 5 + 2**32, 6), z)
    assert np.array_equal(
        S.normals(KEY, 1, agents, -1, 6), S.normals(KEY, 1, agents, 2**32 - 1, 6)
    )
    # broadcasting over 2-d index arrays
    z2 = S.normals(KEY, np.arange(2)[:, None], agents[None, :], 5, 6)
    assert z2.shape == (2, 1000) and np.array_equal(z2[1], z)
    assert S.normals(KEY, 0, np.arange(0), 0, 0).shape == (0,)
    for bad in (-1, 255):
        with pytest.raises(ValueError, match="variates"):
            S.normals(KEY, 0, agents, 0, bad)
    with pytest.raises(ValueError, match="shape"):
        S.normals(np.arange(3), 0, agents, 0, 0)


def test_forced_tail_words_give_the_normal_tail():
    rng = np.random.default_rng(7)
    n = 100_000 if _have_numba() else 20_000
    first = _forced_first_words(rng, n, 0)
    z = _normals_of(KEY, 0, np.arange(n), 3, 1, first=first)
    a = np.abs(z.astype(np.float64))
    assert a.min() >= np.float32(S.ZIG_R)
    # |Z| given |Z| > R
    sf_r = stats.norm.sf(S.ZIG_R)
    res = stats.kstest(a, lambda x: 1 - stats.norm.sf(x) / sf_r)
    assert res.pvalue > 1e-4
    assert abs(np.mean(z < 0) - 0.5) < 5 * 0.5 / math.sqrt(n)


def test_normals_numpy_and_numba_agree_with_rejections():
    k = _compiled()
    rng = np.random.default_rng(8)
    n = 1_000_000
    b = rng.integers(0, 2**32, n, dtype=np.int64)
    i = rng.integers(0, 2**32, n, dtype=np.int64)
    t = rng.integers(0, 2**32, n, dtype=np.int64)
    s = rng.integers(0, 255, n, dtype=np.int64)
    b[:1000], i[:1000], t[:1000], s[:1000] = 0, np.arange(1000), 0, 0
    # natural first words (head blocks inside), ~1.2 % rejections
    ref = S.normals(KEY, b, i, t, s)
    out = np.empty(n, np.float32)
    k["normals_many"](KEY, b, i, t, s, np.zeros(n, np.uint32), False, out, *TABLES)
    assert np.array_equal(out.view(np.uint32), ref.view(np.uint32))
    # forced rejections: tail and wedge first words, plus natural ones
    m = 300_000
    first = np.concatenate(
        [_forced_first_words(rng, 50_000, 150_000), rng.integers(0, 2**32, 100_000)]
    ).astype(np.uint32)
    ref = S.normals(KEY, b[:m], i[:m], t[:m], s[:m], first=first)
    out = np.empty(m, np.float32)
    k["normals_many"](KEY, b[:m], i[:m], t[:m], s[:m], first, True, out, *TABLES)
    assert np.array_equal(out.view(np.uint32), ref.view(np.uint32))
    assert np.abs(ref[:50_000]).min() >= np.float32(S.ZIG_R)  # the tail was taken
    # and from Python through the compiled signature
    N = k["N"]
    for j in range(0, m, 997):
        v = N.normal(first[j], KEY[0], KEY[1], b[j], i[j], t[j], s[j], *TABLES)
        assert np.float32(v).view(np.uint32) == ref[j].view(np.uint32)


def test_numba_in_prange_and_one_signature_each():
    k = _compiled()
    n = 50_000
    out = np.empty((n, 2), np.float32)
    k["prange_normals"](KEY, 3, 2**32 + 4, n, out, *TABLES)
    ref = S.normals(KEY, 3, np.arange(n)[:, None], 4, np.arange(2)[None, :])
    assert np.array_equal(out.view(np.uint32), ref.view(np.uint32))
    # compiled callers inline the functions (or call the one signature)
    _normals_of(KEY, 0, np.arange(10), 0, 0)
    N = k["N"]
    for f in (
        N.philox4x32,
        N.normal,
        N.uniform_f32,
        N.uniform_open,
        N.exp_neg,
        N.log_unit,
        N.head_blocks,
        N._normal_slow,
    ):
        assert len(f.signatures) == 1, f


# ---------------------------------------------------------------------------
# Distribution and independence
# ---------------------------------------------------------------------------


def test_normal_distribution():
    n = 10_000_000
    z = _many_normals(n).astype(np.float64)
    assert np.isfinite(z).all()
    res = stats.kstest(z, "norm")
    assert res.pvalue > 1e-4, res
    m = z.mean()
    c = z - m
    var = np.mean(c * c)
    skew = np.mean(c**3) / var**1.5
    kurt = np.mean(c**4) / var**2 - 3.0
    assert abs(m) < 5 / math.sqrt(n)
    assert abs(var - 1) < 5 * math.sqrt(2 / n)
    assert abs(skew) < 5 * math.sqrt(6 / n)
    assert abs(kurt) < 5 * math.sqrt(24 / n)
    # tails, beyond the base strip's edge included: counts within 5 sd
    a = np.abs(z)
    for c_ in (2.0, 3.5, S.ZIG_R, 4.5):
        p = 2 * stats.norm.sf(c_)
        count = np.count_nonzero(a > c_)
        assert abs(count - n * p) < 5 * math.sqrt(n * p * (1 - p)) + 1, c_
    # fine equiprobable bins (the wedges' shapes)
    counts = np.bincount(np.minimum((stats.norm.cdf(z) * 2000).astype(np.int64), 1999))
    assert stats.chisquare(counts).pvalue > 1e-4
    assert abs(np.mean(z < 0) - 0.5) < 5 * 0.5 / math.sqrt(n)


def test_uniform_distribution():
    n = 4_000_000
    words = S.head_block(KEY, 0, np.arange(n // 4), 0).ravel()
    u = S.uniform_f32(words)
    assert u.min() >= 0 and u.max() < 1
    assert stats.kstest(u, "uniform").pvalue > 1e-4
    uo = S.uniform_open(words)
    assert uo.min() > 0 and uo.max() <= 1
    assert stats.kstest(uo, "uniform").pvalue > 1e-4
    counts = np.bincount((u * 1024).astype(np.int64), minlength=1024)
    assert stats.chisquare(counts).pvalue > 1e-4


def _assert_uncorrelated(a, b):
    n = a.size
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / math.sqrt(n)
    assert abs(np.corrcoef(a * a, b * b)[0, 1]) < 5 / math.sqrt(n)
    assert abs(np.corrcoef(np.abs(a), np.sign(b))[0, 1]) < 5 / math.sqrt(n)


N_CORR = 1_000_000


@pytest.mark.parametrize(
    "other",
    [
        "adjacent agent",
        "variates 0 and 1",
        "variates 3 and 4",
        "consecutive steps",
        "other swarm",
        "key bit 0",
        "key bit 63",
        "key bit 17",
    ],
)
def test_independence(other):
    agents = np.arange(N_CORR, dtype=np.int64)
    base = dict(key=KEY, swarm=0, agent=agents, step=7, variate=0)
    alt = dict(base)
    if other == "adjacent agent":
        alt["agent"] = agents + 1
    elif other == "variates 0 and 1":
        alt["variate"] = 1
    elif other == "variates 3 and 4":
        base["variate"], alt["variate"] = 3, 4
    elif other == "consecutive steps":
        alt["step"] = 8
    elif other == "other swarm":
        alt["swarm"] = 1
    else:
        bit = int(other.split()[-1])
        key = KEY.copy()
        key[bit // 32] ^= np.uint32(1 << (bit % 32))
        alt["key"] = key
    _assert_uncorrelated(
        _normals_of(
            base["key"], base["swarm"], base["agent"], base["step"], base["variate"]
        ),
        _normals_of(
            alt["key"], alt["swarm"], alt["agent"], alt["step"], alt["variate"]
        ),
    )


# ---------------------------------------------------------------------------
# Keys, and the numpy module without numba
# ---------------------------------------------------------------------------


def test_draw_key():
    rng = np.random.default_rng(2024)
    raw = int(np.random.default_rng(2024).bit_generator.random_raw())
    key = S.draw_key(rng)
    assert key.dtype == np.uint32 and key.shape == (2,)
    assert int(key[0]) == raw & 0xFFFFFFFF and int(key[1]) == raw >> 32
    assert not np.array_equal(S.draw_key(rng), key)  # the generator advanced


_NO_NUMBA = """
import sys
sys.modules["numba"] = None
import numpy as np
from swarm_envs.core.engine import streams
assert "numba" not in [m for m in sys.modules if sys.modules[m] is not None]
try:
    import swarm_envs.core.engine.streams_numba
except ImportError:
    pass
else:
    raise SystemExit("streams_numba imported without numba")
z = streams.normals(np.array([5, 6], np.uint32), 1, np.arange(20000), 3, 2)
sys.stdout.write(z.tobytes().hex())
"""


def test_numpy_streams_work_without_numba():
    proc = subprocess.run(
        [sys.executable, "-c", _NO_NUMBA], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    z = S.normals(np.array([5, 6], np.uint32), 1, np.arange(20000), 3, 2)
    assert proc.stdout == z.tobytes().hex()
