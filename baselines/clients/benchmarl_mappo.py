"""BenchMARL's stock experiment entry on the coverage task, changed only in sizes.

BenchMARL's own way to run an algorithm on a task (its README's "Run" section)::

    Experiment(task=..., algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0,
               config=ExperimentConfig.get_from_yaml()).run()

Here the task is ``swarm_envs.benchmarl.SwarmTask.COVERAGE.get_from_yaml()`` (the
package's YAML); the algorithm, model and critic configs are BenchMARL's YAML defaults
as they are. Changed (every change marked "swarm_envs:" below, the list is in
docs/clients.md): the experiment's sizes (frames per batch, envs, minibatch iterations,
iterations), no evaluation / wandb during training (the evaluation is done after it,
by :func:`swarm_envs.torchrl.evaluate_policy`), and the task's settings (``n_agents``,
``max_steps`` and, with ``TASK=v2``, the YAML's training settings dropped so the task
is Coverage-v2's defaults). Run::

    MPLBACKEND=Agg python baselines/clients/benchmarl_mappo.py

Environment variables: ALGORITHM (mappo | ippo), TASK (yaml | v2), N_AGENTS,
MAX_STEPS, FRAMES_PER_BATCH, N_ENVS, MINIBATCH_ITERS, N_ITERS, SAVE_FOLDER,
RESULT (a JSON file to write). The last line printed, ``SWARM_RESULT {...}``, is
the evaluation and the training's curve (mean reward per agent-step of each batch).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from pathlib import Path

from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.experiment import Callback, Experiment, ExperimentConfig
from benchmarl.models import MlpConfig
from tensordict import TensorDictBase

import swarm_envs.torchrl
from swarm_envs.benchmarl import SwarmTask

ALGORITHM = os.environ.get("ALGORITHM", "mappo")
TASK = os.environ.get("TASK", "yaml")
N_AGENTS = int(os.environ.get("N_AGENTS", 200))
MAX_STEPS = int(os.environ.get("MAX_STEPS", 600))
FRAMES_PER_BATCH = int(os.environ.get("FRAMES_PER_BATCH", 600))
N_ENVS = int(os.environ.get("N_ENVS", 1))
MINIBATCH_ITERS = int(os.environ.get("MINIBATCH_ITERS", 6))
N_ITERS = int(os.environ.get("N_ITERS", 7))

#: The YAML's keys that are the training setting, not Coverage-v2's defaults.
TRAINING_SETTING = ("controls", "observations", "init", "metric_grid", "log_features")


class EpisodeReward(Callback):
    """Records each collected batch's mean reward per agent-step (BenchMARL's hook)."""

    def __init__(self) -> None:
        super().__init__()
        self.curve: list[float] = []

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        self.curve.append(float(batch.get(("next", "agents", "reward")).mean()))


def main() -> dict:
    """Train, evaluate, print and return the result."""
    task = SwarmTask.COVERAGE.get_from_yaml()
    # swarm_envs: the task's sizes; TASK=v2 drops the YAML's training setting
    if TASK == "v2":
        for key in TRAINING_SETTING:
            task.config.pop(key, None)
    elif TASK != "yaml":
        raise ValueError(f"TASK must be 'yaml' or 'v2', got {TASK!r}")
    task.config.update(n_agents=N_AGENTS, max_steps=MAX_STEPS)

    config = ExperimentConfig.get_from_yaml()
    # swarm_envs: sizes for 2 shared cores; no evaluation or wandb during training
    config.on_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    config.on_policy_n_envs_per_worker = N_ENVS
    config.on_policy_n_minibatch_iters = MINIBATCH_ITERS
    config.max_n_frames = None
    config.max_n_iters = N_ITERS
    config.evaluation = False
    config.loggers = ["csv"]
    folder = os.environ.get("SAVE_FOLDER") or tempfile.mkdtemp(prefix="benchmarl_")
    Path(folder).mkdir(parents=True, exist_ok=True)
    config.save_folder = folder

    algorithm = {"mappo": MappoConfig, "ippo": IppoConfig}[ALGORITHM]
    rewards = EpisodeReward()
    experiment = Experiment(
        task=task,
        algorithm_config=algorithm.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=config,
        callbacks=[rewards],
    )
    t0, c0 = time.time(), time.process_time()
    experiment.run()
    wall, cpu = time.time() - t0, time.process_time() - c0

    # swarm_envs: evaluation, not in BenchMARL's entry (see docs/clients.md)
    kwargs = dict(task.config)
    kwargs.pop("normalize_actions", None)  # (True: make_env's default)
    log = bool(kwargs.pop("log_features", False))
    result = swarm_envs.torchrl.evaluate_policy(
        experiment.policy, features="log" if log else "raw", **kwargs
    )
    result.update(
        algorithm=ALGORITHM,
        task=TASK,
        train_wall_s=wall,
        train_cpu_s=cpu,
        curve=rewards.curve,
    )
    if not all(math.isfinite(result[k]) for k in ("policy", "law", "random")):
        raise RuntimeError(f"non-finite evaluation: {result}")
    print("SWARM_RESULT", json.dumps(result))
    if os.environ.get("RESULT"):
        Path(os.environ["RESULT"]).write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
