"""What every policy shares: a batched ``policy(obs)`` plus the SB3 and PettingZoo faces."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BatchPolicy"]


class BatchPolicy:
    """Mixin: ``predict`` (SB3) and ``act`` (PettingZoo) on top of ``__call__``.

    Subclasses implement ``__call__(obs (..., k)) -> actions (..., m)`` (a single
    (k,) row gives a single (m,) row, a VectorEnv's (B, N, k) gives (B, N, m)),
    validating input with :meth:`_batch` and reshaping with :meth:`_unbatch`; they
    have ``obs_size`` and ``observations`` attributes.
    """

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:  # pragma: no cover
        """Actions (n, m) for observations (n, k)."""
        raise NotImplementedError

    def _batch(self, obs: ArrayLike) -> tuple[NDArray[np.float64], tuple[int, ...]]:
        """Observations as a float (n, k) batch, and the leading shape to restore.

        Any leading shape is accepted: (k,) (one row), (n, k), or (B, N, k) from a
        VectorEnv; :meth:`_unbatch` gives the actions the same leading shape.

        Raises:
            ValueError: On a last axis other than k = ``obs_size``, or NaN/inf.
        """
        o = np.asarray(obs, dtype=np.float64)
        size = self.obs_size  # type: ignore[attr-defined]
        if o.ndim < 1 or o.shape[-1] != size:
            raise ValueError(
                f"observations must have shape (n, {size}) (or any (..., {size})) for "
                "layout "
                f"{list(self.observations)}, got {np.shape(obs)}"  # type: ignore[attr-defined]
            )
        if not np.isfinite(o).all():
            raise ValueError("observations contain NaN or inf")
        lead = o.shape[:-1]
        return o.reshape(-1, size), lead

    @staticmethod
    def _unbatch(
        act: NDArray[np.float32], lead: tuple[int, ...]
    ) -> NDArray[np.float32]:
        """Actions (n, m) back to the observations' leading shape (..., m)."""
        return act.reshape(*lead, act.shape[-1])

    def predict(
        self,
        obs: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]:
        """SB3-style ``predict``: (actions, None)."""
        return self(obs), None

    def act(self, obs_dict: Mapping[str, ArrayLike]) -> dict[str, NDArray[np.float32]]:
        """PettingZoo face: ``{agent: obs}`` -> ``{agent: action}``, in one batch."""
        agents = list(obs_dict)
        if not agents:
            return {}
        acts = self(np.stack([np.asarray(obs_dict[a]) for a in agents]))
        return dict(zip(agents, acts, strict=True))
