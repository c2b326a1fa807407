"""Random streams, threads, substeps and the non-box domain hook of the core step."""

import hashlib
import pickle

import numpy as np
import pytest

from swarm_envs.core import Box, Swarm


def _golden_run(**kwargs):
    box = Box([0.0, -1.0], [2.0, 0.5])
    rng = np.random.default_rng(2016)
    x0 = box.sample_uniform(rng, (2, 300))
    act = rng.random((2, 300)) < 0.8
    s = Swarm(box, x0, act, **kwargs)
    for _ in range(25):
        d = 0.05 + rng.random((2, 300))
        v = rng.normal(size=(2, 300, 2))
        s.step(rng, 0.01, d, v, None, k=0.0)
    return s


def test_single_stream_reproduces_the_v0_trajectory_bit_for_bit():
    # Digest recorded with the step of the previous release (before streams were
    # added); float64, drift, passive agents and walls crossed on both axes.
    s = _golden_run()
    digest = hashlib.sha256(s.positions.tobytes()).hexdigest()
    assert digest == "a61d1bac072bb61d076467a84682760b96136536b9f393881c75e68fc94e7ab1"
    # threads has no effect on the single stream
    assert np.array_equal(_golden_run(threads=2).positions, s.positions)


def _chunked_run(threads, steps=20, chunk_size=1000, dtype=np.float32):
    box = Box.unit(2)
    rng = np.random.default_rng(7)
    x0 = box.sample_uniform(rng, (3, 2500))
    act = rng.random((3, 2500)) < 0.9
    s = Swarm(
        box, x0, act, dtype, streams="chunked", threads=threads, chunk_size=chunk_size
    )
    d = 0.1 + 0.3 * rng.random((3, 2500))
    v = rng.normal(size=(3, 2500, 2))
    h = 5 * rng.random((3, 2500))
    for _ in range(steps):
        s.step(rng, 0.01, d, v, h, k=3.0)
    return s


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_chunked_trajectories_do_not_depend_on_the_thread_count(dtype):
    one = _chunked_run(1, dtype=dtype)
    two = _chunked_run(2, dtype=dtype)
    assert one.n_chunks == 8
    assert np.array_equal(one.positions, two.positions)
    assert np.array_equal(one.active, two.active)
    assert 0.05 < (~one.active).mean() < 0.95  # switching really happened
    assert Box.unit(2).contains(one.positions).all()
    # ... but they do depend on the chunking (documented)
    other = _chunked_run(2, chunk_size=999, dtype=dtype)
    assert not np.array_equal(one.positions, other.positions)


def test_chunks_draw_independent_noise():
    box = Box.unit(2)
    x0 = np.full((1, 4000, 2), 0.5)
    s = Swarm(box, x0, streams="chunked", threads=2, chunk_size=1000)
    s.step(np.random.default_rng(0), 1e-4, 1.0)
    z = (s.positions[0] - 0.5) / np.sqrt(2e-4)
    blocks = z[:, 0].reshape(4, 1000)
    assert not np.allclose(blocks[0], blocks[1])
    c = np.corrcoef(blocks)
    assert np.abs(c[~np.eye(4, dtype=bool)]).max() < 0.15  # 1000 pairs: sd 0.03
    # a single chunk draws from the passed generator directly
    t = Swarm(box, x0[:, :500], streams="chunked")
    assert t.n_chunks == 1


def test_chunked_step_has_the_right_law():
    box = Box.unit(2)
    n = 200_000
    x0 = np.full((1, n, 2), 0.5)
    dt, d, a = 1e-3, 0.5, np.array([3.0, -2.0])
    s = Swarm(box, x0, streams="chunked", threads=2)
    s.step(np.random.default_rng(1), dt, d, drift=np.broadcast_to(a, (1, n, 2)))
    disp = s.positions[0] - 0.5  # RMS 0.022: no wall is reached
    np.testing.assert_allclose(disp.mean(0), a * dt, atol=4 * d * np.sqrt(2 * dt / n))
    np.testing.assert_allclose(disp.var(0), 2 * d**2 * dt, rtol=0.02)
    assert abs(np.corrcoef(disp.T)[0, 1]) < 0.01
    # switching: active -> passive with 1 - exp(-H dt), passive -> active 1 - exp(-k dt)
    act = np.zeros((1, n), bool)
    act[0, : n // 2] = True
    s = Swarm(box, x0, act, streams="chunked", threads=2)
    s.step(np.random.default_rng(2), 0.1, 0.0, switching=3.0, k=0.5)
    for part, p in ((slice(0, n // 2), 1 - np.exp(-0.3)), (slice(n // 2, n), None)):
        frac = (~s.active[0, part]).mean() if p else s.active[0, part].mean()
        p = p or 1 - np.exp(-0.05)
        assert abs(frac - p) < 4 * np.sqrt(p * (1 - p) / (n // 2))
    np.testing.assert_array_equal(s.positions, x0)  # D = 0: nobody moved


def test_chunked_reflection_is_exact_for_long_moves():
    box = Box([0.0, 1.0], [1.0, 3.0])
    x0 = np.tile([0.5, 2.0], (1, 6, 1))
    act = np.array([[True, False, True, True, True, True]])
    s = Swarm(box, x0, act, streams="chunked")
    v = np.zeros((1, 6, 2))
    v[0, :, 0] = [0.3, 9.0, 2.3, -0.7, -2.6, 0.0]  # agent 1 is passive
    v[0, :, 1] = [1.5, 0.0, 0.0, -1.5, 0.0, 4.5]  # mirrors, and folds (2.3, -2.6, 4.5)
    s.step(np.random.default_rng(0), 1.0, 0.0, drift=v)
    np.testing.assert_allclose(s.positions[0, :, 0], [0.8, 0.5, 0.8, 0.2, 0.1, 0.5])
    np.testing.assert_allclose(s.positions[0, :, 1], [2.5, 2.0, 2.0, 1.5, 2.0, 2.5])
    ref = Swarm(box, x0, act)
    ref.step(np.random.default_rng(0), 1.0, 0.0, drift=v)
    np.testing.assert_allclose(s.positions, ref.positions, atol=1e-12)


@pytest.mark.parametrize("streams", ["single", "chunked"])
def test_held_substeps_keep_the_law_of_the_step(streams):
    # With D held, s substeps of dt/s give the same Gaussian as one step of dt.
    box = Box.unit(1)
    n = 100_000
    x0 = np.full((1, n, 1), 0.5)
    s = Swarm(box, x0, streams=streams)
    s.step(np.random.default_rng(3), 4e-3, 0.5, substeps=4)
    assert s.time == 4e-3
    disp = s.positions[0, :, 0] - 0.5
    assert abs(disp.var() / (2 * 0.25 * 4e-3) - 1) < 0.02
    kurt = (disp**4).mean() / disp.var() ** 2
    assert abs(kurt - 3) < 0.1


class SegmentDomain:
    """A fake non-box domain: the unit square, recording the moves it reflects."""

    is_box = False
    dim = 2

    def __init__(self):
        self.calls = []

    def contains(self, x):
        x = np.asarray(x)
        return np.all((x >= 0) & (x <= 1), axis=-1)

    def reflect_segment(self, start, end, out=None):
        self.calls.append((start.copy(), end.copy()))
        res = np.clip(end, 0.0, 1.0) if out is None else np.clip(end, 0.0, 1.0, out=out)
        return res


@pytest.mark.parametrize("streams", ["single", "chunked"])
def test_non_box_domains_reflect_the_moves_of_the_moving_agents(streams):
    dom = SegmentDomain()
    rng = np.random.default_rng(0)
    x0 = rng.random((2, 50, 2))
    act = rng.random((2, 50)) < 0.6
    s = Swarm(dom, x0, act, streams=streams)
    v = np.zeros((2, 50, 2))
    v[..., 0] = 0.3
    s.step(np.random.default_rng(1), 1.0, 0.0, drift=v)
    ((start, end),) = dom.calls
    np.testing.assert_allclose(start, x0[act])  # only the moving agents
    np.testing.assert_allclose(end, x0[act] + [0.3, 0.0])
    np.testing.assert_allclose(s.positions[act], np.clip(x0[act] + [0.3, 0], 0, 1))
    np.testing.assert_array_equal(s.positions[~act], x0[~act])


def test_box_domains_never_call_reflect_segment():
    class Trap(Box):
        def reflect_segment(self, *a, **k):  # pragma: no cover - must not run
            raise AssertionError("reflect_segment called for a box")

    box = Trap([0.0, 0.0], [1.0, 1.0])
    for streams in ("single", "chunked"):
        s = Swarm(box, np.full((10, 2), 0.5), streams=streams)
        s.step(np.random.default_rng(0), 0.1, 1.0)


def test_chunked_swarm_pickles_and_continues_identically():
    s = _chunked_run(2, steps=3)
    t = pickle.loads(pickle.dumps(s))
    r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
    for a in (s, t):
        a.step(r1 if a is s else r2, 0.01, 0.2, switching=1.0, k=1.0)
    assert np.array_equal(s.positions, t.positions)
    assert np.array_equal(s.active, t.active)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"streams": "many"}, "streams must be one of"),
        ({"threads": 0}, "threads must be an integer ≥ 1"),
        ({"threads": 1.5}, "threads must be an integer ≥ 1"),
        ({"chunk_size": 0}, "chunk_size must be an integer ≥ 1"),
    ],
)
def test_bad_stream_options(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        Swarm(Box.unit(2), np.full((5, 2), 0.5), **kwargs)


def test_bad_substeps():
    s = Swarm(Box.unit(2), np.full((5, 2), 0.5))
    with pytest.raises(ValueError, match="substeps must be an integer ≥ 1"):
        s.step(np.random.default_rng(0), 0.1, 0.1, substeps=0)


@pytest.mark.parametrize("streams", ["single", "chunked"])
def test_any_memory_layout_of_the_start_positions(streams):
    # np.array of a broadcast start keeps its axis-major strides (as the envs' start
    # at the centre does); the step must update the swarm's own positions.
    box = Box.unit(2)
    start = np.broadcast_to(box.center, (2, 3000, 2))
    s = Swarm(box, start, dtype=np.float32, streams=streams, chunk_size=1000)
    s.positions = np.asfortranarray(s.positions)  # reassigned from outside, too
    s.step(np.random.default_rng(0), 0.5, 1.0)
    x = s.positions
    assert box.contains(x).all() and x.std() > 0.2  # moved, folded back inside
    dom = SegmentDomain()
    t = Swarm(dom, start, streams=streams)
    t.positions = np.asfortranarray(t.positions)
    t.step(np.random.default_rng(0), 0.01, 1.0)
    assert len(dom.calls) == 1 and t.positions.std() > 0.05


def test_chunked_agents_move_only_while_active():
    # An agent switching off at τ < dt moves for τ only: the displacement variance of
    # those that end passive is 2 D² E[τ | τ < dt]; on-switchers move for dt − τ.
    box = Box.unit(1)
    n, dt, d, rate = 400_000, 1e-3, 1.0, 700.0
    x0 = np.full((1, n, 1), 0.5)
    act = np.zeros((1, n), bool)
    act[0, : n // 2] = True
    s = Swarm(box, x0, act, streams="chunked", threads=2)
    s.step(np.random.default_rng(4), dt, d, switching=rate, k=rate)
    disp = s.positions[0, :, 0] - 0.5
    p = 1 - np.exp(-rate * dt)
    m_tau = 1 / rate - dt * np.exp(-rate * dt) / p  # E[τ | τ < dt]
    off = ~s.active[0, : n // 2]
    on = s.active[0, n // 2 :]
    assert abs(off.mean() - p) < 4 * np.sqrt(p * (1 - p) / (n // 2))
    assert abs(on.mean() - p) < 4 * np.sqrt(p * (1 - p) / (n // 2))
    var_off = disp[: n // 2][off].var()
    var_on = disp[n // 2 :][on].var()
    assert abs(var_off / (2 * d**2 * m_tau) - 1) < 0.03
    assert abs(var_on / (2 * d**2 * (dt - m_tau)) - 1) < 0.03
    stay = disp[: n // 2][~off]
    assert abs(stay.var() / (2 * d**2 * dt) - 1) < 0.03
    np.testing.assert_array_equal(disp[n // 2 :][~on], 0.0)  # stayed passive
