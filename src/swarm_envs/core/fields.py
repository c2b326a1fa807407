"""Scalar fields F > 0 on a box: value, gradient, normalised density μ_F = F / ∫F.

The presets are the paper's fields (case 1 clipped to stay positive; a seeded smooth
random field standing in for its "numerically constructed" case 2; the 1-D estimation
fields c(sin πx + 0.01) and c(x² + 0.01)), Gaussian mixtures and a gridded field built
from a user's array. Presets are written in the box's normalised coordinates
u = (x − low) / (high − low), so each is defined on any box.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import Box, CellGrid
from swarm_envs.core.validate import ArgumentTypeError

__all__ = [
    "FieldTable",
    "GriddedField",
    "ScalarField",
    "as_field",
    "case1_field",
    "case2_field",
    "check_float32_range",
    "constant_field",
    "gaussian_mixture_field",
    "preset_names",
    "quadratic_field",
    "random_field",
    "random_field_params",
    "real_values",
    "sin_field",
]

ValueFn = Callable[[NDArray], NDArray]

# Points used for quadrature and the positivity check, per dimension.
_QUAD_POINTS = {1: 8192, 2: 512, 3: 96}


class ScalarField:
    """A strictly positive scalar field F on a box, with its gradient.

    Args:
        domain: The box Ω.
        value: Vectorised F: positions (..., d) -> values (...).
        gradient: Vectorised ∇F: (..., d) -> (..., d). If omitted, central finite
            differences of ``value`` are used.
        name: A short label for plots and reprs.

    Raises:
        ValueError: If F is NaN/inf or not strictly positive somewhere on Ω (on a
            fine check grid including the walls); the message names the minimum
            and where it is.

    Example:
        >>> box = Box.unit(1)
        >>> f = ScalarField(box, lambda x: 1 + x[..., 0])
        >>> round(f.normalizer, 6)
        1.5
    """

    #: A preset's recipe (factory name, box low, box high, keywords), set by the
    #: preset factories so that pickling rebuilds the field; absent otherwise.
    _preset_spec: tuple[str, list[float], list[float], dict[str, Any]]

    def __init__(
        self,
        domain: Box,
        value: ValueFn,
        gradient: ValueFn | None = None,
        name: str = "field",
    ) -> None:
        if not isinstance(domain, Box):
            raise TypeError(f"domain must be a Box, got {type(domain).__name__}")
        self.domain = domain
        self._value = value
        self._gradient = gradient
        self.name = name
        self._check_positive()
        self._cell_mass_cache: dict[tuple[int, ...], NDArray] = {}
        self._normalizer: float | None = None
        self._table_cache: dict[int, FieldTable] = {}

    # ---------------------------------------------------------------- basics
    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self.domain.dim

    def value(self, x: ArrayLike) -> NDArray:
        """F at positions (..., d).

        Raises:
            ArgumentTypeError: If the field's function returns complex or
                non-numeric values (never silently made real).
        """
        x = np.asarray(x, dtype=np.float64)
        return real_values(self._value(x), f"field {self.name!r}")

    __call__ = value

    def gradient(self, x: ArrayLike) -> NDArray:
        """∇F at positions (..., d), shape (..., d)."""
        x = np.asarray(x, dtype=np.float64)
        if self._gradient is not None:
            return real_values(
                self._gradient(x), f"the gradient of field {self.name!r}"
            )
        h = 1e-6 * self.domain.lengths
        g = np.empty(x.shape, dtype=np.float64)
        for a in range(self.dim):  # axes, not agents
            e = np.zeros(self.dim)
            e[a] = h[a]
            g[..., a] = (self._value(x + e) - self._value(x - e)) / (2 * h[a])
        return g

    def log_gradient(self, x: ArrayLike) -> NDArray:
        """∇ log F = ∇F / F at positions (..., d)."""
        return self.gradient(x) / self.value(x)[..., None]

    def density(self, x: ArrayLike) -> NDArray:
        """The normalised density F / ∫F at positions (..., d)."""
        return self.value(x) / self.normalizer

    @property
    def normalizer(self) -> float:
        """∫_Ω F dx (midpoint quadrature on a fine grid)."""
        if self._normalizer is None:
            grid = self.domain.grid(_QUAD_POINTS[self.dim])
            vals = self.value(grid.centers())
            self._normalizer = float(vals.sum() * grid.cell_volume)
        return self._normalizer

    @property
    def min(self) -> float:
        """Minimum of F over the check grid (walls included)."""
        return self._min

    @property
    def max(self) -> float:
        """Maximum of F over the check grid (walls included)."""
        return self._max

    @property
    def argmin(self) -> NDArray:
        """Where the minimum over the check grid is attained."""
        return self._argmin

    def max_log_gradient(self) -> float:
        """Max over Ω of |∇ log F| (on the check grid), for drift bounds."""
        pts = self.check_points()
        g = self.log_gradient(pts)
        return float(np.sqrt((g**2).sum(-1)).max())

    def check_points(self) -> NDArray:
        """The fine grid (walls included) on which F is checked and bounded, (n, d)."""
        n = _QUAD_POINTS[self.dim] // (4 if self.dim > 1 else 1) + 1
        axes = [
            np.linspace(lo, hi, n) for lo, hi in zip(self.domain.low, self.domain.high)
        ]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)

    def _check_positive(self) -> None:
        pts = self.check_points()
        vals = self.value(pts)
        if vals.shape != pts.shape[:-1]:
            raise ValueError(
                f"field {self.name!r} returned values of shape {vals.shape} for "
                f"positions of shape {pts.shape}; expected {pts.shape[:-1]}"
            )
        bad = ~np.isfinite(vals)
        if bad.any():
            where = pts[np.argmax(bad)]
            raise ValueError(
                f"field {self.name!r} is NaN or inf at x = {where.tolist()}"
            )
        i = int(np.argmin(vals))
        self._min = float(vals[i])
        self._max = float(vals.max())
        self._argmin = pts[i].copy()
        if self._min <= 0:
            raise ValueError(
                f"field {self.name!r} must be strictly positive on Ω, but its minimum "
                f"is {self._min:.4g} at x = {np.round(pts[i], 4).tolist()}"
            )

    # --------------------------------------------------------- discretisation
    def cell_masses(self, grid: CellGrid) -> NDArray[np.float64]:
        """μ_F of each cell of ``grid`` (flat C order, sums to 1).

        Each cell is integrated with a midpoint rule on sub-cells so that about a
        million field evaluations are spent in total (at least 2 per axis).
        """
        if grid.box != self.domain:
            raise ValueError(f"grid is on {grid.box}, field on {self.domain}")
        key = grid.shape
        if key not in self._cell_mass_cache:
            sub = max(2, int((1_000_000 / grid.n_cells) ** (1 / self.dim)))
            fine = CellGrid(self.domain, tuple(s * sub for s in grid.shape))
            vals = fine.to_array(self.value(fine.centers()))
            # Sum sub-cells back into their parent cell.
            shp: list[int] = []
            for s in grid.shape:
                shp += [s, sub]
            vals = vals.reshape(shp).sum(axis=tuple(range(1, 2 * self.dim, 2)))
            m = vals.ravel()
            self._cell_mass_cache[key] = m / m.sum()
        return self._cell_mass_cache[key]

    def table(self, resolution: int = 1024) -> FieldTable:
        """A nearest-cell lookup table of F and ∇F for fast evaluation in hot loops."""
        if resolution not in self._table_cache:
            self._table_cache[resolution] = FieldTable(self, resolution)
        return self._table_cache[resolution]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_table_cache"] = {}
        return state

    def __reduce__(self) -> Any:
        # Presets hold closures, which pickle cannot store: rebuild them from their
        # recipe (factory name, box, keywords) instead. Other fields pickle as is.
        spec = self.__dict__.get("_preset_spec")
        if spec is not None:
            name, low, high, kwargs = spec
            return (_rebuild_preset, (name, low, high, kwargs))
        return super().__reduce__()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.domain!r})"


class FieldTable:
    """F and ∇F tabulated at cell centres of a fine grid; lookup by nearest cell.

    This is the hot-path evaluator: a lookup is a handful of vectorised integer
    operations, several times cheaper than evaluating analytic bump functions or
    multilinear interpolation. The error is at most |∇F| · h / 2 with h the table
    spacing (h = 1/1024 of the side by default in 2-D).

    Args:
        field: The field to tabulate.
        resolution: Cells per axis (capped in 3-D to keep memory ≤ 64 MB).
    """

    def __init__(self, field: ScalarField, resolution: int = 1024) -> None:
        if resolution < 2:
            raise ValueError(f"resolution must be ≥ 2, got {resolution}")
        d = field.dim
        res = min(resolution, {1: 1 << 20, 2: 4096, 3: 256}[d])
        self.grid = CellGrid(field.domain, res)
        pts = self.grid.centers()
        self.values = field.value(pts)
        self.gradients = field.gradient(pts)
        self.values32 = self.values.astype(np.float32)

    def index(self, x: NDArray) -> NDArray[np.intp]:
        """Flat table index of each point."""
        return self.grid.cell_index(x)

    def value(self, x: NDArray) -> NDArray:
        """Tabulated F at positions (..., d), in the positions' float dtype."""
        tab = self.values32 if x.dtype == np.float32 else self.values
        return tab[self.index(x)]

    def gradient(self, x: NDArray) -> NDArray:
        """Tabulated ∇F at positions (..., d)."""
        return self.gradients[self.index(x)]


class GriddedField(ScalarField):
    """A field given by values at the nodes of a regular grid, multilinear in between.

    The gradient is the exact gradient of the multilinear interpolant (piecewise
    polynomial). scipy's ``RegularGridInterpolator`` interpolates values but gives no
    gradient, which the drift laws and the ``gradient`` observation need, so the
    (short) interpolation is written here.

    Args:
        domain: The box Ω.
        values: Array of shape (n_1, ..., n_d), each n_i ≥ 2: F at the grid nodes,
            which span the box including the walls (node j on axis i sits at
            ``low_i + j · L_i / (n_i − 1)``).
        name: Label.

    Raises:
        ValueError: If the array has the wrong number of axes, fewer than 2 nodes
            on an axis, non-finite or non-positive entries.
    """

    def __init__(self, domain: Box, values: ArrayLike, name: str = "gridded") -> None:
        vals = real_values(values, f"gridded field {name!r}")
        if vals.ndim != domain.dim:
            raise ValueError(
                f"gridded field values must have {domain.dim} axes for a "
                f"{domain.dim}-D domain, got shape {vals.shape}"
            )
        if min(vals.shape) < 2:
            raise ValueError(
                f"gridded field needs ≥ 2 nodes per axis, got {vals.shape}"
            )
        if not np.all(np.isfinite(vals)):
            raise ValueError("gridded field values contain NaN or inf")
        if vals.min() <= 0:
            j = np.unravel_index(int(np.argmin(vals)), vals.shape)
            where = domain.low + np.asarray(j) * domain.lengths / (
                np.asarray(vals.shape) - 1
            )
            raise ValueError(
                f"field {name!r} must be strictly positive on Ω, but its minimum is "
                f"{vals.min():.4g} at x = {np.round(where, 4).tolist()} (node {tuple(map(int, j))})"
            )
        self.nodes = vals
        self._h = domain.lengths / (np.asarray(vals.shape) - 1)
        super().__init__(domain, self._interp, self._interp_grad, name=name)

    def _locate(self, x: NDArray) -> tuple[NDArray, NDArray]:
        t = (x - self.domain.low) / self._h
        n = np.asarray(self.nodes.shape)
        i = np.clip(np.floor(t).astype(np.intp), 0, n - 2)
        f = np.clip(t - i, 0.0, 1.0)
        return i, f

    def _interp(self, x: NDArray) -> NDArray:
        i, f = self._locate(x)
        out = np.zeros(x.shape[:-1])
        for corner in itertools.product((0, 1), repeat=self.dim):  # ≤ 8 corners
            w = np.ones(x.shape[:-1])
            for a, c in enumerate(corner):
                w *= f[..., a] if c else 1 - f[..., a]
            idx = tuple(i[..., a] + c for a, c in enumerate(corner))
            out += w * self.nodes[idx]
        return out

    def _interp_grad(self, x: NDArray) -> NDArray:
        i, f = self._locate(x)
        out = np.zeros(x.shape)
        for corner in itertools.product((0, 1), repeat=self.dim):
            idx = tuple(i[..., a] + c for a, c in enumerate(corner))
            v = self.nodes[idx]
            for g in range(self.dim):
                w = np.full(x.shape[:-1], (1.0 if corner[g] else -1.0) / self._h[g])
                for a, c in enumerate(corner):
                    if a != g:
                        w *= f[..., a] if c else 1 - f[..., a]
                out[..., g] += w * v
        return out


def real_values(values: Any, what: str = "field") -> NDArray[np.float64]:
    """``values`` as float64, refusing complex and non-numeric values by name.

    numpy would drop an imaginary part with only a ``ComplexWarning``; a field
    must be real.

    Raises:
        ArgumentTypeError: On complex, string or object values.
    """
    try:
        arr = np.asarray(values)
    except (ValueError, TypeError):  # ragged sequences
        arr = np.asarray(values, dtype=object)
    kind = arr.dtype.kind
    if kind == "c":
        raise ArgumentTypeError(
            f"{what} has complex values (dtype {arr.dtype}): a field must be real; "
            "take the real part or the modulus yourself"
        )
    if kind not in "biuf":
        raise ArgumentTypeError(
            f"{what} must give real numbers, got {type(values).__name__} of dtype "
            f"{arr.dtype}"
        )
    return arr.astype(np.float64, copy=False)


def check_float32_range(
    low: float, high: float, normalizer: float | None = None, name: str = "field"
) -> None:
    """Field values (and, with ``normalizer``, F / ∫F) must be normal float32 numbers.

    Observations are float32: a value beyond float32's range would be observed as
    inf, one below its smallest normal number as 0 or a denormal. Every task checks
    its field with this (the coverage task, the graph task on its node values, the
    estimation tasks), with the same message.

    Args:
        low: The field's minimum (> 0).
        high: Its maximum.
        normalizer: ∫F (or Σ f over nodes), to check the density F / ∫F too.
        name: What the message calls the field.

    Raises:
        ValueError: Naming the span and float32's normal range.
    """
    f32 = np.finfo(np.float32)
    top, tiny = float(f32.max), float(f32.tiny)
    if not (high <= top and low >= tiny):
        raise ValueError(
            f"{name} values span [{low:.3g}, {high:.3g}], outside the normal float32 "
            f"range [{tiny:.3g}, {top:.3g}] of observations: rescale the field"
        )
    if normalizer is not None:
        lo, hi = low / normalizer, high / normalizer
        if not (hi <= top and lo >= tiny):
            raise ValueError(
                f"{name} normalised (F / ∫F) spans [{lo:.3g}, {hi:.3g}], outside the "
                f"normal float32 range [{tiny:.3g}, {top:.3g}]: its contrast max / min "
                f"= {high / low:.3g} is too large"
            )


# ====================================================================== presets
def _u(domain: Box, x: NDArray) -> NDArray:
    return (x - domain.low) / domain.lengths


def _bump(s: NDArray) -> tuple[NDArray, NDArray]:
    """exp(−1/(1 − s)) for s < 1 else 0, and its derivative in s."""
    inside = s < 1
    denom = np.where(inside, 1 - s, 1.0)
    f = np.where(inside, np.exp(-1 / denom), 0.0)
    df = np.where(inside, -f / denom**2, 0.0)
    return f, df


def case1_field(domain: Box | None = None, eps: float = 0.01) -> ScalarField:
    """The paper's case-1 field, clipped: F = max(f1 − f2, 0) + eps.

    f_n(x) = exp(−1/(1 − |a_n x − b_n|²)) inside the unit ball, 0 outside, with
    a = (2, 6), b = (1, 2) (b_n times the all-ones vector). The paper's unclipped
    f1 − f2 + 0.01 is negative near (0.31, 0.31) (minimum ≈ −0.098 on 2 % of the
    square), which no density can match, so the difference is clipped at 0 first.
    Defined in any dimension; the paper uses the unit square.
    """
    domain = domain or Box.unit(2)
    a = (2.0, 6.0)
    b = (1.0, 2.0)

    def parts(x: NDArray) -> tuple[NDArray, NDArray]:
        u = _u(domain, x)
        val = np.zeros(x.shape[:-1])
        grad = np.zeros(x.shape)
        for an, bn, sign in ((a[0], b[0], 1.0), (a[1], b[1], -1.0)):
            z = an * u - bn
            s = (z**2).sum(-1)
            f, df = _bump(s)
            val += sign * f
            grad += sign * (df * 2 * an)[..., None] * z / domain.lengths
        pos = val > 0
        return np.where(pos, val, 0.0) + eps, np.where(pos[..., None], grad, 0.0)

    return ScalarField(
        domain, lambda x: parts(x)[0], lambda x: parts(x)[1], name="case1"
    )


def case2_field(
    domain: Box | None = None, seed: int = 0, modes: int = 4, contrast: float = 20.0
) -> ScalarField:
    """A seeded smooth random field (the paper's numerically constructed case 2).

    log F is a random combination of Neumann cosine modes cos(k·π u) with
    |k|_∞ ≤ ``modes`` and amplitudes decaying like exp(−|k|²/4), rescaled so that
    max F / min F ≈ ``contrast``. F is normalised to mean 1 over Ω.

    Args:
        domain: The box (unit square by default).
        seed: Seed of the random coefficients.
        modes: Highest mode number per axis.
        contrast: Target ratio of the largest to the smallest value.
    """
    domain = domain or Box.unit(2)
    if contrast <= 1:
        raise ValueError(f"contrast must be > 1, got {contrast}")
    d = domain.dim
    rng = np.random.default_rng(seed)
    ks = np.array(list(itertools.product(range(modes + 1), repeat=d)))[1:]
    amp = np.zeros((modes + 1,) * d)
    amp[tuple(ks.T)] = rng.normal(size=len(ks)) * np.exp(-(ks**2).sum(1) / 4.0)
    kpi = np.pi * np.arange(modes + 1)
    # log F = Σ_k amp[k] Π_a cos(k_a π u_a): separable, so one einsum over the
    # per-axis cosine tables instead of a product per mode.
    letters = "ijk"[:d]
    spec = ",".join(f"...{c}" for c in letters) + f",{letters}->..."

    def tables(x: NDArray, deriv: int | None = None) -> list[NDArray]:
        u = _u(domain, x)
        out = []
        for a in range(d):
            arg = kpi * u[..., a, None]
            if a == deriv:
                out.append(-kpi * np.sin(arg) / domain.lengths[a])
            else:
                out.append(np.cos(arg))
        return out

    def raw(x: NDArray, deriv: int | None = None) -> NDArray:
        return np.einsum(spec, *tables(x, deriv), amp)

    grid = domain.grid(_QUAD_POINTS[d] // 4)
    g = raw(grid.centers())
    scale = np.log(contrast) / (g.max() - g.min())
    shift = -0.5 * (g.max() + g.min()) * scale
    amp *= scale

    def logf(x: NDArray) -> NDArray:
        return raw(x) + shift

    def grad(x: NDArray) -> NDArray:
        dl = np.stack([raw(x, a) for a in range(d)], axis=-1)
        return np.exp(logf(x))[..., None] * dl

    return ScalarField(
        domain, lambda x: np.exp(logf(x)), grad, name=f"case2(seed={seed})"
    )


#: Range of the contrast max F / min F (drawn log-uniformly) and of the highest mode
#: number per axis of :func:`random_field` when they are not given.
RANDOM_CONTRAST = (4.0, 40.0)
RANDOM_MODES = (2, 4)


def random_field_params(seed: int) -> tuple[float, int]:
    """The (contrast, modes) that :func:`random_field` draws for ``seed``.

    Raises:
        TypeError: If ``seed`` is not an integer.
        ValueError: If ``seed`` is negative.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise TypeError(f"seed must be a non-negative integer, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    # Streams of their own (seed sequences [S, 1] and [S, 2]), so that random:S and
    # case2(seed=S) differ.
    rng = np.random.default_rng([int(seed), 1])
    lo, hi = RANDOM_CONTRAST
    contrast = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    modes = int(rng.integers(RANDOM_MODES[0], RANDOM_MODES[1] + 1))
    return contrast, modes


def random_field(
    domain: Box | None = None,
    seed: int = 0,
    contrast: float | None = None,
    modes: int | None = None,
) -> ScalarField:
    """One member of the seeded family of random smooth fields (``"random:SEED"``).

    The family behind generalisation benchmarks and training on many fields: the
    :func:`case2_field` construction (log F a random sum of Neumann cosine modes,
    centred so that √(max F · min F) = 1) with its contrast and shape drawn from
    the seed too, so that seeds differ in contrast (max F / min F log-uniform in
    ``RANDOM_CONTRAST``), in smoothness (highest mode per axis uniform in ``RANDOM_MODES``) and in the
    placement of peaks and valleys. The same seed gives the same field on every
    machine (numpy's PCG64 streams are stable).

    Args:
        domain: The box (unit square by default).
        seed: Non-negative integer seed.
        contrast: Override the drawn contrast (> 1).
        modes: Override the drawn highest mode number (≥ 1).

    Raises:
        TypeError: If ``seed`` or ``modes`` is not an integer.
        ValueError: If ``seed`` < 0, ``contrast`` ≤ 1 or ``modes`` < 1.
    """
    c0, m0 = random_field_params(seed)
    contrast = c0 if contrast is None else float(contrast)
    if modes is None:
        modes = m0
    elif isinstance(modes, bool) or not isinstance(modes, int | np.integer):
        raise TypeError(f"modes must be an integer ≥ 1, got {modes!r}")
    if modes < 1:
        raise ValueError(f"modes must be an integer ≥ 1, got {modes}")
    if not contrast > 1:
        raise ValueError(f"contrast must be > 1, got {contrast}")
    sub = int(np.random.default_rng([int(seed), 2]).integers(2**31))
    f = case2_field(domain, seed=sub, modes=int(modes), contrast=contrast)
    f.name = f"random:{int(seed)}"
    return f


def parse_random_spec(spec: str) -> int | None:
    """The seed of a ``"random:SEED"`` field name, or None for any other name.

    Raises:
        ValueError: If ``spec`` starts with ``random:`` and SEED is not an integer
            ≥ 0.
    """
    if not spec.startswith("random:"):
        return None
    tail = spec[len("random:") :]
    if not tail.isdigit():
        raise ValueError(
            f"field {spec!r}: expected 'random:SEED' with SEED an integer ≥ 0"
        )
    return int(tail)


def sin_field(domain: Box | None = None, eps: float = 0.01) -> ScalarField:
    """F = c (Π sin(π u_i) + eps), the paper's 1-D estimation field in any dimension.

    c normalises F to integrate to 1 over the box.
    """
    domain = domain or Box.unit(1)
    d = domain.dim
    c = 1.0 / (((2 / np.pi) ** d + eps) * domain.volume)

    def val(x: NDArray) -> NDArray:
        return c * (np.prod(np.sin(np.pi * _u(domain, x)), axis=-1) + eps)

    def grad(x: NDArray) -> NDArray:
        u = _u(domain, x)
        s, co = np.sin(np.pi * u), np.cos(np.pi * u)
        out = np.empty(x.shape)
        for a in range(d):
            others = np.prod(np.delete(s, a, axis=-1), axis=-1) if d > 1 else 1.0
            out[..., a] = c * np.pi * co[..., a] * others / domain.lengths[a]
        return out

    return ScalarField(domain, val, grad, name="sin")


def quadratic_field(domain: Box | None = None, eps: float = 0.01) -> ScalarField:
    """F = c (|u|² / d + eps), the paper's c(x² + 0.01) in any dimension.

    c normalises F to integrate to 1 over the box.
    """
    domain = domain or Box.unit(1)
    d = domain.dim
    c = 1.0 / ((1 / 3 + eps) * domain.volume)

    def val(x: NDArray) -> NDArray:
        return c * ((_u(domain, x) ** 2).sum(-1) / d + eps)

    def grad(x: NDArray) -> NDArray:
        return c * 2 * _u(domain, x) / d / domain.lengths

    return ScalarField(domain, val, grad, name="quadratic")


def gaussian_mixture_field(
    domain: Box | None = None,
    means: ArrayLike | None = None,
    stds: ArrayLike | float = 0.1,
    weights: ArrayLike | None = None,
    floor: float = 0.05,
) -> ScalarField:
    """F = floor + Σ_j w_j exp(−|x − m_j|² / (2 s_j²)), in physical coordinates.

    Args:
        domain: The box (unit square by default).
        means: Component centres, shape (J, d); three spread-out centres by default.
        stds: One standard deviation per component (or one for all).
        weights: Component weights (all 1 by default).
        floor: Positive offset that keeps F > 0.
    """
    domain = domain or Box.unit(2)
    d = domain.dim
    if means is None:
        base = np.array([[0.25, 0.3, 0.5], [0.7, 0.75, 0.5], [0.3, 0.8, 0.5]])[:, :d]
        m = domain.low + base * domain.lengths
    else:
        m = np.asarray(means, dtype=np.float64).reshape(-1, d)
    s = np.broadcast_to(np.asarray(stds, dtype=np.float64), (len(m),)).copy()
    w = np.ones(len(m)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(m),):
        raise ValueError(
            f"weights must have one entry per mean ({len(m)}), got {w.shape}"
        )
    if np.any(s <= 0) or np.any(w < 0) or floor <= 0:
        raise ValueError("gaussian mixture needs stds > 0, weights ≥ 0 and floor > 0")

    def comps(x: NDArray) -> tuple[NDArray, NDArray]:
        diff = x[..., None, :] - m  # (..., J, d)
        e = w * np.exp(-(diff**2).sum(-1) / (2 * s**2))  # (..., J)
        return e, diff

    def val(x: NDArray) -> NDArray:
        return floor + comps(x)[0].sum(-1)

    def grad(x: NDArray) -> NDArray:
        e, diff = comps(x)
        return -((e / s**2)[..., None] * diff).sum(-2)

    return ScalarField(domain, val, grad, name="gaussian_mixture")


def constant_field(domain: Box | None = None, value: float = 1.0) -> ScalarField:
    """F ≡ value (μ_F uniform)."""
    domain = domain or Box.unit(2)
    if not value > 0:
        raise ValueError(f"constant field value must be > 0, got {value}")
    return ScalarField(
        domain,
        lambda x: np.full(x.shape[:-1], float(value)),
        lambda x: np.zeros(x.shape),
        name="constant",
    )


def _rebuild_preset(
    name: str, low: list[float], high: list[float], kwargs: dict[str, Any]
) -> ScalarField:
    return _PRESETS[name](Box(low, high), **kwargs)


def _stamp(
    name: str, factory: Callable[..., ScalarField]
) -> Callable[..., ScalarField]:
    """Wrap a preset factory so that its fields remember how to rebuild themselves."""

    def make(domain: Box | None = None, **kwargs: Any) -> ScalarField:
        f = factory(domain, **kwargs)
        f._preset_spec = (name, f.domain.low.tolist(), f.domain.high.tolist(), kwargs)
        return f

    make.__doc__ = factory.__doc__
    make.__name__ = factory.__name__
    return make


case1_field = _stamp("case1", case1_field)
case2_field = _stamp("case2", case2_field)
sin_field = _stamp("sin", sin_field)
quadratic_field = _stamp("quadratic", quadratic_field)
gaussian_mixture_field = _stamp("gaussian_mixture", gaussian_mixture_field)
constant_field = _stamp("constant", constant_field)
random_field = _stamp("random", random_field)

_PRESETS: dict[str, Callable[..., ScalarField]] = {
    "case1": case1_field,
    "case2": case2_field,
    "sin": sin_field,
    "quadratic": quadratic_field,
    "gaussian_mixture": gaussian_mixture_field,
    "constant": constant_field,
    "random": random_field,
}


def preset_names() -> list[str]:
    """Names accepted by :func:`as_field`."""
    return sorted(_PRESETS)


def as_field(
    spec: str | ScalarField | ArrayLike | ValueFn,
    domain: Box | None = None,
    dim: int | None = None,
    **kwargs: Any,
) -> ScalarField:
    """Build a field from a preset name, a ``ScalarField``, a node array or a callable.

    Args:
        spec: ``"case1"``, ``"case2"``, ``"sin"``, ``"quadratic"``,
            ``"gaussian_mixture"``, ``"constant"``, ``"random"`` (keyword ``seed``)
            or ``"random:SEED"`` (see :func:`random_field`); or a ``ScalarField``
            (returned as is after checking its domain); or an array of node values
            (see :class:`GriddedField`); or a callable F(x) for x of shape (..., d).
        domain: The box; the unit box of dimension ``dim`` if omitted.
        dim: Dimension when ``domain`` is omitted (inferred from an array's ndim,
            else 2).
        **kwargs: Passed to the preset factory.

    Returns:
        The field.

    Raises:
        ValueError: Unknown preset, or a field on a different domain.
    """
    if domain is None:
        if isinstance(spec, ScalarField):
            domain = spec.domain
        elif dim is None and not isinstance(spec, str) and not callable(spec):
            domain = Box.unit(np.ndim(spec))
        else:
            domain = Box.unit(dim if dim is not None else 2)
    elif dim is not None and dim != domain.dim:
        raise ValueError(
            f"dim={dim} disagrees with the domain's dimension {domain.dim}"
        )
    if isinstance(spec, ScalarField):
        if spec.domain != domain:
            raise ValueError(f"field is defined on {spec.domain}, expected {domain}")
        if kwargs:
            raise ValueError(f"options {sorted(kwargs)} do not apply to a ScalarField")
        return spec
    if isinstance(spec, str):
        seed = parse_random_spec(spec)
        if seed is not None:
            return random_field(domain, seed=seed, **kwargs)
        if spec not in _PRESETS:
            raise ValueError(f"unknown field preset {spec!r}; known: {preset_names()}")
        return _PRESETS[spec](domain, **kwargs)
    if callable(spec):
        return ScalarField(domain, spec, kwargs.pop("gradient", None), **kwargs)
    return GriddedField(domain, spec, **kwargs)
