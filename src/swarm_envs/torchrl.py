"""Native TorchRL environment: B whole swarms as one batch of tensors.

:func:`make_env` returns a TorchRL :class:`~torchrl.envs.EnvBase` that steps B
independent swarms of N agents with one call of the task's batched numpy simulator
(no Python loop over swarms or agents) and exchanges tensors with TorchRL through
``torch.from_numpy`` (no copy of observations, per-agent rewards or actions on the
CPU).

Tensordict layout (B swarms, N agents, k observation and m action numbers; N is the
task's ``n_rows``: the graph task's ``action_mode="node"`` has one row per node)::

    "agents":                          batch_size [B, N]
        "observation"  [B, N, k] float32   bounds of the task's observation layout
        "action"       [B, N, m] float32   physical bounds, or [−1, 1] if normalised
        "reward"       [B, N, 1] float32   per-agent difference reward, or the team
                                           reward broadcast to every agent
        "done" / "terminated" / "truncated"  [B, N, 1] bool
    "state"            [B, n_cells + 1] float32   ``task.global_state()``: the swarm's
                                                  fractions on the metric cells (or
                                                  nodes) and t/T, for centralised
                                                  critics
    "done" / "terminated" / "truncated"  [B, 1] bool

Done flags come from the task (``truncated``, ``terminated``): a coverage swarm is
never terminated, and all its agents are truncated after ``max_steps``.
Resets follow TorchRL's protocol: ``reset()`` with ``"_reset"`` masks (at the root
[B, 1] or in ``"agents"`` [B, N, 1]) resets only those swarms, so collectors and
``env.rollout(break_when_any_done=False)`` continue the other swarms.

Randomness: one ``numpy.random.Generator`` per env, made by ``env.set_seed(s)`` exactly
as Gymnasium seeds its envs (``gymnasium.utils.seeding.np_random(s)``), so for the same
seed, actions and ``version`` the trajectory equals
``gymnasium.make_vec("swarm_envs/Coverage-v2", num_envs=B)`` (``Coverage-v0`` with
``version=0``; ``GraphCoverage-v0``) after ``reset(seed=s)``.

Bad actions (NaN, inf, a wrong shape) raise the task's ``ValueError``, the same as
every other face, before any state changes; finite out-of-range actions are clipped.

Devices: the simulator is numpy on the CPU. With ``device="cpu"`` (the default) no
tensor is copied; another device costs one host↔device copy of the observations,
rewards, state (to the device) and actions (back) per step, in :meth:`_to_torch` and
:meth:`_to_numpy`, which is the only place a GPU simulator would plug in.

Example:
    >>> from swarm_envs.torchrl import make_env
    >>> env = make_env(num_envs=8, n_agents=3000)  # doctest: +SKIP
    >>> td = env.rollout(100)                      # doctest: +SKIP
    >>> td["next", "agents", "reward"].shape       # doctest: +SKIP
    torch.Size([8, 100, 3000, 1])
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from swarm_envs.core.validate import check_choice, check_float
from swarm_envs.tasks.base import Task
from swarm_envs.tasks.config import TaskConfig

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase, RewardScaling, Transform, TransformedEnv
except ImportError as e:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "swarm_envs.torchrl needs torch, tensordict and torchrl: "
        "pip install torch==2.13.0 'swarm-envs[torchrl]'"
    ) from e

__all__ = [
    "DEFAULT_VERSIONS",
    "TASKS",
    "LogField",
    "SwarmTorchEnv",
    "evaluate_policy",
    "log_field_scaling",
    "make_env",
]

#: Task names accepted by :func:`make_env`.
TASKS = ("coverage", "graph_coverage")
#: The env id version whose defaults :func:`make_env` uses when neither ``config``
#: nor ``version`` is given: ``Coverage-v2`` (the per-agent difference reward, the
#: one stock learners train on, as on every per-agent face); the graph task's v0
#: (its v1 changes the action layout to one row per node).
DEFAULT_VERSIONS = {"coverage": 2, "graph_coverage": 0}


class SwarmTorchEnv(EnvBase):
    """B swarms of a batched swarm task as one TorchRL environment.

    Build it with :func:`make_env`. See the module docstring for the tensordict
    layout, resets and seeding.

    Args:
        task: A batched task (``CoverageTask``, ``GraphCoverageTask``) with
            B = ``task.n_swarms``.
        device: Torch device of the tensors (the simulator stays on the CPU).
        normalize_actions: Actions in [−1, 1] per component, mapped affinely onto
            the physical bounds (the convention of the package's RL adapters);
            otherwise actions are physical.
    """

    group = "agents"

    def __init__(
        self,
        task: Task,
        device: str | torch.device = "cpu",
        normalize_actions: bool = False,
    ) -> None:
        self.task = task
        self.normalize_actions = bool(normalize_actions)
        b, n = int(task.n_swarms), int(task.n_rows)
        super().__init__(device=device, batch_size=torch.Size([b]))
        #: Rows of the "agents" group: the agents (or the graph's nodes in the
        #: graph task's node action mode).
        self.n_agents = n
        self.rng, _ = seeding.np_random(None)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        t = self.task
        b, n = self.batch_size[0], self.n_agents
        dev = self.device
        f32 = torch.float32
        k = int(np.asarray(t.obs_low).size)
        m = int(np.asarray(t.act_low).size)
        if self.normalize_actions:
            a_lo, a_hi = -torch.ones(m), torch.ones(m)
        else:
            a_lo = torch.as_tensor(np.asarray(t.act_low), dtype=f32)
            a_hi = torch.as_tensor(np.asarray(t.act_high), dtype=f32)
        o_lo = torch.as_tensor(np.asarray(t.obs_low), dtype=f32)
        o_hi = torch.as_tensor(np.asarray(t.obs_high), dtype=f32)
        n_state = int(t.fractions.shape[-1]) + 1

        def flags(shape: tuple[int, ...]) -> Composite:
            return Composite(
                {
                    key: Categorical(2, (*shape, 1), dtype=torch.bool, device=dev)
                    for key in ("done", "terminated", "truncated")
                },
                shape=shape,
                device=dev,
            )

        self.full_observation_spec = Composite(
            {
                self.group: Composite(
                    {
                        "observation": Bounded(
                            o_lo.expand(b, n, k), o_hi.expand(b, n, k), (b, n, k),
                            dtype=f32, device=dev,
                        )
                    },
                    shape=(b, n),
                    device=dev,
                ),
                "state": Bounded(0.0, 1.0, (b, n_state), dtype=f32, device=dev),
            },
            shape=(b,),
            device=dev,
        )  # fmt: skip
        self.full_action_spec = Composite(
            {
                self.group: Composite(
                    {
                        "action": Bounded(
                            a_lo.expand(b, n, m), a_hi.expand(b, n, m), (b, n, m),
                            dtype=f32, device=dev,
                        )
                    },
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )  # fmt: skip
        self.full_reward_spec = Composite(
            {
                self.group: Composite(
                    {"reward": Unbounded((b, n, 1), dtype=f32, device=dev)},
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )
        done = flags((b,))
        done[self.group] = flags((b, n))
        self.full_done_spec = done

    # -------------------------------------------------------------- plumbing
    def _to_torch(self, x: NDArray) -> torch.Tensor:
        """Array -> tensor without a copy on the CPU (the device seam)."""
        t = torch.from_numpy(x)
        return t if self.device == t.device else t.to(self.device)

    def _to_numpy(self, x: torch.Tensor) -> NDArray:
        """Tensor -> numpy without a copy on the CPU (the device seam)."""
        return x.detach().cpu().numpy()

    def _output(self, rewards: bool) -> TensorDictBase:
        """The tensordict of the current state of every swarm."""
        t = self.task
        b, n = self.batch_size[0], self.n_agents
        state = t.global_state()
        trunc = self._to_torch(np.asarray(t.truncated, dtype=bool).reshape(b, 1))
        term = self._to_torch(np.asarray(t.terminated, dtype=bool).reshape(b, 1))
        done = trunc | term
        agents: dict[str, torch.Tensor] = {
            "observation": self._to_torch(t.observe()),
            "done": done.unsqueeze(1).expand(b, n, 1).clone(),
            "terminated": term.unsqueeze(1).expand(b, n, 1).clone(),
            "truncated": trunc.unsqueeze(1).expand(b, n, 1).clone(),
        }
        if rewards:
            if t.agent_reward_mode:
                r = np.asarray(t.agent_rewards(), dtype=np.float32)
            else:
                team = np.asarray(t.team_rewards(), dtype=np.float32)
                r = np.repeat(team[:, None], n, axis=1)
            agents["reward"] = self._to_torch(r[..., None])
        return TensorDict(
            {
                self.group: TensorDict(agents, batch_size=(b, n), device=self.device),
                "state": self._to_torch(state),
                "done": done,
                "terminated": term,
                "truncated": trunc,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _reset_mask(self, tensordict: TensorDictBase | None) -> NDArray | None:
        """Swarms to reset from the ``"_reset"`` entries (None: all of them)."""
        if tensordict is None:
            return None
        mask: NDArray[np.bool_] | None = None
        root = tensordict.get("_reset", None)
        if root is not None:
            mask = np.asarray(
                self._to_numpy(root).reshape(self.batch_size[0], -1).any(-1),
                dtype=np.bool_,
            )
        grp = tensordict.get((self.group, "_reset"), None)
        if grp is not None:
            g = np.asarray(
                self._to_numpy(grp).reshape(self.batch_size[0], -1).any(-1),
                dtype=np.bool_,
            )
            mask = g if mask is None else mask | g
        return mask

    # -------------------------------------------------------------- EnvBase
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any):
        mask = self._reset_mask(tensordict)
        if mask is None or mask.all():
            self.task.reset(self.rng)
        elif mask.any():
            self.task.reset(self.rng, swarms=np.flatnonzero(mask))
        return self._output(rewards=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._to_numpy(tensordict.get((self.group, "action")))
        self.task.act(self.rng, action, batched=True, normalized=self.normalize_actions)
        return self._output(rewards=True)

    def _set_seed(self, seed: int | None) -> None:
        self.rng, _ = seeding.np_random(seed)

    def __repr__(self) -> str:
        desc = getattr(self.task, "describe", lambda: "")()
        return (
            f"SwarmTorchEnv(batch_size={list(self.batch_size)}, "
            f"normalize_actions={self.normalize_actions}, {desc})"
        )


def log_field_scaling(env: SwarmTorchEnv) -> tuple[int, float, float]:
    """Column of F and the centre and half-width of log F over its bounds.

    Raises:
        ValueError: If the env's observations have no field value.
    """
    names = tuple(env.task.observations)
    if "field" not in names:
        raise ValueError(
            f"log_features needs a 'field' observation, the layout is {list(names)}"
        )
    dim = int(getattr(env.task, "dim", 1))
    col = 0
    for name in names[: names.index("field")]:
        col += dim if name == "gradient" else 1
    lo = math.log(float(env.task.obs_low[col]))
    hi = math.log(float(env.task.obs_high[col]))
    return col, 0.5 * (lo + hi), max(0.5 * (hi - lo), 1e-6)


class LogField(Transform):
    """Observation transform: F -> (log F − centre) / half-width, ∇F -> ∇F / F.

    The scaled log lies in [−1, 1] over the field's bounds, so a small MLP sees the
    steep part of the law c/√F spread over its input range. It is the ``"log"``
    feature transform of :class:`~swarm_envs.policies.MLPPolicy` followed by a fixed
    normalisation, so an exported actor reproduces it without torch.

    Args:
        column: Column of F in the observation.
        centre: Centre of log F over its bounds.
        half_width: Half-width of log F over its bounds.
        gradient: Columns of ∇F (divided by F), or None.
        key: The observation key.
    """

    def __init__(
        self,
        column: int,
        centre: float,
        half_width: float,
        gradient: slice | None = None,
        key: tuple[str, str] = ("agents", "observation"),
    ) -> None:
        super().__init__(in_keys=[key], out_keys=[key])
        self.column = int(column)
        self.centre = float(centre)
        self.half_width = float(half_width)
        self.gradient = gradient

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        f = obs[..., self.column]
        out = obs.clone()
        out[..., self.column] = (torch.log(f) - self.centre) / self.half_width
        if self.gradient is not None:
            out[..., self.gradient] = obs[..., self.gradient] / f.unsqueeze(-1)
        return out

    def _reset(self, tensordict: Any, tensordict_reset: Any) -> Any:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The observation bounds after the transform.

        F's column gets the transform of F's bounds, computed in float32 like the
        data (rounding is monotone, so transformed observations stay inside); ∇F/F
        gets ±max|∇F| / min F, one float32 step wider.
        """
        spec = observation_spec[self.in_keys[0]]
        low, high = spec.space.low.clone(), spec.space.high.clone()
        c = self.column
        low[..., c] = (
            torch.log(spec.space.low[..., c]) - self.centre
        ) / self.half_width
        high[..., c] = (
            torch.log(spec.space.high[..., c]) - self.centre
        ) / self.half_width
        if self.gradient is not None:
            f_lo = spec.space.low[..., c].unsqueeze(-1)
            bound = spec.space.high[..., self.gradient].abs() / f_lo
            bound = torch.nextafter(bound, torch.full_like(bound, torch.inf))
            low[..., self.gradient], high[..., self.gradient] = -bound, bound
        spec.space.low, spec.space.high = low, high
        return observation_spec


def make_env(
    num_envs: int = 1,
    task: str = "coverage",
    device: str | torch.device = "cpu",
    *,
    config: Any = None,
    version: int | None = None,
    normalize_actions: bool = False,
    seed: int | None = None,
    features: str = "raw",
    reward_scale: float | None = None,
    **kwargs: Any,
) -> Any:
    """A native TorchRL env of ``num_envs`` swarms of a task.

    Args:
        num_envs: B, the number of independent swarms (the env's batch size).
        task: One of :data:`TASKS`.
        device: Torch device of the tensors (see the module docstring).
        config: A task config (``CoverageConfig``, ``GraphCoverageConfig``) or a
            mapping of its fields; keywords override it.
        version: The env id version whose defaults the keywords override when
            ``config`` is None (``version=2`` is ``Coverage-v2``'s); default
            :data:`DEFAULT_VERSIONS` (``Coverage-v2``: the per-agent difference
            reward). ``version=0`` gives the settings (and team reward) this
            function used before.
        normalize_actions: Actions in [−1, 1] (see :class:`SwarmTorchEnv`).
        seed: Seed of the env's generator (``env.set_seed`` later reseeds it).
        features: ``"raw"`` (the task's observations) or ``"log"``: F replaced
            by its log scaled onto [−1, 1] over F's bounds, ∇F by ∇F/F
            (:class:`LogField`), for learners whose inputs should be O(1).
        reward_scale: Multiply the agents' rewards by this (TorchRL's
            ``RewardScaling``); None: unscaled.
        **kwargs: The task's keywords (``n_agents``, ``field``, ``dim``,
            ``controls``, ``observations``, ``reward``, ``max_steps``, ...).

    Returns:
        The env, not yet reset: a :class:`SwarmTorchEnv`, or with ``features="log"``
        or a ``reward_scale`` a ``TransformedEnv`` over one.

    Raises:
        ValueError: On an unknown task or a bad task value (from the task), an
            unknown ``features``, or a ``reward_scale`` that is not finite and > 0.
        TypeError: On a misspelt keyword or a config of the wrong kind.
    """
    from swarm_envs.tasks import make_task

    check_choice("task", task, TASKS)
    if config is not None and not isinstance(config, Mapping | TaskConfig):
        raise TypeError(
            f"config must be a task config or a mapping, got {type(config).__name__}"
        )
    check_choice("features", features, ("raw", "log"))
    if reward_scale is not None:
        reward_scale = check_float("reward_scale", reward_scale)
    if version is None:
        version = DEFAULT_VERSIONS[task]
    swarms = make_task(task, num_envs, config=config, version=version, **kwargs)
    env = SwarmTorchEnv(swarms, device=device, normalize_actions=normalize_actions)
    if seed is not None:
        env.set_seed(seed)
    transforms: list[Transform] = []
    if features == "log":
        transforms.append(_log_field(env))
    if reward_scale is not None:
        key = (SwarmTorchEnv.group, "reward")
        transforms.append(RewardScaling(0.0, reward_scale, in_keys=[key]))
    if not transforms:
        return env
    out = TransformedEnv(env)
    for tf in transforms:
        out.append_transform(tf)
    return out


def _log_field(env: SwarmTorchEnv) -> LogField:
    """The :class:`LogField` transform of an env's observation layout."""
    col, centre, half = log_field_scaling(env)
    names = tuple(env.task.observations)
    grad = None
    if "gradient" in names:
        dim = int(getattr(env.task, "dim", 1))
        j = sum(dim if n == "gradient" else 1 for n in names[: names.index("gradient")])
        grad = slice(j, j + dim)
    return LogField(col, centre, half, grad)


def evaluate_policy(
    policy: Any,
    num_envs: int = 4,
    seed: int = 10_000,
    **kwargs: Any,
) -> dict[str, float]:
    """Final distance of a TorchRL policy, the diffusion law and random actions.

    Each runs one whole episode on the same ``num_envs`` coverage swarms (built by
    :func:`make_env` from ``kwargs``, seeded with ``seed``): the policy with
    deterministic actions (TorchRL's ``ExplorationType.DETERMINISTIC``), again with
    its sampled actions (``ExplorationType.RANDOM``: as it acts in training), the
    :class:`~swarm_envs.policies.DiffusionLaw` of the env, and actions drawn
    uniformly from the action box. The distance is the task's coverage distance
    after the last step, averaged over the swarms.

    Args:
        policy: A TorchRL module writing ``("agents", "action")``.
        num_envs: Evaluation swarms.
        seed: Seed of the evaluation swarms (the same for the three).
        **kwargs: :func:`make_env` keywords (the training env's).

    Returns:
        ``policy``, ``policy_sampled``, ``law`` and ``random``: the mean final
        distances, and
        ``halfway``, (policy − law) / (random − law) (≤ 0.5: at most halfway
        from the law's distance to the random policy's).
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    from swarm_envs.policies import DiffusionLaw

    def run(act: Any) -> float:
        env = make_env(num_envs, seed=seed, **kwargs)
        td = env.reset()
        for _ in range(int(env.task.max_steps)):
            td = step_mdp(env.step(act(env, td)))
        return float(np.mean(env.task.distance))

    def learned(env: SwarmTorchEnv, td: TensorDictBase) -> TensorDictBase:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return policy(td)

    def sampled(env: SwarmTorchEnv, td: TensorDictBase) -> TensorDictBase:
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            return policy(td)

    def law(env: SwarmTorchEnv, td: TensorDictBase) -> TensorDictBase:
        t: Any = env.task  # (a coverage task: make_env(task="coverage"))
        fn = DiffusionLaw.from_bounds(
            t.field, d_max=t.d_max, dim=t.dim, observations=t.observations,
            controls=t.controls,
        )  # fmt: skip
        a = fn(t.observe())  # the raw observation (under any feature transform)
        if env.normalize_actions:
            a = env.task.act_layout.normalize(a)
        td["agents", "action"] = torch.as_tensor(np.asarray(a, np.float32))
        return td

    rng = np.random.default_rng(seed)

    def random(env: SwarmTorchEnv, td: TensorDictBase) -> TensorDictBase:
        space = env.full_action_spec["agents", "action"].space
        lo, hi = space.low.numpy(), space.high.numpy()
        td["agents", "action"] = torch.from_numpy(
            rng.uniform(lo, hi).astype(np.float32)
        )
        return td

    out = {"policy": run(learned), "policy_sampled": run(sampled)}
    out["law"], out["random"] = run(law), run(random)
    out["halfway"] = (out["policy"] - out["law"]) / (out["random"] - out["law"])
    return out
