"""Second-order robots (inertia): a velocity driven by a force, friction and noise.

du = (f − γ u) dt + σ dW, dx = u dt, in d = 1, 2 or 3 dimensions. One step of
length dt with the force held over it (clipped action: each component of f in
[−force_max, force_max]; the friction γ > 0 and the noise σ ≥ 0 are parameters):

* the velocity, exactly for the held force (the Ornstein–Uhlenbeck transition):
  u' = a u + b f + s Z with a = exp(−γ dt) (the package's own ``exp``), b = (1 −
  a)/γ, s = σ √((1 − a²)/(2γ)) and Z the agent's normals (variates 0 … d − 1);
* the position by the trapezoid rule, y = x + (dt/2)(u + u'), in float64;
* the walls: ``"specular"`` reflects the position (exactly, on the box by the
  engine's fold, elsewhere by the domain's ``reflect_segment``) and the velocity
  with it (on the box each component's sign flips once per reflection on its
  axis; elsewhere u' is mirrored by the reflection that takes the move's
  direction to that of the path's last part: exact for one reflection per step);
  ``"slide"`` stops the move at the wall on the axes that reach it and zeroes the
  velocity's component there (elsewhere a move that meets a wall is not made and
  the velocity is zeroed);
* ``wall_contact`` is 1 where the move met a wall.

With f = (σ²/2γ) ∇F/F the stationary law of the continuous dynamics is μ_F times
the Maxwellian N(0, σ²/(2γ)) per component (underdamped Langevin dynamics in the
potential −(σ²/2γ) log F; specular walls keep it), docs/kinematics.md.

:meth:`SecondOrder.step_reference` is the specification (numpy over all agents);
:meth:`SecondOrder.step_fast` is its numba twin on boxes, the same bits (tested).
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
    twin_actions,
    twin_lookup,
)
from swarm_envs.core.dynamics.unicycle import _check_positive
from swarm_envs.core.engine.model import (
    Dynamics,
    StepJob,
    clip_actions,
)

__all__ = ["SecondOrder"]


class SecondOrder(Dynamics):
    """Robots with inertia: force, friction γ, velocity noise σ.

    Args:
        friction: γ > 0.
        noise: σ ≥ 0.
        walls: ``"specular"`` or ``"slide"``.
    """

    name: ClassVar[str] = "second_order"
    controls: ClassVar[tuple[str, ...]] = ("force",)
    default_controls: ClassVar[tuple[str, ...]] = ("force",)
    features: ClassVar[tuple[str, ...]] = ("velocity", "wall_contact")

    def __init__(
        self, friction: float = 10.0, noise: float = 10.0, walls: str = "specular"
    ) -> None:
        if walls not in WALLS:
            raise ValueError(f"walls must be one of {list(WALLS)}, got {walls!r}")
        self.friction = _check_positive("friction", friction)
        self.noise = _check_positive("noise", noise, zero=True)
        self.walls = walls

    @classmethod
    def from_config(cls, config: Any) -> SecondOrder:  # noqa: D102
        return cls(friction=config.friction, noise=config.noise, walls=config.walls)

    @property
    def velocity_std(self) -> float:
        """The Maxwellian's standard deviation per component, σ / √(2γ)."""
        return self.noise / math.sqrt(2.0 * self.friction)

    def state_layout(self, dim: int) -> dict[str, int]:
        """The velocity (d columns) and the wall contact flag."""
        return {"velocity": dim, "wall_contact": 1}

    def initial_state(
        self, rng: np.random.Generator, count: int, dim: int
    ) -> NDArray[np.float32]:
        """Velocities from the stationary Maxwellian (from ``rng``), no contact."""
        s = np.zeros((count, dim + 1), dtype=np.float32)
        s[:, :dim] = self.velocity_std * rng.standard_normal((count, dim))
        return s

    def variates(self, dim: int) -> int:
        """The velocity noise: d normals (variates 0 … d − 1)."""
        return dim

    def step_reference(self, job: StepJob) -> None:
        """The step of every agent in numpy (see the module docstring)."""
        assert job.state is not None and job.state_out is not None
        x = job.x
        total, d = x.shape
        ctl = clip_actions(job.actions, job.bounds)
        cols = job.columns
        a, b, s = self._coefficients(job.dt)
        dt = job.dt
        agent = np.arange(total, dtype=np.int64)
        swarm = agent // job.n_agents
        agent -= swarm * job.n_agents
        head = streams.head_block(job.key, swarm, agent, job.step, 0)
        u = job.state[:, :d].astype(np.float64)
        u1 = np.empty((total, d))
        y = np.empty((total, d))
        for ax in range(d):  # axes (≤ 3), not agents
            z = streams.normals(
                job.key, swarm, agent, job.step, ax, first=head[ax]
            ).astype(np.float64)
            f = (
                ctl[:, cols["force"] + ax].astype(np.float64)
                if "force" in cols
                else 0.0
            )
            u1[:, ax] = a * u[:, ax] + b * f + s * z
            y[:, ax] = x[:, ax].astype(np.float64) + (0.5 * dt) * (u[:, ax] + u1[:, ax])
        if job.walls is not None:
            pos, flip, hit = box_walls(y, job.walls, self.walls)
            if self.walls == "specular":
                u1 = np.where(flip & hit, -u1, u1)
            else:
                u1 = np.where(hit, 0.0, u1)
            contact = hit.any(axis=1)
        else:
            pos, contact, direction = domain_walls(job.domain, x, y, self.walls)
            if direction is None:
                u1[contact] = 0.0
            else:
                idx = np.flatnonzero(contact)
                disp = y[idx] - x[idx].astype(np.float64)
                norm = np.sqrt((disp * disp).sum(axis=1, keepdims=True))
                with np.errstate(invalid="ignore", divide="ignore"):
                    n = disp / norm - direction[idx]
                    n /= np.sqrt((n * n).sum(axis=1, keepdims=True))
                ok = np.isfinite(n).all(axis=1)
                n = np.where(ok[:, None], n, 0.0)
                w = u1[idx]
                u1[idx] = w - 2.0 * (w * n).sum(axis=1, keepdims=True) * n
        job.x_out[...] = pos
        job.active_out[...] = True
        job.state_out[:, :d] = u1
        job.state_out[:, d] = contact

    def _coefficients(self, dt: float) -> tuple[float, float, float]:
        """The step's a = exp(−γ dt) (the package's exp), b = (1 − a)/γ, s = σ √((1 − a²)/2γ)."""
        g = self.friction
        a = float(streams.exp_neg(np.array(-g * dt)))
        return a, (1.0 - a) / g, self.noise * math.sqrt((1.0 - a * a) / (2.0 * g))

    def step_fast(self, job: StepJob) -> bool:
        """The numba twin, for boxes (False elsewhere or without numba)."""
        if job.walls is None or not backend.fast_enabled():
            return False
        from swarm_envs.core.dynamics import _second_order_numba as fast

        assert job.state is not None and job.state_out is not None
        a, b, s = self._coefficients(job.dt)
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
            job.columns.get("force", -1),
            a,
            b,
            s,
            0.5 * job.dt,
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
        )
        return run_twin(fast.run_range, args, job)
