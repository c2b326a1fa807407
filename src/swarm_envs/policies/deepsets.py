"""A learned policy over the neighbours: a DeepSets network in numpy.

Each agent reads its own features and the set of its k nearest neighbours (the
``"neighbours"`` observation, k blocks (x_j − x_i, mask)). The network is
permutation invariant over the neighbours (Zaheer et al., *Deep Sets*, 2017):

    pooled = (1/k) Σ_j mask_j φ((x_j − x_i)/r),     y = ρ([z, pooled]),

φ and ρ small tanh MLPs, z the standardised own features, y ∈ [−1, 1] (clipped)
mapped affinely onto the action bounds (as :class:`~swarm_envs.policies.MLPPolicy`
does). The own features are
(log(F/f_min), ∇F/F, q̃, 1/q̃, ∇q̂/q̃) with q̃ = max(q̂, q_floor) from the
``"field"``, ``"gradient"``, ``"density"`` and ``"density_gradient"`` observations,
standardised by the training data's mean and std; f_min is the field's minimum
(set by :meth:`DeepSetsPolicy.for_env`, as for the ``log_rel`` MLPs) and r the
sensing radius it was trained with. The forward pass is vectorised over agents
and neighbours (one matrix product per layer for all n·k blocks, in float32 as
the weights are stored).

Trained in torch by ``baselines/train_deepsets.py`` and shipped as an ``.npz``
(``kind: "deepsets"`` in its metadata) that :func:`swarm_envs.policies.load_policy`
reads; training, architecture and benchmark are in ``docs/sensing.md``.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.core.layout import CONTROL_NAMES, OBSERVATION_NAMES, Layout
from swarm_envs.core.validate import ArgumentTypeError
from swarm_envs.policies.base import BatchPolicy
from swarm_envs.tasks.base import task_of

__all__ = ["DEEPSETS_KIND", "DeepSetsPolicy", "own_features"]

#: ``meta["kind"]`` of a DeepSets policy file.
DEEPSETS_KIND = "deepsets"
#: Observations a DeepSets policy needs, in this order.
REQUIRED_OBSERVATIONS = (
    "field",
    "gradient",
    "density",
    "density_gradient",
    "neighbours",
)


def own_features(
    parts: Mapping[str, NDArray], f_min: float, q_floor: float
) -> NDArray[np.float64]:
    """(log(F/f_min), ∇F/F, q̃, 1/q̃, ∇q̂/q̃) per agent, (n, 3 + 2d).

    q̃ = max(q̂, q_floor). The building blocks of the density-feedback laws (the
    drift law is −κ(∇q̂/q̃ + (1 − 1/q̃)∇F/F)); the network combines them with the
    neighbours.
    """
    f = np.asarray(parts["field"], dtype=np.float64)
    q = np.maximum(np.asarray(parts["density"], dtype=np.float64), q_floor)
    g = np.asarray(parts["gradient"], dtype=np.float64) / f[:, None]
    gq = np.asarray(parts["density_gradient"], dtype=np.float64) / q[:, None]
    return np.concatenate(
        [
            np.log(f / f_min)[:, None],
            g,
            q[:, None],
            (1.0 / q)[:, None],
            gq,
        ],
        axis=1,
    )


def _mlp(h: NDArray, ws: Sequence[NDArray], bs: Sequence[NDArray]) -> NDArray:
    """Affine layers with tanh between them (none after the last)."""
    for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
        h = h @ w + b
        if i < len(ws) - 1:
            h = np.tanh(h)
    return h


class DeepSetsPolicy(BatchPolicy):
    """Numpy DeepSets policy: (n, obs) → physical actions (n, m), any leading shape.

    Args:
        phi: (weights, biases) of φ, layer by layer (in, out); φ's input is d + 1
            (the offset over r and the mask).
        rho: (weights, biases) of ρ; its input is 3 + 2d own features plus φ's
            output width, its output the action size m.
        feat_mean, feat_std: Standardisation of the own features (3 + 2d,).
        action_low, action_high: Physical bounds (m,).
        observations, controls, dim: The layouts it was trained with (the
            observations must hold :data:`REQUIRED_OBSERVATIONS`).
        k_neighbours: k of the ``"neighbours"`` observation.
        sensing_radius: r it was trained with (offsets are divided by it).
        q_floor: q̃ = max(q̂, q_floor) in the own features.
        env_kwargs, info, name: The training record.
    """

    def __init__(
        self,
        phi: tuple[Sequence[NDArray], Sequence[NDArray]],
        rho: tuple[Sequence[NDArray], Sequence[NDArray]],
        feat_mean: ArrayLike,
        feat_std: ArrayLike,
        action_low: ArrayLike,
        action_high: ArrayLike,
        observations: Sequence[str] = REQUIRED_OBSERVATIONS,
        controls: Sequence[str] = ("diffusion", "drift"),
        dim: int = 2,
        k_neighbours: int = 8,
        sensing_radius: float = 0.058,
        q_floor: float = 0.2,
        env_kwargs: Mapping[str, Any] | None = None,
        info: Mapping[str, Any] | None = None,
        name: str = "deepsets",
    ) -> None:
        if isinstance(dim, bool) or dim not in (1, 2, 3):
            raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
        self.dim = int(dim)
        self.k_neighbours = int(k_neighbours)
        if self.k_neighbours < 1:
            raise ValueError(f"k_neighbours must be ≥ 1, got {k_neighbours!r}")
        self.obs_layout = Layout(
            tuple(observations),
            self.dim,
            OBSERVATION_NAMES,
            kind="observations",
            widths={"neighbours": self.k_neighbours * (self.dim + 1)},
        )
        self.act_layout = Layout(
            tuple(controls), self.dim, CONTROL_NAMES, kind="controls"
        )
        self.observations = self.obs_layout.names
        self.controls = self.act_layout.names
        missing = [o for o in REQUIRED_OBSERVATIONS if o not in self.observations]
        if missing:
            raise ValueError(
                f"a DeepSets policy needs observations {missing} (it has "
                f"{list(self.observations)})"
            )
        self.obs_size = self.obs_layout.size
        self.action_size = self.act_layout.size
        # float32, as stored and trained: np.tanh is several times faster in it.
        self.phi_w = [np.asarray(w, dtype=np.float32) for w in phi[0]]
        self.phi_b = [np.asarray(b, dtype=np.float32) for b in phi[1]]
        self.rho_w = [np.asarray(w, dtype=np.float32) for w in rho[0]]
        self.rho_b = [np.asarray(b, dtype=np.float32) for b in rho[1]]
        n_own = 3 + 2 * self.dim
        for what, ws, bs, first, last in (
            ("phi", self.phi_w, self.phi_b, self.dim + 1, None),
            ("rho", self.rho_w, self.rho_b, None, self.action_size),
        ):
            if not ws or len(ws) != len(bs):
                raise ValueError(f"{what}: weights and biases must be non-empty, equal")
            for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
                if w.ndim != 2 or b.shape != (w.shape[1],):
                    raise ValueError(f"{what} layer {i}: {w.shape} and {b.shape}")
                if i and w.shape[0] != ws[i - 1].shape[1]:
                    raise ValueError(f"{what} layer {i}: input != previous output")
            if first is not None and ws[0].shape[0] != first:
                raise ValueError(f"{what} input {ws[0].shape[0]} != {first}")
            if last is not None and ws[-1].shape[1] != last:
                raise ValueError(f"{what} output {ws[-1].shape[1]} != {last}")
        if self.rho_w[0].shape[0] != n_own + self.phi_w[-1].shape[1]:
            raise ValueError(
                f"rho input {self.rho_w[0].shape[0]} != {n_own} own features + "
                f"{self.phi_w[-1].shape[1]} pooled"
            )
        if tuple(self.controls) != ("diffusion", "drift"):
            raise ValueError(
                f"a DeepSets policy acts by ('diffusion', 'drift'), got {self.controls}"
            )
        self.feat_mean = np.asarray(feat_mean, dtype=np.float64).reshape(n_own)
        self.feat_std = np.asarray(feat_std, dtype=np.float64).reshape(n_own)
        if not (self.feat_std > 0).all():
            raise ValueError("feat_std must be > 0")
        self.action_low = np.asarray(action_low, dtype=np.float64).reshape(-1)
        self.action_high = np.asarray(action_high, dtype=np.float64).reshape(-1)
        if (
            self.action_low.shape != (self.action_size,)
            or not (self.action_low <= self.action_high).all()
        ):
            raise ValueError("action_low/action_high must be (m,) with low ≤ high")
        self.sensing_radius = float(sensing_radius)
        self.q_floor = float(q_floor)
        if not self.sensing_radius > 0 or not self.q_floor > 0:
            raise ValueError("sensing_radius and q_floor must be > 0")
        self.env_kwargs = dict(env_kwargs or {})
        self.info = dict(info or {})
        self.name = name
        #: min F of the field acted on (set by :meth:`for_env` / :meth:`with_f_min`).
        self.f_min: float | None = None
        #: Emit [−1, 1] actions (set by :meth:`for_env` for AgentVecEnv-like envs).
        self.emit_normalized = False

    @property
    def config(self) -> Any:
        """The :class:`~swarm_envs.tasks.CoverageConfig` of the settings it was trained for."""
        from swarm_envs.tasks.config import CoverageConfig

        return CoverageConfig.from_dict(self.env_kwargs)

    # --------------------------------------------------------------- forward
    def network_output(self, obs: NDArray) -> NDArray[np.float32]:
        """The raw output ρ([z, pooled]) (n, m) for a batch (n, obs_size)."""
        if self.f_min is None:
            raise ValueError(
                f"policy {self.name!r} senses log(F / f_min): set f_min with "
                "policy.for_env(env) or policy.with_f_min(f_min)"
            )
        parts = self.obs_layout.split(obs)
        if np.any(parts["field"] <= 0):
            raise ValueError("field observations must be > 0")
        n, d, k = obs.shape[0], self.dim, self.k_neighbours
        blocks = parts["neighbours"].reshape(n, k, d + 1).astype(np.float32)
        mask = blocks[..., d:]  # (n, k, 1)
        x = np.concatenate(
            [blocks[..., :d] / np.float32(self.sensing_radius), mask], axis=2
        )
        h = np.tanh(_mlp(x.reshape(n * k, d + 1), self.phi_w, self.phi_b))
        pooled = (h.reshape(n, k, -1) * mask).sum(axis=1) / np.float32(k)
        own = own_features(parts, self.f_min, self.q_floor)
        z = ((own - self.feat_mean) / self.feat_std).astype(np.float32)
        y = _mlp(np.concatenate([z, pooled], axis=1), self.rho_w, self.rho_b)
        return y

    def physical_action(self, y: NDArray) -> NDArray[np.float64]:
        """Physical (D, a) from the network output: clipped to [−1, 1], affinely."""
        lo, hi = self.action_low, self.action_high
        y = np.asarray(y, dtype=np.float64)
        u = np.clip(y, -1.0, 1.0)
        out = lo + 0.5 * (u + 1.0) * (hi - lo)
        return out

    def normalized_action(self, obs: NDArray) -> NDArray[np.float64]:
        """The action in [−1, 1] (the bounds' affine map) for a batch (n, obs_size)."""
        lo, hi = self.action_low, self.action_high
        phys = self.physical_action(self.network_output(obs))
        scale = np.where(hi > lo, 0.5 * (hi - lo), 1.0)
        return np.clip((phys - 0.5 * (hi + lo)) / scale, -1.0, 1.0)

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Physical actions (..., m) for observations (..., obs_size)."""
        o, lead = self._batch(obs)
        if self.emit_normalized:
            return self._unbatch(self.normalized_action(o).astype(np.float32), lead)
        phys = self.physical_action(self.network_output(o))
        return self._unbatch(phys.astype(np.float32), lead)

    def with_f_min(self, f_min: float) -> DeepSetsPolicy:
        """A copy acting on a field of minimum ``f_min``."""
        v = float(f_min)
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"f_min must be a finite number > 0, got {f_min!r}")
        out = copy.copy(self)
        out.f_min = v
        return out

    def for_env(self, env: Any) -> DeepSetsPolicy:
        """A copy for ``env`` (any face): its field's minimum, its action scaling.

        Raises:
            TypeError: If ``env`` is not a box coverage env.
            ValueError: If its layouts, dimension or k differ from the policy's.
        """
        from swarm_envs.policies.laws import normalizer_of
        from swarm_envs.policies.learned import field_min_of

        task, face = task_of(env)
        if task.name != "coverage":
            raise ArgumentTypeError(
                f"policy {self.name!r} is a box coverage policy, the env is "
                f"{task.name!r}"
            )
        base: Any = task
        got = (
            tuple(base.observations),
            tuple(base.controls),
            int(base.dim),
            int(base.k_neighbours),
        )
        want = (self.observations, self.controls, self.dim, self.k_neighbours)
        if got != want:
            raise ValueError(
                f"policy {self.name!r} was trained for observations/controls/dim/"
                f"k_neighbours {want}, the env has {got}; make the env with "
                "policy.env_kwargs"
            )
        out = self.with_f_min(field_min_of(task))
        out.emit_normalized = normalizer_of(face) is not None
        return out

    # -------------------------------------------------------------- storage
    def save(self, path: str | Path) -> None:
        """Write the policy to an ``.npz`` (float32 weights, JSON metadata)."""
        meta = {
            "format_version": 1,
            "kind": DEEPSETS_KIND,
            "observations": list(self.observations),
            "controls": list(self.controls),
            "dim": self.dim,
            "k_neighbours": self.k_neighbours,
            "sensing_radius": self.sensing_radius,
            "q_floor": self.q_floor,
            "env_kwargs": self.env_kwargs,
            "info": self.info,
            "name": self.name,
            "n_phi": len(self.phi_w),
            "n_rho": len(self.rho_w),
        }
        arrays: dict[str, Any] = {
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            "feat_mean": self.feat_mean,
            "feat_std": self.feat_std,
            "action_low": self.action_low,
            "action_high": self.action_high,
        }
        for net, ws, bs in (
            ("phi", self.phi_w, self.phi_b),
            ("rho", self.rho_w, self.rho_b),
        ):
            for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
                arrays[f"{net}_w{i}"] = w.astype(np.float32)
                arrays[f"{net}_b{i}"] = b.astype(np.float32)
        np.savez_compressed(path, **arrays)

    @classmethod
    def from_arrays(
        cls, arrays: Mapping[str, NDArray], meta: Mapping[str, Any], where: str
    ) -> DeepSetsPolicy:
        """The policy from a file's arrays and metadata (``load_policy`` calls this).

        Raises:
            PolicyFileError: A missing array or key, NaN/inf, or bad shapes.
        """
        from swarm_envs.policies.learned import PolicyFileError

        try:
            nets = {}
            for net in ("phi", "rho"):
                n = int(meta[f"n_{net}"])
                ws = [arrays[f"{net}_w{i}"] for i in range(n)]
                bs = [arrays[f"{net}_b{i}"] for i in range(n)]
                nets[net] = (ws, bs)
            for k, a in arrays.items():
                if k != "meta" and not np.isfinite(a).all():
                    raise ValueError(f"array {k!r} contains NaN or inf")
            return cls(
                nets["phi"],
                nets["rho"],
                arrays["feat_mean"],
                arrays["feat_std"],
                arrays["action_low"],
                arrays["action_high"],
                meta["observations"],
                meta["controls"],
                meta["dim"],
                meta["k_neighbours"],
                meta["sensing_radius"],
                meta["q_floor"],
                meta["env_kwargs"],
                meta["info"],
                meta["name"],
            )
        except (ValueError, TypeError, KeyError) as e:
            raise PolicyFileError(f"{where}: {e}") from None

    def __repr__(self) -> str:
        phi = [self.phi_w[0].shape[0]] + [w.shape[1] for w in self.phi_w]
        rho = [self.rho_w[0].shape[0]] + [w.shape[1] for w in self.rho_w]
        return f"DeepSetsPolicy({self.name!r}, phi={phi}, rho={rho}, k={self.k_neighbours})"
