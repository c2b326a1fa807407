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
    row gives a single (m,) row).
    """

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:  # pragma: no cover
        """Actions (n, m) for observations (n, k)."""
        raise NotImplementedError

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
