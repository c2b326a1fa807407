"""The PettingZoo faces of any task: ``ParallelEnv`` and its AEC form.

A thin shell over a task with B = 1: ``step`` packs the action dict into one
(1, N, m) array and unpacks the (1, N, k) observations into a dict; no per-agent
simulation.

The dicts are what costs at N in the thousands (one Python object per agent), so
the face builds them the cheap ways: the flag dicts are copies of constant
templates; the agents share one info dict per step (read-only by convention),
except at the episode's end, where each agent gets its own (SuperSuit writes the
agent's final observation into it); the observation rows are views of the fresh
(N, k) array the task returns each step (so an observation handed out never
changes), put into a copy of a template dict (presized: no rehashing); and the
action dict's rows are read by one ``bytes.join`` when they are C-ordered numeric
arrays of one dtype and shape (m,), else row by row.

Every value of the action dict goes through the same checks as the Gymnasium
faces' action arrays (:func:`~swarm_envs.tasks.base.check_action_array`): real
numbers only (booleans, complex numbers, strings refused), shape (m,), finite.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_envs.core.validate import ArgumentTypeError, check_int
from swarm_envs.envs.face import TaskFace, check_render_mode, keep_on_error
from swarm_envs.tasks.base import (
    EpisodeOver,
    check_action_array,
    check_options,
    check_seed,
    episode_over,
    guard_rng,
    not_numeric,
    reset_needed,
)
from swarm_envs.tasks.config import TaskConfig

__all__ = ["TaskAECEnv", "TaskOrderEnforcingWrapper", "TaskParallelEnv", "aec_of"]

_DTYPE = operator.attrgetter("dtype")
_NDIM = operator.attrgetter("ndim")


def _few(names: list[str]) -> str:
    return f"{names[:5]}" + (f" (and {len(names) - 5} more)" if len(names) > 5 else "")


def _stack_rows(vals: list[Any], m: int) -> NDArray | None:
    """The action dict's values as one (N, m) array, the fast way, or None.

    For the usual dict of C-ordered (m,) rows of one native numeric dtype (a
    policy's output): one ``bytes.join`` of their buffers (three times as fast as
    ``np.concatenate``), after one pass each over their dtypes, lengths and
    numbers of axes. None for anything else (lists, scalars, mixed dtypes,
    booleans, strided rows): the row-by-row path then checks (and names) each.
    """
    try:
        dtypes = set(map(_DTYPE, vals))
        if len(dtypes) != 1:
            return None
        (dt,) = dtypes
        if (
            not isinstance(dt, np.dtype)
            or dt.kind not in "fiu"
            or not dt.isnative
            or list(map(len, vals)).count(m) != len(vals)
            or set(map(_NDIM, vals)) != {1}
        ):
            return None
        buf = b"".join(vals)  # BufferError for a row that is not C-ordered
    except (AttributeError, TypeError, BufferError, ValueError):
        return None
    if len(buf) != len(vals) * m * dt.itemsize:
        return None
    return np.frombuffer(buf, dtype=dt).reshape(len(vals), m)


def _row(agent: str, value: Any, m: int, layout: str) -> NDArray:
    """One agent's action as an (m,) array, checked like the Gymnasium faces' arrays."""
    try:
        a = np.asarray(value)
    except (ValueError, TypeError):  # ragged sequences
        raise ArgumentTypeError(
            f"action of {agent} must be numeric (real integers or floats), got a "
            f"ragged {type(value).__name__}"
        ) from None
    if a.dtype.kind not in "fiu":
        raise ArgumentTypeError(
            f"action of {agent} must be numeric (real integers or floats), got "
            + not_numeric(value, a.dtype)
        )
    if a.shape != (m,) and not (m == 1 and a.shape == ()):
        raise ValueError(
            f"action of {agent} has shape {a.shape}; it must have shape ({m},) "
            f"(layout {layout})"
        )
    return a.reshape(m)


class TaskParallelEnv(TaskFace, ParallelEnv):
    """One PettingZoo agent per robot of one swarm of a task.

    Args:
        config: The task's config; keywords override it.
        render_mode: ``"rgb_array"``, ``"human"`` or None.
        max_cycles: PettingZoo's name for ``max_steps`` (give one of them).
        **kw: Fields of the task's config.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        *,
        config: TaskConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
        **kw: Any,
    ) -> None:
        if max_cycles is not None:
            max_cycles = check_int("max_cycles", max_cycles)
            given = kw.get("max_steps")
            if given is not None and given != max_cycles:
                raise ValueError(
                    f"max_cycles={max_cycles} and max_steps={given} disagree; give "
                    "one of them"
                )
            kw["max_steps"] = max_cycles
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.task = self.task_class(1, config=config, **kw)
        t = self.task
        self.possible_agents = [f"agent_{i}" for i in range(t.n_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._agent_keys = self._index.keys()
        self._false = dict.fromkeys(self.possible_agents, False)
        self._true = dict.fromkeys(self.possible_agents, True)
        self._template: dict[str, Any] = dict.fromkeys(self.possible_agents)
        obs_space = spaces.Box(t.obs_low, t.obs_high, dtype=np.float32)
        act_space = spaces.Box(t.act_low, t.act_high, dtype=np.float32)
        # One space object per agent, always the same object (PettingZoo's checker).
        self.observation_spaces = dict.fromkeys(self.possible_agents, obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, act_space)
        lo, hi = t.state_bounds()
        self.state_space = spaces.Box(lo, hi, dtype=np.float32)
        self.np_random, self.np_random_seed = seeding.np_random()
        self._renderer = None
        self._needs_reset = True
        self.task.record_history = self.render_mode is not None

    # ---------------------------------------------------------------- spaces
    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(
                f"unknown agent {agent!r}; agents are 'agent_0' … "
                f"'agent_{self.task.n_agents - 1}'"
            )

    def observation_space(self, agent: str) -> spaces.Box:
        """The (shared) per-agent observation space."""
        self._check_agent(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The (shared) per-agent action space."""
        self._check_agent(agent)
        return self.action_spaces[agent]

    @property
    def max_cycles(self) -> int:
        """PettingZoo's name for ``max_steps`` (settable, as PettingZoo's tests do)."""
        return self.task.max_steps

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        steps = check_int("max_cycles", value)
        self.task.config = self.task.config.replace(max_steps=steps)
        self.task.max_steps = steps

    def state(self) -> NDArray[np.float32]:
        """The global state of the swarm (see the task's ``state``)."""
        return self.task.state(0)

    # --------------------------------------------------------------- episode
    def _infos(self, final: bool = True) -> dict[str, dict[str, Any]]:
        info = self.task.info(0, agent_rewards=False)
        if final:
            # One dict per agent: SuperSuit writes each agent's final observation
            # into it.
            return {a: dict(info) for a in self.agents}
        return dict.fromkeys(self._false, info)  # one dict, shared (read-only)

    def _flags(self, value: bool) -> dict[str, bool]:
        return (self._true if value else self._false).copy()

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        """Start an episode (``options``: see the task's reset options).

        Raises:
            ValueError: On a bad ``seed`` or option value (``TypeError`` too for an
                unknown option key); the env is then as it was before the call.
        """
        seed = check_seed(seed)
        opts = self._options(options)
        with keep_on_error(self, ("np_random", "np_random_seed"), self.np_random):
            if seed is not None:
                self.np_random, self.np_random_seed = seeding.np_random(seed)
            self.task.reset(self.np_random, options=opts)
        self._needs_reset = False
        self.agents = self.possible_agents[:]
        if self.render_mode == "human":
            self.render()
        return self._obs_dict(), self._infos()

    def _obs_dict(self) -> dict[str, NDArray[np.float32]]:
        """Rows of a fresh (N, k) observation array, in a copy of the template dict."""
        d: dict[str, Any] = self._template.copy()
        d.update(zip(self._agent_keys, self.task.observe()[0]))
        return d

    def _options(self, options: Any) -> dict[str, Any]:
        # PettingZoo's own API tests call reset(options={"options": 1}) to check that
        # reset takes options; that probe key is dropped, any other unknown key raises.
        return check_options(options, self.task.reset_options, ignore=("options",))

    def _pack(self, actions: Mapping[str, Any]) -> Any:
        """The action dict as one (N, m) array of its rows (the task's door checks it)."""
        if not isinstance(actions, Mapping):
            raise ArgumentTypeError(
                f"actions must be a dict {{agent: action}}, got {type(actions).__name__}"
            )
        in_order = list(actions) == self.possible_agents  # (the usual dict)
        if not in_order and actions.keys() != self._agent_keys:
            unknown = [a for a in actions if a not in self._index]
            if unknown:
                raise ValueError(f"unknown agent id(s) {_few(unknown)} in actions")
            missing = [a for a in self.agents if a not in actions]
            raise ValueError(
                f"actions are missing agent(s) {_few(missing)}; every live agent "
                "needs an action"
            )
        t = self.task
        m = t.action_size
        names = self.possible_agents
        arr = _stack_rows(list(actions.values()), m) if in_order else None
        if arr is None:
            layout = t.act_layout.describe()
            arr = np.array([_row(a, actions[a], m, layout) for a in names])
        return arr

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, NDArray[np.float32]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Step every agent; ``actions`` maps every live agent to its action."""
        if self._needs_reset:
            raise reset_needed()
        if not self.agents:
            raise episode_over(self.task.max_steps)
        t = self.task
        a = self._pack(actions)
        rng = self.np_random
        names = self.possible_agents
        with guard_rng(rng):  # (the task's act: its door, then its step)
            t.act(rng, a, batched=False, describe=lambda b, i: names[i])
        agents = self.agents
        obs = self._obs_dict()
        if t.agent_reward_mode:
            rewards = dict(zip(agents, t.agent_rewards()[0].tolist()))
        else:
            rewards = dict.fromkeys(self._false, float(t.team_rewards()[0]))
        done = bool(t.truncated[0])
        terminations = self._flags(bool(t.terminated[0]))
        truncations = self._flags(done)
        infos = self._infos(final=done)
        if done:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def render(self) -> NDArray[np.uint8] | None:
        """An rgb frame (``"rgb_array"``), a window update (``"human"``) or None."""
        return self._frame(0)

    def close(self) -> None:
        """Close the render window if any (safe to call twice)."""
        self._close_renderer()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_agent_keys")  # dict views do not pickle
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._agent_keys = self._index.keys()

    __str__ = TaskFace.__repr__


class TaskAECEnv(parallel_to_aec_wrapper):
    """``parallel_to_aec`` of a :class:`TaskParallelEnv`, forwarding its attributes.

    PettingZoo's converter hides the parallel env's attributes; this subclass
    passes the task's (``positions``, ``active``, ``field``, the bounds and layout,
    ``task``, ``config``) through, so ``env.positions`` and ``Law.for_env(env)``
    work on the AEC form too. Its ``step`` checks each agent's action when the
    agent acts (the parallel face's checks and messages), so a refused action is
    not stored and the env is as it was; a step after the episode's end raises
    :class:`~swarm_envs.tasks.EpisodeOver`. Everything else is the upstream
    converter.
    """

    def step(self, action: Any) -> None:
        """Take the selected agent's action (the env steps once all have acted).

        Raises:
            ResetNeeded: Before the first reset.
            EpisodeOver: When every agent is gone, or for an action (not None)
                of an agent that is done.
            ValueError: On a bad action, naming the agent (nothing is stored).
        """
        par: TaskParallelEnv = self.env
        if par._needs_reset:
            raise reset_needed()
        agent = self.agent_selection
        t = par.task
        if not self.agents:
            raise episode_over(t.max_steps)
        if self.terminations[agent] or self.truncations[agent]:
            if action is not None:
                raise EpisodeOver(
                    f"the episode is over for {agent} (truncated after "
                    f"{t.max_steps} steps): step(None) to remove it, or call reset()"
                )
        else:
            m = t.action_size
            row = _row(agent, action, m, t.act_layout.describe())
            check_action_array(
                row[None], (1, m), t.act_layout, lambda b, i: agent, batched=False
            )
        super().step(action)

    _FORWARDED: ClassVar[frozenset[str]] = frozenset(
        {"positions", "active", "task", "config", "distance", "max_cycles", "np_random"}
    )

    def __getattr__(self, name: str) -> Any:
        inner = self.__dict__.get("env")
        if inner is not None:
            task = inner.__dict__.get("task")
            if name in self._FORWARDED or (
                task is not None and name in type(task).face_attributes
            ):
                return getattr(inner, name)
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")


class TaskOrderEnforcingWrapper(OrderEnforcingWrapper):
    """PettingZoo's order enforcing, with this package's error for a step before reset.

    Upstream raises an ``AssertionError``; every face here raises
    :class:`~swarm_envs.tasks.ResetNeeded` (a ``RuntimeError`` and a
    ``ValueError``) with the same message.
    """

    def step(self, action: Any) -> None:
        """The wrapped env's step, after the reset check."""
        if not self._has_reset:
            raise reset_needed()
        if not self.env.agents:  # (upstream only warns, and the step is lost)
            raise episode_over(self.env.unwrapped.task.max_steps)
        super().step(action)


def aec_of(parallel: TaskParallelEnv) -> OrderEnforcingWrapper:
    """The AEC form of a parallel face (PettingZoo's converter + order enforcing)."""
    return TaskOrderEnforcingWrapper(TaskAECEnv(parallel))
