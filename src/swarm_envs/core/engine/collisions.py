"""Agents with a body: soft or hard-core repulsion after each move.

A wrapper of the engine's step, applied after the dynamics model's move (and after
:meth:`~swarm_envs.core.engine.Engine.place`): agents are disks (balls) of radius a
and two agents of a swarm overlap when |x_i − x_j| < 2a. A pass pushes every
overlapping pair apart along the line of their centres, each by half the overlap
(plus a few float32 ulp, against rounding), all pairs at once (Jacobi; an agent's
pushes averaged over its overlaps and over-relaxed by 1.5), and reflects
the pushed agents at the walls as a move from where they were. ``"soft"`` runs one
pass per step (overlaps shrink, they may remain); ``"hard"`` repeats passes until
no pair overlaps (hard cores: no two agents overlap after a step; tested).

The pairs come from :class:`scipy.spatial.cKDTree` per swarm (the overlapping
pairs are few at the packing fractions allowed, ≤ 0.3, so a tree per pass costs
less than the cell-list sums; there is no compiled twin). Everything is
deterministic: the result depends only on the positions, never on threads.

What a body does to the stationary law (measured in ``docs/sensing.md``): excluded
volume raises the effective pressure where agents crowd, so the stationary density
flattens where μ_F is high (ρ(1 + b ρ) ∝ μ_F to first order in the packing
fraction, b ≈ 2 π a² in 2-D): the laws' target is reached up to an error that
grows like the packing fraction.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.engine.model import BoxWalls
from swarm_envs.core.engine.walls import reflect_box, reflect_segments

__all__ = ["COLLISIONS", "MAX_PACKING", "Collisions"]

#: The collision models.
COLLISIONS = ("none", "soft", "hard")
#: Largest packing fraction N · |ball(a)| / |Ω| accepted.
MAX_PACKING = 0.3
#: Most passes of the hard model per step (a reset may need more: ×20).
MAX_PASSES = 200
#: Over-relaxation of the averaged pushes.
_RELAX = 1.5
_BALL = {1: 2.0, 2: np.pi, 3: 4.0 * np.pi / 3.0}


class Collisions:
    """Soft or hard-core repulsion of agents of radius ``agent_radius``.

    Args:
        mode: ``"soft"`` or ``"hard"``.
        agent_radius: a > 0.
        domain: The free space (walls reflect the pushes).
        n_agents: N, agents per swarm.

    Raises:
        ValueError: On an unknown mode, a ≤ 0, or a packing fraction above
            :data:`MAX_PACKING` (naming agent_radius).
    """

    def __init__(
        self, mode: str, agent_radius: float, domain: Any, n_agents: int
    ) -> None:
        if mode not in ("soft", "hard"):
            raise ValueError(f"collisions must be 'soft' or 'hard' here, got {mode!r}")
        a = float(agent_radius)
        if not (np.isfinite(a) and a > 0):
            raise ValueError(f"agent_radius must be > 0, got {agent_radius!r}")
        d = int(domain.dim)
        phi = n_agents * _BALL[d] * a**d / float(domain.volume)
        if phi > MAX_PACKING:
            raise ValueError(
                f"agent_radius {a:g} packs {n_agents} agents at a fraction {phi:.3g} of "
                f"the domain's volume; at most {MAX_PACKING} is allowed"
            )
        self.mode = mode
        self.agent_radius = a
        self.packing = phi
        self.domain = domain
        self.n_agents = int(n_agents)
        self.walls = BoxWalls.of(domain) if getattr(domain, "is_box", True) else None
        # (a push clears the contact by a few float32 ulp of the coordinates)
        scale = float(np.max(np.abs(np.r_[domain.low, domain.high])))
        self._slack = max(1e-6 * a, 16 * float(np.finfo(np.float32).eps) * scale)

    def overlaps(self, x: NDArray[np.float32]) -> int:
        """Overlapping pairs among (B·N, d) float32 positions (all swarms)."""
        return sum(len(self._pairs(xb)[0]) for xb in self._swarms(x))

    def _swarms(self, x: NDArray) -> list[NDArray]:
        n = self.n_agents
        return [x[b * n : (b + 1) * n] for b in range(x.shape[0] // n)]

    def _pairs(
        self, xb: NDArray[np.float32]
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        from scipy.spatial import cKDTree

        x64 = xb.astype(np.float64)
        two = 2.0 * self.agent_radius
        pairs = cKDTree(x64).query_pairs(two, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        dx = x64[i] - x64[j]
        s = np.sqrt((dx * dx).sum(-1))
        keep = s < two
        return i[keep], j[keep], dx[keep], s[keep]

    def _pass(self, x: NDArray[np.float32]) -> int:
        """One Jacobi pass over all swarms in place; the overlapping pairs it saw."""
        n, d = self.n_agents, x.shape[1]
        two = 2.0 * self.agent_radius
        seen = 0
        for b, xb in enumerate(self._swarms(x)):
            i, j, dx, s = self._pairs(xb)
            if not i.size:
                continue
            seen += i.size
            e = np.zeros_like(dx)
            ok = s > 0
            e[ok] = dx[ok] / s[ok, None]
            e[~ok, 0] = 1.0  # (coincident agents: apart along the first axis)
            push = (0.5 * (two - s) + self._slack)[:, None] * e
            delta = np.zeros((n, d))
            np.add.at(delta, i, push)
            np.add.at(delta, j, -push)
            # (averaged over an agent's overlaps, over-relaxed: a crowded agent's
            # pushes do not add up to an overshoot, and the passes converge)
            many = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
            delta *= (_RELAX / np.maximum(many, 1))[:, None]
            moved = np.flatnonzero(np.any(delta != 0, axis=1))
            start = xb[moved]
            end = start.astype(np.float64) + delta[moved]
            if self.walls is not None:
                for a in range(d):
                    x[b * n + moved, a] = reflect_box(end[:, a], self.walls, a)
            else:
                x[b * n + moved] = reflect_segments(self.domain, start, end)
        return seen

    def separate(self, rng: Any, x: NDArray, draw: Any, rounds: int = 1000) -> NDArray:
        """Start positions (B, N, d) without overlaps: overlapping agents redrawn.

        For each overlapping pair the agent of the larger index is drawn again
        from ``draw(size)`` until no pair overlaps (the start law conditioned on
        no overlap, by rejection).

        Raises:
            ValueError: If ``rounds`` rounds leave overlaps (a start too dense).
        """
        x = np.array(x, dtype=np.float64)
        for _ in range(rounds):
            bad = []
            for b in range(x.shape[0]):
                i, j, _, _ = self._pairs(x[b].astype(np.float32))
                bad.append(np.unique(np.maximum(i, j)))
            total = sum(v.size for v in bad)
            if total == 0:
                return x
            for b, v in enumerate(bad):
                if v.size:
                    x[b, v] = draw((v.size,))
        raise ValueError(
            f"the start has overlapping agents after {rounds} redraws: agent_radius "
            f"{self.agent_radius:g} is too large for this start (try init='uniform')"
        )

    def __call__(self, x: NDArray[np.float32], passes: int | None = None) -> None:
        """Resolve overlaps of (B·N, d) float32 positions in place.

        Raises:
            RuntimeError: If the hard model still has overlaps after its passes
                (a packing too dense for the projection; never seen at ≤ 0.3).
        """
        if self.mode == "soft":
            self._pass(x)
            return
        limit = MAX_PASSES if passes is None else passes
        for _ in range(limit):
            if self._pass(x) == 0:
                return
        if self.overlaps(x):
            raise RuntimeError(
                f"hard-core agents still overlap after {limit} passes (packing "
                f"fraction {self.packing:.3g})"
            )
