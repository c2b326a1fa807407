"""The step keeps the recorded trajectories, bit for bit, on any thread count.

The digests below were recorded (``python tests/test_fast_paths.py``) with the code
before the speed work of issue 14 (in-place cell lookups, the skipped switching
draw, the dict face's shared records, ...), and the step has kept them since (the
numba kernels of 0.2.0 came and went). Each case runs a face at a size the small
golden cases of ``tests/golden.py`` do not reach (several chunks of the chunked
core, N in the thousands), with law actions (no drift, no switching: the paths that
skip work) and random actions (every control on, passive agents), on one and two
threads, and hashes every array the face hands out plus the state of the face's
generator afterwards.

The bytes also depend on which of numpy's SIMD loops the machine runs for its
transcendental ufuncs (:func:`_loops`), so the digests are kept per family of
loops; on a machine of another family the recorded comparison is skipped. The
core cases (:data:`CORE_DIGESTS`: the chunked step at several chunk sizes) use no
such ufunc and hold on every machine.
"""

from __future__ import annotations

import hashlib
import platform
import sys
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs import coverage_v0, coverage_v1
from swarm_envs.core import Box, Swarm
from swarm_envs.policies import DiffusionLaw
from swarm_envs.wrappers import AgentVecEnv

STEPS = 4


class _Hash:
    def __init__(self) -> None:
        self.h = hashlib.sha256()

    def add(self, *arrays: Any) -> None:
        for a in arrays:
            a = np.ascontiguousarray(np.asarray(a))
            self.h.update(str((a.dtype.str, a.shape)).encode())
            self.h.update(a.tobytes())

    def add_rng(self, rng: np.random.Generator) -> None:
        self.h.update(repr(rng.bit_generator.state).encode())


def _random_actions(space: Any, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(space.low, space.high).astype(np.float32)


def _gym(env_id: str, kw: dict[str, Any]) -> str:
    env = gym.make(env_id, **kw).unwrapped
    h = _Hash()
    obs, info = env.reset(seed=21)
    h.add(obs, info["distance"])
    law = DiffusionLaw.for_env(env)
    rng = np.random.default_rng(5)
    for step in range(2 * STEPS):
        act = law(obs) if step < STEPS else _random_actions(env.action_space, rng)
        obs, r, term, trunc, info = env.step(act)
        h.add(env.positions, env.active, obs, r, term, trunc, info["distance"])
        if "agent_rewards" in info:
            h.add(info["agent_rewards"])
    h.add_rng(env.np_random)
    return h.h.hexdigest()


def _vector(env_id: str, b: int, kw: dict[str, Any]) -> str:
    env = gym.make_vec(env_id, num_envs=b, **kw)
    h = _Hash()
    obs, infos = env.reset(seed=22)
    h.add(obs, infos["distance"])
    law = DiffusionLaw.for_env(env)
    rng = np.random.default_rng(6)
    for step in range(2 * STEPS):
        if step < STEPS:
            act = law(obs.reshape(-1, obs.shape[-1])).reshape(*obs.shape[:2], -1)
        else:
            act = _random_actions(env.action_space, rng)
        obs, r, term, trunc, infos = env.step(act)
        h.add(env.unwrapped.positions, env.unwrapped.active, obs, r, term, trunc)
        h.add(infos["distance"], infos["floor"])
        if "agent_rewards" in infos:
            h.add(infos["agent_rewards"])
    h.add_rng(env.unwrapped.np_random)
    return h.h.hexdigest()


def _parallel(module: Any, kw: dict[str, Any]) -> str:
    env = module.parallel_env(**kw)
    h = _Hash()
    obs, infos = env.reset(seed=23)
    agents = list(env.possible_agents)
    h.add(np.stack([obs[a] for a in agents]), [infos[a]["distance"] for a in agents])
    law = DiffusionLaw.for_env(env)
    space = env.action_space(agents[0])
    rng = np.random.default_rng(7)
    for step in range(2 * STEPS):
        if not env.agents:
            break
        if step < STEPS:
            acts = law.act(obs)
        else:
            acts = {a: _random_actions(space, rng) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        live = list(obs)
        h.add(env.positions, env.active, np.stack([obs[a] for a in live]))
        h.add([rew[a] for a in live], [term[a] for a in live])
        h.add([trunc[a] for a in live])
        h.add([infos[a]["distance"] for a in live], [infos[a]["step"] for a in live])
    h.add_rng(env.np_random)
    return h.h.hexdigest()


def _agent_vec(b: int, kw: dict[str, Any]) -> str:
    env = AgentVecEnv(b, **kw)
    env.seed(24)
    h = _Hash()
    obs = env.reset()
    h.add(obs)
    law = DiffusionLaw.for_env(env)
    rng = np.random.default_rng(8)
    for step in range(2 * STEPS):
        if step < STEPS:
            act = env.normalize_actions(law(obs))
        else:
            act = rng.uniform(-1, 1, (env.num_envs, env.action_space.shape[0]))
        obs, r, d, infos = env.step(act.astype(np.float32))
        h.add(env.positions, env.active, obs, r, d, infos[0]["distance"])
    h.add_rng(env.np_random)
    return h.h.hexdigest()


V0, V1 = "swarm_envs/Coverage-v0", "swarm_envs/Coverage-v1"
RICH = {"observations": ("field", "gradient", "state", "time")}
CASES: dict[str, Callable[[], str]] = {
    "gym_v0_3000": lambda: _gym(V0, {"n_agents": 3000}),
    "gym_v0_rich": lambda: _gym(V0, {"n_agents": 2000, **RICH, "init": "uniform"}),
    "gym_v0_1d": lambda: _gym(V0, {"n_agents": 700, "dim": 1, "field": "sin"}),
    "gym_v0_3d": lambda: _gym(
        V0, {"n_agents": 700, "dim": 3, "field": "gaussian_mixture", **RICH}
    ),
    "gym_v0_metric": lambda: _gym(
        V0, {"n_agents": 900, "metric": "hellinger", "metric_grid": 5}
    ),
    "gym_v0_diff": lambda: _gym(V0, {"n_agents": 1500, "reward": "difference"}),
    "gym_v1_3000": lambda: _gym(V1, {"n_agents": 3000}),
    "gym_v1_rooms": lambda: _gym(V1, {"n_agents": 2000, "domain": "rooms"}),
    "vec_v0_diff": lambda: _vector(
        V0, 3, {"n_agents": 2000, "reward": "difference", "max_steps": 5}
    ),
    "vec_v1_t1": lambda: _vector(V1, 2, {"n_agents": 20000, "threads": 1}),
    "vec_v1_t2": lambda: _vector(V1, 2, {"n_agents": 20000, "threads": 2}),
    "vec_v1_impr": lambda: _vector(
        V1, 3, {"n_agents": 7000, "reward": "improvement", "threads": 2}
    ),
    "pz_v0_team": lambda: _parallel(coverage_v0, {"n_agents": 300}),
    "pz_v0_diff": lambda: _parallel(
        coverage_v0, {"n_agents": 300, "reward": "difference", "max_steps": 6}
    ),
    "pz_v1": lambda: _parallel(coverage_v1, {"n_agents": 500, **RICH}),
    "agentvec_v0": lambda: _agent_vec(
        2, {"n_agents": 1000, "max_steps": 5, "version": 0}
    ),
    "agentvec_v1": lambda: _agent_vec(
        2, {"n_agents": 9000, "version": 1, "threads": 2}
    ),
}

#: The ufuncs whose loops numpy picks by CPU and whose results (in the last bit)
#: depend on the loop: exp/log/sin/cos/tanh/expm1/log1p/power/arctan2 of float32
#: and float64 (the fields, the metric floors, the switching rates use them).
_UFUNCS = "exp|expm1|log|log1p|sin|cos|tanh|power|arctan2"


def _loops(target: str | None = None) -> str:
    """Which loop numpy runs for each of :data:`_UFUNCS` here (or all at ``target``).

    numpy dispatches these ufuncs by CPU: on an x86-64-v4 (AVX-512) machine its
    own vector code, on an x86-64-v3 (AVX2) one other vector code or the C
    library's, and they round differently in the last bit, so a trajectory's
    bytes depend on the machine's family as much as on the code. The digests
    are kept per family.
    """
    try:
        from numpy.lib.introspect import opt_func_info
    except ImportError:  # numpy < 2: no introspection, no recorded family
        return f"{platform.machine()} numpy {np.__version__}"
    info = opt_func_info(func_name=f"^({_UFUNCS})$", signature="^[fd]+$")
    return (
        platform.machine()
        + " "
        + ";".join(
            f"{f}.{sig}={target or v['current']}"
            for f in sorted(info)
            for sig, v in sorted(info[f].items())
        )
    )


#: The digests per family of numpy loops (:func:`_loops`). The first set was
#: recorded in 0.2.0 on the x86-64-v4 (AVX-512) development VM, the second on an
#: x86-64-v3 (AVX2, AMD EPYC) one with the code of 0.2.0's last landing (72a4f6a)
#: before the work that followed: the cases without those ufuncs' results in
#: their bytes agree between the two.
DIGESTS_BY_LOOPS: dict[str, dict[str, str]] = {
    _loops("X86_V4"): {
        "gym_v0_3000": "822aebba53485aa18be0e1f8680b722f49559a9c78ed90b9588cb17c860d92b3",
        "gym_v0_rich": "90ea2894cb69b1bc60f730f7d84ebf5cc2c237693d450c832def79dc17a1cb11",
        "gym_v0_1d": "49405dc27344fbb14b20434852d5530a0c43b2803e3d83bbe5f9782b03294879",
        "gym_v0_3d": "a5e7310520352ae78d8cc8017f8ea4c1837812500cdb34d15eb887534e39ab25",
        "gym_v0_metric": "78eeaa9ddaefab4082db70e9003375aa61f6723bfa8013f0eb34c11c6d4a2a66",
        "gym_v0_diff": "6f8f5fda49366a21caf254aca5a4977d829eeb3f464b824fb3ace8357dfa741f",
        "gym_v1_3000": "1aebc800f7fb8fe32014b095225fccfc752382c7fba8b078d9a8fc40e226ca93",
        "gym_v1_rooms": "d4bc853fdcb802208ea1a9daeed3386b6dd0366b803f84b859144b7fac6679c1",
        "vec_v0_diff": "ba3c903ffaa8b24664d006c1179288ab39613703b3ccee8b1e0c8fb239a008a3",
        "vec_v1_t1": "2cdc1712ff2598e2125e1f01880539e8900328c12bfb3650431911afaac7b592",
        "vec_v1_t2": "2cdc1712ff2598e2125e1f01880539e8900328c12bfb3650431911afaac7b592",
        "vec_v1_impr": "c04adc20652c289e7f10e0d89531810f624fd79b4bf108346df5eebe68c52e57",
        "pz_v0_team": "99acab393a991db26831630f0fa4ad706e37e8183eb30134666eca39c7cb8f87",
        "pz_v0_diff": "89c3229be005b52d96b8c02079acdcc5af7f1cc5ca7449ec8a6da480da894929",
        "pz_v1": "88c079794d6e0bf19544882bf0056ad14ded6f75b1263017e56c4d84e5f4a562",
        "agentvec_v0": "f8befc5e67d5801e04dec4dc50ff7697bfef4ba217668c0adf02c81b170279a7",
        "agentvec_v1": "a8e0dcaeab0c42c929748bc7d0025b52385188f43d60dcd0e93cddeae84a83a7",
    },
    platform.machine()
    + " "
    + ";".join(
        f"{f}.{sig}={t}"
        for f, sig, t in [
            ("arctan2", "ddd", "baseline(X86_V2)"),
            ("arctan2", "fff", "baseline(X86_V2)"),
            ("cos", "dd", "X86_V3"),
            ("cos", "ff", "X86_V3"),
            ("exp", "dd", "X86_V3"),
            ("exp", "ff", "X86_V3"),
            ("expm1", "dd", "baseline(X86_V2)"),
            ("expm1", "ff", "baseline(X86_V2)"),
            ("log", "dd", "X86_V3"),
            ("log", "ff", "X86_V3"),
            ("log1p", "dd", "baseline(X86_V2)"),
            ("log1p", "ff", "baseline(X86_V2)"),
            ("power", "ddd", "baseline(X86_V2)"),
            ("power", "fff", "baseline(X86_V2)"),
            ("sin", "dd", "X86_V3"),
            ("sin", "ff", "X86_V3"),
            ("tanh", "dd", "X86_V3"),
            ("tanh", "ff", "X86_V3"),
        ]
    ): {
        "gym_v0_3000": "822aebba53485aa18be0e1f8680b722f49559a9c78ed90b9588cb17c860d92b3",
        "gym_v0_rich": "90ea2894cb69b1bc60f730f7d84ebf5cc2c237693d450c832def79dc17a1cb11",
        "gym_v0_1d": "49405dc27344fbb14b20434852d5530a0c43b2803e3d83bbe5f9782b03294879",
        "gym_v0_3d": "a5e7310520352ae78d8cc8017f8ea4c1837812500cdb34d15eb887534e39ab25",
        "gym_v0_metric": "551317eb7e526b6d82f9e7450d1a0d763d410f4871adaa769c1baf19520eb9a5",
        "gym_v0_diff": "6f8f5fda49366a21caf254aca5a4977d829eeb3f464b824fb3ace8357dfa741f",
        "gym_v1_3000": "1aebc800f7fb8fe32014b095225fccfc752382c7fba8b078d9a8fc40e226ca93",
        "gym_v1_rooms": "d4bc853fdcb802208ea1a9daeed3386b6dd0366b803f84b859144b7fac6679c1",
        "vec_v0_diff": "8397412801870ba059dcfcd26a249a821dddb358c1a7ddcf663b96c472f6d1d8",
        "vec_v1_t1": "c25d542d7695c1bde8150d74bfe62032d38ef4cd557f5977dd1e83a9f5dcf64f",
        "vec_v1_t2": "c25d542d7695c1bde8150d74bfe62032d38ef4cd557f5977dd1e83a9f5dcf64f",
        "vec_v1_impr": "a7aea01764c8b9a3754934f6870fe686112209d26671f0cdedcd414695ca4cbd",
        "pz_v0_team": "99acab393a991db26831630f0fa4ad706e37e8183eb30134666eca39c7cb8f87",
        "pz_v0_diff": "89c3229be005b52d96b8c02079acdcc5af7f1cc5ca7449ec8a6da480da894929",
        "pz_v1": "88c079794d6e0bf19544882bf0056ad14ded6f75b1263017e56c4d84e5f4a562",
        "agentvec_v0": "f8befc5e67d5801e04dec4dc50ff7697bfef4ba217668c0adf02c81b170279a7",
        "agentvec_v1": "a8e0dcaeab0c42c929748bc7d0025b52385188f43d60dcd0e93cddeae84a83a7",
    },
}

#: This machine's digests, or None where no family like it was recorded.
DIGESTS: dict[str, str] | None = DIGESTS_BY_LOOPS.get(_loops())


def record() -> dict[str, str]:
    """The digest of every case with the current code."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {name: fn() for name, fn in CASES.items()}


def _recorded() -> dict[str, str]:
    """This machine's family of digests (skips where none was recorded)."""
    if DIGESTS is None:
        pytest.skip(
            "no digests recorded for this machine's numpy loops "
            f"({_loops()}); record them with `python tests/test_fast_paths.py` "
            "on the code before a change (the kernels-on/off test still runs)"
        )
    return DIGESTS


@pytest.mark.parametrize("case", sorted(CASES))
def test_fast_paths_keep_the_trajectories(case):
    digests = _recorded()
    assert case in digests, f"no digest recorded for {case}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert CASES[case]() == digests[case]


def test_every_case_has_a_digest_in_every_family():
    for digests in DIGESTS_BY_LOOPS.values():
        assert set(digests) == set(CASES)


def test_v1_digests_do_not_depend_on_the_thread_count():
    for digests in DIGESTS_BY_LOOPS.values():
        assert digests["vec_v1_t1"] == digests["vec_v1_t2"]


#: The v1 cases again on other thread counts: trajectories do not depend on them.
THREAD_CASES: dict[str, tuple[str, Callable[[int], str]]] = {
    "vec_v1": (
        "vec_v1_t1",
        lambda t: _vector(V1, 2, {"n_agents": 20000, "threads": t}),
    ),
    "vec_v1_impr": (
        "vec_v1_impr",
        lambda t: _vector(
            V1, 3, {"n_agents": 7000, "reward": "improvement", "threads": t}
        ),
    ),
    "agentvec_v1": (
        "agentvec_v1",
        lambda t: _agent_vec(2, {"n_agents": 9000, "version": 1, "threads": t}),
    ),
    "gym_v1_3000": (
        "gym_v1_3000",
        lambda t: _gym(V1, {"n_agents": 3000, "threads": t}),
    ),
}


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("case", sorted(THREAD_CASES))
def test_v1_trajectories_on_any_thread_count(case, threads):
    digests = _recorded()
    name, run = THREAD_CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert run(threads) == digests[name]


@pytest.mark.parametrize("case", ["vec_v1_t2", "vec_v1_impr", "agentvec_v1"])
def test_worker_threads_give_the_recorded_trajectories(case, monkeypatch):
    """With the thresholds at 1 every chunked pass runs on the pool, even for the
    small swarms of these cases (which otherwise run inline): same digests."""
    import swarm_envs.core.parallel as parallel
    import swarm_envs.core.swarm as core_swarm
    import swarm_envs.tasks.coverage as coverage_task

    calls = []
    pool_of = parallel._pool

    def counting_pool(threads):
        calls.append(threads)
        return pool_of(threads)

    monkeypatch.setattr(core_swarm, "STEP_MIN_CHUNKS", 1)
    monkeypatch.setattr(coverage_task, "PASS_MIN_CHUNKS", 1)
    monkeypatch.setattr(parallel, "_pool", counting_pool)
    digests = _recorded()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert CASES[case]() == digests[case]
    assert calls and set(calls) == {2}


def _core(chunk_size: int, threads: int, n: int = 9000, b: int = 3) -> str:
    """The chunked core alone: per-agent D, drift (one step of moves longer than
    the box: the fold), a box away from the origin; no switching (whose log
    depends on the machine's loops)."""
    box = Box([-1.0, 0.5], [2.0, 3.0])
    x0 = box.sample_uniform(np.random.default_rng(31), (b, n))
    s = Swarm(
        box,
        x0,
        dtype=np.float32,
        streams="chunked",
        threads=threads,
        chunk_size=chunk_size,
    )
    ctl = np.random.default_rng(32)
    g = np.random.default_rng(33)
    h = hashlib.sha256()
    for step in range(4):
        d = (ctl.random((b, n)) * 1.5).astype(np.float32)
        scale = 1500.0 if step == 2 else 4.0
        a = (ctl.standard_normal((b, n, 2)) * scale).astype(np.float32)
        s.step(g, 0.003, d, a if step else None)
        h.update(np.ascontiguousarray(s.positions).tobytes())
    h.update(repr(g.bit_generator.state).encode())
    return h.hexdigest()


#: :func:`_core` per chunk size, recorded with 0.2.0 (9fed35a; its numba kernels on
#: and off alike). 30 000 agents per chunk: one chunk, drawn from the passed
#: generator.
CORE_DIGESTS = {
    1000: "66bf10b128b1096d8739914c392a271ede86e4d9ed6d82f4db36c541612c8bae",
    4096: "e4fc6a5b4d2f3e77636788cb07e18a95e2de1269da88941c5c42d7d6afedd5e9",
    5001: "f8e58bd5b77c5d1853d9397e2837ab35aee3f714f87b416065fcca36fe8c4809",
    16384: "754b4b3243f2a67af64a161cb53b8f0636e8d89f664dd27ae381109f07fe6558",
    30000: "648f52ae63c28f2edc977537b0f82493680d3053deb0f043b62b8b422e238e86",
}


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("chunk_size", sorted(CORE_DIGESTS))
def test_chunked_core_keeps_its_trajectories_at_any_chunk_size(chunk_size, threads):
    assert _core(chunk_size, threads) == CORE_DIGESTS[chunk_size]


if __name__ == "__main__":
    for name, digest in record().items():
        print(f'    "{name}": "{digest}",')
    sys.exit(0)


def test_observation_rows_handed_out_never_change():
    env = coverage_v1.parallel_env(n_agents=300, max_steps=50)
    obs, _ = env.reset(seed=0)
    law = DiffusionLaw.for_env(env)
    held = [obs]  # a whole dict, kept
    copies = [{a: v.copy() for a, v in obs.items()}]
    row = None
    for step in range(12):
        obs = env.step(law.act(obs))[0]
        if step == 3:  # one row only, from a dict that is then dropped
            row, row_copy = obs["agent_7"], obs["agent_7"].copy()
        if step == 6:  # a view of the buffer behind the rows
            part, part_copy = obs["agent_1"][:1], obs["agent_1"][:1].copy()
        if step == 8:
            held.append(obs)
            copies.append({a: v.copy() for a, v in obs.items()})
    for h, c in zip(held, copies):
        assert all(np.array_equal(h[a], c[a]) for a in c)
    np.testing.assert_array_equal(row, row_copy)
    np.testing.assert_array_equal(part, part_copy)


def test_observation_rows_do_not_depend_on_holding_the_dicts():
    # The usual loop drops the previous dict; holding every dict instead gives
    # the same rows (each step's rows are views of a fresh array, 4f8237f).
    env = coverage_v1.parallel_env(n_agents=300, max_steps=50)
    obs, _ = env.reset(seed=0)
    law = DiffusionLaw.for_env(env)
    for _ in range(6):
        obs = env.step(law.act(obs))[0]
    ref = coverage_v1.parallel_env(n_agents=300, max_steps=50)
    r_obs, _ = ref.reset(seed=0)
    held = [r_obs]
    for _ in range(6):  # holding every dict
        r_obs = ref.step(law.act(r_obs))[0]
        held.append(r_obs)
    assert all(np.array_equal(obs[a], r_obs[a]) for a in obs)


def test_action_dicts_of_any_order_and_type_give_the_same_step():
    runs = []
    for kind in ("rows", "lists", "shuffled", "scalars"):
        env = coverage_v0.parallel_env(n_agents=50, controls=("diffusion",))
        env.reset(seed=3)
        rng = np.random.default_rng(1)
        for _ in range(3):
            a = rng.uniform(0, 1, (50, 1)).astype(np.float32)
            agents = list(env.agents)
            if kind == "rows":
                acts = dict(zip(agents, a))
            elif kind == "lists":
                acts = dict(zip(agents, a.tolist()))
            elif kind == "shuffled":
                acts = {g: a[i] for i, g in reversed(list(enumerate(agents)))}
            else:
                acts = {g: float(a[i, 0]) for i, g in enumerate(agents)}
            env.step(acts)
        runs.append(env.positions)
    for r in runs[1:]:
        np.testing.assert_array_equal(r, runs[0])


def test_infos_are_shared_until_the_episode_ends():
    env = coverage_v0.parallel_env(n_agents=20, max_steps=2)
    obs, infos = env.reset(seed=0)
    law = DiffusionLaw.for_env(env)
    _, _, _, trunc, infos = env.step(law.act(obs))
    assert infos["agent_0"] is infos["agent_1"] and not any(trunc.values())
    _, _, _, trunc, infos = env.step(law.act(obs))
    assert all(trunc.values()) and infos["agent_0"] is not infos["agent_1"]
    assert infos["agent_0"] == infos["agent_1"]


@pytest.mark.parametrize("n", [1, 2, 3, 2999, 3000])
@pytest.mark.parametrize("pre", [0, 1])
def test_a_step_without_switching_leaves_the_generator_as_drawing_would(n, pre):
    # The single stream skips the switching uniforms when no rate is positive; the
    # generator must end where the step that draws them leaves it (odd and even
    # counts, with and without a kept half of a 64-bit output).
    box = Box.unit(2)
    x0 = np.full((1, n, 2), 0.5)
    rng = np.random.default_rng(9)
    ref = np.random.default_rng(9)
    rng.random(pre, dtype=np.float32)
    ref.random(pre, dtype=np.float32)
    s = Swarm(box, x0, dtype=np.float32)
    s.step(rng, 1e-3, 0.3, switching=np.zeros((1, n)), k=2.0)
    z = ref.standard_normal((2, 1, n), dtype=np.float32)
    ref.random((1, n), dtype=np.float32)
    assert rng.bit_generator.state == ref.bit_generator.state
    expect = np.float32(0.5) + z * np.float32(np.sqrt(2e-3) * 0.3)
    np.testing.assert_allclose(s.positions[0], expect[:, 0].T, rtol=1e-6)
    assert s.active.all()


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("b", [1, 3])
def test_chunked_lookup_agrees_with_the_grids(b, threads):
    # The one-pass lookup (several chunks, swarm offsets, threads) against the
    # grids' own cell_index: cell edges, walls and random points.
    from swarm_envs.tasks import CoverageTask

    n = 20_000
    task = CoverageTask(b, n_agents=n, reward="difference", threads=threads)
    rng = np.random.default_rng(4)
    edges = np.concatenate([np.arange(9) / 8, np.arange(0, 1025, 37) / 1024])
    x = rng.random((b, n, 2))
    x[:, : edges.size, 0] = edges
    x[:, edges.size : 2 * edges.size, 1] = edges
    x[:, -1] = 1.0
    task.reset(rng, positions=x)
    pos = task.positions
    grid = task.coverage_metric.grid
    np.testing.assert_array_equal(task.fractions, grid.fractions(pos))
    np.testing.assert_array_equal(task.observe()[..., 0], task.table.value(pos))
    cells = grid.cell_index(pos)
    inv = (1.0 / task.target).astype(np.float32)  # (as the task computes it)
    per_cell = (1.0 - task.fractions * inv).astype(np.float32)
    want = np.take_along_axis(per_cell, cells, axis=1)
    np.testing.assert_array_equal(task.agent_rewards(), want)
