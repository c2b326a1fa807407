"""Batched swarm state and the step with held controls, exact reflection and switching.

The state is B independent swarms of N agents in d dimensions: positions ``(B, N, d)``
and active flags ``(B, N)``. One step of length dt applies, to active agents only,

    X ← reflect(X + a dt + sqrt(2 dt) D Z),   Z ~ N(0, I)        (Itô)

and then switches states: active → passive with probability 1 − exp(−H dt), passive →
active with probability 1 − exp(−k dt). Everything is vectorised over agents and swarms.

The controls (D, a, H) are held over the step: ``dt`` is the control period. With D
and H held, the step is exact in law (the reflected free Gaussian step is the
method-of-images transition density of reflected Brownian motion in a box, and the
switching probabilities are those of the held rates), so splitting a step into
``substeps`` changes nothing for them; it refines only the drift near the walls.
What a held control costs is a bias of the stationary law, first order in dt, which
``docs/defaults.md`` measures and from which the env defaults are chosen.

Random streams. ``streams="single"`` (the default) draws everything from the
generator passed to :meth:`Swarm.step`, in one stream, exactly as earlier versions
did: trajectories are reproduced bit for bit. ``streams="chunked"`` cuts the B·N
agents into chunks of ``chunk_size`` consecutive agents (a cut that depends on B, N
and ``chunk_size`` only, never on the number of threads); each step draws three
64-bit words per chunk from the passed generator and seeds chunk j's SFC64 stream
with them (``swarm_envs.core.chunked``). The chunks run on ``threads`` threads
(:func:`swarm_envs.core.parallel.run_chunks`; numpy releases the GIL in its random
fills and ufuncs), each chunk's work stays in cache, and the same seed gives
bit-identical trajectories with any number of threads. A single chunk draws from the
passed generator directly. The chunked step also does less arithmetic (a mirror per
wall instead of the general fold; the fold only for a move longer than the box) and
times the switches within the step: an agent switching at τ (drawn from the held
rate) moves only while it is active (for τ, or for dt − τ), where the single stream
moves it the whole step and switches it afterwards. That cuts the reaction law's
held-step bias by ~40 % at no extra cost (``docs/defaults.md``); one switch per agent
and step is simulated (a second one has probability O(H k dt²)). No switching draw is made
when no agent in a chunk can switch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.chunked import ChunkStep, axis_major, seed_chunks
from swarm_envs.core.parallel import STEP_MIN_CHUNKS, default_threads, run_chunks
from swarm_envs.core.reflect import Walls, move_starts, reflect_moves

__all__ = [
    "DEFAULT_CHUNK",
    "HOLD_BIAS_RATE",
    "RESOLUTION",
    "STREAMS",
    "Swarm",
    "SwarmDomain",
    "check_rates",
    "check_resolution",
    "stationary_dt",
]

#: Random-stream modes of :class:`Swarm`.
STREAMS = ("single", "chunked")
#: Agents per chunk in the chunked mode: ~200 kB of float32 work per chunk (in L2).
DEFAULT_CHUNK = 1 << 14
#: The state's floats must resolve a step's largest excursion (or, where it is not
#: known, the box's side) to this fraction of the box side.
RESOLUTION = 1e-3

#: Stationary TV bias of a held control per unit of dt·d_max²/L² (2-D case-1 field,
#: diffusion law, TV on 8×8 cells: the largest of the three reference laws), measured
#: by ``benchmarks/bench_bias.py`` (0.0194 at dt = 0.002, 0.0105 at 0.001, 0.0056 at
#: 0.0005, d_max = L = 1).
HOLD_BIAS_RATE = 9.7


def stationary_dt(
    floor: float,
    d_max: float,
    length: float = 1.0,
    dt_max: float = 0.002,
    bias_rate: float = HOLD_BIAS_RATE,
    share: float = 0.9,
) -> float:
    """The longest control period whose stationary bias stays below the noise floor.

    Holding D (and a, H) over a period dt shifts the stationary law of the laws by a
    distance ≈ ``bias_rate`` · dt · d_max² / L² (first order in dt; the law of the
    held step is D²Δ + (dt/2) D⁴Δ² + O(dt²)), while N agents sit at the sampling
    floor ∝ N^−½ from their own law. Keeping the bias at ``share`` × floor keeps the
    expected distance within 1.5× the floor (``docs/defaults.md``: 1.36× at
    share 0.9 for the diffusion law).

    Args:
        floor: The sampling floor of the env's metric at its N (e.g. ``task.floor``).
        d_max: Largest diffusion coefficient D.
        length: Side L of the (smallest side of the) domain.
        dt_max: Upper bound (the period chosen for convergence speed at small N).
        bias_rate: Bias per unit dt·d_max²/L² (field and metric dependent).
        share: Allowed bias as a share of the floor.

    Returns:
        dt = min(dt_max, share · floor · L² / (bias_rate · d_max²)).

    Raises:
        ValueError: On a non-positive argument.
    """
    for name, v in (
        ("floor", floor),
        ("d_max", d_max),
        ("length", length),
        ("dt_max", dt_max),
        ("bias_rate", bias_rate),
        ("share", share),
    ):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    return float(min(dt_max, share * floor * length**2 / (bias_rate * d_max**2)))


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


def check_resolution(domain: Any, dtype: Any, step: float | None = None) -> None:
    """Refuse a domain whose positions the dtype cannot resolve.

    Near the domain's corner farthest from the origin consecutive floats of
    ``dtype`` are a ``spacing`` apart: a move shorter than half of it rounds away,
    and agents freeze on that grid. The spacing must stay below
    :data:`RESOLUTION` × the box side and the step (unless it is below 10⁻⁶ of
    the side, fine for any step).

    Args:
        domain: A domain with ``low``, ``high`` and ``lengths`` (its bounding box);
            one without them is not checked.
        dtype: The positions' float dtype.
        step: A step's largest excursion (e.g. 6 σ of the noise plus the drift),
            or None where it is not known: then only the box side counts.

    Raises:
        ValueError: Naming the box, the spacing, the side (and the step).
    """
    if not all(hasattr(domain, k) for k in ("low", "high", "lengths")):
        return
    side = float(np.min(domain.lengths))
    far = float(np.max(np.abs(np.concatenate([domain.low, domain.high]))))
    reach = side if step is None else step
    t = np.dtype(dtype)
    spacing = float(np.spacing(t.type(far + reach)))
    if spacing > RESOLUTION * min(side, max(reach, 1e-30)) and spacing > 1e-6 * side:
        against = f"a side of {side:.3g}" + (
            "" if step is None else f" and a step of {step:.3g}"
        )
        raise ValueError(
            f"the box {domain} is too far from the origin for its size: {t.name} "
            f"positions there are {spacing:.3g} apart, against {against}; shift "
            "the box towards the origin"
        )


def _skip_float32_draws(rng: np.random.Generator, n: int) -> bool:
    """Move a PCG64 generator past ``n`` float32 uniforms without drawing them.

    A float32 uniform uses 32 bits: the low half of a 64-bit output, its high half
    kept for the next one (``has_uint32``/``uinteger`` of the state). So n draws
    are ⌊r/2⌋ outputs and, for odd r, one more half-used one (r = n less a kept
    half), which is drawn to keep its high half, exactly as drawing would leave
    the state (``tests/test_fast_paths.py`` compares the states). PCG64's
    ``advance`` jumps in O(log n).

    Returns:
        False for another bit generator (then nothing is changed: draw).
    """
    bg = rng.bit_generator
    if type(bg) is not np.random.PCG64:
        return False
    st = bg.state
    kept, half = st["has_uint32"], st["uinteger"]
    q, odd = divmod(n - 1 if kept else n, 2)
    if odd or q:
        bg.advance(q if odd else q - 1)
        half = int(bg.random_raw()) >> 32
    st = bg.state
    st["has_uint32"], st["uinteger"] = int(odd), half
    bg.state = st
    return True


class SwarmDomain(Protocol):
    """What a :class:`Swarm` needs of any domain: ``dim`` and ``contains(x)``.

    A Box, an OccupancyDomain, a PolygonDomain or an object like them. Besides
    these, a domain has ``reflect(x, out=)`` or, when its ``is_box`` attribute is
    False, ``reflect_segment(start, end, out=)`` (see :class:`Swarm`).
    """

    @property
    def dim(self) -> int:
        """The dimension d."""
        ...

    def contains(self, x: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point of x (..., d) lies in the domain."""
        ...


class _ReflectingDomain(SwarmDomain, Protocol):
    """A domain whose ``is_box`` is True (or absent): it reflects points in place."""

    def reflect(self, x: NDArray, out: NDArray | None = None) -> NDArray:
        """Points x (..., d) reflected into the domain (in place with ``out=x``)."""
        ...


@dataclass
class Swarm:
    """B swarms × N agents in a domain, with active/passive flags.

    Args:
        domain: The domain Ω: a :class:`~swarm_envs.core.Box`, or any object with
            ``dim``, ``contains(x)`` and either ``reflect(x, out=)`` or, when its
            ``is_box`` attribute is False, ``reflect_segment(start, end, out=)``
            (the end points of straight moves, reflected at the walls they cross).
        positions: Initial positions (B, N, d) or (N, d) (then B = 1).
        active: Initial flags (B, N); all active by default.
        dtype: Float dtype of the state. float32 halves the memory traffic and
            the cost of drawing normals; float64 is the default.
        streams: ``"single"`` (one stream from the step's generator, the
            trajectories of earlier versions bit for bit) or ``"chunked"``
            (per-chunk streams, multi-threaded; see the module docstring).
        threads: Worker threads of the chunked mode (default: the cores this
            process may use). Trajectories do not depend on it.
        chunk_size: Agents per chunk of the chunked mode. Trajectories depend on
            it (and on B, N and the seed), so keep it fixed to reproduce a run.

    Attributes:
        positions: (B, N, d) array, always inside the domain.
        active: (B, N) bool array.
        time: Elapsed time.

    Raises:
        ValueError: On bad positions, flags, dtype, streams, threads or chunk_size,
            or a domain too far from the origin for ``dtype`` to resolve
            (:func:`check_resolution`).
    """

    domain: SwarmDomain
    positions: NDArray
    active: NDArray[np.bool_]
    time: float = 0.0

    def __init__(
        self,
        domain: SwarmDomain,
        positions: ArrayLike,
        active: ArrayLike | None = None,
        dtype: type = np.float64,
        *,
        streams: str = "single",
        threads: int | None = None,
        chunk_size: int = DEFAULT_CHUNK,
    ) -> None:
        if np.dtype(dtype) not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {dtype}")
        if streams not in STREAMS:
            raise ValueError(f"streams must be one of {STREAMS}, got {streams!r}")
        if threads is None:
            threads = default_threads()
        if not isinstance(threads, int | np.integer) or threads < 1:
            raise ValueError(f"threads must be an integer ≥ 1, got {threads!r}")
        if not isinstance(chunk_size, int | np.integer) or chunk_size < 1:
            raise ValueError(f"chunk_size must be an integer ≥ 1, got {chunk_size!r}")
        check_resolution(domain, dtype)
        x: NDArray = np.array(positions, dtype=dtype)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or x.shape[-1] != domain.dim:
            raise ValueError(
                f"positions must have shape (B, N, {domain.dim}) or (N, {domain.dim}), "
                f"got {np.shape(positions)}"
            )
        if not np.isfinite(x).all():
            raise ValueError("positions contain NaN or inf")
        if not np.all(domain.contains(x)):
            raise ValueError(f"initial positions must lie in {domain}")
        if streams == "chunked":
            x = axis_major(x)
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
        self.streams = streams
        self.threads = int(threads)
        self.chunk_size = int(chunk_size)
        # Single stream: noise drawn axis-major, (d, B, N), one contiguous block
        # per axis (allocated on first use).
        self._noise: NDArray | None = None
        self._uniform: NDArray | None = None
        self._flip: NDArray | None = None
        # Chunked streams: the chunks' generators, kept and reseeded every step.
        self._gens: list[np.random.Generator] = []
        self._walls: Walls | None = None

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

    @property
    def n_chunks(self) -> int:
        """Chunks of the chunked mode (1 in the single-stream mode)."""
        if self.streams == "single":
            return 1
        b, n = self.positions.shape[:2]
        return max(1, -(-(b * n) // self.chunk_size))

    # ------------------------------------------------------------------ step
    def step(
        self,
        rng: np.random.Generator,
        dt: float,
        diffusion: ArrayLike,
        drift: ArrayLike | None = None,
        switching: ArrayLike | None = None,
        k: float = 0.0,
        check: bool = True,
        substeps: int = 1,
    ) -> None:
        """Advance all swarms by one control period ``dt`` in place.

        The controls are held over the period; it is integrated in ``substeps``
        equal substeps (each a Gaussian step, the reflection and the switching).

        Args:
            rng: Generator for the noise (the env's ``np_random``).
            dt: Step length (the control period), > 0.
            diffusion: D ≥ 0 per agent, broadcastable to (B, N). The displacement
                is sqrt(2 dt)·D·Z, so D² is the diffusivity.
            drift: Velocity a per agent, broadcastable to (B, N, d), or None.
            switching: Active→passive rate H ≥ 0, broadcastable to (B, N), or None.
            k: Passive→active rate, ≥ 0.
            check: Validate the inputs (NaN, sign, shape); turn off only in
                trusted hot loops.
            substeps: Integration substeps per period, ≥ 1.

        Raises:
            ValueError: On a bad dt, k, substeps or control array (NaN/inf,
                negative rates, wrong shapes).
        """
        bn = self.positions.shape[:2]
        if check:
            if not (np.isfinite(dt) and dt > 0):
                raise ValueError(f"dt must be positive and finite, got {dt!r}")
            if not (np.isfinite(k) and k >= 0):
                raise ValueError(f"k must be ≥ 0 and finite, got {k!r}")
            if not isinstance(substeps, int | np.integer) or substeps < 1:
                raise ValueError(f"substeps must be an integer ≥ 1, got {substeps!r}")
            diffusion = check_rates(diffusion, bn, "diffusion")
            if drift is not None:
                drift = check_rates(drift, self.positions.shape, "drift", lower=None)
            if switching is not None:
                switching = check_rates(switching, bn, "switching")
        if self.streams == "single":
            h = dt / substeps
            for _ in range(int(substeps)):
                self._step_single(rng, h, diffusion, drift, switching, k)
        else:
            self._step_chunked(rng, dt, diffusion, drift, switching, k, int(substeps))
        self.time += dt

    # ------------------------------------------------------- single stream
    def _step_single(
        self,
        rng: np.random.Generator,
        dt: float,
        diffusion: Any,
        drift: Any,
        switching: Any,
        k: float,
    ) -> None:
        """One step from one stream: the draws and arithmetic of earlier versions."""
        x = self.positions
        if self._noise is None:
            self._noise = np.empty((x.shape[2], *x.shape[:2]), dtype=x.dtype)
            self._uniform = np.empty(x.shape[:2], dtype=x.dtype)
            self._flip = np.empty(x.shape[:2], dtype=bool)
        z = self._noise
        rng.standard_normal(dtype=z.dtype, out=z)
        scale = np.multiply(diffusion, np.sqrt(2.0 * dt), dtype=x.dtype)
        all_active = bool(self.active.all())
        if not all_active:
            scale = scale * self.active
        v = None
        if drift is not None:
            v = np.multiply(drift, dt, dtype=x.dtype)
        box = getattr(self.domain, "is_box", True)
        if not box:
            start = move_starts(x, self.active, all_active)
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
        if box:  # (a domain with is_box True has reflect)
            cast(_ReflectingDomain, self.domain).reflect(x, out=x)
        else:
            reflect_moves(self.domain, x, start, self.active, all_active)
        if switching is not None or not all_active:
            if all_active and not np.max(switching) > 0:  # (NaN: draw, as before)
                # No agent can switch (u < 1 − exp(−H dt) = 0 never holds): skip the
                # uniforms whose values cannot matter, leaving the generator where
                # drawing them would have.
                if _skip_float32_draws(rng, self._uniform.size):  # type: ignore[union-attr]
                    return
            h = 0.0 if switching is None else switching
            p_off = -np.expm1(-np.multiply(h, dt, dtype=x.dtype))  # active -> passive
            u = self._uniform
            assert u is not None  # allocated with self._noise
            rng.random(dtype=u.dtype, out=u)
            if all_active:
                flip = np.less(u, p_off, out=self._flip)
            else:
                p_on = -np.expm1(-k * dt)  # passive -> active
                flip = np.less(u, np.where(self.active, p_off, p_on), out=self._flip)
            self.active ^= flip

    # ------------------------------------------------------- chunked streams
    def _flat_views(self) -> tuple[NDArray, NDArray]:
        """The (d, B·N) positions and (B·N,) flags as views (made axis-major)."""
        if not self.positions.transpose(2, 0, 1).flags.c_contiguous:
            self.positions = axis_major(self.positions)  # reassigned from outside
        if not self.active.flags.c_contiguous:
            self.active = np.ascontiguousarray(self.active)
        b, n, d = self.positions.shape
        x = self.positions.transpose(2, 0, 1).reshape(d, b * n)  # a view
        return x, self.active.reshape(b * n)

    def _step_chunked(
        self,
        rng: np.random.Generator,
        dt: float,
        diffusion: Any,
        drift: Any,
        switching: Any,
        k: float,
        substeps: int,
    ) -> None:
        """One control period, chunk by chunk, each chunk with its own stream."""
        x, act = self._flat_views()
        d, total = x.shape
        size = self.chunk_size
        n_chunks = max(1, -(-total // size))
        dtype = x.dtype
        diff = np.asarray(diffusion, dtype=dtype)
        diff = diff.reshape(total) if diff.ndim else diff
        if drift is not None:
            drift = np.asarray(drift, dtype=dtype)
            if drift.shape != self.positions.shape:  # (broadcast_to costs ~10 µs)
                drift = np.broadcast_to(drift, self.positions.shape)
            drift = drift.reshape(total, d)
        if switching is not None:
            switching = np.asarray(switching, dtype=dtype)
            switching = switching.reshape(total) if switching.ndim else switching
        walls = self._walls
        if walls is None or walls.domain is not self.domain or walls.dtype != dtype:
            walls = self._walls = Walls(self.domain, dtype)
        gens = seed_chunks(rng, self._gens, n_chunks)
        job = ChunkStep(
            walls, x, act, diff, drift, switching, k, dt, substeps, size, gens
        )
        run_chunks(job, n_chunks, self.threads, STEP_MIN_CHUNKS)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_noise"] = state["_uniform"] = state["_flip"] = None
        state["_gens"] = []
        state["_walls"] = None
        return state
