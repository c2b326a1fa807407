"""Reference laws of the kinematic dynamics models (docs/kinematics.md).

===================  =========================  ====================================
law                  dynamics                   controls
===================  =========================  ====================================
:class:`SpeedLaw`    unicycle, run-and-tumble   v = c / F, no turn (no tumble)
:class:`TumbleLaw`   run-and-tumble             v = c / F, λ = λ0 · v / speed_max
:class:`LangevinLaw` second order               f = (σ²/2γ) ∇F / F, |f| ≤ force_max
===================  =========================  ====================================

Each leaves μ_F invariant with specular walls: with v = c/F the density ∝ F,
uniform in heading, has zero flux (∇·(v e F) = c ∇·e = 0); the rotational
diffusion and the tumbles leave a uniform heading law as it is; and with the
Langevin force the stationary law is μ_F times the Maxwellian. ``c`` defaults to
``speed_max · min F`` so that v ≤ speed_max. The laws map per-agent observations
(n, k) to actions (n, m) (a VectorEnv's (B, N, k) to (B, N, m)) in the env's
layout; controls a law does not use are zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.layout import (
    CONTROL_NAMES,
    KINEMATIC_CONTROL_NAMES,
    KINEMATIC_OBSERVATION_NAMES,
    OBSERVATION_NAMES,
    Layout,
)
from swarm_envs.core.validate import ArgumentTypeError
from swarm_envs.policies.base import BatchPolicy
from swarm_envs.policies.laws import normalizer_of
from swarm_envs.tasks.base import task_of

__all__ = ["KinematicLaw", "LangevinLaw", "SpeedLaw", "TumbleLaw"]

_OBS = OBSERVATION_NAMES + KINEMATIC_OBSERVATION_NAMES
_CTL = CONTROL_NAMES + KINEMATIC_CONTROL_NAMES


def _positive(name: str, value: Any, zero: bool = False) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not zero):
        raise ValueError(f"{name} must be {'≥' if zero else '>'} 0, got {value!r}")
    return v


class KinematicLaw(BatchPolicy):
    """Base: a law of a kinematic model, with the env's observation/action layout.

    Args:
        dim: Spatial dimension.
        observations: The observation layout (must hold the law's
            ``required_observations``).
        controls: The action layout (must hold ``required_controls``).
    """

    #: The dynamics models the law is for.
    dynamics: ClassVar[tuple[str, ...]] = ()
    required_observations: ClassVar[tuple[str, ...]] = ("field",)
    required_controls: ClassVar[tuple[str, ...]] = ("speed",)

    def __init__(
        self,
        dim: int = 2,
        observations: Sequence[str] | None = None,
        controls: Sequence[str] | None = None,
    ) -> None:
        self.dim = int(dim)
        self.obs_layout = Layout(
            tuple(observations or self.required_observations),
            self.dim,
            _OBS,
            kind="observations",
        )
        self.act_layout = Layout(
            tuple(controls or self.required_controls), self.dim, _CTL, kind="controls"
        )
        self.observations = self.obs_layout.names
        self.controls = self.act_layout.names
        for what, need, have in (
            ("observations", self.required_observations, self.observations),
            ("controls", self.required_controls, self.controls),
        ):
            missing = [n for n in need if n not in have]
            if missing:
                raise ValueError(
                    f"{type(self).__name__} needs {what} {missing}, which the layout "
                    f"{list(have)} lacks"
                )
        self.obs_size = self.obs_layout.size
        self.action_size = self.act_layout.size
        #: The env's physical→normalised action map (set by the subclasses' ``for_env``).
        self.action_transform: Any = None

    def evaluate(self, parts: dict[str, NDArray]) -> dict[str, NDArray]:
        """The controls ``{name: values}`` from the named observation parts."""
        raise NotImplementedError

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Actions (n, m) for observations (n, k) (any leading shape)."""
        o, lead = self._batch(obs)
        parts = self.obs_layout.split(o)
        f = parts["field"]
        if np.any(f <= 0):
            raise ValueError(
                f"field observations must be > 0, got minimum {f.min():.4g}"
            )
        ctl = self.evaluate(parts)
        act = self.act_layout.assemble(
            {c: v for c, v in ctl.items() if c in self.controls}, (o.shape[0],)
        )
        if self.action_transform is not None:
            act = np.asarray(self.action_transform(act), dtype=np.float32)
        return self._unbatch(act, lead)

    @classmethod
    def _task(cls, env: Any) -> tuple[Any, Any]:
        """The env's coverage task (checked to run a model of this law)."""
        task: Any
        task, face = task_of(env)
        name = getattr(task, "name", None)
        dyn = getattr(getattr(task, "config", None), "dynamics", None)
        if name != "coverage" or dyn not in cls.dynamics:
            raise ArgumentTypeError(
                f"{cls.__name__} is a law of coverage envs with dynamics in "
                f"{list(cls.dynamics)}; this env has task {name!r}, dynamics {dyn!r}"
            )
        for what, need, have in (
            ("observations", cls.required_observations, task.observations),
            ("controls", cls.required_controls, task.controls),
        ):
            missing = [n for n in need if n not in have]
            if missing:
                raise ValueError(
                    f"{cls.__name__} needs {what} {missing}, which the env's "
                    f"{what} {list(have)} lack"
                )
        return task, face

    @staticmethod
    def _f_min(task: Any) -> float:
        """The least F over the free space (the whole box, or the domain's free part)."""
        if getattr(task.domain, "is_box", True):
            return float(task.field.min)
        return float(task.domain.check_field(task.field)[0])

    def _bind(self, face: Any) -> KinematicLaw:
        self.action_transform = normalizer_of(face)
        return self

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return f"{type(self).__name__}({params})"

    @property
    def params(self) -> dict[str, float]:
        """The law's parameters."""
        return {}


class SpeedLaw(KinematicLaw):
    """v = c / F, no turn (and no tumble): μ_F invariant with specular walls.

    Args:
        c: Gain c > 0; :meth:`for_env` takes c = speed_max · min F (v ≤ speed_max).
        dim, observations, controls: The layout, see :class:`KinematicLaw`.
    """

    dynamics: ClassVar[tuple[str, ...]] = ("unicycle", "run_and_tumble")

    def __init__(self, c: float, dim: int = 2, **layout: Any) -> None:
        super().__init__(dim, **layout)
        self.c = _positive("c", c)

    def evaluate(self, parts):  # noqa: D102 - documented on the base class
        return {"speed": self.c / parts["field"]}

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c": self.c}

    @classmethod
    def for_env(cls, env: Any, **params: Any) -> SpeedLaw:
        """The law for an env (unicycle or run-and-tumble) and its speed bound.

        Raises:
            TypeError: If the env is not a coverage env of those dynamics.
            ValueError: If it lacks the field observation or the speed control.
        """
        task, face = cls._task(env)
        params.setdefault("c", task.config.speed_max * cls._f_min(task))
        law = cls(
            dim=task.dim,
            observations=task.observations,
            controls=task.controls,
            **params,
        )
        return law._bind(face)  # type: ignore[return-value]


class TumbleLaw(SpeedLaw):
    """v = c / F and tumble rate λ = λ0 · v / v_top (constant mean run length).

    Args:
        c: Speed gain; :meth:`for_env` takes c = speed_max · min F.
        rate: λ0, the tumble rate at the top speed; :meth:`for_env` takes
            tumble_max.
        v_top: The top speed (speed_max), so that λ ≤ λ0.
        dim, observations, controls: The layout, see :class:`KinematicLaw`.
    """

    dynamics: ClassVar[tuple[str, ...]] = ("run_and_tumble",)
    required_controls: ClassVar[tuple[str, ...]] = ("speed", "tumble")

    def __init__(
        self, c: float, rate: float, v_top: float, dim: int = 2, **layout: Any
    ) -> None:
        super().__init__(c, dim, **layout)
        self.rate = _positive("rate", rate, zero=True)
        self.v_top = _positive("v_top", v_top)

    def evaluate(self, parts):  # noqa: D102
        v = self.c / parts["field"]
        return {"speed": v, "tumble": self.rate * (v / self.v_top)}

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"c": self.c, "rate": self.rate, "v_top": self.v_top}

    @classmethod
    def for_env(cls, env: Any, **params: Any) -> TumbleLaw:  # noqa: D102
        task, _ = cls._task(env)
        params.setdefault("rate", task.config.tumble_max)
        params.setdefault("v_top", task.config.speed_max)
        return super().for_env(env, **params)  # type: ignore[return-value]


class LangevinLaw(KinematicLaw):
    """f = (σ²/2γ) ∇F / F, its norm clipped to f_max: μ_F × Maxwellian stationary.

    Underdamped Langevin dynamics in the potential −(σ²/2γ) log F: exact where
    the clip does not bind (docs/kinematics.md measures what it costs).

    Args:
        gain: σ²/(2γ); :meth:`for_env` takes it from the env's noise and friction.
        f_max: The force's largest norm; :meth:`for_env` takes force_max.
        dim, observations, controls: The layout, see :class:`KinematicLaw`.
    """

    dynamics: ClassVar[tuple[str, ...]] = ("second_order",)
    required_observations: ClassVar[tuple[str, ...]] = ("field", "gradient")
    required_controls: ClassVar[tuple[str, ...]] = ("force",)

    def __init__(self, gain: float, f_max: float, dim: int = 2, **layout: Any) -> None:
        super().__init__(dim, **layout)
        self.gain = _positive("gain", gain)
        self.f_max = _positive("f_max", f_max)

    def evaluate(self, parts):  # noqa: D102
        f = self.gain * parts["gradient"] / parts["field"][:, None]
        norm = np.sqrt((f * f).sum(axis=1, keepdims=True))
        scale = np.minimum(1.0, self.f_max / np.maximum(norm, 1e-300))
        return {"force": f * scale}

    @property
    def params(self) -> dict[str, float]:  # noqa: D102
        return {"gain": self.gain, "f_max": self.f_max}

    @classmethod
    def for_env(cls, env: Any, **params: Any) -> LangevinLaw:
        """The law for a second-order env: its noise, friction and force bound.

        Raises:
            TypeError: If the env is not a second-order coverage env.
            ValueError: If it lacks the field or gradient observation.
        """
        task, face = cls._task(env)
        cfg = task.config
        params.setdefault("gain", cfg.noise**2 / (2.0 * cfg.friction))
        params.setdefault("f_max", cfg.force_max)
        law = cls(
            dim=task.dim,
            observations=task.observations,
            controls=task.controls,
            **params,
        )
        return law._bind(face)  # type: ignore[return-value]
