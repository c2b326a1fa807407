"""MAPPO / IPPO through BenchMARL on the coverage task (one readable script).

The env is ``swarm_envs.benchmarl.SwarmTask.COVERAGE`` (the native TorchRL env: B
swarms of N agents as one batch, one agent group, the swarm's cell histogram plus t/T
as the global state of MAPPO's centralised critic). Its defaults (package YAML) are the
setting in which PPO rediscovers the diffusion law: diffusion control only, the field
value as observation (as scaled log F), the per-agent difference reward, actions
normalised to [−1, 1], a uniform start and 16×16 reward cells. One MLP actor is shared
by all agents. MAPPO's critic is, by default, ``MeanFieldCritic`` (one value per agent
of its own observation and the state, ``--critic state`` for BenchMARL's V(state)); the
networks get SB3's orthogonal init and gradient clip. The runs that reach the law
(docs/clients.md: two of three, 0.87× and 0.96× its excess over the floor; the third
1.27×) used a 6 M agent-step budget, so that the linear decay of the learning rate
stops the policy near the law instead of letting it drift past it::

    .venv/bin/python baselines/train_benchmarl.py --algorithm mappo --seed 1 \
        --agent-steps 6000000 --evals 24 --export runs/benchmarl_mappo_6M/policy.npz

BenchMARL counts *frames* as steps of one swarm; here every budget is in agent-steps
(frames × N); the default budget is the 6 M of the runs above. Run, e.g.::

    .venv/bin/python baselines/train_benchmarl.py --algorithm ippo --seed 0 \
        --export runs/benchmarl_ippo_s0/policy.npz

Writes, under the git-ignored ``runs/<run_name>/``: ``train.csv`` (one row per
iteration), ``eval.csv`` (the learning curve: the deterministic actor, exported to
numpy, for one episode on fresh swarms of the default coverage task with the policy's
layout, against the analytic diffusion law on the same swarms), ``result.json``
(agent_steps_per_s, wall_time_s, final_distance, law_distance, floor),
``last_policy.npz`` (the actor at the end) and BenchMARL's own CSV logs. The eval
rows also give the distance of the actor with the training's exploration noise
(``noisy_final_distance``), from the training's uniform start
(``uniform_start_final_distance``) and, for a D-from-F policy, D(F) at a few F. ``--export`` writes the actor of the best evaluation as a numpy-only
``.npz`` that ``MLPPolicy.load`` (and so the benchmark) reads like the SB3 policies.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.experiment import Callback, Experiment, ExperimentConfig
from benchmarl.models import MlpConfig
from torchrl.modules import MultiAgentMLP

from swarm_envs.benchmark import rollout
from swarm_envs.benchmarl import (
    OPTIONS,
    MeanFieldCriticConfig,
    SwarmTask,
    log_field_scaling,
)
from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import DiffusionLaw, MLPPolicy
from swarm_envs.policies.learned import log_features


@dataclass
class Args:
    """Command-line arguments (``--name value``)."""

    algorithm: str = "mappo"
    """'mappo' (critic on the global state) or 'ippo' (critic on the agent's obs)"""
    seed: int = 0
    agent_steps: int = 6_000_000
    """training budget in agent-steps (6 M: with the linear learning-rate decay the
    policy stops near the law; at 12 M it passes the law at ~4 M and drifts away)"""
    n_swarms: int = 2
    """swarms stepped as one batch (BenchMARL's n_envs_per_worker)"""
    n_agents: int = 3000
    max_steps: int = 600
    rollout_steps: int = 32
    """steps of every swarm per iteration"""
    minibatch_agent_steps: int = 12_000
    epochs: int = 4
    lr: float = 1e-3
    lr_decay: bool = True
    """linear decay of the learning rate to 0 over the budget"""
    gamma: float = 0.95
    lmbda: float = 0.9
    clip_epsilon: float = 0.2
    std_start: float = 0.37
    """exploration std (normalised action units) at the start, annealed linearly"""
    std_end: float = 0.05
    """... to this at the end; a negative value lets the actor learn its own std"""
    hidden: str = "32,32"
    critic: str = "meanfield"
    """MAPPO's critic: 'meanfield' (V(o_i, state) per agent) or 'state' (V(state))"""
    orthogonal_init: bool = True
    """SB3's init: orthogonal weights, gain sqrt(2), policy head 0.01, value head 1"""
    max_grad_norm: float = 0.5
    """gradient-norm clip (SB3's default; BenchMARL's is 5)"""
    evals: int = 12
    """evaluations over the run (plus one at the start)"""
    eval_swarms: int = 4
    eval_seed: int = 10_000
    run_dir: str = "runs"
    run_name: str | None = None
    export: str | None = None
    """write the numpy actor of the best evaluation here (.npz)"""
    save_checkpoints: bool = False
    """save every evaluated actor under runs/<run_name>/checkpoints/"""
    evaluate: str | None = None
    """instead of training: evaluate this .npz, deterministic and with the noise of
    --eval-std, on --eval-swarms swarms of batch seed --eval-seed (the benchmark's:
    8 and 0), default coverage task, against the diffusion law"""
    eval_std: float = 0.0
    threads: int = 1
    progress: bool = False


def parse_args(argv: list[str] | None = None) -> Args:
    """An argparse parser built from the dataclass fields."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        flag = f"--{f.name.replace('_', '-')}"
        if f.type in ("bool", bool):
            ap.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=f.default
            )
        else:
            typ = {"int": int, "float": float}.get(str(f.type), str)
            ap.add_argument(flag, type=typ, default=f.default)
    return Args(**vars(ap.parse_args(argv)))


# ------------------------------------------------------------------ export
def actor_mlp(experiment: Experiment) -> torch.nn.Module:
    """The shared actor network (an MLP whose output is [loc, scale logits])."""
    nets = [m for m in experiment.policy.modules() if isinstance(m, MultiAgentMLP)]
    if len(nets) != 1 or not nets[0].share_params:
        raise ValueError("expected one parameter-shared MultiAgentMLP actor")
    return nets[0].get_stateful_net()


def export_actor(
    experiment: Experiment, task_config: dict[str, Any], info: dict
) -> MLPPolicy:
    """The numpy twin of the deterministic actor (the Gaussian's mean, clipped).

    The actor's input is the env's observation after the task's transforms (the
    scaled log F of ``LogField``), reproduced by ``MLPPolicy``'s ``"log"`` features
    and its normalisation; its loc lives in [−1, 1] (normalised actions) where the
    env clips and maps it onto the physical bounds, as ``MLPPolicy`` does.
    """
    net = actor_mlp(experiment)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    acts = {type(m).__name__.lower() for m in net.modules() if m not in linears}
    acts &= {"tanh", "relu"}
    if len(acts) != 1:
        raise ValueError(f"unsupported activations {acts}")
    base = experiment.test_env.base_env
    task = base.task
    m = int(task.act_low.size)
    weights = [
        lin.weight.detach().cpu().numpy().T.astype(np.float64) for lin in linears
    ]
    biases = [lin.bias.detach().cpu().numpy().astype(np.float64) for lin in linears]
    weights[-1], biases[-1] = weights[-1][:, :m], biases[-1][:m]  # loc half
    mean = std = None
    features = "raw"
    if task_config.get("log_features"):
        features = "log"
        col, centre, half = log_field_scaling(base)
        k = int(task.obs_low.size)
        mean, std = np.zeros(k), np.ones(k)
        mean[col], std[col] = centre, half
    env_kwargs = {
        "n_agents": int(task.n_agents),
        "field": task_config.get("field", "case1"),
        "controls": list(task.controls),
        "observations": list(task.observations),
        "max_steps": int(task.max_steps),
    }
    return MLPPolicy(
        weights,
        biases,
        acts.pop(),
        task.act_low,
        task.act_high,
        mean,
        std,
        obs_clip=1e9,  # the transform does not clip
        observations=task.observations,
        controls=task.controls,
        dim=task.dim,
        env_kwargs=env_kwargs,
        info=info,
        name=f"benchmarl_{info.get('algorithm', 'mappo')}",
        features=features,
    )


def orthogonal_init(experiment: Experiment) -> None:
    """SB3's initialisation of the actor and an MLP critic (BenchMARL: PyTorch's).

    Orthogonal weights with gain √2 on hidden layers, 0.01 on the policy head (the
    first policy's mean is ≈ 0 everywhere, D = d_max / 2, with no accidental slope in
    F to unlearn) and 1 on a value head; zero biases. The ``MeanFieldCritic`` does
    this itself.
    """
    nets = [m for m in experiment.policy.modules() if isinstance(m, MultiAgentMLP)]
    for loss in experiment.losses.values():
        critic = getattr(loss, "critic_network", None)
        if critic is not None:
            nets += [(m, 1.0) for m in critic.modules() if isinstance(m, MultiAgentMLP)]
    for item in nets:
        net, head = item if isinstance(item, tuple) else (item, 0.01)
        params = net.params
        keys = sorted(params.keys(), key=int)
        with torch.no_grad():
            for k in keys:
                w, b = params[k, "weight"], params[k, "bias"]
                gain = head if k == keys[-1] else float(np.sqrt(2.0))
                # Shared parameters are [out, in]; per-agent ones [n_agents, out, in].
                flat = w.reshape(-1, *w.shape[-2:])
                for i in range(flat.shape[0]):
                    q = torch.empty_like(flat[i])
                    torch.nn.init.orthogonal_(q, gain)
                    flat[i].copy_(q)
                w.copy_(flat.reshape(w.shape))
                b.zero_()


class PinnedStd:
    """A state-independent exploration std, annealed by the script.

    BenchMARL's actor outputs [loc, scale logits] and maps the logits through
    ``biased_softplus(std_start)``. The scale rows of the output layer are set to
    weight 0 and the bias that gives the wanted std, and their gradients are masked,
    so the optimiser never moves them. Annealing matters: the shipped action is the
    Gaussian's mean, and under a large noise the mean learns to compensate for it
    (E[D²] = mean² + σ²), which biases the deterministic policy.
    """

    MIN_VAL = 0.01  # biased_softplus's default floor

    def __init__(self, experiment: Experiment, m: int, std_start: float) -> None:
        nets = [n for n in experiment.policy.modules() if isinstance(n, MultiAgentMLP)]
        params = nets[0].params
        last = max((k for k in params.keys()), key=int)
        self.weight, self.bias = params[last, "weight"], params[last, "bias"]
        self.m = m
        self.shift = self._inv_softplus(std_start - self.MIN_VAL)
        mask = torch.ones_like(self.bias)
        mask[m:] = 0.0
        self.weight.register_hook(lambda g: g * mask[:, None])
        self.bias.register_hook(lambda g: g * mask)

    @staticmethod
    def _inv_softplus(y: float) -> float:
        return float(y + np.log(-np.expm1(-y)))

    def set(self, std: float) -> None:
        """Make the policy's std ``std`` for every observation."""
        if std <= self.MIN_VAL:
            raise ValueError(f"std must be > {self.MIN_VAL}, got {std}")
        with torch.no_grad():
            self.weight[self.m :] = 0.0
            self.bias[self.m :] = self._inv_softplus(std - self.MIN_VAL) - self.shift


# -------------------------------------------------------------- evaluation
def evaluate(policy: Any, env_kwargs: dict[str, Any], swarms: int, seed: int) -> dict:
    """Final and late (last 20 % of the episode) distance of one episode."""
    dists, env = rollout(policy, env_kwargs, swarms, seed)
    late = dists[int(0.8 * (len(dists) - 1)) :].mean()
    return {
        "final_distance": float(dists[-1].mean()),
        "late_distance": float(late),
        "floor": float(env.floor),
    }


class NoisyActor:
    """The exported actor with the training's exploration noise, for diagnosis.

    The Gaussian of the torch actor around the network's mean (not clipped: the
    env clips the sample), in normalised action units, then mapped onto the
    physical bounds like :class:`MLPPolicy`. Comparing its distance with the
    deterministic one's shows how much the mean relies on the noise (a mean below
    −1 gives D = 0 deterministically but D > 0 for a part of the samples).
    """

    def __init__(self, policy: MLPPolicy, std: float, seed: int) -> None:
        self.policy, self.std = policy, float(std)
        self.rng = np.random.default_rng(seed)

    def raw_mean(self, obs: np.ndarray) -> np.ndarray:
        """The network's output before the clip of ``normalized_action``."""
        p = self.policy
        h = np.asarray(obs, dtype=np.float64)
        if p.features == "log":
            h = log_features(h, p.observations, p.dim)
        if p.obs_mean is not None and p.obs_std is not None:
            h = np.clip((h - p.obs_mean) / p.obs_std, -p.obs_clip, p.obs_clip)
        act = np.tanh if p.activation == "tanh" else (lambda x: np.maximum(x, 0.0))
        for w, b in zip(p.weights[:-1], p.biases[:-1], strict=True):
            h = act(h @ w + b)
        return h @ p.weights[-1] + p.biases[-1]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        u = self.raw_mean(obs)
        u = np.clip(u + self.std * self.rng.standard_normal(u.shape), -1.0, 1.0)
        lo, hi = self.policy.action_low, self.policy.action_high
        return (lo + 0.5 * (u + 1.0) * (hi - lo)).astype(np.float32)


#: Field values at which the eval rows report the learned D(F) (law: c / sqrt(F)).
PROBE_F = (0.01, 0.05, 0.12, 0.22, 0.33)


def probe_diffusion(policy: MLPPolicy) -> dict[str, float]:
    """D(F) at :data:`PROBE_F` and the lowest raw mean, for a D-from-F policy."""
    if tuple(policy.observations) != ("field",) or tuple(policy.controls) != (
        "diffusion",
    ):
        return {}
    f = np.asarray(PROBE_F)[:, None]
    out = {f"D@{v}": float(d) for v, d in zip(PROBE_F, policy(f)[:, 0], strict=True)}
    grid = np.geomspace(PROBE_F[0], PROBE_F[-1], 64)[:, None]
    out["raw_mean_min"] = float(NoisyActor(policy, 0.0, 0).raw_mean(grid).min())
    return out


class Recorder(Callback):
    """Per-iteration CSV rows, periodic evaluations and the best actor."""

    def __init__(self, args: Args, run: Path, task_config: dict, eval_kwargs: dict):
        super().__init__()
        self.args, self.run = args, run
        self.task_config, self.eval_kwargs = task_config, eval_kwargs
        self.t0 = time.perf_counter()
        self.iteration = 0
        self.eval_rows: list[dict[str, float]] = []
        self.best: tuple[float, MLPPolicy] | None = None
        self.law = DiffusionLaw.for_env(CoverageVectorEnv(1, **eval_kwargs))
        self.law_eval = evaluate(
            self.law, eval_kwargs, args.eval_swarms, args.eval_seed
        )
        self.total_iters = 0
        # BenchMARL pickles its callbacks: rows are appended by path, no open file.
        self.train_path = run / "train.csv"
        self._append(
            ["iteration", "agent_steps", "wall_s", "mean_reward", "mean_scale", "lr"],
            mode="w",
        )

    def _append(self, row: list, mode: str = "a") -> None:
        with open(self.train_path, mode, newline="") as fh:
            csv.writer(fh).writerow(row)

    def on_setup(self) -> None:
        n_iters = self.experiment.config.get_max_n_iters(self.experiment.on_policy)
        self.total_iters = n_iters
        # Advantages normalised per minibatch, as SB3's PPO does (BenchMARL: off).
        for loss in self.experiment.losses.values():
            loss.normalize_advantage = True
        if self.args.orthogonal_init:
            orthogonal_init(self.experiment)
        self.pinned = None
        self.std = self.args.std_start  # the std of the last collection
        if self.args.std_end > 0:
            m = int(self.experiment.test_env.base_env.task.act_low.size)
            self.pinned = PinnedStd(self.experiment, m, self.args.std_start)
            self.pinned.set(self.args.std_start)
        self.eval_at = set(np.linspace(0, n_iters, self.args.evals + 1).astype(int))
        self.evaluate_now(0)

    def evaluate_now(self, agent_steps: int) -> None:
        info = {
            "script": "baselines/train_benchmarl.py",
            **dataclasses.asdict(self.args),
        }
        pol = export_actor(self.experiment, self.task_config, info)
        row = {
            "agent_steps": agent_steps,
            "wall_s": time.perf_counter() - self.t0,
            **evaluate(
                pol, self.eval_kwargs, self.args.eval_swarms, self.args.eval_seed
            ),
            "noisy_final_distance": evaluate(
                NoisyActor(pol, self.std, self.args.eval_seed),
                self.eval_kwargs,
                self.args.eval_swarms,
                self.args.eval_seed,
            )["final_distance"],
            "uniform_start_final_distance": evaluate(
                pol,
                {**self.eval_kwargs, "init": "uniform"},
                self.args.eval_swarms,
                self.args.eval_seed,
            )["final_distance"],
            **probe_diffusion(pol),
            "law_final_distance": self.law_eval["final_distance"],
        }
        self.eval_rows.append(row)
        if self.best is None or row["late_distance"] < self.best[0]:
            pol.info["selected_eval"] = row
            self.best = (row["late_distance"], pol)
        if self.args.save_checkpoints:  # every evaluated actor, with its noise
            pol.info["eval"], pol.info["exploration_std"] = dict(row), self.std
            (self.run / "checkpoints").mkdir(exist_ok=True)
            pol.save(self.run / "checkpoints" / f"{agent_steps:09d}.npz")
        if self.args.progress:
            print({k: round(v, 4) for k, v in row.items()}, flush=True)

    def on_batch_collected(self, batch: Any) -> None:
        a = self.args
        self.iteration += 1
        steps = self.iteration * a.n_swarms * a.rollout_steps * a.n_agents
        lr = a.lr
        if a.lr_decay:  # linear decay, set before this iteration's updates
            lr = a.lr * max(1.0 - (self.iteration - 1) / max(self.total_iters, 1), 0.0)
            for opts in self.experiment.optimizers.values():
                for opt in opts.values():
                    for g in opt.param_groups:
                        g["lr"] = lr
        if self.pinned is not None:  # the std of the next collection
            frac = min(self.iteration / max(self.total_iters, 1), 1.0)
            self.pinned.set(a.std_start + (a.std_end - a.std_start) * frac)
        reward = float(batch.get(("next", "agents", "reward")).mean())
        scale = float(batch.get(("agents", "scale")).mean())
        self.std = scale
        self._append(
            [self.iteration, steps, time.perf_counter() - self.t0, reward, scale, lr]
        )

    def on_train_end(self, training_td: Any, group: str) -> None:
        a = self.args
        if self.iteration in self.eval_at and self.iteration > 0:
            self.evaluate_now(
                self.iteration * a.n_swarms * a.rollout_steps * a.n_agents
            )


def make_experiment(args: Args, run: Path) -> tuple[Experiment, Recorder]:
    """The BenchMARL experiment of ``args`` and its recorder (nothing trained yet)."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    (run / "benchmarl").mkdir(parents=True, exist_ok=True)
    task = SwarmTask.COVERAGE.get_from_yaml()
    task.config.update(n_agents=args.n_agents, max_steps=args.max_steps)
    # The published settings: Coverage-v0's (as the evaluation's VectorEnv); the
    # package's YAML asks for Coverage-v2's since v2.
    task.config.update(version=0)
    task_config = dict(task.config)
    # Evaluation: the default coverage task (Gaussian start, 8×8 TV) with the layout.
    eval_kwargs = {
        k: task_config[k]
        for k in ("n_agents", "controls", "observations", "max_steps", "field", "dim")
        if k in task_config and k not in OPTIONS
    }

    frames_per_batch = args.n_swarms * args.rollout_steps
    n_iters = max(1, round(args.agent_steps / (frames_per_batch * args.n_agents)))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = None
    cfg.max_n_iters = n_iters
    cfg.on_policy_collected_frames_per_batch = frames_per_batch
    cfg.on_policy_n_envs_per_worker = args.n_swarms
    cfg.on_policy_minibatch_size = max(1, args.minibatch_agent_steps // args.n_agents)
    cfg.on_policy_n_minibatch_iters = args.epochs
    cfg.lr = args.lr
    cfg.gamma = args.gamma
    cfg.clip_grad_norm = True
    cfg.clip_grad_val = args.max_grad_norm
    cfg.loggers = ["csv"]
    cfg.evaluation = False
    cfg.render = False
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.save_folder = str((run / "benchmarl").resolve())

    algo_cls = {"mappo": MappoConfig, "ippo": IppoConfig}.get(args.algorithm)
    if algo_cls is None:
        raise SystemExit(f"unknown algorithm {args.algorithm!r}; use mappo or ippo")
    algo = algo_cls.get_from_yaml()
    # IndependentNormal, not TanhNormal: its mean, clipped by the env, is exactly what
    # the exported numpy policy computes.
    algo.use_tanh_normal = False
    algo.lmbda = args.lmbda
    algo.clip_epsilon = args.clip_epsilon
    algo.scale_mapping = f"biased_softplus_{args.std_start}"
    model = MlpConfig.get_from_yaml()
    model.num_cells = [int(h) for h in args.hidden.split(",")]
    critic: Any = MlpConfig.get_from_yaml()
    critic.num_cells = list(model.num_cells)
    if args.algorithm == "mappo" and args.critic == "meanfield":
        # One value per agent from its own observation and the swarm's state: the
        # difference reward differs by location, a value of the state alone cannot.
        algo.share_param_critic = False
        probe = task.get_env_fun(1, True, args.seed, "cpu")()
        critic = MeanFieldCriticConfig(
            num_cells=list(model.num_cells),
            activation_class=critic.activation_class,
            observation_features=int(probe.task.obs_low.size),
            orthogonal_init=args.orthogonal_init,
        )
    elif args.critic not in ("meanfield", "state"):
        raise SystemExit(f"unknown critic {args.critic!r}; use meanfield or state")

    recorder = Recorder(args, run, task_config, eval_kwargs)
    experiment = Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model,
        critic_model_config=critic,
        seed=args.seed,
        config=cfg,
        callbacks=[recorder],
    )
    return experiment, recorder


def evaluate_policy(args: Args) -> dict[str, Any]:
    """``--evaluate``: a saved actor, deterministic and noisy, against the law."""
    pol = MLPPolicy.load(args.evaluate)
    kwargs = {
        k: pol.env_kwargs[k]
        for k in ("n_agents", "controls", "observations", "max_steps", "field")
        if k in pol.env_kwargs
    }
    law = DiffusionLaw.for_env(CoverageVectorEnv(1, **kwargs))
    out: dict[str, Any] = {"policy": args.evaluate, "swarms": args.eval_swarms}
    out["seed"] = args.eval_seed
    for name, p in (
        ("law", law),
        ("deterministic", pol),
        (f"noisy_std_{args.eval_std}", NoisyActor(pol, args.eval_std, args.seed)),
    ):
        dists, env = rollout(p, kwargs, args.eval_swarms, args.eval_seed)
        out[name] = {
            "final_distance": float(dists[-1].mean()),
            "std_over_swarms": float(dists[-1].std()),
        }
        out["floor"] = float(env.floor)
    law_excess = out["law"]["final_distance"] - out["floor"]
    for name in list(out):
        if isinstance(out[name], dict):
            excess = out[name]["final_distance"] - out["floor"]
            out[name]["excess_over_law_excess"] = excess / law_excess
    print(json.dumps(out, indent=2))
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Train, evaluate, export; return the summary written to ``result.json``."""
    args = parse_args(argv)
    if args.evaluate:
        return evaluate_policy(args)
    run = Path(args.run_dir) / (
        args.run_name or f"benchmarl_{args.algorithm}_s{args.seed}"
    )
    experiment, recorder = make_experiment(args, run)
    t0 = time.perf_counter()
    experiment.run()
    wall = time.perf_counter() - t0
    agent_steps = (
        recorder.iteration * args.n_swarms * args.rollout_steps * args.n_agents
    )

    with open(run / "eval.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(recorder.eval_rows[0]))
        w.writeheader()
        w.writerows(recorder.eval_rows)
    final = recorder.eval_rows[-1]
    assert recorder.best is not None
    best_row = recorder.best[1].info["selected_eval"]
    law = recorder.law_eval
    result = {
        "algorithm": args.algorithm,
        "agent_steps": agent_steps,
        "agent_steps_per_s": agent_steps / wall,
        "wall_time_s": wall,
        "final_distance": final["final_distance"],
        "best_final_distance": best_row["final_distance"],
        "best_agent_steps": best_row["agent_steps"],
        "law_distance": law["final_distance"],
        "floor": law["floor"],
        "excess_ratio_final": (final["final_distance"] - law["floor"])
        / (law["final_distance"] - law["floor"]),
        "excess_ratio_best": (best_row["final_distance"] - law["floor"])
        / (law["final_distance"] - law["floor"]),
        "eval": {
            "swarms": args.eval_swarms,
            "seed": args.eval_seed,
            **recorder.eval_kwargs,
        },
    }
    (run / "result.json").write_text(json.dumps(result, indent=2, default=list))
    last = export_actor(experiment, recorder.task_config, {"result": result})
    last.save(run / "last_policy.npz")  # the actor at the end, for diagnosis
    if args.export:
        recorder.best[1].info["result"] = result
        out = Path(args.export)
        out.parent.mkdir(parents=True, exist_ok=True)
        recorder.best[1].save(out)
    print(json.dumps(result, indent=2, default=list))
    return result


if __name__ == "__main__":
    main()
