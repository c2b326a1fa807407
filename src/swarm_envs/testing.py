"""Reusable checks for multi-agent and batched envs (PettingZoo's ``test/`` in spirit).

PettingZoo's ``parallel_seed_test`` compares one step; :func:`determinism_test`
compares whole trajectories: two envs reset with the same seed and driven by the
same action sequence must return identical observations, rewards, terminations,
truncations and infos for ``n_steps`` steps, and an env reset with another seed must
differ. It works on every face of the coverage env and on any env of these kinds:

* a PettingZoo ``ParallelEnv`` or ``AECEnv``,
* a Gymnasium ``Env`` or ``VectorEnv``,
* a stable-baselines3 ``VecEnv`` (seeded with ``.seed()`` before ``reset()``).

Actions are drawn from their spaces by a generator seeded with ``action_seed``, in
the same order in every run, so both runs see the same actions.

Example:
    >>> from swarm_envs import coverage_v0
    >>> determinism_test(lambda: coverage_v0.parallel_env(n_agents=20), n_steps=10)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence

__all__ = ["determinism_test", "rollout"]


def _sample(
    space: spaces.Space, rng: np.random.Generator, count: int | None = None
) -> Any:
    """Draw from ``space`` with ``rng`` (``count`` draws stacked, or one)."""
    shape = () if count is None else (count,)
    if (
        isinstance(space, spaces.Box)
        and np.all(np.isfinite(space.low))
        and np.all(np.isfinite(space.high))
    ):
        u = rng.random(shape + space.shape)
        return (space.low + u * (space.high - space.low)).astype(space.dtype)
    if isinstance(space, spaces.Discrete):
        return (space.start + rng.integers(0, space.n, size=shape)).astype(space.dtype)
    space.seed(int(rng.integers(2**31)))
    if count is None:
        return space.sample()
    return np.stack([space.sample() for _ in range(count)])


def _kind(env: Any) -> str:
    from gymnasium import Env
    from gymnasium.vector import VectorEnv
    from pettingzoo import AECEnv, ParallelEnv

    if isinstance(env, ParallelEnv):
        return "parallel"
    if isinstance(env, AECEnv):
        return "aec"
    if isinstance(env, VectorEnv):
        return "vector"
    if isinstance(env, Env):
        return "gym"
    if hasattr(env, "step_async") and hasattr(env, "step_wait"):
        return "sb3"
    raise TypeError(f"unsupported env type {type(env).__name__}")


def rollout(
    env: Any, seed: int | None, n_steps: int, action_seed: int = 0
) -> list[Any]:
    """Reset ``env`` with ``seed`` and record ``n_steps`` steps of random actions.

    Args:
        env: A PettingZoo Parallel/AEC env, a Gymnasium Env/VectorEnv or an SB3
            VecEnv.
        seed: The reset seed.
        n_steps: Steps to record (cycles of all agents for an AEC env). An
            episode that ends earlier is reset without a seed and continued.
        action_seed: Seed of the action generator.

    Returns:
        The recorded returns of ``reset`` and every step, in order.
    """
    kind = _kind(env)
    rng = np.random.default_rng(action_seed)
    record: list[Any] = []
    if kind == "parallel":
        record.append(env.reset(seed=seed))
        for _ in range(n_steps):
            if not env.agents:
                record.append(env.reset())
            acts = {a: _sample(env.action_space(a), rng) for a in env.agents}
            record.append(env.step(acts))
    elif kind == "aec":
        env.reset(seed=seed)
        for _ in range(n_steps):
            if not env.agents:
                env.reset()
            for _ in range(len(env.agents)):
                agent = env.agent_selection
                obs, rew, term, trunc, info = env.last()
                record.append((agent, obs, rew, term, trunc, info))
                act = None if term or trunc else _sample(env.action_space(agent), rng)
                env.step(act)
                if not env.agents:
                    break
    elif kind in ("gym", "vector"):
        record.append(env.reset(seed=seed))
        for _ in range(n_steps):
            out = env.step(_sample(env.action_space, rng))
            record.append(out)
            if kind == "gym" and (out[2] or out[3]):
                record.append(env.reset())
    else:  # sb3
        env.seed(seed)
        record.append(env.reset())
        for _ in range(n_steps):
            env.step_async(_sample(env.action_space, rng, env.num_envs))
            record.append(env.step_wait())
    return record


def determinism_test(
    env_fn: Callable[[], Any],
    n_steps: int = 100,
    seed: int = 42,
    other_seed: int | None = None,
    action_seed: int = 0,
) -> None:
    """Same seed → identical trajectories for ``n_steps``; another seed differs.

    Args:
        env_fn: Makes a fresh env (called three times).
        n_steps: Length of the compared trajectories.
        seed: The shared reset seed.
        other_seed: A seed whose trajectory must differ (``seed + 1`` by default).
        action_seed: Seed of the action sequence (the same in all three runs).

    Raises:
        AssertionError: If the two same-seed runs differ anywhere (the message
            says at which record), or the other seed's run equals them.
    """
    other_seed = seed + 1 if other_seed is None else other_seed
    envs = [env_fn() for _ in range(3)]
    try:
        first = rollout(envs[0], seed, n_steps, action_seed)
        second = rollout(envs[1], seed, n_steps, action_seed)
        third = rollout(envs[2], other_seed, n_steps, action_seed)
    finally:
        for e in envs:
            e.close()
    assert len(first) == len(second), "same-seed runs recorded different lengths"
    for i, (a, b) in enumerate(zip(first, second)):
        assert data_equivalence(a, b), (
            f"same-seed runs differ at record {i} of {len(first)}"
        )
    assert not all(data_equivalence(a, c) for a, c in zip(first, third)), (
        f"runs with seeds {seed} and {other_seed} are identical"
    )
