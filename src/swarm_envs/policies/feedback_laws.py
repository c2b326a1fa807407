"""Density-feedback laws: agents that use the local density of the others.

The paper's laws are open loop (an agent senses only F); these close the loop
through the sensing observations of :mod:`swarm_envs.core.sensing`: q̂ = ρ̂/μ_F
(``"density"``, 1 at the target) and ∇q̂ (``"density_gradient"``). The mean-field
analysis, and which law needs the gradient and which tolerates the estimator's
noise, are in ``docs/sensing.md``.

=================================  ======================  ==========================
law                                D                       a
=================================  ======================  ==========================
:class:`DensityDiffusionLaw`       c √(q̂^α / F)            0
:class:`DensityDriftLaw`           c / √F                  −κ (∇q̂/q̂ + (1 − 1/q̂) ∇F/F)
=================================  ======================  ==========================

* :class:`DensityDiffusionLaw` needs no gradient: D²ρ = c² q^(1+α) μ_F/F ∝ q^(1+α)
  (μ_F ∝ F), so the flux −∇(D²ρ) vanishes only at q = 1, and the error decays
  (1 + α) times as fast as under the paper's law near the target, faster still far
  from it (crowded agents diffuse at the bound). It is linear in q̂ for α = 1, so
  unbiased noise in q̂ leaves the stationary law unchanged to first order.
* :class:`DensityDriftLaw` adds Eren & Açıkmeşe's velocity v = −κ ∇(ρ − μ)/ρ
  (written with q: ∇(ρ − μ)/ρ = ∇q/q + (1 − 1/q) ∇log F) to the paper's
  diffusion: the flux is −c ∇q − κ ∇(ρ − μ), the error obeys a heat equation
  with diffusivity κ on top of the paper's dynamics, whatever F's contrast.

Both keep D ≤ d_max and |a_i| ≤ v_max (component-wise clip, the action space).
:data:`DensityFeedbackLaw` is the one that converged fastest in the measurement
of ``docs/sensing.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.layout import CONTROL_NAMES, OBSERVATION_NAMES, Layout
from swarm_envs.core.validate import ArgumentTypeError, check_float
from swarm_envs.policies.base import BatchPolicy
from swarm_envs.tasks.base import task_of

__all__ = [
    "DensityDiffusionLaw",
    "DensityDriftLaw",
    "DensityFeedbackLaw",
    "FeedbackLaw",
]


class FeedbackLaw(BatchPolicy):
    """Base of the density-feedback laws: layouts, checks, ``for_env``.

    Args:
        dim: Spatial dimension.
        observations: The observation layout (must hold ``required_observations``).
        controls: The action layout (must hold ``required_controls``).
        widths: Widths of sized observation names (``{"neighbours": k·(d + 1)}``).
        d_max, v_max: The actuation bounds the actions are clipped to.
    """

    required_observations: ClassVar[tuple[str, ...]] = ("field", "density")
    required_controls: ClassVar[tuple[str, ...]] = ("diffusion",)

    def __init__(
        self,
        dim: int = 2,
        observations: Sequence[str] | None = None,
        controls: Sequence[str] | None = None,
        widths: Mapping[str, int] | None = None,
        d_max: float = 1.0,
        v_max: float = 30.0,
    ) -> None:
        if isinstance(dim, bool) or dim not in (1, 2, 3):
            raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
        self.dim = dim
        self.obs_layout = Layout(
            tuple(observations or self.required_observations),
            dim,
            OBSERVATION_NAMES,
            kind="observations",
            widths=widths,
        )
        self.act_layout = Layout(
            tuple(controls or self.required_controls),
            dim,
            CONTROL_NAMES,
            kind="controls",
        )
        self.observations = self.obs_layout.names
        self.controls = self.act_layout.names
        _require(
            type(self).__name__,
            "observations",
            self.required_observations,
            self.observations,
        )
        _require(type(self).__name__, "controls", self.required_controls, self.controls)
        self.obs_size = self.obs_layout.size
        self.action_size = self.act_layout.size
        self.d_max = check_float("d_max", d_max)
        self.v_max = check_float("v_max", v_max)
        self.action_transform: Any = None

    def evaluate(
        self, parts: dict[str, NDArray]
    ) -> tuple[NDArray, NDArray | None]:  # pragma: no cover - abstract
        """(D (n,), a (n, d) or None) from the named observation parts."""
        raise NotImplementedError

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Actions (..., m) for observations (..., k)."""
        o, lead = self._batch(obs)
        parts = self.obs_layout.split(o)
        f = parts["field"]
        if np.any(f <= 0):
            raise ValueError(
                f"field observations must be > 0, got minimum {f.min():.4g}"
            )
        diff, drift = self.evaluate(parts)
        diff = np.clip(diff, 0.0, self.d_max)
        if drift is not None:
            drift = np.clip(drift, -self.v_max, self.v_max)
        given = {"diffusion": diff, "drift": drift}
        act = self.act_layout.assemble(
            {c: given.get(c) for c in self.controls}, (o.shape[0],), np.float32
        )
        if self.action_transform is not None:
            act = np.asarray(self.action_transform(act), dtype=np.float32)
        return self._unbatch(act, lead)

    @classmethod
    def for_env(cls, env: Any, **params: Any) -> FeedbackLaw:
        """The law for an env's layouts and bounds (any face, VectorEnv included).

        Raises:
            TypeError: If ``env`` is not a box coverage env.
            ValueError: If the env lacks an observation or a control the law needs
                (naming them and the keyword that adds them).
        """
        from swarm_envs.policies.laws import normalizer_of

        task, face = task_of(env)
        if task.name != "coverage":
            raise ArgumentTypeError(
                f"{cls.__name__} is a law of the box coverage task, not of {task.name!r}"
            )
        base: Any = task
        for what, need, have in (
            ("observations", cls.required_observations, base.observations),
            ("controls", cls.required_controls, base.controls),
        ):
            missing = [x for x in need if x not in have]
            if missing:
                raise ValueError(
                    f"{cls.__name__} needs {what} {missing}, which the env lacks (its "
                    f"{what}: {list(have)}); make it with {what}="
                    f"{tuple(dict.fromkeys([*have, *missing]))}"
                )
        f_min = float(base.field.min)
        if not getattr(base.domain, "is_box", True):
            f_min = float(base.domain.check_field(base.field)[0])
        make: Any = cls  # (the subclasses take f_min and their gains)
        law = make(
            dim=base.dim,
            observations=base.observations,
            controls=base.controls,
            widths=base.obs_layout.widths,
            d_max=base.d_max,
            v_max=base.v_max,
            f_min=f_min,
            **params,
        )
        law.action_transform = normalizer_of(face)
        return law

    @property
    def params(self) -> dict[str, float]:
        """The law's parameters."""
        return {}

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return f"{type(self).__name__}({ps})"


def _require(law: str, what: str, need: Sequence[str], have: Sequence[str]) -> None:
    missing = [x for x in need if x not in have]
    if missing:
        raise ValueError(
            f"{law} needs {what} {missing}, which the layout {list(have)} lacks"
        )


class DensityDiffusionLaw(FeedbackLaw):
    """D = c √(q̂^α / F), no drift: diffusion that grows where agents crowd.

    Needs ``"field"`` and ``"density"`` (no gradient). At q̂ = 1 it is the paper's
    diffusion law; D²ρ ∝ q^(1 + α) makes μ_F the only stationary law, and the
    error decays (1 + α) times faster near it (docs/sensing.md).

    Args:
        f_min: min F (c = d_max √f_min keeps D ≤ d_max at q̂ ≤ 1).
        alpha: The feedback exponent α ≥ 0 (0: the paper's law).
        q_floor: q̂ is read as at least this (> 0): agents that sense nobody
            still move.
        **layout: See :class:`FeedbackLaw`.
    """

    def __init__(
        self,
        f_min: float = 0.01,
        alpha: float = 1.0,
        q_floor: float = 0.05,
        **layout: Any,
    ) -> None:
        super().__init__(**layout)
        self.f_min = check_float("f_min", f_min)
        self.alpha = check_float("alpha", alpha, allow_low=True)
        self.q_floor = check_float("q_floor", q_floor)
        self.c = self.d_max * np.sqrt(self.f_min)

    def evaluate(self, parts):  # noqa: D102 - documented on the base class
        q = np.maximum(parts["density"], self.q_floor)
        return self.c * np.sqrt(q**self.alpha / parts["field"]), None

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c": self.c, "alpha": self.alpha}


class DensityDriftLaw(FeedbackLaw):
    """The paper's D = c/√F plus Eren & Açıkmeşe's drift a = −κ ∇(ρ − μ)/ρ.

    With q = ρ/μ_F: ∇(ρ − μ)/ρ = ∇q/q + (1 − 1/q) ∇F/F, from the ``"density"``,
    ``"density_gradient"``, ``"field"`` and ``"gradient"`` observations.

    Args:
        f_min: min F (c = d_max √f_min, the paper's gain at the bound).
        kappa: κ > 0, the feedback gain (the heat equation's diffusivity).
        q_floor: q̂ is read as at least this (> 0).
        **layout: See :class:`FeedbackLaw`.
    """

    required_observations = ("field", "gradient", "density", "density_gradient")
    required_controls = ("diffusion", "drift")

    def __init__(
        self,
        f_min: float = 0.01,
        kappa: float = 0.5,
        q_floor: float = 0.2,
        **layout: Any,
    ) -> None:
        super().__init__(**layout)
        self.f_min = check_float("f_min", f_min)
        self.kappa = check_float("kappa", kappa)
        self.q_floor = check_float("q_floor", q_floor)
        self.c = self.d_max * np.sqrt(self.f_min)

    def evaluate(self, parts):  # noqa: D102
        f = parts["field"]
        q = np.maximum(parts["density"], self.q_floor)
        glog = parts["gradient"] / f[:, None]
        err = parts["density_gradient"] / q[:, None] + (1.0 - 1.0 / q)[:, None] * glog
        return self.c / np.sqrt(f), -self.kappa * err

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c": self.c, "kappa": self.kappa}


class DensityFeedbackLaw(DensityDriftLaw):
    """The best of the feedback laws: :class:`DensityDriftLaw` (docs/sensing.md).

    Case 1, N = 3000, 2-D, Coverage-v2's bounds: it reaches 1.2× the sampling floor
    in 0.07× the steps of the paper's diffusion law and settles below the floor
    (agents that sense each other spread more evenly than independent samples).
    """
