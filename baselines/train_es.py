"""Evolution strategies on a residual of the advection–diffusion law (one readable script).

The policy is the numpy :class:`~swarm_envs.policies.MLPPolicy` with
``residual_of`` (the law's c1, c2 for the training field's bounds, a bound on the
correction and a time window): action = clip(law + clip(net, ±bound), −1, 1) while
t/T < window, the law afterwards. The network's last layer starts at zero, so the
search starts at the law.

Why ES and not PPO here: the quantity to improve — how fast the *swarm* reaches
μ_F — is a team objective, and the per-agent difference reward that PPO needs for
credit assignment rewards crowding relief, not speed (measured in
``docs/learning.md``, "All three controls"). OpenAI-ES (Salimans et al. 2017,
arXiv:1703.03864) optimises the team's episode return directly: antithetic Gaussian
perturbations of the weights, centred-rank fitness shaping, Adam on the estimated
gradient. Fitness is minus the mean distance to μ_F in floors over the window (the
area under the distance curve), on swarms drawn from training seeds (common random
numbers within a generation; new ones every generation). Written out (about 40
lines) rather than taken from a library: no maintained numpy ES package is a
dependency of this project, and the update needs the batched env anyway.

Run, e.g.::

    nice -n 19 .venv/bin/python baselines/train_es.py --out runs/es.npz

Every generation's mean fitness and the centre's fitness go to ``<out>.csv``.
``--end-weight w`` adds w times the mean distance over the window's last 20 % to
the area (so that a fast start that drifts away again before the law takes over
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
from swarm_envs.policies.learned import log_features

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
        help="c1,c2 of the base law (default: from the field's bounds)",
    )
    ap.add_argument("--generations", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=8, help="antithetic pairs")
    ap.add_argument("--sigma", type=float, default=0.05, help="weight noise std")
    ap.add_argument("--lr", type=float, default=0.02, help="Adam step size")
    ap.add_argument("--hidden", type=int, default=16)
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
    return ap.parse_args(argv)


class Residual:
    """Flat weight vector <-> MLPPolicy (4 → h → h → m, tanh), last layer last."""

    def __init__(self, env: Any, hidden: int, record: dict[str, Any], stats) -> None:
        k, m = env.task.obs_size, env.task.action_size
        self.shapes = [(k, hidden), (hidden,), (hidden, hidden), (hidden,)]
        self.shapes += [(hidden, m), (m,)]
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
            features="log",
            residual_of=self.record,
            **meta,
        )


def window_curve(policy: Any, kw: dict[str, Any], swarms: int, seed: int, steps: int):
    """Distance curve (steps + 1, swarms) over the first ``steps`` steps, and floor."""
    env = CoverageVectorEnv(swarms, **kw)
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
    from swarm_envs.core.fields import random_field

    @functools.lru_cache(maxsize=4)  # one field per generation: build it once
    def field_of(gen: int) -> Any:
        if args.field != "random":
            return args.field
        return random_field(seed=int(np.random.default_rng(gen).integers(5000)))

    kw = dict(
        field=field_of(-1 if args.field != "random" else 0),
        n_agents=args.n_agents,
        max_steps=args.max_steps,
        controls=CONTROLS,
        observations=OBSERVATIONS,
    )
    probe = CoverageVectorEnv(1, **kw)
    law = AdvectionDiffusionLaw.for_env(probe)
    if args.law_params:
        c1, c2 = (float(v) for v in args.law_params.split(","))
        law = AdvectionDiffusionLaw(
            c1, c2, observations=OBSERVATIONS, controls=CONTROLS
        )
    record = {
        "law": "advection–diffusion law",
        "params": law.params,
        "bound": args.bound,
        "window": args.window,
    }
    steps = int(np.ceil(args.window * args.max_steps))
    # Fixed input normalisation: log-feature statistics along the law's transient.
    env = CoverageVectorEnv(2, **kw)
    obs, _ = env.reset(seed=TRAIN_SEED - 1)
    seen = []
    for _ in range(steps):
        seen.append(log_features(obs.reshape(-1, 4), OBSERVATIONS, 2))
        act = law(obs.reshape(-1, 4))
        obs, *_ = env.step(act.reshape(obs.shape[0], obs.shape[1], -1))
    allobs = np.concatenate(seen)
    stats = (allobs.mean(0), allobs.std(0) + 1e-8)
    if args.init:  # continue from an earlier run (same layout), its input statistics
        start = MLPPolicy.load(args.init)
        if start.residual_of != record or start.weights[0].shape[1] != args.hidden:
            raise SystemExit(f"--init {args.init}: another layout or residual_of")
        stats = (start.obs_mean, start.obs_std)
    net = Residual(probe, args.hidden, record, stats)
    theta = net.init(rng)
    if args.init:
        theta = np.concatenate(
            [a.ravel() for wb in zip(start.weights, start.biases) for a in wb]
        )
    m_adam, v_adam = np.zeros(net.n), np.zeros(net.n)

    def fitness(th: np.ndarray, seed: int) -> float:
        k = {**kw, "field": field_of(seed - TRAIN_SEED)}
        curve, floor = window_curve(net.policy(th), k, args.swarms, seed, steps)
        end = float(curve[-max(1, steps // 5) :].mean())
        return -(float(curve.mean()) + args.end_weight * end) / floor

    log_path = Path(args.out).with_suffix(".csv")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    for gen in range(args.generations):
        seed = TRAIN_SEED + gen
        eps = rng.normal(size=(args.pairs, net.n))
        f_pos = np.array([fitness(theta + args.sigma * e, seed) for e in eps])
        f_neg = np.array([fitness(theta - args.sigma * e, seed) for e in eps])
        # Centred ranks over the whole population (robust to the fitness scale).
        ranks = np.empty(2 * args.pairs)
        ranks[np.argsort(np.concatenate([f_pos, f_neg]))] = np.arange(2 * args.pairs)
        ranks = ranks / (2 * args.pairs - 1) - 0.5
        grad = (ranks[: args.pairs] - ranks[args.pairs :]) @ eps / (2 * args.pairs)
        grad /= args.sigma
        # Adam ascent.
        m_adam = 0.9 * m_adam + 0.1 * grad
        v_adam = 0.999 * v_adam + 0.001 * grad**2
        mh, vh = m_adam / (1 - 0.9 ** (gen + 1)), v_adam / (1 - 0.999 ** (gen + 1))
        theta = theta + args.lr * mh / (np.sqrt(vh) + 1e-8)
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
    probe_obs, _ = CoverageVectorEnv(1, **{**kw, "n_agents": 64}).reset(seed=12_345)
    probe_obs = probe_obs[0]
    probe_obs[:, 3] = np.linspace(0.0, 0.3, len(probe_obs))  # in and out of window
    info = {
        "script": "baselines/train_es.py",
        "command": "baselines/train_es.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "args": vars(args),
        "algorithm": "OpenAI-ES (antithetic, centred ranks, Adam), team fitness",
        "fitness": "minus the mean distance to mu_F in floors over the window",
        "agent_steps": int(
            args.generations
            * (2 * args.pairs + 1)
            * args.swarms
            * args.n_agents
            * steps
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
        "obs": probe_obs.tolist(),
        "actions": pol(probe_obs).tolist(),
    }
    pol.save(args.out)
    print(f"ES: {args.generations} generations in {wall:.0f} s -> {args.out}")
    return {"out": args.out, "wall_s": wall}


if __name__ == "__main__":
    main()
