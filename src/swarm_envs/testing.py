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

:func:`check_door` checks the input contract of an env (run it on your own env
configs): bad actions (wrong dtypes, shapes, NaN/inf), bad seeds and reset options,
a step before the first reset and after the episode's end, each refused with a
clear error (``ValueError``/``TypeError``, which ``ResetNeeded`` and
``EpisodeOver`` are) that leaves the env as it was (positions, step count, the
generator's state); finite out-of-range actions accepted (clipped); and the env
pickled mid-episode continuing exactly as the original.

Example:
    >>> from swarm_envs import coverage_v0
    >>> determinism_test(lambda: coverage_v0.parallel_env(n_agents=20), n_steps=10)
    >>> check_door(lambda: coverage_v0.parallel_env(n_agents=20, max_steps=3))
"""

from __future__ import annotations

import pickle
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from gymnasium import error as gym_error
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence

__all__ = [
    "DoorError",
    "bad_actions",
    "check_door",
    "determinism_test",
    "env_kind",
    "rollout",
    "state_of",
    "step_env",
]

#: What a refused input may raise: every error of the door is one of these
#: (``ResetNeeded``, ``EpisodeOver`` and ``ArgumentTypeError`` included).
CLEAR_ERRORS = (ValueError, TypeError)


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


def env_kind(env: Any) -> str:
    """``"parallel"``, ``"aec"``, ``"vector"``, ``"gym"`` or ``"sb3"``.

    Raises:
        TypeError: For any other object.
    """
    return _kind(env)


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


# ======================================================================= the door
class DoorError(AssertionError):
    """An input contract that :func:`check_door` found broken (the message says how)."""


def _generator(env: Any) -> np.random.Generator | None:
    """The face's generator (unwrapping wrappers), without creating one."""
    todo, seen = [env], set()
    while todo:
        obj = todo.pop(0)
        if obj is None or id(obj) in seen:
            continue
        seen.add(id(obj))
        d = getattr(obj, "__dict__", {})
        for name in ("_np_random", "np_random"):
            g = d.get(name)
            if isinstance(g, np.random.Generator):
                return g
        for attr in ("unwrapped", "env", "venv", "par_env", "aec_env"):
            try:
                todo.append(getattr(obj, attr, None))
            except Exception:  # wrappers may raise on attribute access
                continue
    return None


def state_of(env: Any) -> dict[str, Any]:
    """What a refused input must leave unchanged: positions, steps, the generator.

    Reads the task behind the env (:func:`~swarm_envs.tasks.base.task_of`) where
    there is one, else the env's own ``positions``; and the state of the face's
    generator.
    """
    from swarm_envs.tasks.base import task_of

    out: dict[str, Any] = {}
    task: Any
    try:
        task, _ = task_of(env)
    except TypeError:
        task = getattr(getattr(env, "unwrapped", env), "task", None)
    if task is not None:
        for name in ("positions", "steps", "snapshot", "active"):
            try:
                v = getattr(task, name)
            except Exception:  # (before the first reset)
                continue
            out[name] = np.array(v, copy=True)
    g = _generator(env)
    if g is not None:
        out["rng"] = g.bit_generator.state
    agent = getattr(env, "__dict__", {}).get("agent_selection")
    if agent is not None or _kind(env) == "aec":
        try:
            out["agent_selection"] = env.agent_selection
        except Exception:
            pass
    return out


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(data_equivalence(a[k], b[k]) for k in a)


def _action_space(env: Any) -> spaces.Space:
    kind = _kind(env)
    if kind in ("parallel", "aec"):
        agent = env.agent_selection if kind == "aec" else env.possible_agents[0]
        return env.action_space(agent)
    return env.action_space


def _good_action(env: Any, rng: np.random.Generator) -> Any:
    kind = _kind(env)
    if kind == "parallel":
        agents = env.agents or env.possible_agents
        return {a: _sample(env.action_space(a), rng) for a in agents}
    if kind == "sb3":
        return _sample(env.action_space, rng, env.num_envs)
    return _sample(_action_space(env), rng)


def step_env(env: Any, action: Any) -> Any:
    """One step of any kind of env (``step_async`` + ``step_wait`` for SB3)."""
    if _kind(env) == "sb3":
        env.step_async(action)
        return env.step_wait()
    return env.step(action)


def bad_actions(good: Any) -> Iterator[tuple[str, Any]]:
    """Actions just outside the space, made from a good one: (what, action).

    Booleans, complex numbers, strings and objects of the right shape, a row too
    few or too many, an extra axis, NaN, inf, −inf, a ragged list, and None. For a
    PettingZoo action dict: one agent's value so spoiled, a missing and an unknown
    agent, and not a dict.
    """
    if isinstance(good, dict):
        first = next(iter(good))
        for what, bad in bad_actions(np.asarray(good[first])):
            yield f"{first}: {what}", {**good, first: bad}
        rest = dict(good)
        rest.pop(first)
        yield "a missing agent", rest
        yield "an unknown agent", {**good, "no_such_agent": good[first]}
        yield "a list, not a dict", list(good.values())
        return
    a = np.asarray(good)
    yield "booleans", a.astype(bool)
    yield "complex numbers", a.astype(np.complex128)
    yield "strings", np.full(a.shape, "x")
    yield "objects", np.full(a.shape, None, dtype=object)
    if a.ndim >= 1:
        yield "a row too few", a[:-1]
        yield "a row too many", np.concatenate([a, a[:1]])
    yield "an extra axis", a[..., None, None]
    yield "a ragged list", [[0.0], [0.0, 0.0]]
    yield "None", None
    flat = a.astype(np.float64).ravel()
    for what, v in (("NaN", np.nan), ("inf", np.inf), ("-inf", -np.inf)):
        b = flat.copy()
        if b.size:
            b[b.size // 2] = v
            yield what, b.reshape(a.shape)


def _refused(env: Any, what: str, call: Callable[[], Any]) -> None:
    """``call`` must raise a clear error and leave ``env`` as it was."""
    before = state_of(env)
    try:
        call()
    except CLEAR_ERRORS:
        pass
    except Exception as e:
        raise DoorError(
            f"{what}: raised {type(e).__name__} ({e}), not a ValueError or TypeError"
        ) from e
    else:
        raise DoorError(f"{what}: accepted, but it should be refused")
    if not _same(before, state_of(env)):
        changed = [
            k for k in before if not data_equivalence(before[k], state_of(env).get(k))
        ]
        raise DoorError(f"{what}: refused, but the env changed ({changed})")


def _episode_length(env: Any) -> int:
    from swarm_envs.tasks.base import task_of

    try:
        task, _ = task_of(env)
        return int(task.max_steps)
    except (TypeError, AttributeError):
        return int(getattr(env.unwrapped, "n_snapshots", 0)) + 1


def check_door(
    env_fn: Callable[[], Any], seed: int = 0, max_episode: int = 2000
) -> None:
    """Check an env's input contract: every bad input refused clearly, nothing lost.

    For a Gymnasium ``Env`` or ``VectorEnv``, a PettingZoo parallel or AEC env, or
    an SB3 ``VecEnv`` of this package (build it with a small ``n_agents`` and
    ``max_steps``), checks that

    * ``step()`` before the first ``reset()`` raises ``ResetNeeded``;
    * bad seeds (−1, 1.5, a string, a list) and reset options (not a dict, an
      unknown key) are refused, and leave the env as it was;
    * bad actions (:func:`bad_actions`) are refused with a ``ValueError`` or
      ``TypeError``, and leave the env as it was (positions, step count, the
      generator's state, the AEC agent selection);
    * finite actions beyond the bounds are accepted (clipped);
    * a copy pickled mid-episode steps exactly as the original;
    * ``step()`` after the episode's end raises ``EpisodeOver`` where no
      autoreset applies (single-swarm faces, the PettingZoo faces, a VectorEnv
      with ``autoreset_mode="disabled"``) and steps on where one does.

    Args:
        env_fn: Makes a fresh env (called twice).
        seed: The reset seed.
        max_episode: Longest episode to run to its end (longer ones skip that
            check).

    Raises:
        DoorError: Naming the first broken rule (an ``AssertionError``).
    """
    from swarm_envs.tasks.base import EpisodeOver, ResetNeeded

    env = env_fn()
    kind = _kind(env)
    rng = np.random.default_rng(seed + 1)
    try:
        # -- episode state: before any reset
        good = _good_action(env, rng) if kind != "aec" else None
        if kind == "aec":
            call: Callable[[], Any] = lambda: env.step(np.zeros(1))  # noqa: E731
        else:
            call = lambda: step_env(env, good)  # noqa: E731
        try:
            call()
        except ResetNeeded:
            pass
        except gym_error.ResetNeeded:
            # Gymnasium's OrderEnforcing wrapper (gymnasium.make's default) says it
            # before the env can; any other ResetNeeded is not this package's.
            if not _order_enforced(env):
                raise
        except Exception as e:
            raise DoorError(
                f"step() before reset() raised {type(e).__name__} ({e}), not "
                "ResetNeeded"
            ) from e
        else:
            raise DoorError("step() before reset() was accepted")
        _reset(env, kind, seed)
        # -- bad seeds and options
        if kind != "sb3":
            bad_resets: tuple[tuple[str, dict[str, Any]], ...] = (
                ("seed=-1", {"seed": -1}),
                ("seed=1.5", {"seed": 1.5}),
                ("seed='0'", {"seed": "0"}),
                ("seed=[0, 1]", {"seed": [0, 1]}),
                ("options=[1]", {"options": [1]}),
                ("options={'no_such_option': 1}", {"options": {"no_such_option": 1}}),
            )
            for what, kw in bad_resets:
                _refused(env, f"reset({what})", _call(env.reset, **kw))
        else:
            _refused(env, "seed(-1)", lambda: env.seed(-1))
        # -- bad actions
        good = _good_action(env, rng)
        for what, bad in bad_actions(good):
            _refused(env, f"an action of {what}", _call(step_env, env, bad))
        # -- finite actions beyond the bounds: clipped
        space = _action_space(env)
        if isinstance(space, spaces.Box):
            wild = _good_action(env, rng)
            if isinstance(wild, dict):
                wild = {a: np.asarray(v) * 0 + 1e6 for a, v in wild.items()}
            else:
                wild = np.asarray(wild) * 0 + 1e6
            try:
                step_env(env, wild)
            except Exception as e:
                raise DoorError(
                    f"finite actions beyond the bounds raised {type(e).__name__} "
                    f"({e}); they should be clipped"
                ) from e
        # -- pickled mid-episode
        _check_pickle(env, kind, rng)
        # -- after the end
        _check_end(env, kind, rng, max_episode, EpisodeOver)
    finally:
        env.close()


def _call(fn: Callable[..., Any], *args: Any, **kw: Any) -> Callable[[], Any]:
    """``fn`` with its arguments bound (a typed ``functools.partial``)."""
    return lambda: fn(*args, **kw)


def _order_enforced(env: Any) -> bool:
    """Whether Gymnasium's ``OrderEnforcing`` wrapper is around ``env``."""
    from gymnasium.wrappers import OrderEnforcing

    while hasattr(env, "env"):
        if isinstance(env, OrderEnforcing):
            return True
        env = env.env
    return False


def _reset(env: Any, kind: str, seed: int) -> Any:
    if kind == "sb3":
        env.seed(seed)
        return env.reset()
    return env.reset(seed=seed)


def _check_pickle(env: Any, kind: str, rng: np.random.Generator) -> None:
    if not _alive(env, kind):
        _reset(env, kind, 0)
    try:
        copy = pickle.loads(pickle.dumps(env))
    except Exception as e:
        raise DoorError(
            f"the env does not pickle mid-episode: {type(e).__name__}: {e}"
        ) from e
    try:
        for _ in range(2):
            if not _alive(env, kind):
                break
            act = _good_action(env, rng)
            out_a, out_b = step_env(env, act), step_env(copy, act)
            if not data_equivalence(out_a, out_b):
                raise DoorError("the env pickled mid-episode steps differently")
            if not _same(state_of(env), state_of(copy)):
                raise DoorError("the env pickled mid-episode ends in another state")
    finally:
        copy.close()


def _alive(env: Any, kind: str) -> bool:
    """Whether a step now is in an episode (not after its end)."""
    if kind in ("parallel", "aec"):
        return bool(env.agents) and not (
            kind == "aec"
            and (
                env.terminations[env.agent_selection]
                or env.truncations[env.agent_selection]
            )
        )
    if kind == "gym":
        from swarm_envs.tasks.base import task_of

        try:
            task, _ = task_of(env)
            return not bool(task.truncated[0] or task.terminated[0])
        except TypeError:
            inner = env.unwrapped
            return not getattr(getattr(inner, "task", None), "done", False) and not (
                getattr(inner, "_done", False)
            )
    return True


def _check_end(
    env: Any,
    kind: str,
    rng: np.random.Generator,
    max_episode: int,
    over: type[Exception],
) -> None:
    length = _episode_length(env)
    if length > max_episode:
        return
    _reset(env, kind, 1)
    if kind == "aec":
        for _ in range(length * len(env.possible_agents) + 1):
            if not _alive(env, kind):
                break
            env.step(_good_action(env, rng))
        agent = env.agent_selection
        _refused(
            env,
            f"an action (not None) for {agent}, done",
            lambda: env.step(_good_action(env, rng)),
        )
        for _ in env.agent_iter():
            env.step(None)
        _expect_over(env, lambda: env.step(None), over, "step() after the end")
        return
    for _ in range(length):
        step_env(env, _good_action(env, rng))
    disabled = kind == "vector" and str(getattr(env, "autoreset_mode", "")).endswith(
        "DISABLED"
    )
    if kind in ("gym", "parallel") or disabled:
        _expect_over(
            env,
            lambda: step_env(env, _good_action(env, rng)),
            over,
            "step() after the end",
        )
    else:  # autoreset: the batch steps on
        step_env(env, _good_action(env, rng))


def _expect_over(
    env: Any, call: Callable[[], Any], over: type[Exception], what: str
) -> None:
    before = state_of(env)
    try:
        call()
    except over:
        pass
    except Exception as e:
        raise DoorError(
            f"{what} raised {type(e).__name__} ({e}), not EpisodeOver"
        ) from e
    else:
        raise DoorError(f"{what} was accepted; it should raise EpisodeOver")
    if not _same(before, state_of(env)):
        raise DoorError(f"{what}: refused, but the env changed")
