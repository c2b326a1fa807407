"""Field estimation: observer data and estimators (the paper's Problem 2).

During [0, T1] the swarm converges towards μ_F under the diffusion law; during
(T1, T2] it disperses with a constant diffusivity d, and an observer who sees only the
fractions of agents in the cells of a sub-box O reconstructs μ_F over all of Ω by
inverting the Neumann heat equation.

* :mod:`~swarm_envs.estimation.data` — the two-phase simulation and count records
  (:func:`simulate_counts`, :class:`CountRecord`, :class:`ObservedCells`);
* :mod:`~swarm_envs.estimation.heat` — the heat semigroup in the cosine basis and by
  images, and the finite-difference solver;
* :class:`SpectralEstimator` — fast: one small NNLS with a smoothness prior in the
  cosine basis, λ by the evidence, and per-cell error bars;
* :class:`AdjointEstimator` — paper-faithful: adjoint gradient, projected gradient,
  under a selectable reading of the paper's objective (:data:`SCALINGS`);
* :class:`IdentificationEstimator` — without T1: μ_F from the counts of a swarm
  that runs the diffusion law throughout (:func:`simulate_law_counts`);
* :func:`observer_policy` — either as a policy for ``swarm_envs/FieldEstimation-v0``.
"""

from swarm_envs.estimation.adjoint import (
    ADJOINT_DEFAULT_SCALING,
    AdjointEstimator,
    project_simplex,
)
from swarm_envs.estimation.data import (
    INIT_CONDITIONS,
    CountRecord,
    LawTable,
    ObservedCells,
    converge,
    disperse,
    estimation_error,
    expected_fractions,
    phase1_gain,
    sample_density,
    simulate_counts,
    snapshot_times,
)
from swarm_envs.estimation.identification import (
    IdentificationEstimator,
    simulate_law_counts,
)
from swarm_envs.estimation.objective import (
    SCALINGS,
    EstimationResult,
    scaling_weights,
    trapezoid_weights,
)
from swarm_envs.estimation.policy import METHODS, ObserverPolicy, observer_policy
from swarm_envs.estimation.spectral import (
    CONSTRAINTS,
    LAMBDA_RULES,
    PRIORS,
    SpectralEstimator,
)

__all__ = [
    "ADJOINT_DEFAULT_SCALING",
    "CONSTRAINTS",
    "INIT_CONDITIONS",
    "LAMBDA_RULES",
    "METHODS",
    "PRIORS",
    "SCALINGS",
    "AdjointEstimator",
    "CountRecord",
    "EstimationResult",
    "IdentificationEstimator",
    "LawTable",
    "ObservedCells",
    "ObserverPolicy",
    "SpectralEstimator",
    "converge",
    "disperse",
    "estimation_error",
    "expected_fractions",
    "observer_policy",
    "phase1_gain",
    "project_simplex",
    "sample_density",
    "scaling_weights",
    "simulate_counts",
    "simulate_law_counts",
    "snapshot_times",
    "trapezoid_weights",
]
