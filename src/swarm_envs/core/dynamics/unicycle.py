"""Unicycle (active Brownian) robots: a heading, a speed and a turn rate.

One step of length dt with the controls held over it (clipped actions: speed
v ∈ [0, speed_max], turn rate ω ∈ [−turn_max, turn_max]; the rotational
diffusion D_r is a parameter), 2-D, heading the unit vector e = (cos θ, sin θ):

* the turn: θ ← θ + ω dt + √(2 D_r dt) Z (Z: the agent's normal variate 0), the
  heading rotated by the package's own sine and cosine
  (:func:`~swarm_envs.core.dynamics._kinematics.sincos`), first: the heading a
  step's turn sets is the one the step moves along (a robot that senses a wall can
  turn away from it in the next step);
* the move, in float64 from the float32 state: y = x + (v dt) e, a straight
  segment; the walls (``walls="specular"``: the position is reflected and the
  heading with it, exactly for any step, on the box by the engine's fold and
  elsewhere by the domain's ``reflect_segment``; ``walls="slide"``: the move is
  stopped at the wall on the axes that reach it, the robot slides along it and
  keeps its heading; on occupancy arrays and polygons a move that meets a wall
  is not made), rounded to float32 once; the heading after the walls
  normalised and stored as float32;
* ``wall_contact`` is 1 where the step's move met a wall, else 0.

With v = c / F the density ∝ F, uniform in heading, is stationary (the flux
∇·(v e P) = c ∇·e = 0, the angular terms vanish on a uniform heading law), and
specular walls keep the zero-flux condition (docs/kinematics.md). The controls are
held over the step, so the discrete chain's stationary law differs from μ_F by
O(dt).

The agents never switch to passive: ``active`` stays True.

:meth:`Unicycle.step_reference` is the specification (numpy over all agents);
:meth:`Unicycle.step_fast` is its numba twin over parts on every core, the same
bits (tested), for box domains.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

import swarm_envs.core.engine.backend as backend
import swarm_envs.core.engine.streams as streams
from swarm_envs.core.dynamics._kinematics import (
    WALLS,
    box_walls,
    domain_walls,
    run_twin,
    sincos,
    twin_actions,
    twin_lookup,
)
from swarm_envs.core.engine.model import (
    Dynamics,
    StepJob,
    clip_actions,
)

__all__ = ["HeadingDynamics", "Unicycle"]


def _check_positive(name: str, value: Any, zero: bool = False) -> float:
    v = float(value)
    if not (math.isfinite(v) and (v > 0 or (zero and v == 0))):
        raise ValueError(
            f"{name} must be {'≥' if zero else '>'} 0 and finite, got {value!r}"
        )
    return v


class HeadingDynamics(Dynamics):
    """Base of the models with a heading (2-D): the straight move and its walls.

    Args:
        walls: ``"specular"`` (position and heading reflected) or ``"slide"``.
    """

    features: ClassVar[tuple[str, ...]] = ("heading", "wall_contact")

    def __init__(self, walls: str = "specular") -> None:
        if walls not in WALLS:
            raise ValueError(f"walls must be one of {list(WALLS)}, got {walls!r}")
        self.walls = walls

    def state_layout(self, dim: int) -> dict[str, int]:
        """The heading (d columns, a unit vector) and the wall contact flag."""
        return {"heading": dim, "wall_contact": 1}

    def check_dim(self, dim: int) -> None:
        """2-D only (a heading on the circle)."""
        if dim != 2:
            raise ValueError(
                f"dynamics={self.name!r} runs in 2-D only (a heading angle), got "
                f"dim={dim}"
            )

    def default_state(self, count: int, dim: int) -> NDArray[np.float32]:
        """Heading along the first axis, no contact."""
        s = np.zeros((count, dim + 1), dtype=np.float32)
        s[:, 0] = 1.0
        return s

    def initial_state(
        self, rng: np.random.Generator, count: int, dim: int
    ) -> NDArray[np.float32]:
        """Uniform headings (normalised normal pairs from ``rng``), no contact."""
        z = rng.standard_normal((count, dim))
        norm = np.sqrt((z * z).sum(axis=1, keepdims=True))
        s = np.zeros((count, dim + 1), dtype=np.float32)
        s[:, :dim] = z / norm
        return s

    def _move(
        self, job: StepJob, speed: NDArray[np.float64], e: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """The straight move along ``e`` with the walls: (headings after them, contact)."""
        x = job.x
        step = speed * job.dt
        y = x.astype(np.float64) + step[:, None] * e
        if job.walls is not None:
            pos, flip, hit = box_walls(y, job.walls, self.walls)
            e = np.where(flip & hit, -e, e)
            contact = np.asarray(hit.any(axis=1))
        else:
            pos, contact, direction = domain_walls(job.domain, x, y, self.walls)
            if direction is not None:
                turned = contact & (direction != 0.0).any(axis=1)
                e[turned] = direction[turned]
        job.x_out[...] = pos
        job.active_out[...] = True
        return e, contact

    def _store(
        self, job: StepJob, e: NDArray[np.float64], contact: NDArray[np.bool_]
    ) -> None:
        """Normalise the headings and write the state (float32)."""
        assert job.state_out is not None
        d = e.shape[1]
        norm = np.sqrt((e * e).sum(axis=1))
        job.state_out[:, :d] = e / norm[:, None]
        job.state_out[:, d] = contact

    @staticmethod
    def _agents(job: StepJob) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        total = job.x.shape[0]
        agent = np.arange(total, dtype=np.int64)
        swarm = agent // job.n_agents
        return swarm, agent - swarm * job.n_agents


class Unicycle(HeadingDynamics):
    """Active Brownian robots: speed and turn rate, rotational diffusion D_r.

    Args:
        d_rot: The rotational diffusion D_r ≥ 0 (rad²/time).
        walls: ``"specular"`` or ``"slide"``.
    """

    name: ClassVar[str] = "unicycle"
    controls: ClassVar[tuple[str, ...]] = ("speed", "turn")
    default_controls: ClassVar[tuple[str, ...]] = ("speed", "turn")

    def __init__(self, d_rot: float = 1.0, walls: str = "specular") -> None:
        super().__init__(walls)
        self.d_rot = _check_positive("d_rot", d_rot, zero=True)

    @classmethod
    def from_config(cls, config: Any) -> Unicycle:  # noqa: D102 - see the base class
        return cls(d_rot=config.d_rot, walls=config.walls)

    def variates(self, dim: int) -> int:
        """One normal (variate 0): the heading's rotational noise."""
        return 1

    def step_reference(self, job: StepJob) -> None:
        """The step of every agent in numpy (see the module docstring)."""
        total = job.x.shape[0]
        ctl = clip_actions(job.actions, job.bounds)
        cols = job.columns
        speed = ctl[:, cols["speed"]].astype(np.float64)
        swarm, agent = self._agents(job)
        turn = (
            ctl[:, cols["turn"]].astype(np.float64) * job.dt
            if "turn" in cols
            else np.zeros(total)
        )
        if self.d_rot > 0.0:
            z = streams.normals(job.key, swarm, agent, job.step, 0).astype(np.float64)
            turn = turn + math.sqrt(2.0 * self.d_rot * job.dt) * z
        s, c = sincos(turn)
        assert job.state is not None
        h = job.state.astype(np.float64)
        e0 = c * h[:, 0] - s * h[:, 1]
        e1 = s * h[:, 0] + c * h[:, 1]
        e, contact = self._move(job, speed, np.stack([e0, e1], axis=1))
        self._store(job, e, contact)

    def step_fast(self, job: StepJob) -> bool:
        """The numba twin, for 2-D boxes (False elsewhere or without numba)."""
        if job.walls is None or not backend.fast_enabled():
            return False
        from swarm_envs.core.dynamics import _unicycle_numba as fast

        assert job.state is not None and job.state_out is not None
        cols = job.columns
        actions, bits = twin_actions(job)
        lookup, has_lookup, cells, gathered, counts = twin_lookup(job)
        args = fast.Args(
            job.x,
            job.state,
            job.x_out,
            job.state_out,
            job.active_out,
            actions,
            bits,
            job.bounds,
            cols["speed"],
            cols.get("turn", -1),
            float(job.dt),
            math.sqrt(2.0 * self.d_rot * job.dt) if self.d_rot > 0.0 else 0.0,
            self.walls == "specular",
            np.uint32(job.key[0]),
            np.uint32(job.key[1]),
            np.uint32(job.step & 0xFFFFFFFF),
            job.n_agents,
            job.walls,
            lookup,
            has_lookup,
            cells,
            gathered,
            counts,
            streams.ZIG_KI,
            streams.ZIG_WI,
            streams.ZIG_FI,
            fast._S,
            fast._C,
        )
        return run_twin(fast.run_range, args, job)
