"""The task protocol: B swarms of one task, stepped as one batch.

A *task* is the simulator behind every face (VMAS's scenario/simulator split is the
model). It knows nothing of Gymnasium, PettingZoo or SB3: it holds B independent
swarms, takes a ``(B, R, m)`` array of actions and produces ``(B, R, k)``
observations, per-swarm and per-row rewards, distances, truncation flags and info.
R is the number of observation/action rows per swarm: the agents (``n_rows ==
n_agents``), or the graph's nodes in the graph task's ``action_mode="node"``.

The faces in :mod:`swarm_envs.envs` (Gymnasium ``Env`` and ``VectorEnv``,
PettingZoo parallel/AEC) and :class:`swarm_envs.wrappers.AgentVecEnv` (SB3) are
each written once over this protocol; client integrations (TorchRL, RLlib) build
on it the same way. A face owns the random generator and passes it to
:meth:`Task.reset` and :meth:`Task.step`, so seeding works as in Gymnasium.

The protocol, in the order a face uses it:

===============================  ======================================================
``config``                       the frozen :class:`~swarm_envs.tasks.TaskConfig`
``n_swarms``, ``n_agents``       B and N
``n_rows``                       R, rows of one swarm's observation and action
``obs_layout``                   :class:`~swarm_envs.core.layout.Layout` of an observation row
``observations``                 names of the observed quantities, in column order
``act_layout``                   :class:`~swarm_envs.core.layout.Layout` of an action row
``reset(rng, swarms, options)``  start swarms (all by default)
``check_actions(a, ...)``        validate and clip (B, R, m) actions
``step(rng, actions)``           advance every swarm by one step
``act(rng, a, ...)``             both at once (what the faces call)
``observe()``                    observations (B, R, k), float32
``team_rewards()``               shared reward per swarm (B,)
``agent_rewards()``              per-row reward (B, R), float32
``distance``, ``floor``          distance to the target (B,), sampling floor
``steps``, ``truncated``         steps taken (B,), whether each swarm is done (B,)
``fractions``, ``clock``         the swarm's histogram on the metric cells, t/T
``positions``, ``active``        copies of the swarms' state
``info(b)``, ``infos()``         the info dict of swarm b, and as (B,) arrays
===============================  ======================================================
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.layout import Layout
from swarm_envs.core.validate import ArgumentTypeError, check_keys
from swarm_envs.tasks.config import TaskConfig

__all__ = [
    "Describe",
    "EpisodeOver",
    "ResetNeeded",
    "Task",
    "check_action_array",
    "check_options",
    "check_reset_mask",
    "check_seed",
    "episode_over",
    "guard_rng",
    "not_numeric",
    "reset_needed",
    "task_of",
]

#: Describes a row in error messages: (swarm index, row index) -> text.
Describe = Callable[[int, int], str]


class ResetNeeded(RuntimeError, ValueError):
    """Raised by every face when ``step()`` comes before the first ``reset()``.

    A ``RuntimeError`` (a call in the wrong state) and a ``ValueError`` (what the
    graph faces raised before 0.2), so either ``except`` catches it.
    """


class EpisodeOver(RuntimeError, ValueError):
    """Raised by every face when ``step()`` follows the episode's end without a reset.

    The single-swarm faces raise it after the truncation (or termination); the
    batched Gymnasium face raises it in ``autoreset_mode="disabled"`` while a swarm
    that has ended is not reset (the other modes reset by themselves). Both a
    ``RuntimeError`` and a ``ValueError``, like :class:`ResetNeeded`.
    """


# ================================================================ the door
# Every face checks its input here, so that the same bad input gets the same
# exception type and message on every face (the contract's door).


def reset_needed() -> ResetNeeded:
    """The error of a ``step()`` before the first ``reset()`` (the same on every face)."""
    return ResetNeeded("step() called before reset(); call reset() first")


def episode_over(
    max_steps: int | None = None,
    swarms: ArrayLike | None = None,
    why: str | None = None,
) -> EpisodeOver:
    """The error of a ``step()`` after the episode ended (the same on every face).

    Args:
        max_steps: The episode length, for "truncated after ``max_steps`` steps".
        swarms: On a batched face, the indices of the swarms that ended.
        why: Another reason than the truncation (e.g. "the estimate was taken").
    """
    reason = why if why is not None else f"truncated after {max_steps} steps"
    if swarms is None:
        return EpisodeOver(f"the episode is over ({reason}); call reset()")
    idx = np.asarray(swarms).ravel().tolist()
    return EpisodeOver(
        f"the episode is over for swarm(s) {idx[:8]}{' …' if len(idx) > 8 else ''} "
        f"({reason}); call reset(), or reset(options={{'reset_mask': mask}}) for "
        "those swarms"
    )


def check_seed(seed: Any) -> int | None:
    """A ``reset(seed=...)`` value: None or one integer ≥ 0 (numpy integers too).

    Raises:
        ArgumentTypeError: If ``seed`` is not an integer (a bool, a float, a list).
        ValueError: If it is negative.
    """
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ArgumentTypeError(f"seed must be one integer ≥ 0 (or None), got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be one integer ≥ 0 (or None), got {int(seed)}")
    return int(seed)


def check_options(
    options: Any, known: tuple[str, ...], ignore: tuple[str, ...] = ()
) -> dict[str, Any]:
    """``reset(options=...)`` as a dict with only known keys (``ignore``: dropped).

    Raises:
        TypeError: If ``options`` is not a dict (or None), or has a key that is not
            in ``known`` (a misspelt key would otherwise be silently ignored); both
            as :class:`~swarm_envs.core.validate.ArgumentTypeError`, which is also
            a ``ValueError``.
    """
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ArgumentTypeError(
            f"reset options must be a dict, got {type(options).__name__}; known "
            f"keys: {list(known)}"
        )
    bad = [k for k in options if not isinstance(k, str)]
    if bad:
        raise ArgumentTypeError(
            f"reset option keys must be strings, got {bad[0]!r}; known keys: "
            f"{list(known)}"
        )
    opts = {k: v for k, v in options.items() if k not in ignore}
    check_keys("reset option(s)", opts, known)
    return opts


def check_reset_mask(mask: Any, n_swarms: int) -> NDArray[np.bool_]:
    """``options["reset_mask"]`` of a batched face: a bool array (B,).

    Raises:
        ValueError: On another dtype or shape (an ``ArgumentTypeError`` for a value
            that is not an array of booleans).
    """
    try:
        m = np.asarray(mask)
    except (ValueError, TypeError):  # ragged sequences
        m = np.asarray(mask, dtype=object)
    if m.dtype != np.bool_ or m.shape != (n_swarms,):
        raise ArgumentTypeError(
            f"options['reset_mask'] must be a bool array ({n_swarms},), got "
            f"{m.dtype} {m.shape}"
        )
    return m


def not_numeric(value: Any, dtype: np.dtype) -> str:
    """What a refused action value is, for messages: ``"booleans (dtype bool)"``."""
    what = {"b": "booleans", "c": "complex numbers"}.get(
        dtype.kind, f"a {type(value).__name__}"
    )
    return f"{what} (dtype {dtype})"


def check_action_array(
    actions: Any,
    expected: tuple[int, ...],
    layout: Layout,
    describe: Describe,
    batched: bool = True,
    finite: bool = True,
) -> NDArray:
    """The one check of an action array: dtype, shape, finiteness (every face).

    Actions must be real numbers (integer or float dtypes; booleans, complex
    numbers, strings and objects are refused), of shape ``expected`` (a trailing
    axis of 1 may be left out when the layout has one column) and finite. Finite
    values outside the bounds are left for the task to clip (the bounds policy).

    Args:
        actions: The actions, anything ``numpy.asarray`` takes.
        expected: (B, R, m) if ``batched`` else (R, m).
        layout: The action layout (named in messages).
        describe: Names a row in messages, (swarm, row) -> text.
        batched: Whether ``expected`` has the swarm axis.
        finite: Whether to check finiteness here (False: the caller's task does,
            naming the row its own way).

    Returns:
        The actions as an array (B, R, m) (with the swarm axis added if not
        ``batched``), not copied when already so.

    Raises:
        ValueError: Naming what is wrong (dtype, shape, or the row and control of a
            NaN/inf); ``ArgumentTypeError`` (also a ``TypeError``) for the dtype.
    """
    try:
        arr = np.asarray(actions)
    except (ValueError, TypeError):  # ragged nested sequences and the like
        raise ArgumentTypeError(
            f"actions must be a numeric array of shape {expected} (layout "
            f"{layout.describe()}), got a ragged {type(actions).__name__}"
        ) from None
    kind = arr.dtype.kind
    if kind not in "fiu":
        raise ArgumentTypeError(
            "actions must be numeric (real integers or floats), got "
            + not_numeric(actions, arr.dtype)
        )
    if arr.shape != expected:
        if layout.size == 1 and arr.shape == expected[:-1]:
            arr = arr[..., None]
        else:
            raise ValueError(
                f"actions must have shape {expected} (layout {layout.describe()}), "
                f"got {arr.shape}"
            )
    if not batched:
        arr = arr[None]
    if finite and kind == "f" and not np.isfinite(arr).all():
        bad = ~np.isfinite(arr)
        sb, si, sc = np.unravel_index(int(np.argmax(bad)), arr.shape)
        who = describe(int(sb), int(si))
        raise ValueError(
            f"action of {who} contains {arr[sb, si, sc]} in "
            f"{layout.labels[sc]} (actions must be finite: no NaN or inf)"
        )
    return arr


class guard_rng:
    """Restore a generator's state if the block raises (a refused input changes nothing).

    Example:
        >>> rng = np.random.default_rng(0)
        >>> try:
        ...     with guard_rng(rng):
        ...         rng.random()
        ...         raise ValueError("refused")
        ... except ValueError:
        ...     pass
        >>> rng.random() == np.random.default_rng(0).random()
        True
    """

    __slots__ = ("_rng", "_state")

    def __init__(self, rng: np.random.Generator | None) -> None:
        self._rng = rng
        self._state: Any = None if rng is None else rng.bit_generator.state

    def __enter__(self) -> guard_rng:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None and self._rng is not None:
            self._rng.bit_generator.state = self._state


class Task(abc.ABC):
    """Abstract base of the tasks (see the module docstring for the protocol).

    Subclasses set ``name``, ``reset_options``, the layouts and the batched state,
    and implement the abstract methods.
    """

    #: The task's name, as in ``swarm_envs.torchrl.make_env(task=...)``.
    name: ClassVar[str] = ""
    #: Keys accepted by ``reset(options=...)``.
    reset_options: ClassVar[tuple[str, ...]] = ()
    #: Attributes every face forwards to the task (``env.n_agents`` …).
    face_attributes: ClassVar[frozenset[str]] = frozenset({"n_agents"})

    #: Whether the task records the distance history that rendered frames show
    #: (the faces switch it on when they render).
    record_history: bool = False

    config: TaskConfig
    n_swarms: int
    n_agents: int
    obs_layout: Layout
    #: Names of the observed quantities, in the order of ``obs_layout``'s columns.
    observations: tuple[str, ...]
    act_layout: Layout
    steps: NDArray[np.int64]
    distance: NDArray[np.float64]
    floor: float
    max_steps: int
    dt: float

    # ------------------------------------------------------------- shape
    @property
    def n_rows(self) -> int:
        """R, rows of one swarm's observation and action (agents by default)."""
        return self.n_agents

    @property
    def obs_size(self) -> int:
        """k, columns of an observation row."""
        return self.obs_layout.size

    @property
    def action_size(self) -> int:
        """m, columns of an action row."""
        return self.act_layout.size

    @property
    def obs_low(self) -> NDArray[np.float32]:
        """Lower bound of an observation row (k,)."""
        return self.obs_layout.low

    @property
    def obs_high(self) -> NDArray[np.float32]:
        """Upper bound of an observation row (k,)."""
        return self.obs_layout.high

    @property
    def act_low(self) -> NDArray[np.float32]:
        """Lower bound of an action row (m,)."""
        return self.act_layout.low

    @property
    def act_high(self) -> NDArray[np.float32]:
        """Upper bound of an action row (m,)."""
        return self.act_layout.high

    # ------------------------------------------------------------ clock
    @property
    def truncated(self) -> NDArray[np.bool_]:
        """Whether each swarm has reached ``max_steps`` (B,)."""
        return self.steps >= self.max_steps

    @property
    def terminated(self) -> NDArray[np.bool_]:
        """No coverage swarm terminates (B,), all False."""
        return np.zeros(self.n_swarms, dtype=bool)

    @property
    def time(self) -> NDArray[np.float64]:
        """Elapsed time of each swarm, steps · dt (B,)."""
        return np.multiply(self.steps, self.dt, dtype=np.float64)

    @property
    def clock(self) -> NDArray[np.float64]:
        """t/T of each swarm (B,), at most 1."""
        return np.minimum(self.steps / self.max_steps, 1.0)

    @property
    def agent_reward_mode(self) -> bool:
        """Whether rewards are per row (``reward="difference"``) or shared."""
        return getattr(self.config, "reward", None) == "difference"

    # --------------------------------------------------------- protocol
    @abc.abstractmethod
    def reset(
        self,
        rng: np.random.Generator,
        swarms: ArrayLike | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> None:
        """Start the given swarms (all of them by default)."""

    @abc.abstractmethod
    def check_actions(
        self,
        actions: ArrayLike,
        *,
        batched: bool = True,
        normalized: bool = False,
        describe: Describe | None = None,
    ) -> Any:
        """Validate (B, R, m) actions (or (R, m) unbatched) and clip them.

        ``normalized`` actions lie in [−1, 1] per column and are mapped affinely to
        the physical bounds. NaN/inf, a wrong shape or dtype raise ``ValueError``
        naming the row (``describe``) and the control. The result is what
        :meth:`step` takes.
        """

    @abc.abstractmethod
    def step(self, rng: np.random.Generator, actions: Any) -> None:
        """Advance every swarm by one step under :meth:`check_actions`'s result."""

    def act(
        self,
        rng: np.random.Generator,
        actions: ArrayLike,
        *,
        batched: bool = True,
        normalized: bool = False,
        describe: Describe | None = None,
    ) -> None:
        """:meth:`check_actions` then :meth:`step`: what a face does with its actions.

        The same errors, before any state changes, and the same result as the two
        calls; a task may do them in one go (the coverage task on the engine hands
        the raw actions to the engine, which clips them as it steps).
        """
        phys = self.check_actions(
            actions, batched=batched, normalized=normalized, describe=describe
        )
        self.step(rng, phys)

    @abc.abstractmethod
    def observe(self) -> NDArray[np.float32]:
        """Observations (B, R, k), float32, a new array."""

    @abc.abstractmethod
    def team_rewards(self) -> NDArray[np.float64]:
        """The shared reward of each swarm (B,)."""

    @abc.abstractmethod
    def agent_rewards(self) -> NDArray[np.floating[Any]]:
        """The per-row reward (B, R), float32 (coverage) or float64 (graph)."""

    @property
    @abc.abstractmethod
    def fractions(self) -> NDArray[np.float64]:
        """Each swarm's fraction of agents per metric cell (or node), (B, cells)."""

    @property
    @abc.abstractmethod
    def positions(self) -> NDArray[Any]:
        """A copy of the swarms' positions: (B, N, d) points, or (B, N) nodes."""

    @property
    @abc.abstractmethod
    def active(self) -> NDArray[np.bool_]:
        """A copy of the active flags (B, N)."""

    @abc.abstractmethod
    def info(self, swarm: int = 0, agent_rewards: bool = True) -> dict[str, Any]:
        """The info dict of one swarm (``distance``, ``floor``, ``step``, ``time``).

        With a per-row reward it also holds ``agent_rewards`` (R,), unless
        ``agent_rewards`` is False (the PettingZoo face hands them out as rewards).
        """

    def infos(self) -> dict[str, Any]:
        """The info of every swarm as (B,) arrays, with Gymnasium's ``_key`` masks."""
        b = self.n_swarms
        # (empty + fill: np.ones and np.full are Python functions around them)
        mask = np.empty(b, dtype=bool)
        mask.fill(True)
        floor = np.empty(b)
        floor.fill(self.floor)
        out: dict[str, Any] = {
            "distance": self.distance.copy(),
            "_distance": mask,
            "floor": floor,
            "_floor": mask.copy(),
        }
        if self.agent_reward_mode:
            out["agent_rewards"] = self.agent_rewards()
            out["_agent_rewards"] = mask.copy()
        return out

    def global_state(self) -> NDArray[np.float32]:
        """A compact global state per swarm (B, cells + 1): histogram, then t/T.

        For centralised critics: the swarm's fraction per metric cell (or node) and
        the clock; bounds [0, 1].
        """
        return np.concatenate(
            [self.fractions, self.clock[:, None]], axis=1, dtype=np.float32
        )

    @abc.abstractmethod
    def state(self, swarm: int = 0) -> NDArray[np.float32]:
        """The PettingZoo ``state()`` of one swarm, flat float32."""

    @abc.abstractmethod
    def state_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Low and high of :meth:`state`."""

    @abc.abstractmethod
    def make_renderer(self, render_mode: str, fps: float) -> Any:
        """A renderer for this task (imports matplotlib lazily)."""

    @abc.abstractmethod
    def render_frame(self, renderer: Any, swarm: int = 0) -> NDArray[np.uint8] | None:
        """Draw one swarm."""

    def describe(self) -> str:
        """A short summary for reprs."""
        return repr(self.config)

    def default_describe(self) -> Describe:
        """Names rows in error messages (``agent i`` or ``agent i of swarm b``)."""
        row = "node" if self.n_rows != self.n_agents else "agent"
        if self.n_swarms == 1:
            return lambda b, i: f"{row} {i}"
        return lambda b, i: f"{row} {i} of swarm {b}"

    def check_actions_array(
        self,
        actions: ArrayLike,
        *,
        batched: bool,
        describe: Describe | None,
    ) -> NDArray:
        """:func:`check_action_array` with this task's shape and layout: (B, R, m)."""
        b, n, m = self.n_swarms, self.n_rows, self.action_size
        return check_action_array(
            actions,
            (b, n, m) if batched else (n, m),
            self.act_layout,
            describe or self.default_describe(),
            batched,
        )


def task_of(env: Any) -> tuple[Task, Any]:
    """The task behind any face, wrapper or client adapter, and the face holding it.

    Follows ``unwrapped``, ``env``, ``venv``, ``par_env`` and ``aec_env`` (the
    attributes Gymnasium, PettingZoo, SuperSuit and SB3 wrappers use) until an
    object with a ``.task`` that is a :class:`Task` is found.

    Raises:
        TypeError: If ``env`` holds no task (naming its type).
    """
    seen: set[int] = set()
    todo = [env]
    while todo:
        obj = todo.pop(0)
        if obj is None or id(obj) in seen:
            continue
        seen.add(id(obj))
        d = getattr(obj, "__dict__", {})
        task = d.get("task")
        if isinstance(task, Task):
            return task, obj
        for attr in ("unwrapped", "env", "venv", "par_env", "aec_env"):
            try:
                todo.append(getattr(obj, attr, None))
            except Exception:  # wrappers may raise on attribute access
                continue
    raise ArgumentTypeError(
        f"{type(env).__name__} is not a swarm_envs env (no task behind it)"
    )
