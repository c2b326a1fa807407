"""RLlib integration: env registration, the agent-slot fast path and policy export.

Two ways to train one shared policy on the coverage task with RLlib (new API stack):

* **Agent slots (fast)**: :class:`~swarm_envs.wrappers.agent_slot_vector_env.
  AgentSlotVectorEnv`, a Gymnasium ``VectorEnv`` with one slot per agent of B swarms
  (flat per-agent spaces, actions in [−1, 1], the per-agent reward of the config),
  stepped by RLlib's ``SingleAgentEnvRunner`` through its vector entry point. Set up
  by :func:`agent_slot_config`.
* **Multi-agent**: RLlib's ``ParallelPettingZooEnv`` over ``coverage_v0.parallel_env``
  with every agent mapped to one module; RLlib keeps per-agent dicts and episodes,
  which costs several times the agent-slot path's sampling time (``docs/rllib.md``).

Ray is imported only inside the functions that need it: ``import swarm_envs`` and
``import swarm_envs.rllib`` work without it.

The agent-slot env is a Gymnasium id, registered when this module is imported:
:data:`AGENT_SLOT_ENV` is its module-qualified form
``"swarm_envs.rllib:swarm_envs/CoverageAgentSlots-v0"``, which Gymnasium resolves in
any process by importing this module first (RLlib's remote env runners, a checkpoint
restored in a fresh process), with no ``register()`` call anywhere. The plain id
``swarm_envs/CoverageAgentSlots-v0`` works wherever ``swarm_envs.rllib`` is imported.

Example:
    >>> from ray.rllib.algorithms.ppo import PPOConfig          # doctest: +SKIP
    >>> import swarm_envs.rllib as sr                          # doctest: +SKIP
    >>> config = sr.agent_slot_config(PPOConfig(), n_swarms=2,  # doctest: +SKIP
    ...                               controls=["diffusion"], n_agents=3000)
    >>> algo = sr.build_algo(config)  # checks the env runner settings first  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from swarm_envs.core.validate import ArgumentTypeError, check_int
from swarm_envs.policies.learned import FEATURES, MLPPolicy, log_features
from swarm_envs.wrappers.agent_slot_vector_env import AgentSlotVectorEnv

__all__ = [
    "AGENT_SLOT_ENV",
    "AGENT_SLOT_GYM_ID",
    "MULTI_AGENT_ENV",
    "AgentSlotVectorEnv",
    "agent_slot_config",
    "build_algo",
    "check_config",
    "feature_map",
    "make_agent_slot_env",
    "make_multi_agent_env",
    "multi_agent_config",
    "policy_from_module",
    "register",
]

#: Gymnasium id of the agent-slot vector env (registered at ``import swarm_envs.rllib``).
AGENT_SLOT_GYM_ID = "swarm_envs/CoverageAgentSlots-v0"
#: The name to give RLlib: the id qualified by this module, which Gymnasium imports
#: itself, so it resolves in every env runner and in a fresh process.
AGENT_SLOT_ENV = f"swarm_envs.rllib:{AGENT_SLOT_GYM_ID}"
#: Names RLlib may be given for the agent-slot env.
_SLOT_NAMES = (AGENT_SLOT_ENV, AGENT_SLOT_GYM_ID)
#: The env runner settings the agent-slot env needs, as a user writes them.
_RUNNER_HINT = (
    "config.env_runners(gym_env_vectorize_mode='vector_entry_point', "
    "num_envs_per_env_runner=n_swarms * n_agents) (see agent_slot_config)"
)
#: RLlib name of the multi-agent env (``ParallelPettingZooEnv`` over coverage_v0).
MULTI_AGENT_ENV = "swarm_envs/coverage_v0"

#: env_config keys read by :func:`make_agent_slot_env` besides the task's keywords.
_SLOT_KEYS = ("features", "normalize_obs")


def feature_map(
    env: AgentSlotVectorEnv, features: str = "raw", normalize_obs: bool = False
) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None, gym.spaces.Box]:
    """The observation map a learner sees: features, then a fixed affine scaling.

    ``features="log"`` replaces F by log F and ∇F by ∇F/F (see
    :func:`~swarm_envs.policies.learned.log_features`); ``normalize_obs`` maps the
    resulting box affinely onto [−1, 1] with constants taken from the bounds (not
    running statistics, so the map is exact, fixed, and the same on every env
    runner). The exported :class:`~swarm_envs.policies.MLPPolicy` applies the same
    map to raw observations.

    Returns:
        ``(mean, std, space)``: the scaling (None when not normalising) and the
        per-slot observation space after the map.

    Raises:
        ValueError: On an unknown ``features`` name, or ``"log"`` without a
            ``"field"`` observation.
    """
    if features not in FEATURES:
        raise ValueError(f"unknown features {features!r}; known: {list(FEATURES)}")
    lo = env.single_observation_space.low.astype(np.float64)
    hi = env.single_observation_space.high.astype(np.float64)
    names, dim = env.observations, env.dim
    if features == "log":
        if "field" not in names:
            raise ValueError('features="log" needs the "field" observation')
        f_col = _column(names, dim, "field")
        new_lo, new_hi = log_features(lo, names, dim), log_features(hi, names, dim)
        if "gradient" in names:  # |∇F / F| ≤ max|∇F| / min F
            g_col = _column(names, dim, "gradient")
            cols = slice(g_col, g_col + dim)
            g = max(np.abs(lo[cols]).max(), np.abs(hi[cols]).max()) / lo[f_col]
            new_lo[g_col : g_col + dim], new_hi[g_col : g_col + dim] = -g, g
        lo, hi = new_lo, new_hi
    if not normalize_obs:
        return None, None, gym.spaces.Box(lo.astype(np.float32), hi.astype(np.float32))
    mean = 0.5 * (lo + hi)
    std = np.maximum(0.5 * (hi - lo), 1e-12)
    one = np.ones_like(lo, dtype=np.float32)
    return mean, std, gym.spaces.Box(-one, one)


def _column(names: tuple[str, ...], dim: int, which: str) -> int:
    j = 0
    for name in names:
        if name == which:
            return j
        j += dim if name == "gradient" else 1
    raise ValueError(f"layout {list(names)} has no {which!r}")


def make_agent_slot_env(
    config: Mapping[str, Any] | None = None,
) -> gym.vector.VectorEnv:
    """RLlib env creator of the agent-slot vector env (``vector_entry_point`` only).

    ``config`` (RLlib's ``env_config`` plus the ``num_envs`` that the env runner
    adds) holds the coverage task's keywords, ``reward`` (default
    ``"difference"``), ``slot_infos``, and ``features`` / ``normalize_obs`` (see
    :func:`feature_map`). ``num_envs`` must be a multiple of ``n_agents``: the env
    has ``num_envs / n_agents`` swarms.

    Raises:
        ValueError: Without ``num_envs`` (RLlib's ``sync`` mode would build one
            sub-env per slot), when it is not a multiple of ``n_agents``, or on a
            bad setting (naming it; ``TypeError`` too for one of the wrong kind).
    """
    kw = dict(config or {})
    num_envs = kw.pop("num_envs", None)
    features = kw.pop("features", "raw")
    normalize = kw.pop("normalize_obs", False)
    if num_envs is None:
        raise ValueError(
            f"{AGENT_SLOT_GYM_ID} is a vector env of one slot per agent: use it "
            f"with {_RUNNER_HINT}"
        )
    num_envs = check_int("num_envs", num_envs)
    probe_n = check_int("n_agents", kw.get("n_agents", _default_n_agents()))
    if not isinstance(normalize, bool):
        raise ArgumentTypeError(
            f"normalize_obs must be True or False, got {normalize!r}"
        )
    if num_envs < probe_n or num_envs % probe_n:
        raise ValueError(
            f"num_envs ({num_envs}) must be a positive multiple of n_agents "
            f"({probe_n}): one slot per agent of whole swarms"
        )
    env = AgentSlotVectorEnv(num_envs // probe_n, **kw)
    if features == "raw" and not normalize:
        return env
    mean, std, space = feature_map(env, features, normalize)
    names, dim = env.observations, env.dim

    def transform(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        h = log_features(obs, names, dim) if features == "log" else obs
        if mean is not None and std is not None:
            h = np.clip((h - mean) / std, -1.0, 1.0)
        return np.asarray(h, dtype=np.float32)

    return gym.wrappers.vector.TransformObservation(
        env, transform, single_observation_space=space
    )


def _default_n_agents() -> int:
    from swarm_envs.tasks.config import CoverageConfig

    return CoverageConfig().n_agents


def make_multi_agent_env(config: Mapping[str, Any] | None = None) -> Any:
    """RLlib env creator of the multi-agent path: ``ParallelPettingZooEnv``.

    ``config`` holds ``coverage_v0.parallel_env`` keywords. Its actions are
    physical (the PettingZoo env's boxes); RLlib's action normalisation maps the
    module's [−1, 1] output onto them.
    """
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from swarm_envs import coverage_v0

    kw = dict(config or {})
    kw.pop("num_envs", None)
    return ParallelPettingZooEnv(coverage_v0.parallel_env(**kw))


def make_agent_slot_vector_env(
    num_envs: int | None = None, **kwargs: Any
) -> gym.vector.VectorEnv:
    """Gymnasium ``vector_entry_point`` of :data:`AGENT_SLOT_GYM_ID`.

    ``gym.make_vec(AGENT_SLOT_ENV, num_envs=B * N,
    vectorization_mode="vector_entry_point", **env_config)`` (what RLlib's env
    runner calls) lands here; the keywords are those of
    :func:`make_agent_slot_env`.
    """
    return make_agent_slot_env({**kwargs, "num_envs": num_envs})


class VectorOnlyError(gym.error.Error, ValueError):
    """The agent-slot id made as a single env (``gym.make``, or sub-envs).

    It exists only as a vector env of one slot per agent.
    """


def _single_agent_slot_env(**kwargs: Any) -> gym.Env:
    """``entry_point`` of :data:`AGENT_SLOT_GYM_ID`: refuses, naming the settings."""
    raise VectorOnlyError(
        f"{AGENT_SLOT_GYM_ID} is a vector env of one slot per agent, not a single "
        "env: make it with gym.make_vec(..., num_envs=n_swarms * n_agents, "
        "vectorization_mode='vector_entry_point'); in RLlib, " + _RUNNER_HINT
    )


def _register_gym() -> None:
    """Register :data:`AGENT_SLOT_GYM_ID` with Gymnasium (idempotent)."""
    if AGENT_SLOT_GYM_ID not in gym.registry:
        gym.register(
            AGENT_SLOT_GYM_ID,
            entry_point=_single_agent_slot_env,
            vector_entry_point=make_agent_slot_vector_env,
            order_enforce=False,
            disable_env_checker=True,
        )


_register_gym()


def register() -> tuple[str, str]:
    """Register both env creators with ``ray.tune`` (idempotent; optional).

    Not needed for the agent-slot env: :data:`AGENT_SLOT_ENV` is a Gymnasium id
    that resolves in every process. Registers the plain id
    :data:`AGENT_SLOT_GYM_ID` and :data:`MULTI_AGENT_ENV` with ``ray.tune`` (for
    the session's Ray instance only: a checkpoint restored in a new process needs
    it again for these two names, not for :data:`AGENT_SLOT_ENV`).

    Returns:
        The names registered, ``(AGENT_SLOT_GYM_ID, MULTI_AGENT_ENV)``.
    """
    from ray.tune.registry import register_env

    register_env(AGENT_SLOT_GYM_ID, make_agent_slot_env)
    register_env(MULTI_AGENT_ENV, make_multi_agent_env)
    return AGENT_SLOT_GYM_ID, MULTI_AGENT_ENV


def check_config(config: Any) -> Any:
    """Check, at the driver, the env runner settings of an agent-slot config.

    RLlib builds the env only in its env runners; with the wrong settings they
    fail there, and the driver then reports an ``IndexError`` from RLlib's space
    inference. This names the settings before any env runner starts. Configs of
    other envs pass unchanged.

    Args:
        config: An ``AlgorithmConfig``.

    Returns:
        ``config``, for chaining.

    Raises:
        ValueError: If ``config.env`` is the agent-slot env and
            ``gym_env_vectorize_mode`` is not ``"vector_entry_point"`` or
            ``num_envs_per_env_runner`` is not a positive multiple of ``n_agents``
            (each named, with the setting to write).
    """
    if config.env not in _SLOT_NAMES:
        return config
    mode = config.gym_env_vectorize_mode
    mode = getattr(mode, "value", mode)
    problems = []
    if str(mode).lower() != "vector_entry_point":
        problems.append(f"gym_env_vectorize_mode is {mode!r}, not 'vector_entry_point'")
    env_config = dict(config.env_config or {})
    n = check_int("n_agents", env_config.get("n_agents", _default_n_agents()))
    num_envs = config.num_envs_per_env_runner
    if not isinstance(num_envs, int) or num_envs < n or num_envs % n:
        problems.append(
            f"num_envs_per_env_runner is {num_envs!r}, not a positive multiple of "
            f"n_agents ({n}): one slot per agent of whole swarms"
        )
    if problems:
        raise ValueError(
            f"{config.env} needs other env runner settings: {'; '.join(problems)}. "
            f"Set {_RUNNER_HINT}"
        )
    return config


def build_algo(config: Any) -> Any:
    """:func:`check_config`, then ``config.build_algo()``.

    Raises:
        ValueError: From :func:`check_config`, before RLlib starts its env runners.
    """
    return check_config(config).build_algo()


def agent_slot_config(
    config: Any,
    *,
    n_swarms: int = 1,
    features: str = "raw",
    normalize_obs: bool = False,
    **env_kwargs: Any,
) -> Any:
    """Point an RLlib ``AlgorithmConfig`` at the agent-slot env of B swarms.

    Checks the keywords by building the env once, and sets
    ``environment(AGENT_SLOT_ENV, env_config=..., normalize_actions=False,
    clip_actions=False)`` (the env clips its [−1, 1] actions itself) and ``env_runners(
    num_envs_per_env_runner=B·N, gym_env_vectorize_mode="vector_entry_point")``:
    each env runner steps B swarms of N agents as B·N slots.

    Args:
        config: An ``AlgorithmConfig`` (e.g. ``PPOConfig()``); modified in place.
        n_swarms: B, swarms per env runner.
        features: ``"raw"`` or ``"log"`` observations (see :func:`feature_map`).
        normalize_obs: Scale observations onto [−1, 1] by their bounds.
        **env_kwargs: The coverage task's keywords, ``reward`` and ``slot_infos``.

    Returns:
        ``config``, for chaining.

    Raises:
        ValueError, TypeError: On a bad keyword, from the env itself.
    """
    env_config = {**env_kwargs, "features": features, "normalize_obs": normalize_obs}
    probe = AgentSlotVectorEnv(n_swarms, **env_kwargs)
    feature_map(probe, features, normalize_obs)  # validates features
    # The env takes [-1, 1] actions and clips them itself, so RLlib's per-slot
    # unsquash/clip connector (a deepcopy and a tree map per slot and step: a third
    # of the sampling time at N = 3000) is switched off; the env sees the same values.
    config.environment(
        AGENT_SLOT_ENV,
        env_config=env_config,
        normalize_actions=False,
        clip_actions=False,
    )
    config.env_runners(
        num_envs_per_env_runner=probe.num_envs,
        gym_env_vectorize_mode="vector_entry_point",
    )
    return check_config(config)


def multi_agent_config(config: Any, **env_kwargs: Any) -> Any:
    """Point an RLlib ``AlgorithmConfig`` at the multi-agent env, one shared module.

    Every agent maps to the module ``"shared"``; steps are counted per agent
    (``count_steps_by="agent_steps"``), as on the agent-slot path.

    Returns:
        ``config``, for chaining.
    """
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    register()
    config.environment(MULTI_AGENT_ENV, env_config=dict(env_kwargs))
    config.multi_agent(
        policies={"shared"},
        policy_mapping_fn=_shared_policy,
        count_steps_by="agent_steps",
    )
    config.rl_module(
        rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()})
    )
    return config


def _shared_policy(agent_id: Any, episode: Any, **kwargs: Any) -> str:
    return "shared"


def policy_from_module(
    module: Any,
    env: AgentSlotVectorEnv,
    *,
    name: str = "rllib",
    features: str = "raw",
    normalize_obs: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    info: Mapping[str, Any] | None = None,
) -> MLPPolicy:
    """The numpy :class:`~swarm_envs.policies.MLPPolicy` of an RLlib PPO module.

    Reads the actor path of RLlib's default PPO torch module (MLP encoder, then
    the policy head; with a state-dependent log std the head's first m outputs
    are the Gaussian mean) and folds in the observation map of
    :func:`feature_map`. The result reproduces the module's deterministic action
    (its mean, clipped to [−1, 1] as the env does) mapped
    onto the env's physical bounds; ``MLPPolicy.save`` writes the ``.npz`` that
    ``swarm-envs benchmark`` and ``MLPPolicy.load`` read.

    Args:
        module: A ``DefaultPPOTorchRLModule`` (e.g. ``algo.get_module()``).
        env: The agent-slot env it was trained on (layout and bounds).
        name: The policy's name.
        features: The ``features`` it was trained with.
        normalize_obs: Whether it was trained with ``normalize_obs``.
        env_kwargs: Env settings to store with the policy.
        info: Training record to store with the policy.

    Raises:
        ValueError: If the module is not a plain MLP actor of the env's sizes.
    """
    import torch

    encoder = module.encoder
    actor = getattr(encoder, "actor_encoder", None) or encoder.encoder
    layers: list[Any] = [*actor.net.mlp, *module.pi.net.mlp]
    weights: list[NDArray] = []
    biases: list[NDArray] = []
    acts: set[str] = set()
    for layer in layers:
        if isinstance(layer, torch.nn.Linear):
            weights.append(layer.weight.detach().cpu().double().numpy().T.copy())
            biases.append(layer.bias.detach().cpu().double().numpy().copy())
        elif not isinstance(layer, torch.nn.Identity):
            acts.add(type(layer).__name__.lower())
    if len(acts) > 1:
        raise ValueError(f"mixed activations {sorted(acts)} are not supported")
    m = env.single_action_space.shape[0]
    out = weights[-1].shape[1]
    if out == 2 * m:  # (mean, log std) head: keep the mean
        weights[-1], biases[-1] = weights[-1][:, :m], biases[-1][:m]
    elif out != m:
        raise ValueError(f"policy head has {out} outputs, expected {m} or {2 * m}")
    activation = acts.pop() if acts else "identity"
    mean, std, _ = feature_map(env, features, normalize_obs)
    task = env.task
    return MLPPolicy(
        weights,
        biases,
        activation,
        task.act_low,
        task.act_high,
        mean,
        std,
        1.0,
        observations=env.observations,
        controls=env.controls,
        dim=env.dim,
        env_kwargs=dict(env_kwargs or {}),
        info=dict(info or {}),
        name=name,
        features=features,
    )
