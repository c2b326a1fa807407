"""The coverage faces: the whole swarm as a Gymnasium ``Env`` and B swarms as a ``VectorEnv``.

Both are the generic faces of :mod:`swarm_envs.envs` over
:class:`~swarm_envs.tasks.CoverageTask`, with their documentation. The PettingZoo
face is :mod:`swarm_envs.envs.coverage_parallel`; the SB3 face
:class:`~swarm_envs.wrappers.AgentVecEnv`.
"""

from __future__ import annotations

from typing import Any

from swarm_envs.envs.gym_env import TaskEnv
from swarm_envs.envs.vector_env import TaskVectorEnv
from swarm_envs.tasks.coverage import CoverageTask

__all__ = ["CoverageEnv", "CoverageTask", "CoverageVectorEnv"]


class CoverageEnv(TaskEnv):
    r"""The whole swarm as one Gymnasium env: N agents spread out to match μ_F.

    | | |
    |---|---|
    | Action Space | `Box(low, high, (N, m), float32)` |
    | Observation Space | `Box(low, high, (N, k), float32)` |
    | Import | `gymnasium.make("swarm_envs/Coverage-v0")` |
    | Vector form | `gymnasium.make_vec("swarm_envs/Coverage-v0", num_envs=B)` |

    ## Description
    N point robots in the box Ω = (0, 1)^d sense the local value of a positive
    field F and choose how to move; the team goal is that their distribution
    approach μ_F = F / ∫F (Elamvazhuthi, Adams & Berman, CDC 2016). The paper's
    analytic laws (`swarm_envs.policies`) solve it from local measurements alone;
    `DiffusionLaw.for_env(env)` builds the law for this env's bounds.

    ## Dynamics
    Each agent i with state Y_i ∈ {0 passive, 1 active} follows, per step of `dt`
    (Euler–Maruyama with exact specular reflection at the walls),

        X ← reflect(X + Y (a dt + √(2 dt) D Z)),  Z ~ N(0, I)
        P(active → passive) = 1 − exp(−H dt),  P(passive → active) = 1 − exp(−k dt)

    with D, a, H the agent's action. D² is the diffusivity (units: box side² per
    time unit); passive agents stand still. The mean field is
    ∂t y1 = Δ(D² y1) − ∇·(a y1) − H y1 + k y2, ∂t y2 = H y1 − k y2.

    ## Action Space
    Row i is agent i's action, its components in the order of `controls`:

    | Control | Num | Min | Max |
    |---|---|---|---|
    | `"diffusion"` D | 1 | 0 | `d_max` |
    | `"drift"` a | d | −`v_max` | `v_max` |
    | `"switching"` H | 1 | 0 | `h_max` |

    Finite out-of-range actions are clipped to these bounds; NaN/inf or a wrong
    shape raise `ValueError` naming the agent and the control, and booleans,
    complex numbers or strings `TypeError` (also a `ValueError`; see the Errors
    page).

    ## Observation Space
    Row i is agent i's local observation, features in the order of
    `observations`:

    | Feature | Num | Min | Max |
    |---|---|---|---|
    | `"field"` F(x_i) | 1 | min F | max F |
    | `"gradient"` ∇F(x_i) | d | −max‖∇F‖∞ | max‖∇F‖∞ |
    | `"state"` Y_i (1 active) | 1 | 0 | 1 |
    | `"time"` t / T | 1 | 0 | 1 |

    F and ∇F are read from a nearest-cell table of the field (1024² cells in
    2-D, 2¹⁶ in 1-D, 96³ in 3-D); the bounds contain every tabulated value, so
    observations always lie in the space.

    ## Rewards
    `reward="distance"` (default): −distance(empirical distribution of all
    agents, μ_F) after the step, with the `metric` on `metric_grid` cells;
    `"improvement"`: the decrease of the distance during the step;
    `"difference"`: the mean of the per-agent difference rewards
    r_i = −(c_j/P_j − 1) (c_j the swarm's fraction in agent i's cell, P_j =
    μ_F(cell)), which is −χ²; the per-agent values are in `info["agent_rewards"]`.

    ## Starting State
    `init="gaussian"`: positions from N(centre, (`init_std`·side)²) truncated to
    the box (the paper's start); `"uniform"`: uniform in the box. All agents are
    active. `reset(options={"positions": X})` starts from given positions (N, d); other option keys raise `TypeError`.

    ## Episode End
    Never terminated. Truncated after `max_steps` steps (T = `max_steps`·`dt`).
    `info` holds `distance`, `floor` (the expected distance of N i.i.d. samples
    of μ_F: the best a swarm of N agents can do), `step` and `time`. `step()`
    before `reset()` raises `ResetNeeded`, `step()` after the truncation
    `EpisodeOver` (both `RuntimeError`).

    The env's `positions` (N, d) and `active` (N,) are copies of the swarm's
    state (float32, bool). Gymnasium 1.x wrappers do not forward attributes: use
    `env.unwrapped.positions` or `env.get_wrapper_attr("positions")`;
    `DiffusionLaw.for_env(env)` unwraps by itself.

    ## Arguments
    ```python
    gymnasium.make("swarm_envs/Coverage-v0", config=CoverageConfig(...), render_mode=None)
    gymnasium.make("swarm_envs/Coverage-v0", n_agents=3000, field="case1", ...)
    ```
    The keywords are the fields of :class:`~swarm_envs.tasks.CoverageConfig` (the
    single source of names, defaults and checks; a misspelt keyword raises
    ``TypeError``). `render_mode` is `"rgb_array"` (720×400×3 uint8 frames drawn in
    numpy: agents over the field and the walls, active white, passive red, and the
    distance so far; `render_backend="matplotlib"` for matplotlib frames) or
    `"human"` (a matplotlib window); see docs/rendering.md. `flatten=True` gives
    1-D spaces (N·k,) and (N·m,) with the same numbers, row-major.

    ## Version History
    * v2 (`swarm_envs/Coverage-v2`, since 0.3): the stepping engine
      (`swarm_envs.core.engine`, docs/engine.md) with its own counter-based random
      streams: a trajectory depends on the config and the seed only (not on
      `threads`, nor on numba being installed); the switch times within a step
      as v1's chunked streams; the per-agent `"difference"` reward by default;
      `dynamics=` names the model (`"diffusive"`). v1's `dt` and `max_steps` rule.
    * v1 (`swarm_envs/Coverage-v1`, since 0.2): `dt` and `max_steps` follow the
      faithful rule `dt = min(0.002, 0.9·floor·L²/(9.7·d_max²))`, T = 1.2 (the
      laws' hold bias stays under the sampling floor at every N, docs/defaults.md);
      chunked random streams on `threads` worker threads. `domain=` (walls and
      obstacles) works on both versions.
    * v0: Initial version (keywords and `config=` since 0.2, same dynamics;
      `flatten=True` on `gymnasium.make` since 0.3).
    """

    task_class = CoverageTask
    task: CoverageTask
    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's Env.metadata)
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
    }


class CoverageVectorEnv(TaskVectorEnv):
    r"""B independent coverage swarms in one natively batched Gymnasium VectorEnv.

    | | |
    |---|---|
    | Action Space | `Box(low, high, (B, N, m), float32)` |
    | Observation Space | `Box(low, high, (B, N, k), float32)` |
    | Import | `gymnasium.make_vec("swarm_envs/Coverage-v0", num_envs=B)` |
    | Autoreset | `NEXT_STEP` (default), `SAME_STEP` or `DISABLED` |

    ## Description
    The dynamics, spaces (per swarm), rewards and starting state of
    :class:`CoverageEnv`, for B swarms stepped as one (B, N, d) batch by one core
    `Swarm`: one call to the noise generator, the reflection and the metric for
    all swarms, no loop over swarms or agents.

    ## Dynamics
    As :class:`CoverageEnv`.

    ## Action Space
    (B, N, m): swarm b, agent i, components in the order of `controls`, bounds
    as in :class:`CoverageEnv`; finite out-of-range actions are clipped.

    ## Observation Space
    (B, N, k): features in the order of `observations`, bounds as in
    :class:`CoverageEnv`.

    ## Rewards
    (B,) float64: each swarm's reward as in :class:`CoverageEnv`; with
    `reward="difference"`, `infos["agent_rewards"]` (B, N) holds the per-agent
    values.

    ## Starting State
    As :class:`CoverageEnv`; `reset(options={"positions": X})` takes (N, d) or
    (B, N, d). All swarms draw from one generator, seeded by `reset(seed=s)`;
    with `num_envs=1` the trajectory equals the single env's for the same seed.

    ## Episode End
    Never terminated; every swarm is truncated after `max_steps`. With
    `autoreset_mode="next_step"` (default) the `step()` after a truncation
    resets those swarms, ignores their actions and returns reward 0; with
    `"same_step"` they reset within the step that ended them (their last
    observation and info in `infos["final_obs"]`, `infos["final_info"]`); with
    `"disabled"` `reset(options={"reset_mask": m})` resets the swarms of `m`.
    `infos` holds `distance` and `floor` arrays (B,) with the masks
    `_distance`, `_floor`.

    ## Arguments
    ```python
    gymnasium.make_vec("swarm_envs/Coverage-v0", num_envs=1,
                       autoreset_mode="next_step", flatten=False, **kwargs)
    ```
    with the keyword arguments of :class:`CoverageEnv` (or `config=`);
    `flatten=True` gives flat per-swarm spaces (N·k,) and (N·m,) for clients
    that reject 2-D Boxes.

    ## Version History
    * v2: as :class:`CoverageEnv` v2.
    * v1: as :class:`CoverageEnv` v1.
    * v0: Initial version (autoreset modes, `flatten` and `config=` since 0.2).
    """

    task_class = CoverageTask
    task: CoverageTask
