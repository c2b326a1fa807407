"""The coverage task as a PettingZoo ``ParallelEnv`` (and its AEC form).

The generic PettingZoo face of :mod:`swarm_envs.envs.parallel_env` over
:class:`~swarm_envs.tasks.CoverageTask`, with its documentation and PettingZoo's
module functions ``parallel_env`` and ``env``.
"""

from __future__ import annotations

from typing import Any, ClassVar

from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_envs.envs.parallel_env import TaskAECEnv, TaskParallelEnv, aec_of
from swarm_envs.tasks.coverage import CoverageTask

__all__ = [
    "CoverageAECEnv",
    "CoverageParallelEnv",
    "CoverageParallelEnvV1",
    "env",
    "parallel_env",
]


class CoverageParallelEnv(TaskParallelEnv):
    r"""N agents, one PettingZoo agent each, spread out to match μ_F.

    | | |
    |---|---|
    | Import | `from swarm_envs import coverage_v0` |
    | Parallel API | Yes |
    | Agents | `agents = ["agent_0", ..., "agent_{N-1}"]` |
    | Agents count | `n_agents` (3000) |
    | Action Shape | `(m,)`: 1 per scalar control, d for `"drift"` |
    | Action Values | `[0, d_max]`, `[−v_max, v_max]^d`, `[0, h_max]` |
    | Observation Shape | `(k,)`: 1 per scalar feature, d for `"gradient"` |
    | Observation Values | `[min F, max F]`, `±max‖∇F‖∞`, `[0, 1]`, `[0, 1]` |
    | State Shape | `(N (d + 1) + 1,)` |

    ## Description
    Every agent is a point robot in the box Ω that senses only the local value
    of an unknown positive field F (optionally its gradient, its own
    active/passive state and the clock) and chooses a diffusion coefficient D, a
    drift a and an active→passive switching rate H. The team goal is that the
    swarm's distribution approach μ_F = F / ∫F (Elamvazhuthi, Adams & Berman,
    CDC 2016). `swarm_envs.policies.DiffusionLaw.for_env(env).act(obs)` is the
    paper's law for this env.

    ## Dynamics
    Per step of `dt`, for active agents (passive agents stand still):
    X ← reflect(X + a dt + √(2 dt) D Z), Z ~ N(0, I) (Itô, exact specular
    reflection); then active → passive with probability 1 − exp(−H dt) and
    passive → active with probability 1 − exp(−k dt).

    ## Action Space
    Per agent `Box(low, high, (m,), float32)`, components in the order of
    `controls` (default `("diffusion", "drift", "switching")`): D ∈ [0, d_max],
    a ∈ [−v_max, v_max]^d, H ∈ [0, h_max]. Finite out-of-range actions are
    clipped to the box; NaN/inf, a wrong shape, or a missing or unknown agent id
    raise `ValueError` naming the agent, and booleans, complex numbers or strings
    `TypeError` (also a `ValueError`), as on the Gymnasium faces.

    ## Observation Space
    Per agent `Box(low, high, (k,), float32)`, features in the order of
    `observations` (default `("field",)`): F(x) ∈ [min F, max F], ∇F(x) ∈
    ±max‖∇F‖∞, the active flag ∈ {0, 1}, t/T ∈ [0, 1]. F and ∇F come from a
    nearest-cell table of the field (1024² cells in 2-D).

    ## Rewards
    `reward="distance"` (default, shared): every agent gets −distance(swarm,
    μ_F) after the step (`metric` on `metric_grid` cells, active and passive
    agents counted); `"improvement"` (shared): the decrease of the distance;
    `"difference"` (per agent): r_i = −(c_j/P_j − 1), c_j the swarm's fraction
    in agent i's cell j, P_j = μ_F(cell j): the agent's marginal effect on the
    χ² distance. A shared reward gives each of N agents a 1/N share of the
    credit; the difference reward is what parameter-shared RL learns from.

    ## Starting State
    `init="gaussian"` (default): N(centre, (`init_std`·side)²) truncated to Ω,
    the paper's start; `"uniform"`. All agents active.
    `reset(options={"positions": X})` starts from X (N, d).

    ## Episode End
    No agent terminates. All agents are truncated together after `max_steps`
    steps (alias `max_cycles`); `agents` is then empty. `infos[agent]` holds
    `distance`, `floor` (the sampling floor: the expected distance of N
    i.i.d. samples of μ_F), `step` and `time` (a copy per agent).

    ## Arguments
    ```python
    coverage_v0.parallel_env(config=CoverageConfig(...), render_mode=None)
    coverage_v0.parallel_env(n_agents=3000, field="case1", ..., max_cycles=None)
    ```
    The keywords are the fields of :class:`~swarm_envs.tasks.CoverageConfig`;
    `max_cycles` is PettingZoo's name for `max_steps`; `render_mode`:
    `"rgb_array"` or `"human"`. `step()` before `reset()` raises `ResetNeeded`,
    after the episode `EpisodeOver` (both `RuntimeError` and `ValueError`).

    ## Version History
    * v2 (`coverage_v2`): the stepping engine's own random streams and the
      difference reward by default (as `Coverage-v2`).
    * v1 (`coverage_v1`): v1's `dt` and `max_steps` rule, chunked streams.
    * v0: Initial version.
    """

    task_class = CoverageTask
    task: CoverageTask
    metadata: ClassVar[dict[str, Any]] = {
        "name": "coverage_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        "is_parallelizable": True,
    }


class CoverageParallelEnvV1(CoverageParallelEnv):
    """``coverage_v1``: :class:`CoverageParallelEnv` with the v1 defaults.

    The faithful time-step rule (``dt`` and ``max_steps`` from N: the laws' hold bias
    stays under the sampling floor, ``docs/defaults.md``) and chunked random streams
    stepped on threads. ``coverage_v0`` keeps the v0 defaults and trajectories.
    """

    metadata: ClassVar[dict[str, Any]] = {
        **CoverageParallelEnv.metadata,
        "name": "coverage_v1",
    }

    def __init__(self, **kw: Any) -> None:
        kw.setdefault("version", 1)
        super().__init__(**kw)


class CoverageParallelEnvV2(CoverageParallelEnv):
    """``coverage_v2``: :class:`CoverageParallelEnv` with the v2 defaults.

    The v1 time-step rule on the stepping engine's own random streams (a
    trajectory depends on the config and the seed only: not on threads, nor on
    numba being installed) and the per-agent difference reward by default.
    """

    metadata: ClassVar[dict[str, Any]] = {
        **CoverageParallelEnv.metadata,
        "name": "coverage_v2",
    }

    def __init__(self, **kw: Any) -> None:
        kw.setdefault("version", 2)
        super().__init__(**kw)


#: The AEC form of :class:`CoverageParallelEnv` (PettingZoo's converter).
CoverageAECEnv = TaskAECEnv


def parallel_env(**kwargs: Any) -> CoverageParallelEnv:
    """The PettingZoo parallel coverage env (keywords: :class:`~swarm_envs.tasks.CoverageConfig`)."""
    return CoverageParallelEnv(**kwargs)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC coverage env: ``parallel_to_aec`` of :func:`parallel_env`.

    The AEC form steps the simulator once per cycle, after the last agent acted.
    """
    return aec_of(CoverageParallelEnv(**kwargs))
