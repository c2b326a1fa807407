"""Evolution strategies on a residual of the advection–diffusion law (one readable script).

The policy is the numpy :class:`~swarm_envs.policies.MLPPolicy` with
``residual_of`` (the base law, a bound on the correction and a time window):
action = clip(law + clip(net, ±bound), −1, 1) while t/T < window, the law
afterwards. The base law is the AD law for the training field's bounds (c1, c2
stored), given c1, c2 (``--law-params c1,c2``), or, with ``--law-params for_env``,
no constants at all: the AD law of each field the policy acts on
(``AdvectionDiffusionLaw.for_env``, set by ``MLPPolicy.for_env``). The network's
last layer starts at zero, so the search starts at the law (or, with
``--init-drift-gain g`` and a linear residual, ``--hidden 0``, at the law with its
drift multiplied by g inside the window).

Why ES and not PPO here: the quantity to improve — how fast the *swarm* reaches
μ_F — is a team objective, and the per-agent difference reward that PPO needs for
credit assignment rewards crowding relief, not speed (measured in
``docs/learning.md``, "All three controls"). OpenAI-ES (Salimans et al. 2017,
arXiv:1703.03864) optimises the team's episode return directly: antithetic Gaussian
perturbations of the weights, centred-rank fitness shaping, Adam on the estimated
gradient. Fitness is minus the mean distance to μ_F in floors over the window (the
area under the distance curve; ``--horizon`` looks further, ``--objective
soft-time`` counts a smooth time above 1.2× the floor instead), on swarms drawn
from training seeds (common random numbers within a generation: the same swarms
and, with ``--field random``, the same ``--fields-per-generation`` training fields
for the whole population; new ones every generation). Written out (about 40
lines) rather than taken from a library: no maintained numpy ES package is a
dependency of this project, and the update needs the batched env anyway.

Run, e.g.::

    nice -n 19 .venv/bin/python baselines/train_es.py --out runs/es.npz

Every generation's mean fitness and the centre's fitness go to ``<out>.csv``.
``--end-weight w`` adds w times the mean distance over the horizon's last 20 % to
the fitness (so that a fast start that drifts away again before the law takes over
scores worse); ``--init`` continues from an earlier run's policy.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.envs.coverage import CoverageVectorEnv
from swarm_envs.policies import AdvectionDiffusionLaw, MLPPolicy
from swarm_envs.policies.learned import (
    PARAMS_FOR_ENV,
    field_min_of,
    log_features,
    log_rel_features,
)

CONTROLS = ("diffusion", "drift", "switching")
OBSERVATIONS = ("field", "gradient", "time")
#: Training swarms are seeded from here (the benchmark uses batch seed 0 and up).
TRAIN_SEED = 1_000_000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line arguments."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="the exported policy (.npz)")
    ap.add_argument(
        "--field",
        default="case1",
        help="a preset, or 'random': a new training field random:SEED (seeds "
        "0-4999) every generation, the same for the whole population",
    )
    ap.add_argument(
        "--law-params",
        default=None,
        help="c1,c2 of the base law (default: from the training field's bounds), or "
        "'for_env': no constants stored, the base law is the AD law of each field the "
        "policy acts on (AdvectionDiffusionLaw.for_env)",
    )
    ap.add_argument(
        "--features",
        choices=("log", "log_rel"),
        default="log",
        help="network inputs: (log F, ∇F/F, t/T) or (log F/f_min, ∇F/F, t/T), f_min "
        "the field's minimum (set per field by MLPPolicy.for_env)",
    )
    ap.add_argument(
        "--fields-per-generation",
        type=int,
        default=1,
        help="with --field random: fields per fitness evaluation (the same for "
        "the whole population: common random numbers)",
    )
    ap.add_argument(
        "--horizon",
        type=float,
        default=None,
        help="fraction of the episode the fitness looks at (default: the window)",
    )
    ap.add_argument(
        "--objective",
        choices=("area", "soft-time"),
        default="area",
        help="area: mean distance in floors over the horizon; soft-time: mean over "
        "the horizon of sigmoid((distance/floor - 1.2)/0.1), a smooth time above "
        "1.2x the floor",
    )
    ap.add_argument("--generations", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=8, help="antithetic pairs")
    ap.add_argument("--sigma", type=float, default=0.05, help="weight noise std")
    ap.add_argument("--lr", type=float, default=0.02, help="Adam step size")
    ap.add_argument(
        "--hidden", type=int, default=16, help="hidden width (0: a linear residual)"
    )
    ap.add_argument("--n-agents", type=int, default=1000)
    ap.add_argument("--swarms", type=int, default=2, help="swarms per fitness")
    ap.add_argument("--window", type=float, default=0.2)
    ap.add_argument("--bound", type=float, default=2.0)
    ap.add_argument("--max-steps", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--end-weight",
        type=float,
        default=0.0,
        help="weight of the mean distance over the window's last 20 %% in the fitness",
    )
    ap.add_argument(
        "--init", default=None, help="start from this policy's weights (.npz)"
    )
    ap.add_argument(
        "--init-drift-gain",
        type=float,
        default=None,
        help="with --hidden 0: start from the residual that multiplies the base "
        "law's drift ∇F/F by this gain in the window (for the family's law, c2 = 1)",
    )
    return ap.parse_args(argv)


class Residual:
    """Flat weight vector <-> MLPPolicy (4 → h → h → m, tanh; 4 → m if h = 0)."""

    def __init__(
        self,
        env: Any,
        hidden: int,
        record: dict[str, Any],
        stats,
        features: str = "log",
    ) -> None:
        k, m = env.task.obs_size, env.task.action_size
        self.shapes = [(k, hidden), (hidden,), (hidden, hidden), (hidden,)]
        self.shapes += [(hidden, m), (m,)]
        if hidden == 0:
            self.shapes = [(k, m), (m,)]
        self.features = features
        self.sizes = [int(np.prod(s)) for s in self.shapes]
        self.n = sum(self.sizes)
        self.n_last = self.sizes[-2] + self.sizes[-1]
        self.env, self.record, self.stats = env, record, stats

    def init(self, rng: np.random.Generator) -> np.ndarray:
        """Glorot-scaled hidden layers, a zero output layer (the law exactly)."""
        parts = []
        for s in self.shapes[:-2]:
            fan = s[0] if len(s) == 2 else 1
            parts.append(
                rng.normal(0, 1 / np.sqrt(fan), size=s).ravel()
                if len(s) == 2
                else np.zeros(s)
            )
        parts += [np.zeros(self.sizes[-2]), np.zeros(self.sizes[-1])]
        return np.concatenate(parts)

    def policy(self, theta: np.ndarray, **meta: Any) -> MLPPolicy:
        """The numpy policy of a weight vector."""
        arrays, j = [], 0
        for s, n in zip(self.shapes, self.sizes):
            arrays.append(theta[j : j + n].reshape(s))
            j += n
        t = self.env.task
        return MLPPolicy(
            arrays[0::2],
            arrays[1::2],
            "tanh",
            t.act_layout.low,
            t.act_layout.high,
            self.stats[0],
            self.stats[1],
            observations=OBSERVATIONS,
            controls=CONTROLS,
            features=self.features,
            residual_of=self.record,
            **meta,
        )


def es_step(
    theta: np.ndarray,
    eps: np.ndarray,
    f_pos: np.ndarray,
    f_neg: np.ndarray,
    adam: tuple[np.ndarray, np.ndarray],
    gen: int,
    sigma: float,
    lr: float,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """One OpenAI-ES ascent step from antithetic fitnesses, with Adam.

    Centred ranks over the whole population (robust to the fitness scale), the
    antithetic gradient estimate, then Adam (β = 0.9, 0.999) at rate ``lr``.
    Returns the new parameters and Adam's moments.
    """
    pairs = len(eps)
    ranks = np.empty(2 * pairs)
    ranks[np.argsort(np.concatenate([f_pos, f_neg]))] = np.arange(2 * pairs)
    ranks = ranks / (2 * pairs - 1) - 0.5
    grad = (ranks[:pairs] - ranks[pairs:]) @ eps / (2 * pairs)
    grad /= sigma
    m_adam, v_adam = adam
    m_adam = 0.9 * m_adam + 0.1 * grad
    v_adam = 0.999 * v_adam + 0.001 * grad**2
    mh, vh = m_adam / (1 - 0.9 ** (gen + 1)), v_adam / (1 - 0.999 ** (gen + 1))
    return theta + lr * mh / (np.sqrt(vh) + 1e-8), (m_adam, v_adam)


def window_curve(policy: Any, kw: dict[str, Any], swarms: int, seed: int, steps: int):
    """Distance curve (steps + 1, swarms) over the first ``steps`` steps, and floor."""
    env = CoverageVectorEnv(swarms, **kw)
    policy = policy.for_env(env)  # f_min and base law of this field, where needed
    obs, info = env.reset(seed=seed)
    b, n, k = obs.shape
    out = [info["distance"].copy()]
    for _ in range(steps):
        act = np.asarray(policy(obs.reshape(b * n, k)), dtype=np.float32)
        obs, _, _, _, info = env.step(act.reshape(b, n, -1))
        out.append(info["distance"].copy())
    env.close()
    return np.array(out), float(env.floor)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run ES; export the final centre as a numpy policy."""
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    from swarm_envs.core.fields import as_field

    per_gen = args.fields_per_generation if args.field == "random" else 1
    if per_gen < 1:
        raise SystemExit("--fields-per-generation must be >= 1")

    def field_name(gen: int, j: int = 0) -> str:
        if args.field != "random":
            return args.field
        # Training seeds 0-4999 only (validation 5000+, held out 10000+).
        rng_f = np.random.default_rng(gen if j == 0 else (gen, j))
        return f"random:{int(rng_f.integers(5000))}"

    @functools.lru_cache(maxsize=4 * per_gen)  # the generation's fields, built once
    def field_of(gen: int, j: int = 0) -> Any:
        name = field_name(gen, j)
        return as_field(name) if args.field == "random" else name

    kw = dict(
        field=field_of(-1 if args.field != "random" else 0),
        n_agents=args.n_agents,
        max_steps=args.max_steps,
        controls=CONTROLS,
        observations=OBSERVATIONS,
    )
    probe = CoverageVectorEnv(1, **kw)
    law = AdvectionDiffusionLaw.for_env(probe)
    params: Any = law.params
    if args.law_params == PARAMS_FOR_ENV:
        params = PARAMS_FOR_ENV
    elif args.law_params:
        c1, c2 = (float(v) for v in args.law_params.split(","))
        law = AdvectionDiffusionLaw(
            c1, c2, observations=OBSERVATIONS, controls=CONTROLS
        )
        params = law.params
    record = {
        "law": "advection–diffusion law",
        "params": params,
        "bound": args.bound,
        "window": args.window,
    }
    steps = int(np.ceil(args.window * args.max_steps))
    horizon = args.horizon if args.horizon is not None else args.window
    h_steps = int(np.ceil(horizon * args.max_steps))
    if h_steps < steps:
        raise SystemExit("--horizon must be >= --window")
    # Fixed input normalisation: feature statistics along the law's transient
    # (on the first generation's fields).
    seen = []
    for j in range(max(per_gen, 2) if args.field == "random" else 1):
        env = CoverageVectorEnv(2, **{**kw, "field": field_of(0, j)})
        base = law if params != PARAMS_FOR_ENV else AdvectionDiffusionLaw.for_env(env)
        f_min = field_min_of(env.task)
        obs, _ = env.reset(seed=TRAIN_SEED - 1 - j)
        for _ in range(steps):
            o = obs.reshape(-1, 4)
            seen.append(
                log_rel_features(o, OBSERVATIONS, 2, f_min)
                if args.features == "log_rel"
                else log_features(o, OBSERVATIONS, 2)
            )
            act = base(o)
            obs, *_ = env.step(act.reshape(obs.shape[0], obs.shape[1], -1))
    allobs = np.concatenate(seen)
    stats = (allobs.mean(0), allobs.std(0) + 1e-8)
    width = args.hidden
    if args.init:  # continue from an earlier run (same layout), its input statistics
        start = MLPPolicy.load(args.init)
        width = 0 if len(start.weights) == 1 else start.weights[0].shape[1]
        if (
            start.residual_of != record
            or width != args.hidden
            or start.features != args.features
        ):
            raise SystemExit(f"--init {args.init}: another layout or residual_of")
        stats = (start.obs_mean, start.obs_std)
    net = Residual(probe, args.hidden, record, stats, args.features)
    theta = net.init(rng)
    if args.init:
        theta = np.concatenate(
            [a.ravel() for wb in zip(start.weights, start.biases) for a in wb]
        )
    if args.init_drift_gain is not None:
        if args.hidden != 0 or args.init:
            raise SystemExit("--init-drift-gain needs --hidden 0 and no --init")
        # Linear residual r = W z + b on z = (x - mean) / std: the drift columns
        # (1, 2) get (gain - 1)/v_max times the ∇F/F inputs (1, 2), un-normalised.
        w = np.zeros((4, 4))
        b = np.zeros(4)
        scale = (args.init_drift_gain - 1.0) / probe.task.v_max
        for i in (1, 2):
            w[i, i] = scale * stats[1][i]
            b[i] = scale * stats[0][i]
        theta = np.concatenate([w.ravel(), b])
    m_adam, v_adam = np.zeros(net.n), np.zeros(net.n)

    def fitness(th: np.ndarray, seed: int) -> float:
        total = 0.0
        for j in range(per_gen):
            k = {**kw, "field": field_of(seed - TRAIN_SEED, j)}
            curve, floor = window_curve(
                net.policy(th), k, args.swarms, seed + 7919 * j, h_steps
            )
            x = curve / floor
            end = float(x[-max(1, h_steps // 5) :].mean())
            if args.objective == "soft-time":
                main = float(np.mean(1.0 / (1.0 + np.exp(-(x - 1.2) / 0.1))))
            else:
                main = float(x.mean())
            total += main + args.end_weight * end
        return -total / per_gen

    log_path = Path(args.out).with_suffix(".csv")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    for gen in range(args.generations):
        seed = TRAIN_SEED + gen
        eps = rng.normal(size=(args.pairs, net.n))
        f_pos = np.array([fitness(theta + args.sigma * e, seed) for e in eps])
        f_neg = np.array([fitness(theta - args.sigma * e, seed) for e in eps])
        theta, (m_adam, v_adam) = es_step(
            theta, eps, f_pos, f_neg, (m_adam, v_adam), gen, args.sigma, args.lr
        )
        row = {
            "generation": gen,
            "wall_s": round(time.perf_counter() - t0, 1),
            "population_mean": float(np.mean(np.r_[f_pos, f_neg])),
            "population_best": float(np.max(np.r_[f_pos, f_neg])),
            "centre": fitness(theta, seed + 500_000),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
        with open(log_path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(row))
            w.writeheader()
            w.writerows(rows)
    wall = time.perf_counter() - t0
    # The training-time actions on fixed probe observations, for the load test.
    # On the first training field (its name is recorded: a "for_env" or log_rel
    # policy needs the field to act).
    probe_env = CoverageVectorEnv(1, **{**kw, "n_agents": 64})
    probe_obs, _ = probe_env.reset(seed=12_345)
    probe_obs = probe_obs[0]
    t_max = min(1.0, 1.5 * args.window)  # in and out of the window
    probe_obs[:, 3] = np.linspace(0.0, t_max, len(probe_obs))
    info = {
        "script": "baselines/train_es.py",
        "command": "baselines/train_es.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "args": vars(args),
        "algorithm": "OpenAI-ES (antithetic, centred ranks, Adam), team fitness",
        "fitness": f"minus the {args.objective} objective over the first "
        f"{h_steps} steps (+ end weight {args.end_weight}), mean over {per_gen} "
        "field(s) per generation",
        "agent_steps": int(
            args.generations
            * (2 * args.pairs + 1)
            * args.swarms
            * args.n_agents
            * h_steps
            * per_gen
        ),
        "wall_s": round(wall, 1),
        "train_seeds": [TRAIN_SEED, TRAIN_SEED + args.generations],
        "final": rows[-1],
    }
    env_kwargs = probe.task.config.to_dict()
    if args.field == "random":  # the family's preset name (as train_ppo.py records it)
        env_kwargs["field"] = "random"
    pol = net.policy(theta, env_kwargs=env_kwargs, info=info)
    pol.name = Path(args.out).stem
    pol.info["probe"] = {
        "field": field_name(-1 if args.field != "random" else 0),
        "obs": probe_obs.tolist(),
        "actions": pol.for_env(probe_env)(probe_obs).tolist(),
    }
    pol.save(args.out)
    print(f"ES: {args.generations} generations in {wall:.0f} s -> {args.out}")
    return {"out": args.out, "wall_s": wall}


if __name__ == "__main__":
    main()
