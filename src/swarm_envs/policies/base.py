"""What every policy shares: a batched ``policy(obs)`` plus the SB3 and PettingZoo faces."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BatchPolicy"]


class BatchPolicy:
    """Mixin: ``predict`` (SB3) and ``act`` (PettingZoo) on top of ``__call__``.

    Subclasses implement ``__call__(obs (n, k)) -> actions (n, m)`` (a single (k,)
    row gives a single (m,) row), validating input with :meth:`_batch`; they have
    ``obs_size`` and ``observations`` attributes.
    """

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:  # pragma: no cover
        """Actions (n, m) for observations (n, k)."""
        raise NotImplementedError

    def _batch(self, obs: ArrayLike) -> tuple[NDArray[np.float64], bool]:
        """Observations as a float (n, k) batch, and whether a single row was given.

        Raises:
            ValueError: On a shape other than (n, k) or (k,) with k = ``obs_size``,
                or NaN/inf entries.
        """
        o = np.asarray(obs, dtype=np.float64)
        single = o.ndim == 1
        if single:
            o = o[None]
        size = self.obs_size  # type: ignore[attr-defined]
        if o.ndim != 2 or o.shape[1] != size:
            raise ValueError(
                f"observations must have shape (n, {size}) for layout "
                f"{list(self.observations)}, got {np.shape(obs)}"  # type: ignore[attr-defined]
            )
        if not np.isfinite(o).all():
            raise ValueError("observations contain NaN or inf")
        return o, single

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
