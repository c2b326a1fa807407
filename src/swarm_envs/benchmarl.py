"""BenchMARL tasks over the native TorchRL env (:mod:`swarm_envs.torchrl`).

``SwarmTask.COVERAGE`` and ``SwarmTask.GRAPH_COVERAGE`` plug the swarm envs into
BenchMARL's ``Experiment``: every agent of a swarm (every node, in the graph task's
``action_mode="node"``) is a member of one group ``"agents"``, the swarm's histogram
on the metric cells (or the graph's nodes) plus t/T is the global ``"state"`` a
centralised critic (MAPPO) reads, and BenchMARL's ``num_envs`` swarms are stepped as
one batch. :class:`MeanFieldCriticConfig` is a MAPPO critic with one value per
agent, of its own observation and that state. The defaults are in the
package's YAML (``swarm_envs/conf/benchmarl/<task>.yaml``): the keywords of
:func:`swarm_envs.torchrl.make_env` on top of the task's own defaults, plus
``log_features`` (the policy sees the scaled log of the field, see
:class:`LogField`).

Example:
    >>> from benchmarl.algorithms import MappoConfig
    >>> from benchmarl.experiment import Experiment, ExperimentConfig
    >>> from benchmarl.models import MlpConfig
    >>> from swarm_envs.benchmarl import SwarmTask
    >>> task = SwarmTask.COVERAGE.get_from_yaml()           # doctest: +SKIP
    >>> task.config.update(n_agents=500)                     # doctest: +SKIP
    >>> Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
    ...            model_config=MlpConfig.get_from_yaml(), critic_model_config=
    ...            MlpConfig.get_from_yaml(), seed=0,
    ...            config=ExperimentConfig.get_from_yaml()).run()  # doctest: +SKIP
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import MISSING, dataclass
from importlib import resources
from typing import Any

try:
    import torch
    import yaml
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.models.common import Model, ModelConfig
    from tensordict import TensorDictBase
    from torchrl.data import Composite
    from torchrl.envs import EnvBase, Transform
except ImportError as e:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "swarm_envs.benchmarl needs benchmarl: "
        "pip install torch==2.13.0 'swarm-envs[benchmarl]'"
    ) from e

from swarm_envs.torchrl import (
    LogField,
    SwarmTorchEnv,
    _log_field,
    log_field_scaling,
    make_env,
)

__all__ = [
    "LogField",
    "MeanFieldCritic",
    "MeanFieldCriticConfig",
    "SwarmTask",
    "SwarmTaskClass",
    "log_field_scaling",
]

#: Keys of a task config that are options of this integration, not task keywords.
OPTIONS = ("normalize_actions", "log_features")


class SwarmTaskClass(TaskClass):
    """BenchMARL's view of a swarm task: how to build it and read its specs."""

    def _env_kwargs(self) -> tuple[dict[str, Any], dict[str, Any]]:
        config = copy.deepcopy(dict(self.config))
        options = {key: config.pop(key) for key in OPTIONS if key in config}
        for key in ("controls", "observations"):
            if key in config:
                config[key] = tuple(config[key])
        return config, options

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], EnvBase]:
        """A function building ``num_envs`` swarms as one batched env."""
        if not continuous_actions:
            raise ValueError("the swarm tasks have continuous actions only")
        kwargs, options = self._env_kwargs()
        task = self.name.lower()
        normalize = bool(options.get("normalize_actions", True))
        return lambda: make_env(
            num_envs,
            task,
            device=device,
            seed=seed,
            normalize_actions=normalize,
            **kwargs,
        )

    def supports_continuous_actions(self) -> bool:
        """Yes: D, a and H are continuous."""
        return True

    def supports_discrete_actions(self) -> bool:
        """No."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The episode length of the task."""
        return int(_base(env).task.max_steps)

    def has_render(self, env: EnvBase) -> bool:
        """No rendering through BenchMARL (use the Gymnasium face to draw)."""
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """One group of N agents, named like the PettingZoo face's agents."""
        return {"agents": [f"agent_{i}" for i in range(_base(env).n_agents)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        """The agents' observations (without the global state)."""
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        """No info entries."""
        return None

    def state_spec(self, env: EnvBase) -> Composite | None:
        """The global state: cell fractions and t/T."""
        spec = env.full_observation_spec_unbatched
        return Composite({"state": spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        """The agents' actions."""
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """No action masks."""
        return None

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        """:class:`LogField` when the config asks for ``log_features``."""
        _, options = self._env_kwargs()
        if not options.get("log_features", False):
            return []
        return [_log_field(_base(env))]

    @staticmethod
    def env_name() -> str:
        """The environment's name in BenchMARL's logs."""
        return "swarm_envs"


class SwarmTask(Task):
    """The swarm tasks for BenchMARL; ``get_from_yaml()`` reads the package's YAML."""

    COVERAGE = None
    GRAPH_COVERAGE = None

    @staticmethod
    def associated_class() -> type[SwarmTaskClass]:
        """The class that builds the tasks."""
        return SwarmTaskClass

    def get_from_yaml(self, path: str | None = None) -> SwarmTaskClass:
        """The task with the defaults of the package's YAML (or of ``path``)."""
        if path is None:
            res = resources.files("swarm_envs") / "conf" / "benchmarl"
            text = (res / f"{self.name.lower()}.yaml").read_text()
        else:
            with open(path) as fh:
                text = fh.read()
        config = yaml.safe_load(text) or {}
        return self.get_task(config=config)


class MeanFieldCritic(Model):
    """A per-agent value V(o_i, s) of the agent's observation and the swarm's state.

    MAPPO's stock critic is one value of the global state shared by every agent of
    the group. Under the per-agent difference reward the return differs from agent
    to agent by where it stands, so that value can leave the location term in
    every advantage as noise. This critic reads both the group's observations
    ``(group, observation_key)`` ``[..., N, k]`` and the global state ``[..., S]``
    and outputs one value per agent ``[..., N, 1]``: an MLP of the concatenation
    ``[o_i, s]`` with one set of parameters for all agents (the agents of a swarm
    are exchangeable, so it is a mean-field critic whatever ``share_params``
    says). The first layer is split, ``W_o o_i + W_s s``, so the state's part is
    computed once per swarm and step and broadcast over the N agents instead of
    copying the state N times.

    Built by :class:`MeanFieldCriticConfig` as MAPPO's critic (BenchMARL passes the
    state spec as ``input_spec``); MAPPO must have ``share_param_critic=False`` so
    that it asks for a value per agent.

    Raises:
        ValueError: If the model is not asked for one output per agent, or its
            input has an agent dimension (it must be MAPPO's state-based critic).
    """

    def __init__(
        self,
        num_cells: Sequence[int],
        activation_class: type[torch.nn.Module],
        observation_key: str,
        observation_features: int,
        orthogonal_init: bool,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if not self.output_has_agent_dim:
            raise ValueError(
                "MeanFieldCritic outputs one value per agent: use it with "
                "MappoConfig(share_param_critic=False)"
            )
        if self.input_has_agent_dim:
            raise ValueError(
                "MeanFieldCritic reads the global state: use it as MAPPO's critic "
                "on a task with a state spec"
            )
        if int(observation_features) < 1:
            raise ValueError(
                f"observation_features must be >= 1, got {observation_features}"
            )
        # The state keys are the input spec's; the group's observation is added.
        self.state_keys: list[Any] = list(self.input_spec.keys(True, True))
        self.obs_key = (self.agent_group, observation_key)
        self.in_keys = [*self.state_keys, self.obs_key]
        state_features = sum(
            int(math.prod(spec.shape[-1:]))
            for spec in self.input_spec.values(True, True)
        )
        cells = [int(c) for c in num_cells]
        if not cells:
            raise ValueError("num_cells must name at least one hidden layer")
        self.obs_layer = torch.nn.Linear(int(observation_features), cells[0])
        self.state_layer = torch.nn.Linear(state_features, cells[0], bias=False)
        layers: list[torch.nn.Module] = [activation_class()]
        for a, b in itertools.pairwise(cells):
            layers += [torch.nn.Linear(a, b), activation_class()]
        layers.append(torch.nn.Linear(cells[-1], self.output_leaf_spec.shape[-1]))
        self.trunk = torch.nn.Sequential(*layers).to(self.device)
        self.obs_layer.to(self.device)
        self.state_layer.to(self.device)
        if orthogonal_init:
            linears = [self.obs_layer, self.state_layer]
            linears += [m for m in self.trunk if isinstance(m, torch.nn.Linear)]
            for lin in linears:
                # SB3's init: sqrt(2) on hidden layers, 1 on the value head.
                gain = 1.0 if lin is linears[-1] else math.sqrt(2.0)
                torch.nn.init.orthogonal_(lin.weight, gain)
                if lin.bias is not None:
                    torch.nn.init.zeros_(lin.bias)

    def _forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = torch.cat([tensordict.get(k) for k in self.state_keys], dim=-1)
        obs = tensordict.get(self.obs_key)
        hidden = self.obs_layer(obs) + self.state_layer(state).unsqueeze(-2)
        tensordict.set(self.out_key, self.trunk(hidden))
        return tensordict


@dataclass
class MeanFieldCriticConfig(ModelConfig):
    """Config of :class:`MeanFieldCritic` (MAPPO's critic, one value per agent).

    Example:
        >>> critic = MeanFieldCriticConfig(num_cells=[32, 32],
        ...     activation_class=torch.nn.Tanh, observation_features=1)
        >>> algo = MappoConfig.get_from_yaml()          # doctest: +SKIP
        >>> algo.share_param_critic = False              # doctest: +SKIP

    Args:
        num_cells: Hidden layer widths.
        activation_class: Activation after every hidden layer.
        observation_features: k, the width of the agents' observation.
        observation_key: The observation's key in the agent group.
        orthogonal_init: Orthogonal weights (gain √2, value head 1), zero biases.
    """

    num_cells: Sequence[int] = MISSING  # type: ignore[assignment]
    activation_class: type[torch.nn.Module] = MISSING  # type: ignore[assignment]
    observation_features: int = MISSING  # type: ignore[assignment]
    observation_key: str = "observation"
    orthogonal_init: bool = True

    @staticmethod
    def associated_class() -> type[MeanFieldCritic]:
        """The model class."""
        return MeanFieldCritic


def _base(env: EnvBase) -> SwarmTorchEnv:
    """The :class:`SwarmTorchEnv` under any TorchRL transforms."""
    base = getattr(env, "base_env", env)
    if not isinstance(base, SwarmTorchEnv):
        raise TypeError(f"expected a swarm_envs TorchRL env, got {type(base).__name__}")
    return base
