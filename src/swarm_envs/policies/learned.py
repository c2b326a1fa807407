"""Learned policies as numpy-only networks, with weights shipped inside the package.

A learned policy is a small MLP exported from a stable-baselines3 PPO policy
(``baselines/export.py``): observations are (optionally) normalised, passed through the
hidden layers, and the deterministic action (the Gaussian mean) is clipped to [−1, 1]
and mapped affinely onto the physical action bounds — exactly what SB3's
``predict(deterministic=True)`` followed by ``AgentVecEnv``'s rescaling does. Using a
shipped policy needs no torch.

Example:
    >>> from swarm_envs.policies import available_policies, load_policy
    >>> policy = load_policy(available_policies()[0])   # doctest: +SKIP
    >>> actions = policy(obs)                            # doctest: +SKIP
"""

from __future__ import annotations

import copy
import json
import zipfile
from collections.abc import Callable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.validate import ArgumentTypeError
from swarm_envs.policies.base import BatchPolicy
from swarm_envs.policies.laws import (
    action_size,
    normalizer_of,
    observation_size,
    split_observation,
)
from swarm_envs.tasks.base import task_of

__all__ = [
    "FORMAT_VERSION",
    "PARAMS_FOR_ENV",
    "RESIDUAL_LAWS",
    "MLPPolicy",
    "PolicyFileError",
    "available_policies",
    "field_min_of",
    "load_policy",
    "log_features",
    "log_rel_features",
    "residual_law",
]

_ACTIVATIONS: dict[str, Callable[[NDArray], NDArray]] = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "identity": lambda x: x,
}


#: Version of the ``.npz`` policy format :meth:`MLPPolicy.save` writes (files
#: without one are version 1); :meth:`MLPPolicy.load` refuses newer versions.
FORMAT_VERSION = 1

#: The metadata keys every policy file holds.
_META_KEYS = (
    "activation",
    "observations",
    "controls",
    "dim",
    "obs_clip",
    "env_kwargs",
    "info",
    "name",
    "n_layers",
)


class PolicyFileError(ValueError):
    """A policy file that cannot be loaded, with the file and what is wrong.

    Raised by :func:`load_policy` and :meth:`MLPPolicy.load` for a missing file,
    one that is not an ``.npz`` archive (or is corrupt), one that lacks an array or
    a metadata key, holds arrays of the wrong shape or dtype or with NaN/inf, or
    was written in a newer format version. A ``ValueError``.
    """


FEATURES = ("raw", "log", "log_rel")
#: How the network's [−1, 1] output maps onto the physical bounds [low, high]:
#: ``"linear"`` affinely (SB3's rescaling), ``"log"`` as low + (high − low)·exp(k(u − 1)).
OUTPUTS = ("linear", "log")


def log_features(obs: NDArray, observations: Sequence[str], dim: int) -> NDArray:
    """(F, ∇F, state, time) -> (log F, ∇F / F, state, time), column by column.

    The analytic laws are smooth in log F (c/√F = exp(log c − ½ log F)) and the drift
    law is linear in ∇ log F, so these inputs are easy for a small MLP; raw F puts the
    steep part of c/√F into a sliver of the input range. Only local quantities are
    used: the policy still senses F (and ∇F) alone.
    """
    out = np.array(obs, dtype=np.float64, copy=True)
    j = 0
    f_col = None
    for name in observations:
        if name == "field":
            f_col = j
        j += dim if name == "gradient" else 1
    if f_col is None:
        return out
    f = np.asarray(obs[..., f_col], dtype=np.float64)
    j = 0
    for name in observations:
        if name == "gradient":
            out[..., j : j + dim] = obs[..., j : j + dim] / f[..., None]
        j += dim if name == "gradient" else 1
    out[..., f_col] = np.log(f)
    return out


def log_rel_features(
    obs: NDArray, observations: Sequence[str], dim: int, f_min: ArrayLike
) -> NDArray:
    """(F, ∇F, state, time) -> (log(F / f_min), ∇F / F, state, time).

    ``f_min`` is the minimum of the task's field where the agents are, the number the
    analytic laws are given (:func:`field_min_of`): with it the diffusion law
    D = d_max·min(1, √(f_min / F)) is the one function d_max·exp(−u/2) of
    u = log(F / f_min) on every field. ``f_min`` is a scalar or one value per row.
    """
    out = log_features(obs, observations, dim)
    fcol = log_features_column(observations, dim)
    out[..., fcol] -= np.log(np.asarray(f_min, dtype=np.float64))
    return out


def field_min_of(task: Any) -> float:
    """Minimum of a coverage task's field where its agents are.

    The same number the analytic laws' ``for_env`` uses: over the free space on a
    domain with obstacles, the field's minimum over its box otherwise.
    """
    domain = task.domain
    if not getattr(domain, "is_box", True):
        return float(domain.check_field(task.field)[0])
    return float(task.field.min)


def log_features_column(observations: Sequence[str], dim: int) -> int:
    """Column of the field value in an observation of this layout."""
    j = 0
    for name in observations:
        if name == "field":
            return j
        j += dim if name == "gradient" else 1
    raise ValueError("layout has no field observation")


#: Analytic laws a residual policy may be built on (``residual_of["law"]``).
RESIDUAL_LAWS = ("advection–diffusion law",)


#: ``residual_of["params"]`` value meaning "the law's ``for_env`` parameters on the
#: env the policy acts on" (set by :meth:`MLPPolicy.for_env`).
PARAMS_FOR_ENV = "for_env"


def residual_law(
    residual_of: Mapping[str, Any],
    observations: Sequence[str],
    controls: Sequence[str],
    dim: int,
    env: Any = None,
) -> Any:
    """The analytic law (physical actions) named by a ``residual_of`` record.

    ``residual_of`` is ``{"law": name, "params": {...}, "bound": R}`` and optionally
    ``"window": w``: the policy's action is clip(law_normalised(obs) + clip(net(obs),
    −R, R), −1, 1), and with a window the law's alone once the time observation
    t/T ≥ w (the residual shapes the transient only; needs the "time" observation).
    ``"params": "for_env"`` (:data:`PARAMS_FOR_ENV`) stores no constants: the base
    law is ``AdvectionDiffusionLaw.for_env(env)`` on each env the policy acts on
    (the same law the benchmark compares with, on every field), so ``env`` must be
    given.

    Args:
        residual_of: The record.
        observations: Observation layout of the policy.
        controls: Action layout of the policy.
        dim: Spatial dimension.
        env: The env whose law a ``"for_env"`` record takes (ignored otherwise).

    Raises:
        ValueError: Unknown law, missing parameters, a bound ≤ 0, a window
            outside (0, 1] or without the time observation, or a ``"for_env"``
            record without ``env``.
    """
    from swarm_envs.policies.laws import AdvectionDiffusionLaw

    name = residual_of.get("law")
    if name not in RESIDUAL_LAWS:
        raise ValueError(
            f"residual_of['law'] must be one of {list(RESIDUAL_LAWS)}, got {name!r}"
        )
    bound = residual_of.get("bound")
    if not isinstance(bound, int | float) or not np.isfinite(bound) or bound <= 0:
        raise ValueError(f"residual_of['bound'] must be a number > 0, got {bound!r}")
    window = residual_of.get("window")
    if window is not None:
        if not isinstance(window, int | float) or not 0 < window <= 1:
            raise ValueError(f"residual_of['window'] must be in (0, 1], got {window!r}")
        if "time" not in observations:
            raise ValueError("residual_of['window'] needs the 'time' observation")
    if residual_of.get("params") == PARAMS_FOR_ENV:
        if env is None:
            raise ValueError(
                "residual_of['params'] is 'for_env': the base law is the env's own; "
                "get the policy for an env with policy.for_env(env)"
            )
        law = AdvectionDiffusionLaw.for_env(env)
        if tuple(law.observations) != tuple(observations) or tuple(
            law.controls
        ) != tuple(controls):
            raise ValueError(
                f"the env's layout {law.observations}/{law.controls} is not the "
                f"policy's {tuple(observations)}/{tuple(controls)}"
            )
        law.action_transform = None  # physical actions: the policy normalises them
        return law
    raw = residual_of.get("params") or {}
    params = dict(raw) if isinstance(raw, Mapping) else {}
    if set(params) != {"c1", "c2"}:
        raise ValueError(
            f"residual_of['params'] of the {name} must be {{c1, c2}} or "
            f"{PARAMS_FOR_ENV!r}, got {raw!r}"
        )
    return AdvectionDiffusionLaw(
        float(params["c1"]),
        float(params["c2"]),
        dim=dim,
        observations=observations,
        controls=controls,
    )


class MLPPolicy(BatchPolicy):
    """A numpy MLP mapping per-agent observations (n, k) to physical actions (n, m).

    Args:
        weights: Weight matrices, layer by layer, each (in, out).
        biases: Bias vectors, one per layer.
        activation: Hidden activation name (``"tanh"`` or ``"relu"``).
        action_low: Physical lower bounds of the action, (m,).
        action_high: Physical upper bounds of the action, (m,).
        obs_mean: Observation normalisation mean (k,), or None.
        obs_std: Observation normalisation std (k,), or None.
        obs_clip: Clip of normalised observations (SB3 ``VecNormalize`` style).
        observations: Observation layout the policy was trained with.
        controls: Action layout the policy was trained with.
        dim: Spatial dimension.
        env_kwargs: The env settings it was trained for.
        info: Free-form training record (script, args, seed, steps, wall time).
        name: The policy's name.
        features: ``"raw"`` (the observation as is), ``"log"`` (see
            :func:`log_features`) or ``"log_rel"`` (see :func:`log_rel_features`;
            needs :attr:`f_min`, set by :meth:`for_env`), applied before the
            normalisation.
        output: ``"linear"`` (the [−1, 1] output mapped affinely onto the bounds) or
            ``"log"`` (u ↦ low + (high − low)·exp(k(u − 1)), k = ``output_scale``):
            with ``log_rel`` features a network without hidden layer is then a
            power law D ∝ F^s.
        output_scale: k of the ``"log"`` output (> 0).
        residual_of: None (the network's output is the action), or a residual
            policy's base law ``{"law": name, "params": {...}, "bound": R}`` (see
            :func:`residual_law`): the normalised action is then
            clip(law(obs) + clip(net(obs), −R, R), −1, 1), the law's physical
            actions normalised by the action bounds, as in training; with
            ``"window": w`` the law's alone once t/T ≥ w. With ``"params":
            "for_env"`` the base law is the env's own (set by :meth:`for_env`,
            which must be called before the policy acts).
    """

    def __init__(
        self,
        weights: Sequence[NDArray],
        biases: Sequence[NDArray],
        activation: str,
        action_low: NDArray,
        action_high: NDArray,
        obs_mean: NDArray | None = None,
        obs_std: NDArray | None = None,
        obs_clip: float = 10.0,
        observations: Sequence[str] = ("field",),
        controls: Sequence[str] = ("diffusion",),
        dim: int = 2,
        env_kwargs: Mapping[str, Any] | None = None,
        info: Mapping[str, Any] | None = None,
        name: str = "mlp",
        features: str = "raw",
        output: str = "linear",
        output_scale: float = 1.0,
        residual_of: Mapping[str, Any] | None = None,
    ) -> None:
        if features not in FEATURES:
            raise ValueError(f"unknown features {features!r}; known: {list(FEATURES)}")
        if output not in OUTPUTS:
            raise ValueError(f"unknown output {output!r}; known: {list(OUTPUTS)}")
        k = float(output_scale)
        if not np.isfinite(k) or k <= 0:
            raise ValueError(f"output_scale must be a finite number > 0, got {k!r}")
        self.features = features
        self.output = output
        self.output_scale = k
        #: Minimum of the field the policy acts on (``log_rel`` features only; set
        #: by :meth:`for_env` or :meth:`with_f_min`).
        self.f_min: float | None = None
        if activation not in _ACTIVATIONS:
            raise ValueError(
                f"unknown activation {activation!r}; known: {sorted(_ACTIVATIONS)}"
            )
        if len(weights) != len(biases) or not weights:
            raise ValueError(
                "weights and biases must be non-empty lists of equal length"
            )
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise ValueError(
                    f"layer {i}: weight {w.shape} and bias {b.shape} disagree"
                )
            if i and w.shape[0] != self.weights[i - 1].shape[1]:
                raise ValueError(f"layer {i} input {w.shape[0]} != previous output")
        self.activation = activation
        self.observations = tuple(observations)
        self.controls = tuple(controls)
        self.dim = int(dim)
        self.obs_size = observation_size(self.observations, self.dim)
        self.action_size = action_size(self.controls, self.dim)
        if self.weights[0].shape[0] != self.obs_size:
            raise ValueError(
                f"network input {self.weights[0].shape[0]} != observation size {self.obs_size}"
            )
        if self.weights[-1].shape[1] != self.action_size:
            raise ValueError(
                f"network output {self.weights[-1].shape[1]} != action size {self.action_size}"
            )
        self.action_low = np.asarray(action_low, dtype=np.float64).reshape(
            self.action_size
        )
        self.action_high = np.asarray(action_high, dtype=np.float64).reshape(
            self.action_size
        )
        self.obs_mean = (
            None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        )
        self.obs_std = (
            None if obs_std is None else np.asarray(obs_std, dtype=np.float64)
        )
        self.obs_clip = float(obs_clip)
        self.env_kwargs = dict(env_kwargs or {})
        self.info = dict(info or {})
        self.name = name
        #: Emit the network's [−1, 1] actions instead of physical ones (set by
        #: :meth:`for_env` for envs with normalised actions, e.g. AgentVecEnv).
        self.emit_normalized = False
        if residual_of is not None and output != "linear":
            raise ValueError(
                "a residual policy adds to the law's normalised action: it needs "
                f"output='linear', got output={output!r}"
            )
        self.residual_of = None if residual_of is None else dict(residual_of)
        self._law: Any = None
        if residual_of is not None:
            if residual_of.get("params") == PARAMS_FOR_ENV:
                # Checks the record; the law itself comes with for_env.
                residual_law(
                    {**residual_of, "params": {"c1": 0.0, "c2": 1.0}},
                    self.observations,
                    self.controls,
                    self.dim,
                )
            else:
                self._law = residual_law(
                    residual_of, self.observations, self.controls, self.dim
                )

    @property
    def config(self) -> Any:
        """The :class:`~swarm_envs.tasks.CoverageConfig` of the settings it was trained for.

        Built with ``CoverageConfig.from_dict(env_kwargs)``, so a record with a
        misspelt or invalid setting fails here, naming it.
        """
        from swarm_envs.tasks.config import CoverageConfig

        return CoverageConfig.from_dict(self.env_kwargs)

    # --------------------------------------------------------------- forward
    def normalized_action(self, obs: NDArray) -> NDArray:
        """The deterministic action in [−1, 1] (the network's mean, clipped).

        A residual policy adds its clipped output to the base law's normalised action.
        """
        if self.residual_of is not None:
            if self._law is None:
                raise ValueError(
                    f"policy {self.name!r} is a residual of the env's own "
                    "advection–diffusion law (params 'for_env'): get it for an env "
                    "with policy.for_env(env)"
                )
            bound = float(self.residual_of["bound"])
            net = self._network(obs, -bound, bound)
            window = self.residual_of.get("window")
            if window is not None:
                t = split_observation(np.asarray(obs), self.observations, self.dim)
                net = net * (t["time"] < window)[..., None]
            return np.clip(self.normalize_physical(self._law(obs)) + net, -1.0, 1.0)
        return self._network(obs, -1.0, 1.0)

    def normalize_physical(self, actions: NDArray) -> NDArray:
        """Physical actions → [−1, 1] by the action bounds (the envs' map, float32)."""
        lo = self.action_low.astype(np.float32)
        hi = self.action_high.astype(np.float32)
        scale = np.where(hi > lo, 0.5 * (hi - lo), 1.0).astype(np.float32)
        u = (np.asarray(actions, dtype=np.float32) - 0.5 * (hi + lo)) / scale
        return np.clip(u.astype(np.float32), -1.0, 1.0)

    def _network(self, obs: NDArray, low: float, high: float) -> NDArray:
        h = np.asarray(obs, dtype=np.float64)
        if self.features == "log":
            h = log_features(h, self.observations, self.dim)
        elif self.features == "log_rel":
            if self.f_min is None:
                raise ValueError(
                    f"policy {self.name!r} senses log(F / f_min): set f_min, the "
                    "minimum of the field, with policy.for_env(env) or "
                    "policy.with_f_min(f_min)"
                )
            h = log_rel_features(h, self.observations, self.dim, self.f_min)
        if self.obs_mean is not None and self.obs_std is not None:
            h = np.clip(
                (h - self.obs_mean) / self.obs_std, -self.obs_clip, self.obs_clip
            )
        act = _ACTIVATIONS[self.activation]
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            h = act(h @ w + b)
        out = h @ self.weights[-1] + self.biases[-1]
        return np.clip(out, low, high)

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Physical actions (n, m) for observations (n, k) (a (k,) row is allowed)."""
        o, lead = self._batch(obs)
        if self.features in ("log", "log_rel") and "field" in self.observations:
            fcol = log_features_column(self.observations, self.dim)
            if np.any(o[:, fcol] <= 0):
                raise ValueError("field observations must be > 0 for log features")
        u = self.normalized_action(o)
        if self.output == "log":
            frac = np.exp(self.output_scale * (u - 1.0))
            lo, hi = self.action_low, self.action_high
            phys = 2.0 * frac - 1.0 if self.emit_normalized else lo + frac * (hi - lo)
            out = phys.astype(np.float32)
        elif self.emit_normalized:
            out = u.astype(np.float32)
        else:
            lo, hi = self.action_low, self.action_high
            out = (lo + 0.5 * (u + 1.0) * (hi - lo)).astype(np.float32)
        return self._unbatch(out, lead)

    def with_f_min(self, f_min: float) -> MLPPolicy:
        """A copy acting on a field of minimum ``f_min`` (for ``log_rel`` features).

        Raises:
            ValueError: ``f_min`` is not a finite number > 0.
        """
        v = float(f_min)
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"f_min must be a finite number > 0, got {f_min!r}")
        out = copy.copy(self)
        out.f_min = v
        return out

    def for_env(self, env: Any) -> MLPPolicy:
        """Check that ``env`` has this policy's layout; return the policy for it.

        For an env that takes normalised actions (``AgentVecEnv``) the result is a
        copy that emits them; a ``log_rel`` policy gets a copy with :attr:`f_min`
        the env's field minimum (where the analytic laws take it,
        :func:`field_min_of`), and a residual policy with ``"params": "for_env"``
        a copy whose base law is ``AdvectionDiffusionLaw.for_env(env)``; otherwise
        the policy itself (physical actions).
        """
        task, face = task_of(env)
        base: Any = task
        if task.name != "coverage":
            raise ArgumentTypeError(
                f"policy {self.name!r} is a box coverage policy, the env is "
                f"{task.name!r}"
            )
        got = (tuple(base.observations), tuple(base.controls), int(base.dim))
        want = (self.observations, self.controls, self.dim)
        if got != want:
            raise ValueError(
                f"policy {self.name!r} was trained for observations/controls/dim {want}, "
                f"the env has {got}; make the env with policy.env_kwargs"
            )
        out = self
        if self.features == "log_rel":
            out = self.with_f_min(field_min_of(task))
        if self.residual_of is not None and (
            self.residual_of.get("params") == PARAMS_FOR_ENV
        ):
            out = copy.copy(out)
            out._law = residual_law(
                self.residual_of, self.observations, self.controls, self.dim, env
            )
        if normalizer_of(face) is None:
            return out
        out = copy.copy(out)
        out.emit_normalized = True
        return out

    # -------------------------------------------------------------- storage
    def save(self, path: str | Path) -> None:
        """Write the policy to an ``.npz`` (arrays) plus metadata in the same file."""
        meta = {
            "format_version": FORMAT_VERSION,
            "activation": self.activation,
            "observations": list(self.observations),
            "controls": list(self.controls),
            "dim": self.dim,
            "obs_clip": self.obs_clip,
            "env_kwargs": self.env_kwargs,
            "info": self.info,
            "name": self.name,
            "n_layers": len(self.weights),
            "features": self.features,
            "output": self.output,
            "output_scale": self.output_scale,
        }
        if self.residual_of is not None:
            meta["residual_of"] = self.residual_of
        # Any, not NDArray: numpy's stubs would match ``**arrays`` to ``allow_pickle``.
        arrays: dict[str, Any] = {
            "action_low": self.action_low,
            "action_high": self.action_high,
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        }
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"] = w.astype(np.float32)
            arrays[f"b{i}"] = b.astype(np.float32)
        if self.obs_mean is not None and self.obs_std is not None:
            arrays["obs_mean"] = self.obs_mean
            arrays["obs_std"] = self.obs_std
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> MLPPolicy:
        """Read a policy written by :meth:`save`, checking the file first.

        Raises:
            PolicyFileError: If the file is missing, not an ``.npz`` archive (or
                corrupt), lacks an array or a metadata key, holds arrays of the
                wrong dtype or shape or with NaN/inf, or has a newer format
                version; the message names the file.
        """
        where = f"policy file {str(path)!r}"
        if not Path(path).is_file():
            raise PolicyFileError(f"no policy file {str(path)!r}: no such file")
        if not zipfile.is_zipfile(path):
            raise PolicyFileError(f"{where} is not an .npz archive (not a zip file)")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as e:  # BadZipFile, pickled data, a truncated file, ...
            raise PolicyFileError(
                f"{where} is not a readable .npz archive ({type(e).__name__}: {e})"
            ) from None
        if not hasattr(z, "files"):  # np.load of a .npy file gives one array
            raise PolicyFileError(f"{where} is a .npy array, not an .npz archive")
        with z:
            try:
                arrays = {k: z[k] for k in z.files}
            except Exception as e:  # a corrupt member
                raise PolicyFileError(
                    f"{where} has an unreadable array ({type(e).__name__}: {e})"
                ) from None
        meta = _read_meta(arrays, where)
        n = meta["n_layers"]
        names = ["action_low", "action_high"]
        names += [f"{k}{i}" for i in range(n) for k in ("w", "b")]
        names += [k for k in ("obs_mean", "obs_std") if k in arrays]
        for k in names:
            if k not in arrays:
                raise PolicyFileError(
                    f"{where} has no array {k!r} (it has {sorted(arrays)})"
                )
            a = arrays[k]
            if a.dtype.kind not in "iuf":
                raise PolicyFileError(
                    f"{where}: array {k!r} must hold real numbers, got dtype {a.dtype}"
                )
            if not np.isfinite(a).all():
                raise PolicyFileError(f"{where}: array {k!r} contains NaN or inf")
        if ("obs_mean" in arrays) != ("obs_std" in arrays):
            raise PolicyFileError(f"{where} has one of obs_mean/obs_std, not both")
        if "obs_std" in arrays and not (arrays["obs_std"] > 0).all():
            raise PolicyFileError(f"{where}: obs_std must be > 0 everywhere")
        try:
            policy = cls(
                [arrays[f"w{i}"] for i in range(n)],
                [arrays[f"b{i}"] for i in range(n)],
                meta["activation"],
                arrays["action_low"],
                arrays["action_high"],
                arrays.get("obs_mean"),
                arrays.get("obs_std"),
                meta["obs_clip"],
                meta["observations"],
                meta["controls"],
                meta["dim"],
                meta["env_kwargs"],
                meta["info"],
                meta["name"],
                meta.get("features", "raw"),
                meta.get("output", "linear"),
                meta.get("output_scale", 1.0),
                meta.get("residual_of"),
            )
        except (ValueError, TypeError, KeyError, AttributeError) as e:
            raise PolicyFileError(f"{where}: {e}") from None
        if not (policy.action_low <= policy.action_high).all():
            raise PolicyFileError(f"{where}: action_low exceeds action_high")
        return policy

    def __repr__(self) -> str:
        sizes = [self.weights[0].shape[0]] + [w.shape[1] for w in self.weights]
        extra = "" if self.features == "raw" else f", features={self.features}"
        extra += "" if self.output == "linear" else f", output={self.output}"
        return f"MLPPolicy({self.name!r}, layers={sizes}, {self.activation}{extra})"


def _read_meta(arrays: Mapping[str, NDArray], where: str) -> dict[str, Any]:
    """The metadata record of a policy file, checked (keys, version, types)."""
    if "meta" not in arrays:
        raise PolicyFileError(f"{where} has no 'meta' record")
    raw = arrays["meta"]
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise PolicyFileError(
            f"{where}: 'meta' must be JSON bytes (uint8), got {raw.dtype} {raw.shape}"
        )
    try:
        meta = json.loads(bytes(raw).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PolicyFileError(f"{where}: 'meta' is not JSON ({e})") from None
    if not isinstance(meta, dict):
        raise PolicyFileError(
            f"{where}: 'meta' must be a JSON object, got {type(meta).__name__}"
        )
    version = meta.get("format_version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise PolicyFileError(f"{where}: bad format_version {version!r}")
    if version > FORMAT_VERSION:
        raise PolicyFileError(
            f"{where} has format version {version}; this swarm_envs reads versions "
            f"≤ {FORMAT_VERSION} (upgrade swarm_envs)"
        )
    missing = [k for k in _META_KEYS if k not in meta]
    if missing:
        raise PolicyFileError(f"{where}: 'meta' lacks {missing}")
    n = meta["n_layers"]
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
        raise PolicyFileError(
            f"{where}: n_layers must be an integer in [1, 64], got {n!r}"
        )
    for key in ("env_kwargs", "info"):
        if not isinstance(meta[key], dict):
            raise PolicyFileError(f"{where}: {key!r} must be a JSON object")
    return meta


def _weights_dir() -> Path:
    return Path(str(resources.files("swarm_envs.policies") / "weights"))


def available_policies() -> list[str]:
    """Names of the learned policies shipped with the package."""
    d = _weights_dir()
    return sorted(p.stem for p in d.glob("*.npz")) if d.is_dir() else []


def load_policy(name: str | Path) -> Any:
    """A learned policy: a shipped one by name, or any exported ``.npz`` by path.

    Shipped names are listed by :func:`available_policies`; a path (``str`` ending
    in ``.npz`` or a ``Path``) loads a policy exported by the SB3, BenchMARL or
    RLlib training scripts, or a :class:`~swarm_envs.policies.DeepSetsPolicy`
    (``baselines/train_deepsets.py``). The result has the analytic laws' interface
    (``policy(obs)``, ``.act``, ``.for_env``) and an ``env_kwargs`` dict of the
    settings it was trained for.

    Raises:
        ValueError: Unknown name (the message lists the known ones).
        PolicyFileError: A path that does not exist or a file that is not a valid
            policy (a ``ValueError`` too; see :meth:`MLPPolicy.load`).
    """
    if isinstance(name, Path) or str(name).endswith(".npz"):
        return _load_file(Path(name))
    if not isinstance(name, str):
        raise ArgumentTypeError(
            f"load_policy takes a name or a path, got {type(name).__name__}"
        )
    known = available_policies()
    if name not in known:
        raise ValueError(f"unknown learned policy {name!r}; known: {known}")
    return _load_file(_weights_dir() / f"{name}.npz")


def _load_file(path: Path) -> Any:
    """An MLP or a DeepSets policy (``meta["kind"] == "deepsets"``) from a file."""
    from swarm_envs.policies.deepsets import DEEPSETS_KIND, DeepSetsPolicy

    if path.is_file() and zipfile.is_zipfile(path):
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files} if hasattr(z, "files") else {}
        except Exception:  # MLPPolicy.load reports what is wrong with the file
            arrays = {}
        if "meta" in arrays:
            try:
                meta = json.loads(bytes(arrays["meta"]).decode())
            except (UnicodeDecodeError, json.JSONDecodeError):
                meta = None
            if isinstance(meta, dict) and meta.get("kind") == DEEPSETS_KIND:
                return DeepSetsPolicy.from_arrays(
                    arrays, meta, f"policy file {str(path)!r}"
                )
    return MLPPolicy.load(path)
