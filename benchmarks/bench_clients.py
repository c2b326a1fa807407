"""Agent-steps per second through each RL client's entry point, N = 3000 agents.

Run: ``.venv/bin/python benchmarks/bench_clients.py`` (``--n``, ``--swarms``,
``--rounds``, ``--version``; ``--no-benchmarl`` skips the training measurement).

Setting: 2-D, case-1 field, the defaults of ``swarm_envs/Coverage-v{version}``
(``--version``, default 2: what ``make_env`` and ``AgentVecEnv`` default to; every
path runs the same version), all three
controls, ``"field"`` observation), actions of the diffusion law computed once (the
policy is not timed), episodes longer than the run (no resets). The stepping paths
are timed interleaved in one process (drift in machine load hits every row alike),
best of ``--rounds``; the last column is the median over the rounds of each
round's ratio to the VectorEnv (the two timed back to back):

* ``Gymnasium VectorEnv``: ``gymnasium.make_vec("swarm_envs/Coverage-v2",
  num_envs=B).step(actions)``;
* ``TorchRL native``: ``swarm_envs.torchrl.make_env(num_envs=B)``, one
  ``env.step_and_maybe_reset(td)`` (the collectors' loop: the step, ``step_mdp``,
  the done check);
* ``TorchRL native rollout``: ``env.rollout(T, policy)``, per step (the rollout
  also stacks the T steps);
* ``SB3 AgentVecEnv``: ``step_async`` + ``step_wait`` (B·N agent slots);
* ``PettingZooWrapper``: ``torchrl.envs.PettingZooWrapper(coverage_v2.parallel_env
  (...)).step(td)`` (one swarm);
* ``SuperSuit``: ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(parallel_env
  (...)), 1, base_class="stable_baselines3")`` ``step`` (one swarm: N slots).

``BenchMARL MAPPO`` is a training throughput, measured apart: ``Experiment.run()`` on
``swarm_envs.benchmarl.SwarmTask.COVERAGE`` (B swarms, 16 steps each per
iteration, 4 epochs of minibatches of 12000 agent-steps, 32×32 MLPs), agent-steps
collected per second of the whole run, and of the collection phases alone.
"""

from __future__ import annotations

import argparse
import importlib
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs.policies import DiffusionLaw
from swarm_envs.torchrl import make_env
from swarm_envs.wrappers import AgentVecEnv

BIG = 10**9  # max_steps: no truncation during the benchmark


def _time(fn: Callable[[], object], inner: int) -> float:
    t0 = time.perf_counter()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - t0) / inner


def stepping(
    n: int, b: int, rounds: int, version: int = 2
) -> dict[str, tuple[float, int, float]]:
    """Best seconds per step, agents per step and the median per-round speed ratio
    to the VectorEnv of each stepping path."""
    kw = {"n_agents": n, "max_steps": BIG, "version": version}
    vec = gym.make_vec(f"swarm_envs/Coverage-v{version}", num_envs=b, **kw)
    obs, _ = vec.reset(seed=0)
    law = DiffusionLaw.for_env(vec)
    acts = law(obs.reshape(-1, obs.shape[-1])).reshape(b, n, -1).astype(np.float32)

    tenv = make_env(num_envs=b, seed=0, **kw)
    state = {"td": tenv.reset()}
    action = torch.from_numpy(acts)

    def native_step() -> None:
        td = state["td"]
        td["agents", "action"] = action
        _, state["td"] = tenv.step_and_maybe_reset(td)

    def policy(td):
        td["agents", "action"] = action
        return td

    t_roll = 20

    def native_rollout() -> None:
        tenv.rollout(t_roll, policy, auto_reset=False, tensordict=state["td"],
                     break_when_any_done=False)  # fmt: skip

    agent_vec = AgentVecEnv(b, **kw)
    agent_vec.seed(0)
    agent_vec.reset()
    norm = agent_vec.normalize_actions(acts.reshape(b * n, -1))

    def agent_step() -> None:
        agent_vec.step_async(norm)
        agent_vec.step_wait()

    from torchrl.envs import PettingZooWrapper

    pz_kw = {"n_agents": n, "max_steps": BIG}
    pz_mod = importlib.import_module(f"swarm_envs.coverage_v{version}")
    pz = PettingZooWrapper(env=pz_mod.parallel_env(**pz_kw))
    pz_td = pz.reset()
    (group,) = pz.group_map
    pz_td[group, "action"] = torch.from_numpy(acts[0])

    paths: dict[str, tuple[Callable[[], object], int, int]] = {
        "Gymnasium VectorEnv": (lambda: vec.step(acts), b * n, 20),
        "TorchRL native": (native_step, b * n, 20),
        "TorchRL native rollout": (native_rollout, b * n * t_roll, 1),
        "SB3 AgentVecEnv": (agent_step, b * n, 20),
        "PettingZooWrapper": (lambda: pz.step(pz_td), n, 2),
    }
    try:
        import supersuit as ss

        ssv = ss.concat_vec_envs_v1(
            ss.pettingzoo_env_to_vec_env_v1(pz_mod.parallel_env(**pz_kw)),
            1,
            num_cpus=0,
            base_class="stable_baselines3",
        )
        ssv.reset()
        ss_acts = acts[0]
        paths["SuperSuit"] = (lambda: ssv.step(ss_acts), n, 5)
    except ImportError as e:  # reported, not hidden
        print(f"SuperSuit skipped: {e}")
    times: dict[str, list[float]] = {name: [] for name in paths}
    for _ in range(rounds):
        for name, (fn, _, inner) in paths.items():
            times[name].append(_time(fn, inner))
    ref = np.array(times["Gymnasium VectorEnv"]) / paths["Gymnasium VectorEnv"][1]
    out = {}
    for name, (_, agents, _) in paths.items():
        per_agent = np.array(times[name]) / agents
        out[name] = (min(times[name]), agents, float(np.median(ref / per_agent)))
    return out


def _clock_class():
    """A BenchMARL callback that timestamps collection and training (picklable)."""
    from benchmarl.experiment import Callback

    class Clock(Callback):
        def __init__(self) -> None:
            super().__init__()
            self.marks: list[tuple[str, float]] = []

        def on_batch_collected(self, batch) -> None:
            self.marks.append(("collected", time.perf_counter()))

        def on_train_end(self, training_td, group) -> None:
            self.marks.append(("trained", time.perf_counter()))

    Clock.__qualname__ = "Clock"
    globals()["Clock"] = Clock
    return Clock


def benchmarl(n: int, b: int, iters: int) -> dict[str, float]:
    """Agent-steps/s of a short MAPPO run through BenchMARL (and of its collection)."""
    import tempfile

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    from swarm_envs.benchmarl import SwarmTask

    rollout = 16
    task = SwarmTask.COVERAGE.get_from_yaml()
    task.config.update(n_agents=n)
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = None
    cfg.max_n_iters = iters
    cfg.on_policy_collected_frames_per_batch = b * rollout
    cfg.on_policy_n_envs_per_worker = b
    cfg.on_policy_minibatch_size = max(1, 12_000 // n)
    cfg.on_policy_n_minibatch_iters = 4
    cfg.loggers, cfg.evaluation, cfg.render, cfg.create_json = [], False, False, False
    cfg.checkpoint_at_end = False
    cfg.save_folder = tempfile.mkdtemp()
    algo = MappoConfig.get_from_yaml()
    algo.use_tanh_normal = False
    model = MlpConfig.get_from_yaml()
    model.num_cells = [32, 32]
    clock = _clock_class()()
    exp = Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model,
        critic_model_config=model,
        seed=0,
        config=cfg,
        callbacks=[clock],
    )
    t0 = time.perf_counter()
    exp.run()
    wall = time.perf_counter() - t0
    steps = iters * b * rollout * n
    collect, last = 0.0, t0
    for kind, t in clock.marks:
        if kind == "collected":
            collect += t - last
        last = t
    return {"wall": wall, "total": steps / wall, "collection": steps / collect}


def main() -> None:
    """Print the Markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--swarms", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--benchmarl-iters", type=int, default=3)
    ap.add_argument("--benchmarl", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--version", type=int, default=2, help="Coverage-v<version>")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    res = stepping(args.n, args.swarms, args.rounds, args.version)
    vec_rate = res["Gymnasium VectorEnv"][1] / res["Gymnasium VectorEnv"][0]
    print(
        f"Coverage-v{args.version}, N = {args.n}, B = {args.swarms} "
        "(1 for PettingZooWrapper and SuperSuit)\n"
    )
    print(
        "| path | ms per call, best | agent-steps/s, best | vs VectorEnv, best "
        "| vs VectorEnv, median of rounds |"
    )
    print("|---|---|---|---|---|")
    for name, (sec, agents, ratio) in res.items():
        rate = agents / sec
        print(
            f"| {name} | {1e3 * sec:.2f} | {rate:,.0f} | {rate / vec_rate:.3f} "
            f"| {ratio:.3f} |"
        )
    if args.benchmarl:
        bm = benchmarl(args.n, args.swarms, args.benchmarl_iters)
        print(
            f"| BenchMARL MAPPO (collect + train, {args.benchmarl_iters} iterations) "
            f"| {bm['wall']:.1f} s | {bm['total']:,.0f} | {bm['total'] / vec_rate:.3f} |"
        )
        print(
            f"| BenchMARL MAPPO (collection only) | | {bm['collection']:,.0f} "
            f"| {bm['collection'] / vec_rate:.3f} |"
        )


if __name__ == "__main__":
    main()
