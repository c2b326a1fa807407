"""Nothing silent, nothing lost (issue 27): configs frozen, fields checked alike,
policy files checked, and messages that name the parameter instead of numpy."""

import copy
import json
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import CoverageConfig, FieldEstimationConfig, GraphCoverageConfig
from swarm_envs.core.domain_presets import as_domain
from swarm_envs.core.occupancy import OccupancyDomain
from swarm_envs.policies import (
    MLPPolicy,
    PolicyFileError,
    available_policies,
    load_policy,
)
from swarm_envs.tasks import CoverageTask
from swarm_envs.tasks.field_estimation import FieldEstimationTask


# ------------------------------------------------------------------ configs
def test_a_config_keeps_copies_of_arrays_and_dicts():
    field = np.linspace(1, 2, 64).reshape(8, 8)
    opts = {"door_width": 0.25}
    cfg = CoverageConfig(n_agents=10, field=field, domain="rooms", domain_options=opts)
    field[0, 0] = -5.0  # the caller's objects, mutated afterwards
    opts["door_width"] = "wide"
    assert cfg.field[0, 0] == 1.0 and cfg.domain_options["door_width"] == 0.25
    with pytest.raises(ValueError, match="read-only"):
        cfg.field[0, 0] = 3.0
    with pytest.raises(TypeError):
        cfg.domain_options["door_width"] = 0.5  # an immutable mapping
    CoverageTask(1, config=cfg)  # still builds
    free = np.ones((8, 8), bool)
    cfg2 = CoverageConfig(domain=free)
    free[:] = False
    assert cfg2.domain.all() and not cfg2.domain.flags.writeable


def test_configs_hash_consistently_with_equality():
    a = CoverageConfig(n_agents=12, controls=["diffusion"], field=np.ones((4, 4)))
    b = CoverageConfig(n_agents=12, controls=("diffusion",), field=np.ones((4, 4)))
    assert a == b and hash(a) == hash(b)
    assert len({a, b, a.replace(n_agents=13)}) == 2
    g = GraphCoverageConfig(graph_options={"shape": 4}, init=[0.5] * 16)
    assert hash(g) == hash(
        GraphCoverageConfig(graph_options={"shape": 4}, init=[0.5] * 16)
    )
    f = FieldEstimationConfig(observed=np.array([0.6, 1.0]), cell_width=0.05)
    assert f == FieldEstimationConfig(observed=(0.6, 1.0), cell_width=0.05)
    assert hash(f) == hash(FieldEstimationConfig(observed=(0.6, 1.0), cell_width=0.05))
    for cfg in (
        a,
        g,
        f,
        CoverageConfig(domain="rooms", domain_options={"door_width": 0.3}),
    ):
        assert pickle.loads(pickle.dumps(cfg)) == cfg
        assert copy.deepcopy(cfg) == cfg
        assert type(cfg).from_dict(cfg.to_dict()) == cfg
    d = CoverageConfig(domain="rooms", domain_options={"door_width": 0.3}).to_dict()
    assert type(d["domain_options"]) is dict  # plain values
    assert "mappingproxy" not in repr(
        CoverageConfig(domain_options={"door_width": 0.3}, domain="rooms")
    )


@pytest.mark.parametrize(
    ("kw", "error", "match"),
    [
        ({"domain": 5}, TypeError, "domain must be None, a Box"),
        ({"domain": "room"}, ValueError, "did you mean 'rooms'"),
        ({"domain": np.full((4, 4), 2)}, TypeError, "0/1 integers"),
        ({"domain": "rooms", "domain_options": {"door": 0.1}}, TypeError, "door_width"),
        ({"domain_options": {"door_width": 0.1}}, ValueError, "without a domain"),
        ({"domain": [[(0, 0), (1, 0)]]}, ValueError, r"domain\[0\] must be"),
    ],
)
def test_from_dict_validates_every_field_when_made(kw, error, match):
    with pytest.raises(error, match=match):
        CoverageConfig.from_dict(kw)  # not only when the env is built


def test_a_01_int_array_is_a_domain_like_in_occupancy_domain():
    free = np.ones((8, 8), dtype=np.int64)
    free[2:4, 2:4] = 0
    t = CoverageTask(1, n_agents=10, domain=free)
    assert isinstance(t.domain, OccupancyDomain)
    np.testing.assert_array_equal(t.domain.free, OccupancyDomain(free).free)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: as_domain("rooms", door_width="wide"), "door_width must be a number"),
        (lambda: as_domain("obstacles", seed=-1), "seed must be an integer ≥ 0"),
        (lambda: as_domain("maze", seed=1.5), "seed must be an integer"),
        (lambda: as_domain("obstacles", radius=0.7), r"radius must be in \(0, 0.5\)"),
        (lambda: as_domain("rooms", doors=2), r"'doors'.*known: \['dim', 'door_width'"),
        (
            lambda: FieldEstimationConfig(observed=(0.9, 0.7)),
            "observed must be .*high > low",
        ),
        (lambda: FieldEstimationConfig(observed=(0.7, "b")), "observed must be"),
        (lambda: FieldEstimationConfig(cell_width="a"), "cell_width must be a number"),
        (
            lambda: FieldEstimationTask(n_agents=5, cell_width=(0.01, 0.02)),
            "one per axis of the 1-D",
        ),
        (
            lambda: GraphCoverageConfig(init=["a", "b"]),
            "init must be node probabilities",
        ),
    ],
)
def test_messages_name_the_parameter(call, match):
    with pytest.raises(ValueError, match=match):  # (ArgumentTypeError is one too)
        call()


# ------------------------------------------------------------------- fields
@pytest.mark.parametrize("value", [1e39, 1e-50])
def test_the_graph_env_refuses_fields_float32_cannot_hold(value):
    with pytest.raises(ValueError, match="outside the normal float32 range"):
        gym.make("swarm_envs/GraphCoverage-v0", n_agents=5, field=np.full(100, value))
    with pytest.raises(ValueError, match="outside the normal float32 range"):
        CoverageTask(1, n_agents=5, field=np.full((4, 4), value))  # (the same words)


def test_a_huge_contrast_is_refused_after_normalisation():
    from swarm_envs.core.fields import check_float32_range

    with pytest.raises(ValueError, match=r"normalised \(F / ∫F\)"):
        check_float32_range(1e-30, 1e30, normalizer=1e30 * 1e10)


@pytest.mark.parametrize(
    "make",
    [
        lambda f: CoverageTask(1, n_agents=5, field=f),
        lambda f: gym.make(
            "swarm_envs/GraphCoverage-v0", n_agents=5, field=lambda p: f(p)
        ),
        lambda f: FieldEstimationTask(n_agents=5, field=f, dim=1),
    ],
)
def test_complex_fields_are_refused_not_made_real(make):
    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.ComplexWarning)  # none either
        with pytest.raises(TypeError, match="complex values"):
            make(lambda x: 1.0 + x[..., 0] + 0.5j)
    with pytest.raises(TypeError, match="complex values"):
        CoverageConfig(field=np.ones((4, 4)) * (1 + 1j))
    with pytest.raises(TypeError, match="complex values"):
        GraphCoverageConfig(field=np.ones(100) * (1 + 1j))


def test_the_estimation_env_refuses_a_field_float32_cannot_hold():
    with pytest.raises(ValueError, match="outside the normal float32 range"):
        FieldEstimationTask(n_agents=5, field=lambda x: np.exp(200 * x[..., 0]), dim=1)


# ---------------------------------------------------------------- policies
@pytest.fixture
def policy_file(tmp_path):
    path = tmp_path / "good.npz"
    load_policy(available_policies()[0]).save(path)
    return path


def _rewrite(src, dst, change):
    z = dict(np.load(src))
    change(z)
    np.savez(dst, **z)
    return dst


def _meta(**kw):
    def change(z):
        meta = json.loads(bytes(z["meta"]).decode())
        meta.update(kw)
        z["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)

    return change


def _set(name, value):
    def change(z):
        z[name] = z[name].astype(np.float64)
        z[name].flat[0] = value

    return change


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (_set("w0", np.nan), "array 'w0' contains NaN or inf"),
        (_set("b1", np.inf), "array 'b1' contains NaN or inf"),
        (lambda z: z.pop("b0"), "has no array 'b0'"),
        (lambda z: z.pop("meta"), "has no 'meta' record"),
        (_meta(format_version=99), "format version 99"),
        (_meta(n_layers="3"), "n_layers must be an integer"),
        (lambda z: z.update(w0=z["w0"][:1]), "network input"),
        (
            lambda z: (
                z.update(obs_std=-z["obs_std"])
                if "obs_std" in z
                else z.update(w0=np.full((1, 1), "x"))
            ),
            "obs_std must be > 0|real numbers",
        ),
        (
            lambda z: z.update(meta=np.frombuffer(b"{not json", np.uint8)),
            "'meta' is not JSON",
        ),
    ],
)
def test_load_policy_checks_the_file(policy_file, tmp_path, change, match):
    bad = _rewrite(policy_file, tmp_path / "bad.npz", change)
    with pytest.raises(PolicyFileError, match=match) as err:
        load_policy(bad)
    assert str(bad) in str(err.value) and isinstance(err.value, ValueError)


def test_load_policy_on_corrupt_and_missing_files(policy_file, tmp_path):
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(policy_file.read_bytes()[:200])  # truncated
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    for path, match in (
        (corrupt, "not an .npz archive|not a readable|unreadable"),
        (junk, "not an .npz archive"),
        (tmp_path / "missing.npz", "no policy file"),
    ):
        with pytest.raises(PolicyFileError, match=match):
            load_policy(path)
    pol = MLPPolicy.load(policy_file)  # a good file still loads, with its version
    assert (
        json.loads(bytes(np.load(policy_file)["meta"]).decode())["format_version"] == 1
    )
    assert pol.name
    for name in available_policies():
        load_policy(name)  # the shipped files (version 1, written before the field)
