"""Reference observers for the FieldEstimation env: the estimators as stateful policies.

>>> import gymnasium as gym, swarm_envs
>>> from swarm_envs.estimation import observer_policy
>>> env = gym.make("swarm_envs/FieldEstimation-v0", n_agents=500, t1=0.2, dt=1e-3)
>>> policy = observer_policy(env, method="spectral")
>>> obs, info = env.reset(seed=0)
>>> done = False
>>> while not done:
...     obs, reward, done, truncated, info = env.step(policy(obs))
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs.estimation.adjoint import AdjointEstimator
from swarm_envs.estimation.objective import EstimationResult
from swarm_envs.estimation.spectral import SpectralEstimator

__all__ = ["METHODS", "ObserverPolicy", "observer_policy"]

METHODS = ("spectral", "adjoint")


class ObserverPolicy:
    """Collects the observations of an episode and returns the estimate at the end.

    Call it on every observation of the episode, in order (the first is the one
    returned by ``reset``; a new episode is recognised by its time T1, or call
    :meth:`reset`). Before the last snapshot it returns the uniform estimate (the
    env ignores those actions); once it has seen y(T2) it fits the estimator and
    returns the estimated cell probabilities.

    Args:
        estimator: A :class:`SpectralEstimator` or :class:`AdjointEstimator` built
            for the env's cells, grid, snapshot times and diffusivity.
        times: The env's snapshot times t_0 = T1 … t_K = T2.
        n_agents: N (the discrepancy rule uses it).
    """

    def __init__(
        self,
        estimator: SpectralEstimator | AdjointEstimator,
        times: ArrayLike,
        n_agents: int,
    ) -> None:
        self.estimator = estimator
        self.times = np.asarray(times, dtype=np.float64)
        self.n_agents = int(n_agents)
        self.n_obs = estimator.cells.n_cells
        self.n_cells = estimator.grid.n_cells
        self._data = np.full((self.times.size, self.n_obs), np.nan)
        self.result: EstimationResult | None = None
        span = float(self.times[-1] - self.times[0])
        self._tol = 1e-5 * max(span, abs(float(self.times[-1])), 1e-12)

    @property
    def std(self) -> NDArray[np.float64] | None:
        """Per-cell standard deviation of the last estimate emitted (None before it).

        Same cells and normalisation as the action of the last step (cell
        probabilities over the reconstruction grid); a 90 % band is
        ``action ± 1.645 std``. None also for estimators without error bars (the
        adjoint).
        """
        if self.result is None or self.result.std is None:
            return None
        return np.asarray(self.result.std, dtype=np.float64)

    def reset(self) -> None:
        """Forget the episode's observations."""
        self._data[:] = np.nan
        self.result = None

    def _index(self, t: float) -> int:
        k = int(np.argmin(np.abs(self.times - t)))
        if abs(self.times[k] - t) > self._tol + 1e-6 * max(abs(t), 1.0):
            raise ValueError(
                f"observation time {t} is not one of the env's snapshot times "
                f"{self.times[0]} … {self.times[-1]}"
            )
        return k

    def __call__(self, obs: ArrayLike) -> NDArray[np.float32]:
        """The action for one observation (fractions over O, then the time)."""
        o = np.asarray(obs, dtype=np.float64)
        if o.shape != (self.n_obs + 1,):
            raise ValueError(
                f"observation must have shape ({self.n_obs + 1},), got {o.shape}"
            )
        if not np.isfinite(o).all():
            raise ValueError("observation contains NaN or inf")
        k = self._index(float(o[-1]))
        if k == 0:
            self.reset()
        self._data[k] = o[:-1]
        if k < self.times.size - 1:
            return np.full(self.n_cells, 1.0 / self.n_cells, dtype=np.float32)
        missing = np.nonzero(np.isnan(self._data[:, 0]))[0]
        if missing.size:
            raise ValueError(
                f"the observer missed snapshots {missing.tolist()[:10]}; call it on "
                "every observation of the episode, from the one reset() returns"
            )
        if self.result is None:
            self.result = self.estimator.fit(
                np.clip(self._data, 0.0, 1.0), n_agents=self.n_agents
            )
        return np.clip(self.result.probabilities, 0.0, 1.0).astype(np.float32)

    def predict(
        self,
        obs: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]:
        """SB3-style ``predict``: (action, None)."""
        return self(obs), None


def observer_policy(
    env: Any, method: str = "spectral", **kwargs: Any
) -> ObserverPolicy:
    """The reference observer for a FieldEstimation env.

    Args:
        env: A ``FieldEstimationEnv`` (wrappers are looked through via ``unwrapped``).
        method: ``"spectral"`` (fast; H² smoothness prior, λ by the evidence, error
            bars in ``policy.std``) or ``"adjoint"`` (paper-faithful; 1-D; λ = 0.1
            in the ``"sum"`` reading of the paper's objective unless given). On
            an env with a ``domain=`` with walls the spectral estimator gets that
            domain; the adjoint one raises.
        **kwargs: Passed to :class:`SpectralEstimator` or :class:`AdjointEstimator`.

    Returns:
        A stateful :class:`ObserverPolicy`.
    """
    base = getattr(env, "unwrapped", env)
    for attr in ("grid", "cells", "times", "t1", "diffusivity", "n_agents"):
        if not hasattr(base, attr):
            raise ValueError(
                f"env has no attribute {attr!r}: not a FieldEstimation env"
            )
    taus = np.asarray(base.times) - base.t1
    domain = getattr(base, "domain", None)
    walled = not getattr(domain, "is_box", True)
    if method == "spectral":
        if walled:
            kwargs.setdefault("domain", domain)
        if kwargs.get("scaling") == "counts":
            kwargs.setdefault("n_agents", base.n_agents)
        est: SpectralEstimator | AdjointEstimator = SpectralEstimator(
            base.grid, base.cells, taus, base.diffusivity, **kwargs
        )
    elif method == "adjoint":
        if walled:
            raise ValueError(
                f"the adjoint estimator works on boxes only; on {domain!r} use "
                "method='spectral' (its heat semigroup comes from finite volumes "
                "on the free cells)"
            )
        if kwargs.get("scaling") == "counts":
            kwargs.setdefault("n_agents", base.n_agents)
        est = AdjointEstimator(base.grid, base.cells, taus, base.diffusivity, **kwargs)
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return ObserverPolicy(est, base.times, base.n_agents)
