"""The engine's boundary: what a dynamics model is given and what it must write.

A dynamics model (one file in :mod:`swarm_envs.core.dynamics`) subclasses
:class:`Dynamics`. The engine hands it one :class:`StepJob` per step, a named
bundle of everything the step reads and writes, and the model advances every agent
of every swarm by ``dt``:

* :meth:`Dynamics.step_reference` is the readable specification, vectorised numpy
  over all agents. It draws its randomness from the engine's counter-based streams
  (:mod:`swarm_envs.core.engine.streams`: variate ``s`` of agent ``i`` of swarm
  ``b`` at engine step ``t``), clips the raw actions with :func:`clip_actions`,
  reflects at the walls with :mod:`swarm_envs.core.engine.walls`, and leaves the
  cell lookup to the engine.
* :meth:`Dynamics.step_fast` is its compiled twin (numba, chunks on every core),
  which must produce the same bits; it returns False where it does not apply (no
  numba, a domain other than a box, a dtype it was not written for), and the engine
  then runs the reference. The fast twin fuses the engine's cell lookup into its
  loop through the numba helpers of ``swarm_envs.core.engine.kernels``.

Because every random number is a pure function of (key, swarm, agent, step,
variate), a trajectory depends on the config, the seed and the package version
only: not on the number of threads, the chunking or whether numba is installed.

The positions and flags are double-buffered: the model reads ``x``/``active`` and
writes ``x_out``/``active_out``, and the engine swaps the buffers only when the
step succeeded. A step refused for a NaN action therefore leaves the state as it
was, whatever part of the agents had been computed.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ActionBounds",
    "BoxWalls",
    "Dynamics",
    "Lookup",
    "NonFiniteActions",
    "StepJob",
    "clip_actions",
]


class NonFiniteActions(ValueError):
    """A step's actions hold NaN or inf; nothing moved (the state is as before)."""


class ActionBounds(NamedTuple):
    """How raw action columns become physical controls (the clip).

    Physical actions are clipped to ``[low, high]``; normalised ones (the RL
    adapters' convention) are clipped to [−1, 1] and mapped affinely,
    ``v · scale + offset`` (float32, two roundings, in that order).
    """

    low: NDArray[np.float32]  # (m,)
    high: NDArray[np.float32]  # (m,)
    scale: NDArray[np.float32]  # (m,) (high − low) / 2
    offset: NDArray[np.float32]  # (m,) (high + low) / 2
    normalized: bool

    @classmethod
    def from_limits(
        cls, low: NDArray, high: NDArray, normalized: bool = False
    ) -> ActionBounds:
        """Bounds of columns with limits ``low``, ``high`` (float32 arrays (m,))."""
        lo = np.array(low, dtype=np.float32)  # (fresh, writable: one signature of
        hi = np.array(high, dtype=np.float32)  # the fast twins, whatever came in)
        scale = (0.5 * (hi - lo)).astype(np.float32)
        offset = (0.5 * (hi + lo)).astype(np.float32)
        return cls(lo, hi, scale, offset, bool(normalized))


class BoxWalls(NamedTuple):
    """A box's walls in the state's float32 and in float64 (the move's precision).

    ``low32``/``high32`` are the box's corners rounded to float32 (what
    ``Box.contains`` compares float32 positions with); ``low``/``high`` are the
    same numbers as float64, where the move and the reflection are computed.
    """

    low: NDArray[np.float64]  # (d,)
    high: NDArray[np.float64]  # (d,)
    low32: NDArray[np.float32]  # (d,)
    high32: NDArray[np.float32]  # (d,)

    @classmethod
    def of(cls, domain: Any) -> BoxWalls:
        """The walls of a box domain (``domain.low``, ``domain.high``)."""
        lo32 = np.array(domain.low, dtype=np.float32)  # (fresh and writable)
        hi32 = np.array(domain.high, dtype=np.float32)
        return cls(lo32.astype(np.float64), hi32.astype(np.float64), lo32, hi32)


class Lookup(NamedTuple):
    """The engine's cell lookup after a step: two regular grids over the box.

    The *table* grid gives each agent's table cell (and, with ``gather``, the
    table's value there: the field observation); the *metric* grid gives each
    agent's metric cell and the counts per swarm and cell. A cell's index on an
    axis is ``(x − low) · inv_width`` (float64) truncated to an integer and
    clipped to ``[0, shape − 1]``, the flat index C-ordered (first axis slowest).
    """

    table_low: NDArray[np.float64]  # (d,)
    table_inv: NDArray[np.float64]  # (d,) cells per unit length
    table_shape: NDArray[np.int64]  # (d,)
    values: NDArray[np.float32]  # (table cells,) gathered where ``gather``
    gather: bool
    metric_low: NDArray[np.float64]
    metric_inv: NDArray[np.float64]
    metric_shape: NDArray[np.int64]
    n_cells: int  # metric cells (the product of metric_shape)


class StepJob(NamedTuple):
    """Everything one step reads and writes (flat over the B·N agents, swarm-major).

    Attributes:
        x: (B·N, d) float32 positions before the step (read only).
        active: (B·N,) bool flags before the step (read only).
        x_out: (B·N, d) float32, the positions after the step (written).
        active_out: (B·N,) bool, the flags after the step (written).
        actions: (B·N, m) float32 raw actions, C-ordered (clip with ``bounds``).
        columns: The first action column of each control name present.
        bounds: The clip of the action columns.
        dt: The step (control period).
        key: (2,) uint32, the streams' key (set by the engine's seeding).
        step: The engine's step counter (the streams' counter word).
        n_agents: N (agent ``i`` of the flat arrays is agent ``i % N`` of swarm
            ``i // N``).
        domain: The domain (its ``reflect_segment`` where it is not a box).
        walls: The box's walls, or None when the domain is not a box.
        lookup: The cell lookup the fast twin fuses into its loop, or None.
        cells: (2, B·N) int32: rows table cell, metric cell of the flat
            (B · cells) histogram (written by the
            fast twin's fused lookup).
        gathered: (B·N,) float32 gathered table values (fast twin, if gathering).
        counts: (parts, B·cells) int64 per-part metric cell counts (fast twin).
        parts: The parts the fast twin cuts the agents into (its units of
            work on the threads; ``cells`` rows of ``counts``).
        part_size: Agents per part (the last may have fewer).
        threads: Threads the fast twin may use.
        state: (B·N, w) float32, the model's extra per-agent state before the
            step (read only; w = 0 for models without one: the heading of the
            kinematic models, the velocity of the second-order one and their
            wall contact flag, see :meth:`Dynamics.state_layout`).
        state_out: (B·N, w) float32, the extra state after the step (written).
    """

    x: NDArray[np.float32]
    active: NDArray[np.bool_]
    x_out: NDArray[np.float32]
    active_out: NDArray[np.bool_]
    actions: NDArray[np.float32]
    columns: Mapping[str, int]
    bounds: ActionBounds
    dt: float
    key: NDArray[np.uint32]
    step: int
    n_agents: int
    domain: Any
    walls: BoxWalls | None
    lookup: Lookup | None
    cells: NDArray[np.int32]
    gathered: NDArray[np.float32]
    counts: NDArray[np.int64]
    parts: int
    part_size: int
    threads: int
    state: NDArray[np.float32] | None = None
    state_out: NDArray[np.float32] | None = None


def clip_actions(actions: NDArray[np.float32], bounds: ActionBounds) -> NDArray:
    """Physical controls (R, m) float32 from raw action rows (the reference clip)."""
    if bounds.normalized:
        out = np.clip(actions, np.float32(-1.0), np.float32(1.0))
        out *= bounds.scale
        out += bounds.offset
        return out
    return np.clip(actions, bounds.low, bounds.high)


class Dynamics(abc.ABC):
    """A dynamics model: the agents' controls and how a step moves them.

    Subclasses set :attr:`name` and :attr:`controls`, take their physical
    parameters in ``__init__`` (from a task config through :meth:`from_config`),
    and implement :meth:`step_reference` (numpy) and, optionally,
    :meth:`step_fast` (its compiled twin, the same bits).
    """

    #: The name configs use (``dynamics="diffusive"``).
    name: ClassVar[str]
    #: The control names the model reads, in canonical order.
    controls: ClassVar[tuple[str, ...]]
    #: The controls of a config that names none (None: all of :attr:`controls`).
    default_controls: ClassVar[tuple[str, ...] | None] = None
    #: Observation features of the model's extra state (``"heading"`` …).
    features: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_config(cls, config: Any) -> Dynamics:
        """The model with the physical parameters of a task config."""
        return cls()

    def state_layout(self, dim: int) -> dict[str, int]:
        """The model's extra per-agent state: ``{name: columns}`` in column order.

        The engine keeps these columns double-buffered next to the positions
        (float32, (B·N, w)), hands them to the step as ``state``/``state_out`` and
        shows them read-only (:meth:`Engine.state`). None by default.
        """
        return {}

    def check_dim(self, dim: int) -> None:
        """Raise ValueError if the model does not run in ``dim`` dimensions."""
        return None

    def default_state(self, count: int, dim: int) -> NDArray[np.float32]:
        """The extra state of ``count`` agents placed without one, (count, w)."""
        width = sum(self.state_layout(dim).values())
        return np.zeros((count, width), dtype=np.float32)

    def initial_state(
        self, rng: np.random.Generator, count: int, dim: int
    ) -> NDArray[np.float32] | None:
        """The extra state of ``count`` agents at a reset, drawn from ``rng``.

        None for models without extra state (nothing is drawn).
        """
        return None

    @abc.abstractmethod
    def variates(self, dim: int) -> int:
        """Random variates per agent and step (the streams' variate indices used)."""

    @abc.abstractmethod
    def step_reference(self, job: StepJob) -> None:
        """Advance every agent by ``job.dt`` (numpy; the specification)."""

    def step_fast(self, job: StepJob) -> bool:
        """The compiled twin of :meth:`step_reference`; False where it does not apply.

        When it returns True it has written ``x_out``, ``active_out`` and, if
        ``job.lookup`` is set, the lookup's ``cells``, ``gathered`` and
        ``counts``; it raises :class:`NonFiniteActions` (having moved nothing
        the engine keeps) on a NaN or inf action.
        """
        return False

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({params})"
