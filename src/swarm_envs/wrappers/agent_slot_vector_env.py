"""A Gymnasium ``VectorEnv`` with one slot per agent of B coverage swarms.

The Gymnasium form of parameter-shared training: every agent of every swarm is one
sub-env slot with flat per-agent spaces, so a single-agent learner (RLlib's
``SingleAgentEnvRunner`` through its vector entry point, or any Gymnasium 1.x vector
consumer) trains one shared policy on all agents' local observations and rewards. The
swarms are stepped as one batch of the coverage task; no per-agent Python objects.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from swarm_envs.envs.face import keep_on_error
from swarm_envs.tasks import CoverageTask
from swarm_envs.tasks.base import (
    check_action_array,
    check_options,
    check_seed,
    guard_rng,
    reset_needed,
)
from swarm_envs.tasks.config import CoverageConfig

__all__ = ["AgentSlotVectorEnv"]

_RENDER_MODES = ("rgb_array",)


class AgentSlotVectorEnv(VectorEnv):
    r"""B coverage swarms as a Gymnasium VectorEnv of B·N slots, one per agent.

    | | |
    |---|---|
    | `num_envs` | B·N (slot b·N + i is agent i of swarm b) |
    | Action Space | per slot `Box(-1, 1, (m,), float32)`, normalised |
    | Observation Space | per slot `Box(low, high, (k,), float32)` |
    | Reward | per slot; `"difference"` (per agent) by default |
    | Autoreset | `AutoresetMode.NEXT_STEP` (what RLlib's env runner expects) |

    ## Description
    The coverage task (the PettingZoo `coverage_v0` env's dynamics, spaces and
    rewards) for parameter-shared training by single-agent learners: each agent
    of each swarm is one vector slot and one policy is shared by all of them. It
    is what RLlib's `SingleAgentEnvRunner` steps with
    `gym_env_vectorize_mode="vector_entry_point"` (see `swarm_envs.rllib`), and
    the Gymnasium counterpart of the SB3 `AgentVecEnv`.

    ## Dynamics
    As the coverage env: Itô Euler–Maruyama with exact specular reflection,
    active/passive switching, passive agents still.

    ## Action Space
    `Box(-1, 1, (m,))` per slot, components in the order of `controls`; the
    batch is (B·N, m) (or (B·N,) when m = 1). A value u ∈ [−1, 1] maps affinely
    onto the physical bound of its control: D = d_max (u + 1)/2, a = v_max u,
    H = h_max (u + 1)/2. Finite values outside [−1, 1] are clipped; NaN/inf or a
    wrong shape raise `ValueError` naming the slot. Physical actions (e.g. of an
    analytic law) convert with :meth:`normalize_actions`; `DiffusionLaw.for_env
    (env)` does so itself.

    ## Observation Space
    The PettingZoo env's per-agent Box: features in the order of
    `observations`; the batch is (B·N, k) float32.

    ## Rewards
    `reward="difference"` (default): slot i gets r_i = −(c_j/P_j − 1), c_j its
    swarm's fraction in the agent's metric cell j and P_j = μ_F(cell j): the
    agent's marginal effect on the χ² distance, the credit a shared policy
    learns from. `"distance"` and `"improvement"` give every slot its swarm's
    shared reward.

    ## Starting State
    As the coverage env. All swarms draw from one generator seeded by
    `reset(seed=s)` (one integer for the whole batch);
    `reset(options={"positions": X})` starts from X, (N, d) or (B, N, d); any other
    option key raises `TypeError`.

    ## Episode End
    Never terminated; every slot of a swarm is truncated after `max_steps`.
    Next-step autoreset: the `step()` after a truncation resets those swarms,
    ignores their slots' actions and returns reward 0 there. `infos` holds
    `distance` and `floor` arrays (B·N,) (each slot's swarm) with the masks
    `_distance` and `_floor`, unless `slot_infos=False` (then `{}`: converting
    per-slot infos to lists costs a consumer like RLlib a Python loop over the
    slots per key).

    ## Arguments
    ```python
    AgentSlotVectorEnv(n_swarms=1, *, config=None, version=2, reward="difference",
                       slot_infos=True, render_mode=None, **task_kwargs)
    ```
    Without `config`, the keywords override the defaults of `Coverage-v{version}`
    (`version=2`, the default: the v2 step sizes and engine streams; `version=0`:
    the settings this env had before v2).
    `task_kwargs` are the coverage task's keywords (`n_agents`, `field`, `dim`,
    `controls`, `observations`, `d_max`, `v_max`, `h_max`, `k`, `dt`,
    `max_steps`, `metric`, `metric_grid`, `init`, `init_std`); a misspelt one
    raises `TypeError`. `render_mode="rgb_array"` renders swarm 0.

    ## Version History
    * v0: Initial version. Its task defaults are `Coverage-v2`'s since v2 (before:
      `Coverage-v0`'s, still there with `version=0`).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium's VectorEnv.metadata)
        "render_modes": list(_RENDER_MODES),
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    # One agent slot's spaces: Boxes (set in __init__).
    single_observation_space: spaces.Box
    single_action_space: spaces.Box

    def __init__(
        self,
        n_swarms: int = 1,
        *,
        config: CoverageConfig | dict[str, Any] | None = None,
        version: int = 2,
        reward: str | None = None,
        slot_infos: bool = True,
        render_mode: str | None = None,
        **task_kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in _RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {list(_RENDER_MODES)} or None, "
                f"got {render_mode!r}"
            )
        if not isinstance(slot_infos, bool):
            raise TypeError(f"slot_infos must be a bool, got {slot_infos!r}")
        self.render_mode = render_mode
        self.slot_infos = slot_infos
        # The difference reward unless the config or the keywords say otherwise.
        if reward is not None:
            task_kwargs["reward"] = reward
        elif config is None:
            task_kwargs["reward"] = "difference"
        self.task = CoverageTask(
            n_swarms, config=config, version=version, **task_kwargs
        )
        t = self.task
        self.n_swarms = t.n_swarms
        self.num_envs = t.n_swarms * t.n_agents
        self._obs_shape = (self.num_envs, t.obs_low.size)
        self._act_shape = (self.num_envs, t.act_low.size)
        self.single_observation_space = spaces.Box(
            t.obs_low, t.obs_high, dtype=np.float32
        )
        self.single_action_space = spaces.Box(
            -1.0, 1.0, (t.act_low.size,), dtype=np.float32
        )
        self.observation_space = batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.n_swarms, dtype=bool)
        self._renderer: Any = None
        self._needs_reset = True

    def _describe(self, b: int, i: int) -> str:
        """Names agent i of swarm b in error messages (its slot first)."""
        return f"slot {b * self.task.n_agents + i} (agent {i} of swarm {b})"

    def _describe_slot(self, b: int, slot: int) -> str:
        n = self.task.n_agents
        return self._describe(slot // n, slot % n)

    # -------------------------------------------------------------- accessors
    @property
    def n_agents(self) -> int:
        """N, agents per swarm."""
        return self.task.n_agents

    @property
    def field(self) -> Any:
        """The target field F."""
        return self.task.field

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.task.dim

    @property
    def controls(self) -> tuple[str, ...]:
        """Action layout."""
        return self.task.controls

    @property
    def observations(self) -> tuple[str, ...]:
        """Observation layout."""
        return self.task.observations

    @property
    def d_max(self) -> float:
        """Bound of D."""
        return self.task.d_max

    @property
    def v_max(self) -> float:
        """Bound of each drift component."""
        return self.task.v_max

    @property
    def h_max(self) -> float:
        """Bound of the switching rate H."""
        return self.task.h_max

    @property
    def k(self) -> float:
        """Passive→active rate."""
        return self.task.k

    @property
    def dt(self) -> float:
        """Time step."""
        return self.task.dt

    @property
    def max_steps(self) -> int:
        """Steps per episode."""
        return self.task.max_steps

    @property
    def floor(self) -> float:
        """Sampling floor of the metric at N agents."""
        return self.task.floor

    @property
    def distance(self) -> NDArray[np.float64]:
        """Current distance of each swarm to μ_F (B,), a copy."""
        return np.array(self.task.distance, dtype=np.float64)

    @property
    def positions(self) -> NDArray[np.float32]:
        """Agent positions (B, N, d), a copy."""
        return self.task.positions

    @property
    def active(self) -> NDArray[np.bool_]:
        """Active flags (B, N), a copy."""
        return self.task.active

    def normalize_actions(self, actions: ArrayLike) -> NDArray[np.float32]:
        """Physical actions (…, m) → this env's [−1, 1] actions (clipped)."""
        a = np.asarray(actions, dtype=np.float32)
        lo, hi = self.task.act_low, self.task.act_high
        return np.clip(2.0 * (a - lo) / (hi - lo) - 1.0, -1.0, 1.0).astype(np.float32)

    def physical_actions(self, actions: ArrayLike) -> NDArray[np.float32]:
        """This env's [−1, 1] actions (…, m) → physical actions (clipped)."""
        u = np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0)
        lo, hi = self.task.act_low, self.task.act_high
        return (lo + 0.5 * (u + 1.0) * (hi - lo)).astype(np.float32)

    # --------------------------------------------------------------- episodes
    def _infos(self) -> dict[str, Any]:
        if not self.slot_infos:
            return {}
        t = self.task
        mask = np.ones(self.num_envs, dtype=bool)
        return {
            "distance": np.repeat(np.asarray(t.distance, dtype=np.float64), t.n_agents),
            "_distance": mask,
            "floor": np.full(self.num_envs, t.floor),
            "_floor": mask.copy(),
        }

    def _observe(self) -> NDArray[np.float32]:
        return self.task.observe().reshape(self._obs_shape)

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every swarm; one integer seed seeds the whole batch.

        ``options={"positions": X}`` starts from X, (N, d) or (B, N, d).

        Raises:
            ValueError: If ``seed`` is not one integer ≥ 0 (or None), or on bad
                ``positions``; the env is then as it was before the call.
            TypeError: If ``options`` is not a dict or has an unknown key.
        """
        seed = check_seed(seed)
        opts = check_options(options, self.task.reset_options)
        with keep_on_error(
            self, ("_np_random", "_np_random_seed"), self.__dict__.get("_np_random")
        ):
            super().reset(seed=seed)
            self.task.reset(self.np_random, options=opts)
        self._autoreset[:] = False
        self._needs_reset = False
        return self._observe(), self._infos()

    def step(
        self, actions: ArrayLike
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float32],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every swarm with the slots' actions (B·N, m) in [−1, 1].

        Swarms truncated at the previous step are reset instead (their slots'
        actions are ignored and their rewards are 0).

        Raises:
            ResetNeeded: Before the first :meth:`reset`.
            ValueError: On a wrong dtype or shape or NaN/inf, naming the slot; the
                env is then as it was before the call.
        """
        if self._needs_reset:
            raise reset_needed()
        t = self.task
        n = t.n_agents
        a = check_action_array(
            actions,
            self._act_shape,
            t.act_layout,
            self._describe_slot,
            batched=False,
            finite=False,
        )[0]
        rewards: NDArray[np.float32]
        if self._autoreset.all():
            t.reset(self.np_random)
            self._autoreset[:] = False
            rewards = np.zeros(self.num_envs, dtype=np.float32)
            done = np.zeros(self.n_swarms, dtype=bool)
        else:
            rng = self.np_random
            with guard_rng(rng):
                t.act(
                    rng,
                    a.reshape(t.n_swarms, n, -1),
                    normalized=True,
                    describe=self._describe,
                )
            if t.agent_reward_mode:
                rewards = t.agent_rewards().reshape(-1)
            else:
                rewards = np.repeat(t.team_rewards().astype(np.float32), n)
            if self._autoreset.any():
                idx = np.flatnonzero(self._autoreset)
                t.reset(self.np_random, swarms=idx)
                rewards = rewards.reshape(t.n_swarms, n)
                rewards[idx] = 0.0
                rewards = rewards.reshape(-1)
            done = np.asarray(t.truncated, dtype=bool).copy()
            self._autoreset = done.copy()
        truncated = np.repeat(done, n)
        terminated = np.zeros(self.num_envs, dtype=bool)
        return self._observe(), rewards, terminated, truncated, self._infos()

    # ------------------------------------------------------------------ misc
    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """An rgb frame of swarm 0 (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            self._renderer = self.task.make_renderer(
                self.render_mode, self.metadata["render_fps"]
            )
        frame = self.task.render_frame(self._renderer, 0)
        assert frame is not None  # rgb_array, the only render mode, draws a frame
        return (frame,)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the renderer if any (``close()`` may be called twice)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __repr__(self) -> str:
        return f"AgentSlotVectorEnv(n_swarms={self.n_swarms}, {self.task.describe()})"
