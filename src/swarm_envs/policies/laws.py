"""The paper's analytic control laws as batched policies.

Every law needs only local measurements. It maps a batch of per-agent observations
``(n, k)`` to actions ``(n, m)``: the observation concatenates the features named in
``observations`` (``"field"`` F, ``"gradient"`` ∇F with d numbers, ``"state"`` the
active flag, ``"time"`` t/T) and the action concatenates the controls named in
``controls`` (``"diffusion"`` D, ``"drift"`` a with d numbers, ``"switching"`` H), in
the order given — the layout of the coverage envs (see ``docs/science.md``). Controls a law does
not use are zero.

==============================  =================  =========  ====
law                             D                  a          H
==============================  =================  =========  ====
:class:`DiffusionLaw`           c / sqrt(F)        0          0
:class:`AdvectionDiffusionLaw`  sqrt(c1 / F + c2)  c2 ∇F / F  0
:class:`ReactionLaw`            c1                 0          c2 F
==============================  =================  =========  ====
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.domain import CellGrid
from swarm_envs.core.fields import ScalarField
from swarm_envs.core.layout import CONTROL_NAMES, OBSERVATION_NAMES, Layout, layout_size
from swarm_envs.core.mean_field import MeanField
from swarm_envs.core.validate import ArgumentTypeError
from swarm_envs.policies.base import BatchPolicy
from swarm_envs.tasks.base import task_of

__all__ = [
    "CONTROL_NAMES",
    "OBSERVATION_NAMES",
    "AdvectionDiffusionLaw",
    "AnalyticLaw",
    "DiffusionLaw",
    "ReactionLaw",
    "action_size",
    "observation_size",
    "split_observation",
]


def observation_size(observations: Sequence[str], dim: int) -> int:
    """Length of a per-agent observation vector for this layout."""
    return layout_size(observations, dim)


def action_size(controls: Sequence[str], dim: int) -> int:
    """Length of a per-agent action vector for this layout."""
    return layout_size(controls, dim)


def split_observation(
    obs: NDArray, observations: Sequence[str], dim: int
) -> dict[str, NDArray]:
    """Named features of (n, k) observations (gradient: (n, d), others (n,))."""
    return Layout(
        tuple(observations), dim, OBSERVATION_NAMES, kind="observations"
    ).split(obs)


class AnalyticLaw(BatchPolicy):
    """Base class: a law D, a, H of the local field, with an observation/action layout.

    Subclasses implement :meth:`evaluate`. Calling the law on a batch of observations
    returns the actions in the layout's order, as float32.

    Args:
        dim: Spatial dimension (the drift and the gradient have ``dim`` entries).
        observations: Layout of the observation vector (must include what the law
            needs, see ``required_observations``).
        controls: Layout of the action vector (must include every control the law
            uses non-trivially, see ``required_controls``).
    """

    required_observations: tuple[str, ...] = ("field",)
    required_controls: tuple[str, ...] = ("diffusion",)
    default_controls: tuple[str, ...] = ("diffusion",)

    def __init__(
        self,
        dim: int = 2,
        observations: Sequence[str] | None = None,
        controls: Sequence[str] | None = None,
    ) -> None:
        if isinstance(dim, bool) or dim not in (1, 2, 3):
            raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
        self.dim = dim
        self.obs_layout = Layout(
            tuple(observations or self.required_observations),
            dim,
            OBSERVATION_NAMES,
            kind="observations",
        )
        self.act_layout = Layout(
            tuple(controls or self.default_controls),
            dim,
            CONTROL_NAMES,
            kind="controls",
        )
        self.observations = self.obs_layout.names
        self.controls = self.act_layout.names
        missing = [o for o in self.required_observations if o not in self.observations]
        if missing:
            raise ValueError(
                f"{type(self).__name__} needs observations {missing}, which the layout "
                f"{list(self.observations)} lacks"
            )
        missing = [c for c in self.required_controls if c not in self.controls]
        if missing:
            raise ValueError(
                f"{type(self).__name__} needs controls {missing}, which the layout "
                f"{list(self.controls)} lacks"
            )
        self.obs_size = self.obs_layout.size
        self.action_size = self.act_layout.size
        #: Maps the law's physical actions to what the env expects (set by
        #: :meth:`for_env` for envs with normalised actions, e.g. AgentVecEnv).
        self.action_transform: Any = None

    # -------------------------------------------------------- the law itself
    def evaluate(
        self, f: NDArray, grad: NDArray | None = None
    ) -> tuple[NDArray, NDArray | None, NDArray | None]:
        """The controls from local measurements.

        Args:
            f: Field values F, shape (n,), all > 0.
            grad: Field gradients ∇F, shape (n, d) (needed by drift laws).

        Returns:
            (D (n,), a (n, d) or None, H (n,) or None).
        """
        raise NotImplementedError

    # ---------------------------------------------------------- batch policy
    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Actions (n, m) for observations (n, k) (a single (k,) row is allowed)."""
        o, lead = self._batch(obs)
        parts = self.obs_layout.split(o)
        f = parts["field"]
        if np.any(f <= 0):
            raise ValueError(
                f"field observations must be > 0, got minimum {f.min():.4g}"
            )
        d, a, h = self.evaluate(f, parts.get("gradient"))
        act = self._assemble(f.shape[0], d, a, h)
        if self.action_transform is not None:
            act = np.asarray(self.action_transform(act), dtype=np.float32)
        return self._unbatch(act, lead)

    def _assemble(
        self, n: int, d: NDArray, a: NDArray | None, h: NDArray | None
    ) -> NDArray[np.float32]:
        parts = {"diffusion": d, "drift": a, "switching": h}
        return self.act_layout.assemble(
            {c: parts[c] for c in self.controls}, (n,), np.float32
        )

    # ------------------------------------------------------------ analysis
    def control_fn(self):
        """The law as a :data:`~swarm_envs.core.mean_field.ControlFn`."""
        return self.evaluate

    def mean_field(
        self, field: ScalarField, grid: CellGrid | int = 64, k: float = 1.0
    ) -> MeanField:
        """The finite-volume mean field of this law on ``field``."""
        return MeanField.from_controls(field, grid, self.evaluate, k=k)

    def max_controls(self, field: ScalarField) -> dict[str, float]:
        """Largest |D|, |a|, H over the field (on its check grid)."""
        pts = field.check_points()
        d, a, h = self.evaluate(field.value(pts), field.gradient(pts))
        return {
            "diffusion": float(np.max(d)),
            "drift": 0.0 if a is None else float(np.sqrt((a**2).sum(-1)).max()),
            "switching": 0.0 if h is None else float(np.max(h)),
        }

    @classmethod
    def for_env(cls, env: Any, **params: Any) -> AnalyticLaw:
        """The law for an env's field, bounds and observation/action layout.

        Parameters not given are derived from the env's actuation bounds with
        :meth:`from_bounds`, so the law never exceeds them (on a domain with
        obstacles, from F over the free space: ``f_min``/``f_max``). For an env that takes
        normalised actions in [−1, 1] (``AgentVecEnv``, which has
        ``normalize_actions``), the law's outputs are normalised the same way, so
        ``env.step(law(obs))`` works on every face; on a VectorEnv the law maps
        (B, N, k) observations to (B, N, m) actions.

        Raises:
            TypeError: If ``env`` is not a box coverage env (a graph env, say).
        """
        task, face = task_of(env)
        if task.name != "coverage":
            raise ArgumentTypeError(
                f"{cls.__name__} is a law of the box coverage task, not of "
                f"{task.name!r}; use GraphDiffusionLaw.for_env for graph envs"
            )
        base: Any = task
        kwargs = {
            "dim": base.dim,
            "observations": base.observations,
            "controls": base.controls,
        }
        bounds = {"d_max": base.d_max, "v_max": base.v_max, "h_max": base.h_max}
        if not getattr(base.domain, "is_box", True):
            # Bounds over the free space, where the agents are (not the whole box).
            f_min, _, f_max = base.domain.check_field(base.field)
            bounds.update(f_min=f_min, f_max=f_max)
        law = cls.from_bounds(base.field, **bounds, **kwargs, **params)
        law.action_transform = normalizer_of(face)
        return law

    @classmethod
    def from_bounds(cls, field: ScalarField, **kwargs: Any) -> AnalyticLaw:
        """The law with parameters chosen so that it respects the actuation bounds."""
        raise NotImplementedError

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return f"{type(self).__name__}({params})"

    @property
    def params(self) -> dict[str, float]:
        """The law's parameters."""
        return {}


def normalizer_of(env: Any) -> Any:
    """The env's physical→normalised action map, if it takes normalised actions."""
    fn = getattr(env, "normalize_actions", None)
    return fn if callable(fn) else None


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(
            f"{name} must be {'≥' if allow_zero else '>'} 0, got {value!r}"
        )
    return v


class DiffusionLaw(AnalyticLaw):
    """D = c / sqrt(F), no drift, no switching: μ_F is invariant and exponentially stable.

    This is the paper's main law (its Theorem): the stationary density of the Itô
    diffusion with coefficient D is ∝ 1/D² = F/c².

    Args:
        c: Gain c > 0. :meth:`from_bounds` picks c = d_max · sqrt(min F), the largest
            gain that keeps D ≤ d_max everywhere.
        dim, observations, controls: Layout, see :class:`AnalyticLaw`.
    """

    def __init__(self, c: float, dim: int = 2, **layout: Any) -> None:
        super().__init__(dim, **layout)
        self.c = _positive("c", c)

    def evaluate(self, f, grad=None):  # noqa: D102 - documented on the base class
        return self.c / np.sqrt(f), None, None

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c": self.c}

    @classmethod
    def from_bounds(  # noqa: D102
        cls, field: ScalarField, d_max: float = 1.0, **kwargs: Any
    ) -> DiffusionLaw:
        kwargs.pop("v_max", None)
        kwargs.pop("h_max", None)
        kwargs.setdefault("dim", field.dim)
        kwargs.pop("f_max", None)
        f_min = kwargs.pop("f_min", None) or field.min
        c = kwargs.pop("c", None)
        if c is None:
            c = _positive("d_max", d_max) * np.sqrt(f_min)
        return cls(c, **kwargs)


class AdvectionDiffusionLaw(AnalyticLaw):
    """D = sqrt(c1/F + c2), a = c2 ∇F / F: μ_F is invariant (the corrected law).

    The paper prints D = c1/F^½ + c2, which does **not** make μ_F invariant (its
    stationary flux is far from zero). With D² = c1/F + c2 the flux vanishes:
    ∇(D² F) = c2 ∇F = a F. With c1 = 0 this is Langevin dynamics in the potential
    −c2 log F at constant diffusivity c2.

    Args:
        c1: ≥ 0, weight of the field-dependent diffusion.
        c2: ≥ 0, weight of the drift (and of the constant diffusivity); c1 + c2 > 0.
        dim, observations, controls: Layout, see :class:`AnalyticLaw`.
    """

    required_observations = ("field", "gradient")
    required_controls = ("diffusion", "drift")
    default_controls = ("diffusion", "drift")

    def __init__(self, c1: float, c2: float, dim: int = 2, **layout: Any) -> None:
        super().__init__(dim, **layout)
        self.c1 = _positive("c1", c1, allow_zero=True)
        self.c2 = _positive("c2", c2, allow_zero=True)
        if self.c1 + self.c2 <= 0:
            raise ValueError("c1 + c2 must be > 0")

    def evaluate(self, f, grad=None):  # noqa: D102
        if grad is None:
            raise ValueError("AdvectionDiffusionLaw needs the field gradient")
        d = np.sqrt(self.c1 / f + self.c2)
        a = self.c2 * grad / f[:, None]
        return d, a, None

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c1": self.c1, "c2": self.c2}

    @classmethod
    def from_bounds(
        cls,
        field: ScalarField,
        d_max: float = 1.0,
        v_max: float = np.inf,
        drift_share: float = 1.0,
        **kwargs: Any,
    ) -> AdvectionDiffusionLaw:
        """Largest drift the bounds allow, the rest of D_max² as field diffusion.

        c2 = min(drift_share · d_max², v_max / max|∇ log F|) and
        c1 = (d_max² − c2) · min F, so that D ≤ d_max and |a| ≤ v_max everywhere.
        """
        kwargs.pop("h_max", None)
        kwargs.setdefault("dim", field.dim)
        kwargs.pop("f_max", None)
        f_min = kwargs.pop("f_min", None) or field.min
        d_max = _positive("d_max", d_max)
        if not 0 <= drift_share <= 1:
            raise ValueError(f"drift_share must be in [0, 1], got {drift_share}")
        c2 = kwargs.pop("c2", None)
        c1 = kwargs.pop("c1", None)
        if c2 is None:
            glog = field.max_log_gradient()
            c2 = drift_share * d_max**2
            if np.isfinite(v_max) and glog > 0:
                c2 = min(c2, float(v_max) / glog)
        if c1 is None:
            c1 = max(d_max**2 - c2, 0.0) * f_min
        return cls(c1, c2, **kwargs)


class ReactionLaw(AnalyticLaw):
    """D = c1 (constant), H = c2 F: agents pause where F is large.

    Approximate: with r = c2/k the passive agents are exactly ∝ F, but the total
    stationary density is ∝ 1 + r F, so the error to μ_F falls only as r grows,
    and the convergence rate falls like π² c1² / (1 + r F̄): accuracy costs speed.

    Args:
        c1: Diffusion coefficient > 0.
        c2: Switching gain ≥ 0.
        dim, observations, controls: Layout, see :class:`AnalyticLaw`.
    """

    required_controls = ("diffusion", "switching")
    default_controls = ("diffusion", "switching")

    def __init__(self, c1: float, c2: float, dim: int = 2, **layout: Any) -> None:
        super().__init__(dim, **layout)
        self.c1 = _positive("c1", c1)
        self.c2 = _positive("c2", c2, allow_zero=True)

    def evaluate(self, f, grad=None):  # noqa: D102
        return np.full(f.shape, self.c1), None, self.c2 * f

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c1": self.c1, "c2": self.c2}

    @classmethod
    def from_bounds(  # noqa: D102
        cls, field: ScalarField, d_max: float = 1.0, h_max: float = 1.0, **kwargs: Any
    ) -> ReactionLaw:
        kwargs.pop("v_max", None)
        kwargs.pop("f_min", None)
        kwargs.setdefault("dim", field.dim)
        f_max = kwargs.pop("f_max", None) or field.max
        c1 = kwargs.pop("c1", _positive("d_max", d_max))
        c2 = kwargs.pop("c2", _positive("h_max", h_max, allow_zero=True) / f_max)
        return cls(c1, c2, **kwargs)
