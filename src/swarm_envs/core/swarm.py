"""Batched swarm state and the Euler–Maruyama step with exact reflection and switching.

The state is B independent swarms of N agents in d dimensions: positions ``(B, N, d)``
and active flags ``(B, N)``. One step of length dt applies, to active agents only,

    X ← reflect(X + a dt + sqrt(2 dt) D Z),   Z ~ N(0, I)        (Itô, DESIGN.md §2)

and then switches states: active → passive with probability 1 − exp(−H dt), passive →
active with probability 1 − exp(−k dt). Everything is vectorised over agents and swarms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box

__all__ = ["Swarm", "check_rates"]


def check_rates(
    values: ArrayLike, shape: tuple[int, ...], name: str, lower: float | None = 0.0
) -> NDArray:
    """Validate a per-agent control array and broadcast it to ``shape``.

    Args:
        values: Scalar or array broadcastable to ``shape``.
        shape: Target shape, e.g. (B, N) or (B, N, d).
        name: Name used in error messages.
        lower: Smallest allowed value (None: no bound).

    Returns:
        A float array of shape ``shape`` (a view when no copy is needed).

    Raises:
        ValueError: On NaN/inf, values below ``lower``, or a shape that does not
            broadcast.
    """
    arr = np.asarray(values)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(
            f"{name} has shape {np.shape(values)}, which does not broadcast to {shape}"
        ) from None
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    if lower is not None and arr.size and arr.min() < lower:
        raise ValueError(f"{name} must be ≥ {lower}, got minimum {arr.min():.4g}")
    return arr


@dataclass
class Swarm:
    """B swarms × N agents in a box, with active/passive flags.

    Args:
        domain: The box Ω.
        positions: Initial positions (B, N, d) or (N, d) (then B = 1).
        active: Initial flags (B, N); all active by default.
        dtype: Float dtype of the state. float32 halves the memory traffic and
            the cost of drawing normals; float64 is the default.

    Attributes:
        positions: (B, N, d) array, always inside the box.
        active: (B, N) bool array.
        time: Elapsed time.
    """

    domain: Box
    positions: NDArray
    active: NDArray[np.bool_]
    time: float = 0.0

    def __init__(
        self,
        domain: Box,
        positions: ArrayLike,
        active: ArrayLike | None = None,
        dtype: type = np.float64,
    ) -> None:
        if np.dtype(dtype) not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {dtype}")
        x = np.array(positions, dtype=dtype)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or x.shape[-1] != domain.dim:
            raise ValueError(
                f"positions must have shape (B, N, {domain.dim}) or (N, {domain.dim}), "
                f"got {np.shape(positions)}"
            )
        if not np.isfinite(x).all():
            raise ValueError("positions contain NaN or inf")
        if not domain.contains(x).all():
            raise ValueError(f"initial positions must lie in {domain}")
        self.domain = domain
        self.positions = x
        if active is None:
            self.active = np.ones(x.shape[:2], dtype=bool)
        else:
            a = np.asarray(active)
            if a.shape != x.shape[:2]:
                raise ValueError(f"active must have shape {x.shape[:2]}, got {a.shape}")
            self.active = a.astype(bool, copy=True)
        self.time = 0.0
        # Noise is drawn axis-major, (d, B, N), so each axis is one contiguous block.
        self._noise = np.empty((x.shape[2], *x.shape[:2]), dtype=x.dtype)
        self._uniform = np.empty(x.shape[:2], dtype=x.dtype)
        self._flip = np.empty(x.shape[:2], dtype=bool)

    @property
    def n_swarms(self) -> int:
        """B."""
        return self.positions.shape[0]

    @property
    def n_agents(self) -> int:
        """N."""
        return self.positions.shape[1]

    @property
    def dim(self) -> int:
        """D."""
        return self.positions.shape[2]

    def step(
        self,
        rng: np.random.Generator,
        dt: float,
        diffusion: ArrayLike,
        drift: ArrayLike | None = None,
        switching: ArrayLike | None = None,
        k: float = 0.0,
        check: bool = True,
    ) -> None:
        """Advance all swarms by one Euler–Maruyama step of length ``dt`` in place.

        Args:
            rng: Generator for the noise (the env's ``np_random``).
            dt: Step length, > 0.
            diffusion: D ≥ 0 per agent, broadcastable to (B, N). The displacement
                is sqrt(2 dt)·D·Z, so D² is the diffusivity.
            drift: Velocity a per agent, broadcastable to (B, N, d), or None.
            switching: Active→passive rate H ≥ 0, broadcastable to (B, N), or None.
            k: Passive→active rate, ≥ 0.
            check: Validate the inputs (NaN, sign, shape); turn off only in
                trusted hot loops.

        Raises:
            ValueError: On a bad dt, k or control array (NaN/inf, negative rates,
                wrong shapes).
        """
        bn = self.positions.shape[:2]
        if check:
            if not (np.isfinite(dt) and dt > 0):
                raise ValueError(f"dt must be positive and finite, got {dt!r}")
            if not (np.isfinite(k) and k >= 0):
                raise ValueError(f"k must be ≥ 0 and finite, got {k!r}")
            diffusion = check_rates(diffusion, bn, "diffusion")
            if drift is not None:
                drift = check_rates(drift, self.positions.shape, "drift", lower=None)
            if switching is not None:
                switching = check_rates(switching, bn, "switching")
        x = self.positions
        z = self._noise
        rng.standard_normal(dtype=z.dtype, out=z)
        scale = np.multiply(diffusion, np.sqrt(2.0 * dt), dtype=x.dtype)
        all_active = bool(self.active.all())
        if not all_active:
            scale = scale * self.active
        v = None
        if drift is not None:
            v = np.multiply(drift, dt, dtype=x.dtype)
        # Per-axis views: broadcasting a (B, N, 1) factor against (B, N, d) makes
        # numpy loop over d ≤ 3 elements at a time, several times slower.
        for a in range(self.dim):
            za = z[a]
            za *= scale
            x[..., a] += za
            if v is not None:
                va = v[..., a]
                if not all_active:
                    va *= self.active
                x[..., a] += va
        self.domain.reflect(x, out=x)
        if switching is not None or not all_active:
            h = 0.0 if switching is None else switching
            p_off = -np.expm1(-np.multiply(h, dt, dtype=x.dtype))  # active -> passive
            u = self._uniform
            rng.random(dtype=u.dtype, out=u)
            if all_active:
                flip = np.less(u, p_off, out=self._flip)
            else:
                p_on = -np.expm1(-k * dt)  # passive -> active
                flip = np.less(u, np.where(self.active, p_off, p_on), out=self._flip)
            self.active ^= flip
        self.time += dt
