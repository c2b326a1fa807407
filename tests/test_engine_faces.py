"""Coverage-v2 on the stepping engine, through every face: the same bits everywhere.

A v2 trajectory is a function of the config and the seed only: the same on the
numpy and numba backends, on any number of threads, with or without numba
installed, and equal to the digests recorded in ``tests/data/golden_v2.json``
(``python tests/test_engine_faces.py`` records them anew, which only a new env id
version may do). A dynamics model written against the engine alone steps through
every face.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v2
from swarm_envs.core.dynamics import DYNAMICS, register_dynamics
from swarm_envs.core.engine import fast_available, use_backend
from swarm_envs.wrappers import AgentVecEnv
from toy_dynamics import Hop

GOLDEN = Path(__file__).parent / "data" / "golden_v2.json"
STEPS = 5
BACKENDS = ["numpy"] + (["numba"] if fast_available() else [])


def _digest(arrays: dict[str, Any]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(np.asarray(arrays[key]))
        h.update(key.encode() + str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _uniform(space: Any, rng: np.random.Generator, shape: tuple = ()) -> np.ndarray:
    low = np.broadcast_to(space.low, (*shape, *space.shape))
    high = np.broadcast_to(space.high, (*shape, *space.shape))
    return rng.uniform(low, high).astype(np.float32)


def gym_face(kw: dict[str, Any]) -> dict[str, Any]:
    env = gym.make("swarm_envs/Coverage-v2", **kw)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(7)
    out: dict[str, Any] = {"obs0": obs}
    for t in range(STEPS):
        obs, r, _, _, info = env.step(_uniform(env.action_space, rng))
        out[f"x{t}"] = env.unwrapped.positions
        out[f"r{t}"] = np.float64(r)
        out[f"d{t}"] = np.float64(info["distance"])
    out["obs"] = obs
    out["active"] = env.unwrapped.active
    return out


def vector_face(kw: dict[str, Any]) -> dict[str, Any]:
    env = gym.make_vec("swarm_envs/Coverage-v2", num_envs=3, max_steps=3, **kw)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(8)
    out: dict[str, Any] = {"obs0": obs}
    for t in range(STEPS):  # (autoresets after 3 steps: a partial reset too)
        obs, r, _, tr, _ = env.step(_uniform(env.single_action_space, rng, (3,)))
        out[f"x{t}"] = env.positions
        out[f"r{t}"] = r
        out[f"tr{t}"] = tr
    out["obs"] = obs
    return out


def parallel_face(kw: dict[str, Any]) -> dict[str, Any]:
    env = coverage_v2.parallel_env(**kw)
    obs, _ = env.reset(seed=11)
    agents = list(env.possible_agents)
    space = env.action_space(agents[0])
    rng = np.random.default_rng(9)
    out: dict[str, Any] = {}
    for t in range(STEPS):
        obs, r, _, _, _ = env.step({a: _uniform(space, rng) for a in agents})
        out[f"x{t}"] = env.positions
        out[f"r{t}"] = np.array([r[a] for a in agents])
    out["obs"] = np.stack([obs[a] for a in agents])
    return out


def aec_face(kw: dict[str, Any]) -> dict[str, Any]:
    env = coverage_v2.env(**kw)
    env.reset(seed=13)
    rng = np.random.default_rng(10)
    rewards = []
    for agent in env.agent_iter(STEPS * len(env.possible_agents)):
        _, r, term, trunc, _ = env.last()
        rewards.append(r)
        space = env.action_space(agent)
        env.step(None if term or trunc else _uniform(space, rng))
    return {"x": env.unwrapped.positions, "r": np.array(rewards, dtype=np.float64)}


def agent_vec_face(kw: dict[str, Any]) -> dict[str, Any]:
    env = AgentVecEnv(2, version=2, max_steps=3, **kw)
    env.seed(17)
    obs = env.reset()
    rng = np.random.default_rng(12)
    out: dict[str, Any] = {"obs0": obs}
    for t in range(STEPS):
        a = rng.uniform(-1, 1, (env.num_envs, *env.action_space.shape))
        obs, r, d, _ = env.step(a.astype(np.float32))
        out[f"x{t}"] = env.positions
        out[f"r{t}"] = r
        out[f"d{t}"] = d
    return out


FACES: dict[str, tuple[Callable[[dict[str, Any]], dict[str, Any]], dict]] = {
    "gym2d": (gym_face, {"n_agents": 60}),
    "gym1d_rich": (
        gym_face,
        {
            "n_agents": 40,
            "dim": 1,
            "field": "sin",
            "observations": ("field", "gradient", "state", "time"),
        },
    ),
    "gym3d": (
        gym_face,
        {"n_agents": 30, "dim": 3, "field": "gaussian_mixture", "reward": "distance"},
    ),
    "gym_rooms": (gym_face, {"n_agents": 50, "domain": "rooms"}),
    "vector": (vector_face, {"n_agents": 40}),
    "parallel": (parallel_face, {"n_agents": 12, "max_steps": 8}),
    "aec": (aec_face, {"n_agents": 5, "max_steps": 3}),
    "agent_vec": (
        agent_vec_face,
        {"n_agents": 10, "controls": ("diffusion", "switching")},
    ),
}


def _run(name: str, backend: str = BACKENDS[-1], **extra: Any) -> dict[str, Any]:
    fn, kw = FACES[name]
    with use_backend(backend), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return fn({**kw, **extra})


def record() -> dict[str, str]:
    """The digest of every face's trajectory (the reference backend)."""
    return {name: _digest(_run(name, "numpy")) for name in FACES}


@pytest.mark.parametrize("name", sorted(FACES))
def test_v2_trajectories_equal_the_recorded_digests(name):
    recorded = json.loads(GOLDEN.read_text())
    assert set(recorded) == set(FACES)
    for backend in BACKENDS:
        assert _digest(_run(name, backend)) == recorded[name], backend


@pytest.mark.parametrize("name", ["gym2d", "vector", "parallel"])
def test_v2_the_same_on_any_thread_count(name):
    # Enough agents for several parts on threads (the engine splits ≥ 8192).
    size = {"gym2d": 9000, "vector": 3000, "parallel": 9000}[name]
    runs = [
        _digest(_run(name, BACKENDS[-1], n_agents=size, threads=t)) for t in (1, 2, 4)
    ]
    assert len(set(runs)) == 1
    assert _digest(_run(name, "numpy", n_agents=size, threads=1)) == runs[0]


def test_v2_the_same_without_numba_installed():
    # A fresh interpreter where numba cannot be imported: the reference backend,
    # the same digest.
    here = str(Path(__file__).parent)
    code = (
        "import sys; sys.modules['numba'] = None\n"
        f"sys.path.insert(0, {here!r})\n"
        "import test_engine_faces as t\n"
        "from swarm_envs.core.engine import fast_available\n"
        "assert not fast_available()\n"
        "print(t._digest(t._run('gym2d', 'numpy')))\n"
    )
    got = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()[-1]
    assert got == json.loads(GOLDEN.read_text())["gym2d"]


def test_v2_refused_nan_changes_nothing():
    env = gym.make("swarm_envs/Coverage-v2", n_agents=50)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    before = env.unwrapped.positions
    bad = np.zeros(env.action_space.shape, dtype=np.float32)
    bad[7, 0] = np.nan
    with pytest.raises(ValueError, match="agent 7"):
        env.step(bad)
    assert np.array_equal(env.unwrapped.positions, before)
    env.step(np.zeros_like(bad))  # (and the env steps on)


def test_v2_reaches_the_floor_with_the_diffusion_law():
    from swarm_envs.policies import DiffusionLaw

    env = gym.make("swarm_envs/Coverage-v2", n_agents=3000)
    law = DiffusionLaw.for_env(env)
    obs, info = env.reset(seed=1)
    start = info["distance"]
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(law(obs))
        done = term or trunc
    assert info["distance"] < 1.5 * info["floor"] < 0.2 * start


@pytest.fixture
def toy():
    if "toy_hop" not in DYNAMICS:
        register_dynamics(Hop)
    yield {"dynamics": "toy_hop", "controls": ("diffusion",)}


@pytest.mark.parametrize("name", sorted(FACES))
def test_a_toy_model_steps_through_every_face(name, toy):
    kw = {**toy}
    if name == "agent_vec":
        kw["controls"] = ("diffusion",)
    out = _run(name, **kw)
    moved = [v for k, v in out.items() if k.startswith("x")]
    assert moved and np.isfinite(np.concatenate([np.ravel(m) for m in moved])).all()
    assert _digest(out) != json.loads(GOLDEN.read_text())[name]  # (not diffusive)


def test_a_toy_model_steps_through_the_client_faces(toy):
    # The RLlib agent-slot env and TorchRL's batched env, on the same model.
    from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

    slots = AgentSlotVectorEnv(n_swarms=2, version=2, n_agents=15, **toy)
    slots.reset(seed=0)
    before = slots.task.positions
    slots.step(slots.action_space.sample())
    assert not np.array_equal(slots.task.positions, before)
    torchrl = pytest.importorskip("swarm_envs.torchrl")
    env = torchrl.make_env(num_envs=2, version=2, n_agents=15, **toy)
    td = env.rollout(3)
    assert td["next", "agents", "observation"].shape[:3] == (2, 3, 15)


def test_a_toy_model_needs_the_engine_and_its_controls(toy):
    with pytest.raises(ValueError, match="streams='engine'"):
        gym.make("swarm_envs/Coverage-v1", **toy)
    with pytest.raises(ValueError, match="not controls of"):
        gym.make("swarm_envs/Coverage-v2", dynamics="toy_hop")
    with pytest.raises(ValueError, match="dynamics must be one of"):
        gym.make("swarm_envs/Coverage-v2", dynamics="teleport")


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(record(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")


def test_v2_start_positions_are_free_in_float32(monkeypatch):
    # x < 1/3 is free, x ≥ 1/3 blocked: the float64 point just below 1/3 is free
    # but rounds to float32 above it; the engine's reset draws that agent again.
    free = np.zeros((3, 3), dtype=bool)
    free[0] = True
    env = gym.make("swarm_envs/Coverage-v2", n_agents=5, domain=free, init="uniform")
    task = env.unwrapped.task
    cls = type(task.domain)
    real = cls.sample_uniform
    calls = []

    def first_on_the_edge(self, rng, shape):
        x = real(self, rng, shape)
        if not calls:
            x[0, 0, 0] = np.nextafter(1 / 3, 0)
            assert self.contains(x[0, 0]) and not self.contains(np.float32(x[0, 0]))
        calls.append(shape)
        return x

    monkeypatch.setattr(cls, "sample_uniform", first_on_the_edge)
    env.reset(seed=0)
    assert len(calls) == 2 and calls[1] == (1,)
    assert task.domain.contains(env.unwrapped.positions).all()


@pytest.mark.skipif(not fast_available(), reason="the fast backend's compiled twin")
def test_the_twin_compiles_one_signature():
    # numba's on-disk cache index is not safe against two processes saving two
    # versions of one function at once: every way in gives the twin the same types.
    from swarm_envs.core.dynamics import _diffusive_numba as twin
    from swarm_envs.core.engine.kernels import any_non_finite

    for name in ("gym2d", "vector", "parallel", "agent_vec", "gym3d"):
        _run(name, "numba")
    env = gym.make("swarm_envs/Coverage-v2", n_agents=20)
    env.reset(seed=0)
    frozen = np.zeros(env.action_space.shape, dtype=np.float32)
    frozen.flags.writeable = False
    env.step(frozen)
    assert len(twin.run_range.signatures) == 1
    assert len(any_non_finite.signatures) <= 1


def test_v2_falls_back_to_the_reference_when_the_twin_does_not_import():
    # numba installed but the fast backend unusable (here: its streams module
    # cannot be imported): a warning, then the reference's same digest.
    here = str(Path(__file__).parent)
    code = (
        "import sys, warnings\n"
        "sys.modules['swarm_envs.core.engine.streams_numba'] = None\n"
        f"sys.path.insert(0, {here!r})\n"
        "import test_engine_faces as t\n"
        "from swarm_envs.core.engine import fast_enabled\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    assert not fast_enabled()\n"
        "assert any('does not import' in str(x.message) for x in w)\n"
        "print(t._digest(t._run('gym2d', 'numba')))\n"
    )
    got = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()[-1]
    assert got == json.loads(GOLDEN.read_text())["gym2d"]
