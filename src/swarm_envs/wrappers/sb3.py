"""Stable-Baselines3 helpers: the log-feature wrapper and SB3 → numpy policy export.

Training-time halves of what the shipped numpy policies do at inference:
:class:`LogFeatures` feeds the network log F and ∇F/F (the transform
:func:`~swarm_envs.policies.learned.log_features` that :class:`MLPPolicy` applies
with ``features="log"``), and :func:`build_policy` / :func:`export_policy` turn a
trained SB3 PPO policy into an :class:`~swarm_envs.policies.MLPPolicy` (``.npz``).
:class:`RandomFieldVecEnv` trains one policy on a stream of seeded random fields
(several at once, a fresh draw every episode), so that it learns a law of the field
rather than a lookup table of one. Needs the ``baselines`` extra (stable-baselines3, torch).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from swarm_envs.core.domain import Box
from swarm_envs.core.fields import random_field
from swarm_envs.policies.laws import split_observation
from swarm_envs.policies.learned import (
    MLPPolicy,
    field_min_of,
    log_features,
    log_features_column,
    log_rel_features,
    residual_law,
)
from swarm_envs.tasks.base import check_action_array, reset_needed, task_of

__all__ = [
    "LogActions",
    "LogFeatures",
    "RandomFieldVecEnv",
    "ResidualActions",
    "build_policy",
    "export_policy",
    "mlp_from_sb3",
]

#: Attributes forwarded to the first sub-env (layout and bounds are the same in all).
_FORWARD = (
    "controls",
    "observations",
    "dim",
    "n_agents",
    "d_max",
    "v_max",
    "h_max",
    "k",
    "dt",
    "max_steps",
    "normalize_actions",
    "physical_actions",
)


class LogFeatures(VecEnvWrapper):
    """Feed the network log F and ∇F/F instead of F and ∇F (``features: log``).

    With ``relative=True`` (``features: log_rel``) the field input is log(F / f_min)
    with f_min the minimum of each slot's own field (:func:`field_min_of`; a
    :class:`RandomFieldVecEnv` gives one per slot, ``slot_f_min``), the number the
    analytic laws are given. Terminal observations use the f_min of the field they
    were observed on (the sub-env may be rebuilt on a new field at an episode end).

    The same transform is stored in the exported policy (``MLPPolicy.features``), so
    the shipped numpy policy sees exactly what the trained network saw.
    """

    def __init__(self, venv: Any, relative: bool = False) -> None:
        self.relative = bool(relative)
        self._f_prev: np.ndarray | None = None
        lo, hi = (
            venv.observation_space.low.astype(np.float64),
            venv.observation_space.high.astype(np.float64),
        )
        obs_names, dim = venv.observations, venv.dim
        self._obs_names, self._dim = tuple(obs_names), int(dim)
        f_col = log_features_column(obs_names, dim)
        new_lo, new_hi = (
            log_features(lo, obs_names, dim),
            log_features(hi, obs_names, dim),
        )
        j = 0
        for name in obs_names:  # |∇F / F| ≤ max|∇F| / min F
            if name == "gradient":
                g = (
                    max(np.abs(lo[j : j + dim]).max(), np.abs(hi[j : j + dim]).max())
                    / lo[f_col]
                )
                new_lo[j : j + dim], new_hi[j : j + dim] = -g, g
            j += dim if name == "gradient" else 1
        if self.relative:  # 0 ≤ log(F / f_min) ≤ log(max F / min F)
            new_lo[f_col], new_hi[f_col] = 0.0, new_hi[f_col] - new_lo[f_col]
        space = gym.spaces.Box(
            new_lo.astype(np.float32), new_hi.astype(np.float32), dtype=np.float32
        )
        super().__init__(venv, observation_space=space)

    def slot_f_min(self) -> np.ndarray:
        """Field minimum of every slot now, (num_envs,)."""
        per_slot = getattr(self.venv, "slot_f_min", None)
        if callable(per_slot):
            return np.asarray(per_slot(), dtype=np.float64)
        return np.full(self.num_envs, field_min_of(task_of(self.venv)[0]))

    def _tf(self, obs: Any, f_min: Any = None) -> np.ndarray:
        """The transform of (num_envs, k) observations (``f_min``: the slots' now)."""
        o = np.asarray(obs)
        if not self.relative:
            return log_features(o, self._obs_names, self._dim).astype(np.float32)
        f = self.slot_f_min() if f_min is None else f_min
        return log_rel_features(o, self._obs_names, self._dim, f).astype(np.float32)

    def reset(self) -> np.ndarray:
        """Reset and transform the observations."""
        return self._tf(self.venv.reset())

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the slots' fields (for terminal observations) and step."""
        if self.relative:
            self._f_prev = self.slot_f_min()
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        """Step and transform the observations (terminal ones too)."""
        obs, rew, done, infos = self.venv.step_wait()
        for i, info in enumerate(infos):
            if "terminal_observation" in info:
                o = np.asarray(info["terminal_observation"])[None]
                f = None if self._f_prev is None else self._f_prev[i : i + 1]
                info["terminal_observation"] = self._tf(
                    o, f if self.relative else None
                )[0]
        return self._tf(obs), rew, done, infos


class LogActions(VecEnvWrapper):
    """The network's action u ∈ [−1, 1] as a fraction exp(k(u − 1)) of the bounds.

    Training half of ``MLPPolicy(output="log")``: the env (normalised actions, as
    ``AgentVecEnv``) receives 2·exp(k(u − 1)) − 1, i.e. the physical action
    low + (high − low)·exp(k(u − 1)). With ``log_rel`` features a network without a
    hidden layer is then log D = log d_max + k(w·u + b − 1), a power law of F/f_min,
    which holds the diffusion law (w·u + b = 1 − u/(2k)).

    Args:
        venv: The env (normalised actions in [−1, 1]).
        scale: k > 0.
    """

    def __init__(self, venv: Any, scale: float) -> None:
        k = float(scale)
        if not np.isfinite(k) or k <= 0:
            raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
        self.scale = k
        super().__init__(venv)

    def to_env(self, actions: np.ndarray) -> np.ndarray:
        """Network actions -> the env's normalised actions."""
        u = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        return (2.0 * np.exp(self.scale * (u - 1.0)) - 1.0).astype(np.float32)

    def reset(self) -> Any:
        """Reset the env."""
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        """Step with the mapped actions."""
        self.venv.step_async(self.to_env(actions))

    def step_wait(self) -> Any:
        """Step the env."""
        return self.venv.step_wait()


class ResidualActions(VecEnvWrapper):
    """Residual policy learning: the network's action corrects an analytic law.

    Residual policy learning (Silver et al. 2018, arXiv:1812.06298): the slot's
    action is u = clip(u_law(obs) + r, −1, 1), where u_law is the law's physical
    action normalised by the env's bounds and r ∈ [−bound, bound] the network's
    output. With the network's last layer at zero, training starts at the law. Wrap
    the raw :class:`~swarm_envs.wrappers.AgentVecEnv` (below :class:`LogFeatures`):
    the law reads the raw observations of the step. The exported
    :class:`~swarm_envs.policies.MLPPolicy` with the same ``residual_of`` computes
    the same action (:meth:`compose`).

    With ``residual_of["window"] = w`` the residual acts while t/T < w only, and
    training episodes are cut there (a curriculum on time): after the first
    ⌈w · max_steps⌉ steps every slot is truncated (``TimeLimit.truncated``, with its
    ``terminal_observation``) and the swarms start a new episode, so every rollout
    is spent on the transient the residual shapes, and the time observation keeps
    its meaning (t over the full episode T).

    Args:
        venv: The agent-slot VecEnv (normalised actions).
        residual_of: ``{"law": name, "params": {...}, "bound": R}``, optionally
            ``"window": w`` (see :func:`~swarm_envs.policies.learned.residual_law`).
    """

    def __init__(self, venv: Any, residual_of: dict[str, Any]) -> None:
        self.residual_of = dict(residual_of)
        self.law = residual_law(
            self.residual_of, venv.observations, venv.controls, venv.dim
        )
        self.bound = float(self.residual_of["bound"])
        m = venv.action_space.shape[0]
        space = gym.spaces.Box(-self.bound, self.bound, (m,), dtype=np.float32)
        super().__init__(venv, action_space=space)
        self._normalize = venv.normalize_actions  # physical → [−1, 1], clipped
        self._obs: np.ndarray | None = None
        window = self.residual_of.get("window")
        #: Steps of a training episode (the env's own length without a window).
        self.episode_steps = (
            int(venv.max_steps)
            if window is None
            else min(int(np.ceil(window * venv.max_steps)), int(venv.max_steps))
        )
        self._t = 0

    def compose(self, obs: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """Normalised actions clip(u_law(obs) + clip(r, ±bound), −1, 1)."""
        r = np.clip(np.asarray(residual, dtype=np.float32), -self.bound, self.bound)
        window = self.residual_of.get("window")
        if window is not None:
            t = split_observation(np.asarray(obs), self.law.observations, self.law.dim)
            r = r * (t["time"] < window)[..., None]
        base = self._normalize(self.law(np.asarray(obs)))
        return np.clip(base + r, -1.0, 1.0).astype(np.float32)

    def reset(self) -> np.ndarray:
        """Reset; keep the raw observations for the law."""
        self._obs = np.asarray(self.venv.reset())
        self._t = 0
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        """Add the law's action to the network's residual, then step."""
        if self._obs is None:
            raise reset_needed()
        self.venv.step_async(self.compose(self._obs, actions))

    def step_wait(self) -> Any:
        """Step; keep the raw observations (after an auto-reset: the new ones)."""
        obs, rew, done, infos = self.venv.step_wait()
        self._t = 0 if np.all(done) else self._t + 1
        if self._t == self.episode_steps:  # end of the window: cut the episode here
            last = np.asarray(obs)
            obs = self.venv.reset()
            done = np.ones_like(done, dtype=bool)
            infos = [
                {
                    **info,
                    "terminal_observation": last[i],
                    "TimeLimit.truncated": True,
                }
                for i, info in enumerate(infos)
            ]
            self._t = 0
        self._obs = np.asarray(obs)
        return obs, rew, done, infos


class RandomFieldVecEnv(VecEnv):
    """Parameter-shared training over a stream of seeded random fields.

    ``n_fields`` :class:`~swarm_envs.wrappers.AgentVecEnv` s, each on its own
    :func:`~swarm_envs.core.fields.random_field`, are stacked into one SB3 VecEnv
    (slots field-major: the ``n_swarms · n_agents`` slots of field 0, then field
    1, …). All episodes end together (same ``max_steps``); then every sub-env is
    rebuilt on the next seeds of ``field_seeds`` (shuffled by ``seed``, cycled
    when exhausted) and reset, so each rollout mixes several fields and each
    episode brings new ones. Keep held-out seeds out of ``field_seeds``.

    The observation space is the union of the first fields' spaces; later fields
    may step outside it (SB3 does not clip observations; train with normalised
    observations). Layout attributes (``controls``, ``observations``, ``dim``,
    ``n_agents``, bounds, ``normalize_actions``) come from the sub-envs, and
    ``task`` is the current first sub-env's task (for :func:`task_of`).

    Args:
        n_fields: Fields stepped at once (≥ 1).
        n_swarms: Swarms per field.
        field_seeds: Seeds of the training fields (non-empty, each ≥ 0).
        seed: Seeds the field order and the swarms' generators.
        **kw: :class:`~swarm_envs.CoverageConfig` keywords except ``field``.

    Raises:
        ValueError: ``n_fields`` < 1, empty ``field_seeds`` or a ``field`` keyword.
    """

    def __init__(
        self,
        n_fields: int,
        n_swarms: int = 1,
        field_seeds: Sequence[int] = range(0, 5000),
        seed: int = 0,
        **kw: Any,
    ) -> None:
        if isinstance(n_fields, bool) or not isinstance(n_fields, int | np.integer):
            raise TypeError(f"n_fields must be an integer ≥ 1, got {n_fields!r}")
        if n_fields < 1:
            raise ValueError(f"n_fields must be an integer ≥ 1, got {n_fields}")
        if "field" in kw:
            raise ValueError("RandomFieldVecEnv draws its own fields: drop 'field'")
        seeds = np.asarray(list(field_seeds), dtype=np.int64)
        if seeds.size == 0 or np.any(seeds < 0):
            raise ValueError("field_seeds must be a non-empty list of integers ≥ 0")
        self.n_fields, self.n_swarms_per_field = int(n_fields), int(n_swarms)
        self._kw = kw
        self._rng = np.random.default_rng(seed)
        self._order = self._rng.permutation(seeds)
        self._next = 0
        #: Seeds of every field used so far, in order (the training record).
        self.fields_seen: list[int] = []
        self.envs = [self._build() for _ in range(self.n_fields)]
        #: The first sub-env's task (same layout and bounds as every other).
        self.task = self.envs[0].task
        self._slots = self.envs[0].num_envs
        lo = np.min([e.observation_space.low for e in self.envs], axis=0)
        hi = np.max([e.observation_space.high for e in self.envs], axis=0)
        super().__init__(
            self._slots * self.n_fields,
            gym.spaces.Box(lo, hi, dtype=np.float32),
            self.envs[0].action_space,
        )
        self._actions: np.ndarray | None = None

    def _build(self) -> Any:
        from swarm_envs.wrappers.agent_vec_env import AgentVecEnv

        if self._next == len(self._order):
            self._order, self._next = self._rng.permutation(self._order), 0
        s = int(self._order[self._next])
        self._next += 1
        self.fields_seen.append(s)
        dim = self._kw.get("dim")
        env = AgentVecEnv(
            self.n_swarms_per_field,
            field=random_field(Box.unit(2 if dim is None else dim), seed=s),
            **self._kw,
        )
        env.seed(int(self._rng.integers(2**31)))
        return env

    def __getattr__(self, name: str) -> Any:
        if name in _FORWARD and "envs" in self.__dict__:
            return getattr(self.envs[0], name)
        raise AttributeError(name)

    def slot_f_min(self) -> np.ndarray:
        """Minimum of each slot's current field (:func:`field_min_of`), (num_envs,)."""
        per_field = [field_min_of(e.task) for e in self.envs]
        return np.repeat(np.asarray(per_field, dtype=np.float64), self._slots)

    @property
    def field_seeds_now(self) -> list[int]:
        """Seeds of the fields of the current episode."""
        return self.fields_seen[-self.n_fields :]

    def reset(self) -> np.ndarray:
        """Reset every sub-env (on its current field)."""
        return np.concatenate([e.reset() for e in self.envs])

    def step_async(self, actions: np.ndarray) -> None:
        """Store the slots' actions (num_envs, m)."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every sub-env; at an episode end, move them to new fields."""
        if self._actions is None:
            raise RuntimeError("step_wait() called before step_async()")
        a, self._actions = self._actions, None
        t = self.task
        n = self._slots
        # (every slot checked before any sub-env steps: a refusal changes nothing)
        a = check_action_array(
            a,
            (self.num_envs, t.action_size),
            t.act_layout,
            lambda b, s: f"slot {s} (field {s // n}, slot {s % n} there)",
            batched=False,
            finite=False,
        )[0]
        obs, rew, done, infos = [], [], [], []
        for i, e in enumerate(self.envs):
            e.step_async(a[i * self._slots : (i + 1) * self._slots])
            o, r, d, inf = e.step_wait()
            if d.all():  # episode over: this slot block continues on a new field
                e.close()
                e = self.envs[i] = self._build()
                o = e.reset()
                self.task = self.envs[0].task
            obs.append(o)
            rew.append(r)
            done.append(d)
            infos += inf
        return np.concatenate(obs), np.concatenate(rew), np.concatenate(done), infos

    def close(self) -> None:
        """Close every sub-env."""
        for e in self.envs:
            e.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of the first sub-env, once per requested slot."""
        n = len(list(self._get_indices(indices)))
        return [getattr(self.envs[0], attr_name)] * n

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute on every sub-env."""
        for e in self.envs:
            setattr(e, attr_name, value)

    def env_method(
        self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any
    ) -> list[Any]:
        """Call a method of every sub-env; the first one's result per slot."""
        res = [getattr(e, method_name)(*args, **kwargs) for e in self.envs]
        return [res[0]] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """No slot is a wrapped gymnasium env."""
        return [False] * len(list(self._get_indices(indices)))

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the sub-envs' swarm generators (fields keep their order)."""
        for i, e in enumerate(self.envs):
            e.seed(None if seed is None else int(seed) + i)
        return [seed]


def mlp_from_sb3(model: PPO) -> tuple[list[np.ndarray], list[np.ndarray], str]:
    """Weights (in, out), biases and activation of the policy's actor path."""
    pol = model.policy
    if (
        not pol.share_features_extractor and pol.pi_features_extractor is None
    ):  # pragma: no cover
        raise ValueError("unsupported policy layout")
    weights, biases, acts = [], [], set()
    for layer in pol.mlp_extractor.policy_net:
        if isinstance(layer, torch.nn.Linear):
            weights.append(layer.weight.detach().cpu().numpy().T.copy())
            biases.append(layer.bias.detach().cpu().numpy().copy())
        else:
            acts.add(type(layer).__name__.lower())
    head = pol.action_net
    if not isinstance(head, torch.nn.Linear):
        raise ValueError(f"the action head must be a Linear layer, got {type(head)}")
    weights.append(head.weight.detach().cpu().numpy().T.copy())
    biases.append(head.bias.detach().cpu().numpy().copy())
    if len(acts) > 1:
        raise ValueError(f"mixed activations {acts} are not supported")
    act = acts.pop() if acts else "identity"
    return weights, biases, {"tanh": "tanh", "relu": "relu"}.get(act, act)


def build_policy(
    model: PPO,
    vecnormalize: VecNormalize | None,
    swarm_env: Any,
    name: str,
    env_kwargs: dict[str, Any],
    info: dict[str, Any],
    features: str = "raw",
    output: str = "linear",
    output_scale: float = 1.0,
    residual_of: dict[str, Any] | None = None,
) -> MLPPolicy:
    """The numpy policy equivalent to ``model`` (with ``vecnormalize``'s obs stats).

    ``residual_of``: the base law of a model trained under :class:`ResidualActions`.
    """
    weights, biases, act = mlp_from_sb3(model)
    mean = std = None
    clip = 10.0
    if vecnormalize is not None:
        rms = vecnormalize.obs_rms
        if isinstance(rms, dict):
            raise ValueError("dict observation spaces are not supported by the export")
        mean = rms.mean.astype(np.float64)
        std = np.sqrt(rms.var + vecnormalize.epsilon)
        clip = float(vecnormalize.clip_obs)
    task, _ = task_of(swarm_env)
    low = task.act_layout.low.astype(np.float64)
    high = task.act_layout.high.astype(np.float64)
    return MLPPolicy(
        weights,
        biases,
        act,
        low,
        high,
        mean,
        std,
        clip,
        observations=swarm_env.observations,
        controls=swarm_env.controls,
        dim=swarm_env.dim,
        env_kwargs=env_kwargs,
        info=info,
        name=name,
        features=features,
        output=output,
        output_scale=output_scale,
        residual_of=residual_of,
    )


def export_policy(
    model: PPO,
    vecnormalize: VecNormalize | None,
    swarm_env: Any,
    path: str | Path,
    name: str,
    env_kwargs: dict[str, Any],
    info: dict[str, Any],
    features: str = "raw",
    output: str = "linear",
    output_scale: float = 1.0,
    residual_of: dict[str, Any] | None = None,
) -> MLPPolicy:
    """Build the numpy policy, save it to ``path`` and return it."""
    pol = build_policy(
        model,
        vecnormalize,
        swarm_env,
        name,
        env_kwargs,
        info,
        features,
        output=output,
        output_scale=output_scale,
        residual_of=residual_of,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pol.save(path)
    return pol
