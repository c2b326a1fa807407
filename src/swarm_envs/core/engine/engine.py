"""The stepping engine: B swarms × N agents of one dynamics model in a domain.

The one interface between the tasks and the simulation:

* **state**: :attr:`Engine.positions` (B, N, d) float32 and :attr:`Engine.active`
  (B, N), read-only views of the current buffers (:meth:`Engine.place` writes);
* **controls**: raw action rows (B·N, m) float32 with the columns of each control
  and their :class:`~swarm_envs.core.engine.model.ActionBounds` (the **clip**);
* **step**: :meth:`Engine.step` advances every agent by dt through the model;
* **cell lookup**: :meth:`Engine.set_lookup` names two grids; after every step
  and placement :attr:`Engine.cells`, :attr:`Engine.counts` and
  :attr:`Engine.gathered` hold each agent's cells, the agents per metric cell of
  each swarm and the gathered table values.

The engine owns its random streams: Philox4x32-10 keyed by :meth:`Engine.seed`
(two words drawn from the caller's generator) with the counter (agent, step,
variate, swarm) (:mod:`swarm_envs.core.engine.streams`). The chunks (agents
``j·chunk_size …``) are only the fast backend's unit of work; a trajectory depends
on the config, the seed and the package version, never on threads, chunks or
the backend.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

import swarm_envs.core.engine.backend as backend
import swarm_envs.core.engine.streams as streams
from swarm_envs.core.engine.lookup import locate
from swarm_envs.core.engine.model import (
    ActionBounds,
    BoxWalls,
    Dynamics,
    Lookup,
    NonFiniteActions,
    StepJob,
)
from swarm_envs.core.parallel import default_threads
from swarm_envs.core.validate import check_int

__all__ = ["DEFAULT_CHUNK", "Engine"]

#: Most agents per part of a step on several threads: a part is one GIL-free call,
#: and fewer, larger parts cost fewer dispatches (docs/speed.md, "Threads").
DEFAULT_CHUNK = 1 << 16


class _Frame:
    """One buffer of the state and its lookup (the engine keeps two)."""

    def __init__(
        self, total: int, dim: int, n_chunks: int, cells: int, width: int = 0
    ) -> None:
        self.x = np.zeros((total, dim), dtype=np.float32)
        self.s = np.zeros((total, width), dtype=np.float32)  # (the model's extra)
        self.active = np.ones(total, dtype=bool)
        self.cells = np.zeros((2, total), dtype=np.int32)
        self.gathered = np.zeros(total, dtype=np.float32)
        self.rows = np.zeros((n_chunks, cells), dtype=np.int64)
        self.counts = np.zeros(cells, dtype=np.int64)


class Engine:
    """B swarms × N agents of a dynamics model in a domain, on the engine's streams.

    Args:
        model: The dynamics model (:mod:`swarm_envs.core.dynamics`).
        domain: The domain: a :class:`~swarm_envs.core.Box` or any domain with
            ``contains`` and ``reflect_segment`` (occupancy arrays, polygons).
        n_swarms: B.
        n_agents: N.
        threads: Threads of the fast backend (default: the cores this process
            may use). Trajectories do not depend on it.
        chunk_size: Agents per chunk of the fast backend (nor on this).

    Raises:
        ValueError: On a bad size, thread count or chunk size.
    """

    def __init__(
        self,
        model: Dynamics,
        domain: Any,
        n_swarms: int,
        n_agents: int,
        *,
        threads: int | None = None,
        chunk_size: int = DEFAULT_CHUNK,
    ) -> None:
        n_swarms = check_int("n_swarms", n_swarms)
        n_agents = check_int("n_agents", n_agents)
        threads = check_int(
            "threads", default_threads() if threads is None else threads
        )
        chunk_size = check_int("chunk_size", chunk_size)
        self.model = model
        self.domain = domain
        self.n_swarms = int(n_swarms)
        self.n_agents = int(n_agents)
        self.dim = int(domain.dim)
        self.threads = int(threads)
        self.chunk_size = int(chunk_size)
        self.walls = BoxWalls.of(domain) if getattr(domain, "is_box", True) else None
        model.check_dim(self.dim)
        #: The model's extra state columns ``{name: slice}`` (:meth:`state`).
        self.state_columns: dict[str, slice] = {}
        width = 0
        for name, w in model.state_layout(self.dim).items():
            self.state_columns[name] = slice(width, width + int(w))
            width += int(w)
        self.state_width = width
        #: The streams' key and the engine's step counter (set by :meth:`seed`).
        self.key = np.zeros(2, dtype=np.uint32)
        self.steps = 0
        self.lookup: Lookup | None = None
        #: The collision model applied after every move (checked at placements), or
        #: None (:class:`swarm_envs.core.engine.collisions.Collisions`).
        self.collisions: Any = None
        self._frames: list[_Frame] = []
        self._make_frames()
        self._cur = 0

    def _make_frames(self) -> None:
        total = self.n_swarms * self.n_agents
        self._parts = backend.plan_parts(total, self.threads, self.chunk_size)
        n_chunks = self._parts[0]
        cells = self.n_swarms * (self.lookup.n_cells if self.lookup else 1)
        old = self._frames[self._cur] if self._frames else None
        self._frames = [
            _Frame(total, self.dim, n_chunks, cells, self.state_width) for _ in range(2)
        ]
        self._cur = 0
        if old is not None:
            self._frames[0].x[...] = old.x
            self._frames[0].active[...] = old.active
            self._frames[0].s[...] = old.s
        elif self.state_width:
            self._frames[0].s[...] = self.model.default_state(total, self.dim)

    # ------------------------------------------------------------------ state
    @property
    def positions(self) -> NDArray[np.float32]:
        """Positions (B, N, d), a read-only view of the current state."""
        v = self._frames[self._cur].x.view()
        v.flags.writeable = False
        return v.reshape(self.n_swarms, self.n_agents, self.dim)

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (B, N), a read-only view of the current state."""
        v = self._frames[self._cur].active.view()
        v.flags.writeable = False
        return v.reshape(self.n_swarms, self.n_agents)

    def state(self, name: str | None = None) -> NDArray[np.float32]:
        """The model's extra state (B, N, w), or its part ``name``: a read-only view.

        Raises:
            ValueError: On a name the model's state does not have.
        """
        v = self._frames[self._cur].s.view()
        v.flags.writeable = False
        v = v.reshape(self.n_swarms, self.n_agents, self.state_width)
        if name is None:
            return v
        if name not in self.state_columns:
            raise ValueError(
                f"dynamics {self.model.name!r} has no state {name!r} (its state: "
                f"{list(self.state_columns)})"
            )
        return v[..., self.state_columns[name]]

    @property
    def cells(self) -> NDArray[np.int32]:
        """(2, B, N): each agent's table cell and metric cell (read-only).

        The metric cell is that of the flat (B · cells) histogram: swarm b's
        cells are b · cells … b · cells + cells − 1.
        """
        v = self._frames[self._cur].cells.view()
        v.flags.writeable = False
        return v.reshape(2, self.n_swarms, self.n_agents)

    @property
    def counts(self) -> NDArray[np.int64]:
        """(B, cells): the agents of each swarm per metric cell (read-only)."""
        v = self._frames[self._cur].counts.view()
        v.flags.writeable = False
        return v.reshape(self.n_swarms, -1)

    @property
    def gathered(self) -> NDArray[np.float32] | None:
        """(B, N) table values at the agents' table cells, or None (no gather)."""
        if self.lookup is None or not self.lookup.gather:
            return None
        v = self._frames[self._cur].gathered.view()
        v.flags.writeable = False
        return v.reshape(self.n_swarms, self.n_agents)

    def seed(self, rng: np.random.Generator) -> None:
        """Key the streams from ``rng`` (two words) and restart the step counter."""
        self.key = streams.draw_key(rng)
        self.steps = 0

    def set_lookup(self, lookup: Lookup | None) -> None:
        """The grids of the cell lookup after each step (None: no lookup)."""
        self.lookup = lookup
        self._make_frames()
        self.locate()

    def place(
        self,
        swarms: ArrayLike,
        positions: ArrayLike,
        active: ArrayLike | None = None,
        state: ArrayLike | None = None,
    ) -> None:
        """Put the agents of some swarms at ``positions`` (all active by default).

        The model's extra state (:meth:`state`) is ``state`` where given, else
        the model's :meth:`~swarm_envs.core.engine.model.Dynamics.default_state`.

        The positions are converted to float32 first and checked after the
        conversion (a float64 point one ulp inside the free space may round onto
        a wall: it is refused here rather than by every later step).

        Args:
            swarms: Indices of the swarms, (n,).
            positions: (n, N, d) or (N, d) for all of them alike.
            active: Flags (n, N), or None (all active).
            state: The extra state (n, N, w), or None (the model's default).

        Raises:
            ValueError: On a wrong shape, NaN/inf, or a point outside the domain
                (as float32). Nothing changes then.
        """
        idx = np.atleast_1d(np.asarray(swarms, dtype=np.int64))
        n, d = self.n_agents, self.dim
        x = np.asarray(positions, dtype=np.float32)
        if x.shape == (n, d):
            x = np.broadcast_to(x, (idx.size, n, d))
        if x.shape != (idx.size, n, d):
            raise ValueError(
                f"positions must have shape ({n}, {d}) or ({idx.size}, {n}, {d}), "
                f"got {np.shape(positions)}"
            )
        if not np.isfinite(x).all():
            raise ValueError("positions contain NaN or inf (as float32)")
        inside = np.asarray(self.domain.contains(x))
        if not inside.all():
            bad = np.argwhere(~inside)[0]
            raise ValueError(
                f"positions must lie in {self.domain} as float32: agent "
                f"{int(bad[-1])} at {x[tuple(bad)].tolist()} does not"
            )
        flags = np.ones((idx.size, n), dtype=bool)
        if active is not None:
            flags = np.asarray(active, dtype=bool)
            if flags.shape != (idx.size, n):
                raise ValueError(
                    f"active must have shape ({idx.size}, {n}), got {flags.shape}"
                )
        extra = None
        if self.state_width:
            w = self.state_width
            if state is None:
                extra = self.model.default_state(idx.size * n, d)
            else:
                extra = np.asarray(state, dtype=np.float32)
            extra = extra.reshape(-1, w) if extra.size == idx.size * n * w else extra
            if extra.shape != (idx.size * n, w):
                raise ValueError(
                    f"state must have shape ({idx.size}, {n}, {w}), got {extra.shape}"
                )
            if not np.isfinite(extra).all():
                raise ValueError("state contains NaN or inf (as float32)")
        f = self._frames[self._cur]
        coll = self.collisions
        old = (f.x.copy(), f.active.copy()) if coll is not None else None
        xs = f.x.reshape(self.n_swarms, n, d)
        xs[idx] = x
        if extra is not None:
            f.s.reshape(self.n_swarms, n, self.state_width)[idx] = extra.reshape(
                idx.size, n, self.state_width
            )
        f.active.reshape(self.n_swarms, n)[idx] = flags
        if coll is not None and old is not None and coll.overlaps(f.x):
            f.x[...], f.active[...] = old  # (refused: nothing changes)
            raise ValueError(
                f"positions overlap: agents of radius {coll.agent_radius:g} "
                "(collisions) must be ≥ 2·agent_radius apart"
            )
        self.locate()

    def locate(self) -> None:
        """Recompute the lookup of the current state (after :meth:`place`)."""
        if self.lookup is None:
            return
        f = self._frames[self._cur]
        cells, counts, gathered = locate(f.x, self.lookup, self.n_agents)
        f.cells[...] = cells
        f.counts[...] = counts.reshape(-1)
        if gathered is not None:
            f.gathered[...] = gathered

    # ------------------------------------------------------------------- step
    def step(
        self,
        actions: NDArray[np.float32],
        columns: Mapping[str, int],
        bounds: ActionBounds,
        dt: float,
    ) -> None:
        """Advance every swarm by ``dt`` under the raw actions.

        Args:
            actions: (B·N, m) float32, C-ordered (a (B, N, m) array reshaped).
            columns: The first column of each control present.
            bounds: The clip of the columns.
            dt: The step, > 0.

        Raises:
            NonFiniteActions: When an action is NaN or inf; nothing changed.
        """
        cur = self._frames[self._cur]
        nxt = self._frames[1 - self._cur]
        job = StepJob(
            cur.x,
            cur.active,
            nxt.x,
            nxt.active,
            actions,
            columns,
            bounds,
            float(dt),
            self.key,
            self.steps,
            self.n_agents,
            self.domain,
            self.walls,
            self.lookup,
            nxt.cells,
            nxt.gathered,
            nxt.rows,
            self._parts[0],
            self._parts[1],
            self.threads,
            cur.s,
            nxt.s,
        )
        if not self.model.step_fast(job):
            if not np.isfinite(actions).all():
                raise NonFiniteActions("the actions hold NaN or inf (nothing moved)")
            self.model.step_reference(job)
            if self.lookup is not None:
                cells, counts, gathered = locate(nxt.x, self.lookup, self.n_agents)
                nxt.cells[...] = cells
                nxt.counts[...] = counts.reshape(-1)
                if gathered is not None:
                    nxt.gathered[...] = gathered
        elif self.lookup is not None:
            if len(nxt.rows) == 1:
                nxt.counts[...] = nxt.rows[0]
            else:
                nxt.rows.sum(axis=0, out=nxt.counts)
        if self.collisions is not None:  # (after the model's move; then look up)
            self.collisions(nxt.x)
            self._cur = 1 - self._cur
            self.locate()
            self.steps += 1
            return
        self._cur = 1 - self._cur
        self.steps += 1

    def __repr__(self) -> str:
        return (
            f"Engine({self.model!r}, {self.domain!r}, n_swarms={self.n_swarms}, "
            f"n_agents={self.n_agents}, threads={self.threads})"
        )
