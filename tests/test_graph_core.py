"""Graph core: validation, exact jump simulation, mean field, metrics."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp

from swarm_envs.core import Box, CellGrid, as_field, tv_floor
from swarm_envs.core.graph import (
    Graph,
    GraphMeanField,
    GraphMetric,
    GraphSwarm,
    as_graph,
    cell_grid_graph,
    held_rate_kernel,
    lattice_graph,
    node_counts,
    node_values,
    random_geometric_graph,
    stationary_of_kernel,
)
from swarm_envs.policies import DiffusionLaw, GraphDiffusionLaw


def chi2_stat(counts: np.ndarray, p: np.ndarray) -> float:
    """Pearson's χ² of counts against probabilities (cells with N p < 1e-9 skipped)."""
    n = counts.sum()
    e = n * p
    keep = e > 1e-9
    assert counts[~keep].sum() == 0
    return float(((counts[keep] - e[keep]) ** 2 / e[keep]).sum())


def chi2_ok(counts: np.ndarray, p: np.ndarray) -> bool:
    """χ² within mean + 5 sd of its null distribution (dof = occupied cells − 1)."""
    dof = int((counts.sum() * p > 1e-9).sum()) - 1
    return chi2_stat(counts, p) < dof + 5 * np.sqrt(2 * dof)


# ------------------------------------------------------------------ construction
def test_presets_shapes_and_weights():
    g = lattice_graph((4, 3))
    assert g.n_nodes == 12 and g.n_edges == 4 * 2 + 3 * 3
    assert not g.weighted
    np.testing.assert_allclose(g.positions[0], [0.5, 0.5])
    assert g.box == Box([0, 0], [4, 3])
    path = lattice_graph(5, spacing=0.2)
    assert path.degree.tolist() == [1, 2, 2, 2, 1]
    # An anisotropic cell grid: weights (h0 / h_axis)².
    grid = CellGrid(Box([0, 0], [1, 2]), (4, 4))  # h = (0.25, 0.5)
    g2 = cell_grid_graph(grid)
    assert g2.weighted
    assert sorted(set(g2.weights.round(12).tolist())) == [0.25, 1.0]
    np.testing.assert_allclose(g2.positions, grid.centers())
    lap = g2.laplacian()
    np.testing.assert_allclose(np.asarray(lap.sum(axis=1)).ravel(), 0, atol=1e-14)


def test_random_geometric_graph_is_seeded_and_connected():
    a = random_geometric_graph(80, 0.22, seed=3)
    b = random_geometric_graph(80, 0.22, seed=3)
    c = random_geometric_graph(80, 0.22, seed=4)
    assert (a.adjacency != b.adjacency).nnz == 0
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    d = np.sqrt(((a.positions[:, None] - a.positions[None]) ** 2).sum(-1))
    adj = a.adjacency.toarray() > 0
    np.testing.assert_array_equal(adj, (d <= 0.22) & ~np.eye(80, dtype=bool))
    with pytest.raises(ValueError, match="try radius"):
        random_geometric_graph(200, 0.01, seed=0, max_tries=3)


def test_networkx_and_matrix_inputs_agree():
    gnx = nx.grid_2d_graph(3, 4)
    g = as_graph(gnx)
    assert g.n_nodes == 12 and g.n_edges == gnx.number_of_edges()
    dense = nx.to_numpy_array(gnx)
    g_dense = as_graph(dense)
    g_sparse = as_graph(sp.csr_matrix(dense))
    for other in (g_dense, g_sparse):
        assert (other.adjacency != g.adjacency).nnz == 0
    # Positions from node attributes, weights from edges, and back.
    h = nx.path_graph(3)
    nx.set_node_attributes(h, {0: (0.0,), 1: (0.5,), 2: (1.0,)}, "pos")
    h.edges[0, 1]["weight"] = 2.5
    gh = Graph.from_networkx(h)
    assert gh.weighted and gh.adjacency[0, 1] == 2.5 and gh.positions.shape == (3, 1)
    back = gh.to_networkx()
    assert back.edges[0, 1]["weight"] == 2.5
    # Self-loops are dropped; a boolean matrix means unit weights.
    loops = np.array([[1, 1, 0], [1, 0, 1], [0, 1, 1]], dtype=bool)
    gl = Graph(loops)
    assert gl.adjacency.diagonal().sum() == 0 and not gl.weighted


@pytest.mark.parametrize(
    ("adjacency", "match"),
    [
        (np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]]), "disconnected.*node 2"),
        (np.array([[0, 1], [0, 0]]), "symmetric"),
        (np.array([[0, -1], [-1, 0]]), "≥ 0"),
        (np.ones((2, 3)), "square"),
        (np.zeros((1, 1)), "at least 2 nodes"),
        (np.array([[0, np.nan], [np.nan, 0]]), "NaN"),
        (np.array([["a", "b"], ["b", "a"]]), "numeric"),
        (np.ones(4), "2-D"),
    ],
)
def test_bad_adjacency(adjacency, match):
    with pytest.raises(ValueError, match=match):
        Graph(adjacency)


def test_bad_graph_specs():
    with pytest.raises(ValueError, match="disconnected"):
        as_graph(nx.Graph([(0, 1), (2, 3)]))
    with pytest.raises(ValueError, match="undirected"):
        as_graph(nx.DiGraph([(0, 1), (1, 0)]))
    with pytest.raises(ValueError, match="unknown graph preset"):
        as_graph("hexagonal")
    with pytest.raises(ValueError, match="bad options"):
        as_graph("grid", shap=4)
    with pytest.raises(ValueError, match="positions must have shape"):
        Graph(np.ones((3, 3)), positions=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="outside the box"):
        Graph(np.ones((2, 2)), positions=[[0.5], [1.5]], box=Box.unit(1))


def test_node_values_sources():
    g = as_graph("grid", shape=4)
    by_name = node_values(g, "case1")
    box_field = as_field("case1")
    np.testing.assert_array_equal(by_name, node_values(g, box_field))
    np.testing.assert_array_equal(by_name, box_field.value(g.grid.centers()))
    by_callable = node_values(g, lambda x: 1.0 + x[:, 0])
    np.testing.assert_allclose(by_callable, 1.0 + g.positions[:, 0])
    grid_shaped = node_values(g, np.arange(1.0, 17.0).reshape(4, 4))
    np.testing.assert_array_equal(grid_shaped, np.arange(1.0, 17.0))
    bare = as_graph(nx.cycle_graph(5))
    np.testing.assert_array_equal(node_values(bare, [1, 2, 3, 4, 5]), [1, 2, 3, 4, 5])


@pytest.mark.parametrize(
    ("field", "match"),
    [
        (
            np.array([1.0, 2.0, 0.0, 1.0, 1.0]),
            "strictly positive.*minimum is 0 at node 2",
        ),
        (np.array([1.0, -2.0, 3.0, 1.0, 1.0]), "minimum is -2 at node 1"),
        (np.ones(4), r"shape \(4,\) but the graph has 5 nodes"),
        (np.array([1.0, np.inf, 1, 1, 1]), "NaN or inf at node 1"),
        ("case1", "needs a graph embedded in a box"),
        (lambda x: x, "needs node positions"),
    ],
)
def test_bad_node_values(field, match):
    with pytest.raises(ValueError, match=match):
        node_values(as_graph(nx.cycle_graph(5)), field)


def test_bad_node_values_on_a_box_graph():
    g = as_graph("grid", shape=4)
    with pytest.raises(ValueError, match="do not lie in the field's domain"):
        node_values(g, as_field("case1", domain=Box([0, 0], [0.5, 0.5])))
    with pytest.raises(ValueError, match="returned shape"):
        node_values(g, lambda x: np.ones(3))


# --------------------------------------------------------------- simulation
def test_neighbour_sampling_follows_weights():
    # Star: centre 0 with leaves 1, 2, 3 of weights 1, 2, 5.
    a = np.zeros((4, 4))
    a[0, 1:] = a[1:, 0] = [1.0, 2.0, 5.0]
    g = Graph(a)
    rng = np.random.default_rng(0)
    picks = g.sample_neighbours(rng, np.zeros(80_000, dtype=np.intp))
    counts = np.bincount(picks, minlength=4)
    assert counts[0] == 0
    assert chi2_ok(counts[1:], np.array([1, 2, 5]) / 8)
    leaves = g.sample_neighbours(rng, np.array([1, 2, 3]))
    assert leaves.tolist() == [0, 0, 0]


def test_particles_match_the_exact_mean_field_with_node_rates():
    """Many jumps per step (r s dt up to 8): exact, unlike one jump per step."""
    g = as_graph("grid", shape=6)
    f = node_values(g, "case1")
    law = GraphDiffusionLaw(2.0 * f.min())  # rate 2 at the lowest f
    rates = law.node_rates(g, "case1")
    mf = law.mean_field(g, "case1")
    p0 = np.zeros(g.n_nodes)
    p0[0] = 1.0
    rng = np.random.default_rng(1)
    swarm = GraphSwarm(g, np.zeros((4, 5000), dtype=np.intp))
    for _ in range(3):
        swarm.step(rng, 1.0, node_rates=rates)
    assert swarm.time == 3.0
    p3 = mf.evolve(p0, [3.0])[0]
    counts = swarm.counts()
    assert all(chi2_ok(c, p3) for c in counts)
    # Power check: at most one jump per step would be a different law.
    leave = 1.0 - np.exp(-rates * g.strength)
    w = g.adjacency.toarray()
    one_jump = np.diag(1.0 - leave) + w * (leave / g.strength)[None, :]
    p_one = np.linalg.matrix_power(one_jump, 3) @ p0
    q = counts[0] / counts[0].sum()
    assert np.abs(q - p_one).sum() > 5 * np.abs(q - p3).sum()
    tv = 0.5 * np.abs(counts / 5000 - p3).sum(-1)
    assert np.all(tv < 1.5 * tv_floor(p3, 5000))


def test_held_rates_match_the_held_rate_kernel():
    """Agents holding their start-node rate: the step kernel is exp(−r_i dt L) e_i."""
    g = random_geometric_graph(40, 0.3, seed=2)
    f = node_values(g, "gaussian_mixture")
    rates = f.min() / f
    dt = 1.5
    m_held = held_rate_kernel(g, rates, dt)
    np.testing.assert_allclose(m_held.sum(0), 1.0, atol=1e-12)
    assert m_held.min() > -1e-12
    m_exact = GraphMeanField.diffusion(g, rates).kernel(dt)
    rng = np.random.default_rng(5)
    start = np.arange(g.n_nodes).repeat(500)
    swarm = GraphSwarm(g, start)
    swarm.step(rng, dt, rates=rates[start])
    p_held = m_held @ (np.bincount(start, minlength=g.n_nodes) / start.size)
    p_exact = m_exact @ (np.bincount(start, minlength=g.n_nodes) / start.size)
    counts = swarm.counts()[0]
    assert chi2_ok(counts, p_held)
    assert not chi2_ok(counts, p_exact)  # the held-rate effect is visible ...
    pi_held = stationary_of_kernel(m_held)
    bias = 0.5 * np.abs(pi_held - f / f.sum()).sum()
    assert 0.005 < bias < 0.5  # ... and so is its O(dt) stationary bias
    small = stationary_of_kernel(held_rate_kernel(g, rates, dt / 10))
    assert 0.5 * np.abs(small - f / f.sum()).sum() < bias / 5


def test_metropolis_walk_targets_f_and_mixes_faster():
    g = as_graph("grid", shape=8)
    f = node_values(g, "case1")
    p = f / f.sum()
    mh = GraphMeanField.metropolis(g, f, rate=1.0)
    law = GraphMeanField.diffusion(g, f.min() / f)  # same rate bound, r ≤ 1
    assert mh.residual(p) < 1e-14 and law.residual(p) < 1e-14
    np.testing.assert_allclose(mh.stationary(), p, rtol=1e-10)
    gap_mh, gap_law = mh.spectral_gap(), law.spectral_gap()
    assert gap_mh > 5 * gap_law
    # Gaps agree with the dense spectrum of the generator.
    ev = np.sort(-np.linalg.eigvals(law.generator.toarray()).real)
    np.testing.assert_allclose(gap_law, ev[1], rtol=1e-8)
    # Particles of the Metropolis walk follow its mean field.
    rng = np.random.default_rng(3)
    swarm = GraphSwarm(g, np.zeros(20_000, dtype=np.intp))
    for _ in range(4):
        swarm.step_metropolis(rng, 0.5, f, rate=1.0)
    p0 = np.eye(g.n_nodes)[0]
    assert chi2_ok(swarm.counts()[0], mh.evolve(p0, [2.0])[0])


def test_step_guards():
    g = lattice_graph(4)
    s = GraphSwarm(g, [0, 1, 2])
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="exactly one"):
        s.step(rng, 0.1)
    with pytest.raises(ValueError, match="exactly one"):
        s.step(rng, 0.1, rates=1.0, node_rates=np.ones(4))
    with pytest.raises(ValueError, match="dt must be > 0"):
        s.step(rng, 0.0, rates=1.0)
    with pytest.raises(ValueError, match="NaN or inf"):
        s.step(rng, 0.1, rates=[1.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="≥ 0"):
        s.step(rng, 0.1, rates=-1.0)
    with pytest.raises(ValueError, match="does not broadcast"):
        s.step(rng, 0.1, node_rates=np.ones(3))
    with pytest.raises(ValueError, match="too many"):
        s.step(rng, 1.0, rates=1e5)
    with pytest.raises(ValueError, match=r"node indices in 0\.\.3"):
        GraphSwarm(g, [0, 4])
    s.step(rng, 0.1, rates=0.0)
    assert s.nodes.tolist() == [[0, 1, 2]] and s.last_jumps == 0


# --------------------------------------------------------------- mean field
@pytest.mark.parametrize("graph", ["grid", "geometric", "networkx"])
def test_law_mean_field_keeps_f_invariant_at_round_off(graph):
    if graph == "networkx":
        g = as_graph(nx.barabasi_albert_graph(60, 2, seed=1))
        f = np.random.default_rng(0).uniform(0.1, 3.0, g.n_nodes)
    else:
        g = as_graph(graph)
        f = node_values(g, "case1")
    law = GraphDiffusionLaw.from_bounds(f, r_max=2.0)
    assert law.node_rates(g, f).max() == pytest.approx(2.0)
    mf = law.mean_field(g, f)
    p = f / f.sum()
    assert mf.residual(p) < 1e-14
    pt = mf.evolve(p, [1.0, 30.0])
    np.testing.assert_allclose(pt, np.broadcast_to(p, pt.shape), rtol=1e-10, atol=1e-15)
    p0 = np.eye(g.n_nodes)[0]
    far = mf.kernel(25.0 / mf.spectral_gap()) @ p0  # dense expm: cheap at large t
    np.testing.assert_allclose(far.sum(), 1.0, rtol=1e-12)
    assert 0.5 * np.abs(far - p).sum() < 1e-7


def test_lattice_law_is_the_finite_volume_pde_of_the_box_law():
    """On the cell-grid graph, r = D²/h² makes ṗ = −L R p the FV scheme of Δ(D² y)."""
    for box, shape, name in [
        (Box.unit(2), (16, 16), "case1"),
        (Box([0.0, 0.0], [1.0, 2.0]), (8, 12), "gaussian_mixture"),
        (Box.unit(1), (40,), "sin"),
    ]:
        grid = CellGrid(box, shape)
        field = as_field(name, domain=box)
        box_law = DiffusionLaw(0.05, dim=box.dim)
        fv = box_law.mean_field(field, grid)
        g = cell_grid_graph(grid)
        graph_law = GraphDiffusionLaw.from_diffusion_law(box_law, grid)
        gm = graph_law.mean_field(g, field)
        scale = abs(fv.generator).max()
        assert abs(fv.generator - gm.generator).max() < 1e-13 * scale
        p0 = np.zeros(grid.n_cells)
        p0[grid.n_cells // 3] = 1.0
        ts = [0.5 / scale, 50.0 / scale]
        np.testing.assert_allclose(
            gm.evolve(p0, ts), fv.evolve(fv.initial(p0), ts), atol=1e-12
        )
        np.testing.assert_allclose(gm.stationary(), fv.stationary(), atol=1e-12)
        assert gm.spectral_gap() == pytest.approx(fv.spectral_gap(), rel=1e-6)


def test_mean_field_guards():
    g = lattice_graph(3)
    with pytest.raises(ValueError, match="rates must be finite and > 0"):
        GraphMeanField.diffusion(g, [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        GraphMeanField.diffusion(g, [1.0, 1.0])
    with pytest.raises(ValueError, match="sum to 0"):
        GraphMeanField(g, sp.identity(3))
    mf = GraphMeanField.diffusion(g, np.ones(3))
    with pytest.raises(ValueError, match="ascending"):
        mf.evolve(np.ones(3) / 3, [2.0, 1.0])
    with pytest.raises(ValueError, match="positive total"):
        mf.initial(np.zeros(3))


# ------------------------------------------------------------------ metrics
def test_graph_metric_and_floor():
    f = np.array([1.0, 2.0, 3.0, 4.0])
    m = GraphMetric(f, "tv")
    nodes = np.array([[0, 1, 2, 3], [3, 3, 3, 3]])
    np.testing.assert_allclose(m(nodes), [0.5 * np.abs(0.25 - f / 10).sum(), 0.6])
    rng = np.random.default_rng(0)
    draws = rng.choice(4, size=(4000, 50), p=f / 10)
    assert m.floor(50) == pytest.approx(m(draws).mean(), rel=0.03)
    assert GraphMetric(f, "chi2").floor(50) == 3 / 50  # exact: (n − 1) / N
    for name in ("hellinger", "chi2", "kl", "l2"):
        mm = GraphMetric(f, name)
        assert mm.floor(50, n_draws=4000) == pytest.approx(mm(draws).mean(), rel=0.05)
    np.testing.assert_array_equal(node_counts(nodes, 4), [[1, 1, 1, 1], [0, 0, 0, 4]])
    with pytest.raises(ValueError, match="unknown metric"):
        GraphMetric(f, "wasserstein")
