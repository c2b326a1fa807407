"""Train a DeepSets neighbour policy by behaviour cloning with DAgger (one script).

The policy (:class:`swarm_envs.policies.DeepSetsPolicy`) reads an agent's own
features and the set of its k nearest neighbours on Coverage-v2: φ over each block
(offset/r, mask), summed with the mask (over k), concatenated with the own features
(log(F/f_min), ∇F/F, q̃, 1/q̃, ∇q̂/q̃), then ρ → (D, a) in [−1, 1] (the bounds).
It is permutation invariant over the neighbours by construction.

Training: the teacher is :class:`~swarm_envs.policies.DensityFeedbackLaw` (the best
density-feedback law of ``docs/sensing.md``). Round 0 rolls the teacher out and
records (features, neighbours, the teacher's normalised action); every later round
(DAgger, Ross et al. 2011) rolls the *network* out (with probability ``beta`` per
step the teacher acts instead, ``beta`` halving each round) and labels the states it
visits with the teacher's action, so the network learns to recover from its own
mistakes; after each round the network is fitted to all data so far (Adam, the MSE
on the normalised action, each output weighted by 1/its variance). Each round uses a
new training field (``random:SEED``, seeds 0, 1, ...): the benchmark's fields
(case1, the held-out random fields 10000+) are never seen. No RL fine-tuning: see
``docs/sensing.md`` for why and for what the clone measures.

Run (≈ 6 min on two shared cores)::

    python baselines/train_deepsets.py --out src/swarm_envs/policies/weights/deepsets_neighbours.npz

The loss per epoch goes to ``<out>.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import swarm_envs  # noqa: F401  (registers the env ids)
from swarm_envs.core.sensing import neighbour_blocks
from swarm_envs.policies import DeepSetsPolicy, DensityFeedbackLaw
from swarm_envs.policies.deepsets import REQUIRED_OBSERVATIONS, own_features
from swarm_envs.policies.learned import field_min_of
from swarm_envs.tasks.base import task_of

CONTROLS = ("diffusion", "drift")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line arguments."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="the exported policy (.npz)")
    ap.add_argument("--rounds", type=int, default=4, help="DAgger rounds (fields)")
    ap.add_argument("--steps", type=int, default=200, help="steps per round")
    ap.add_argument("--swarms", type=int, default=4, help="swarms per round")
    ap.add_argument("--n-agents", type=int, default=3000)
    ap.add_argument("--k-neighbours", type=int, default=8)
    ap.add_argument("--keep", type=int, default=48, help="agents kept per swarm, step")
    ap.add_argument("--epochs", type=int, default=8, help="epochs after each round")
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--beta", type=float, default=0.5, help="teacher share, round 1")
    ap.add_argument("--hidden", type=int, default=64, help="ρ's width")
    ap.add_argument("--phi", type=int, default=32, help="φ's width")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    return ap.parse_args(argv)


class DeepSets(nn.Module):
    """φ (d+1 → w → w, tanh) summed over the masked blocks / k; ρ (→ h → h → m)."""

    def __init__(self, dim: int, n_own: int, m: int, phi: int, hidden: int) -> None:
        super().__init__()
        self.phi = nn.Sequential(
            nn.Linear(dim + 1, phi), nn.Tanh(), nn.Linear(phi, phi), nn.Tanh()
        )
        self.rho = nn.Sequential(
            nn.Linear(n_own + phi, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, m),
        )

    def forward(self, own: torch.Tensor, blocks: torch.Tensor) -> torch.Tensor:
        """own (n, n_own) standardised; blocks (n, k, d+1) as (offset/r, mask)."""
        mask = blocks[..., -1:]
        pooled = (self.phi(blocks) * mask).sum(1) / blocks.shape[1]
        return self.rho(torch.cat([own, pooled], 1))


def to_numpy(
    net: DeepSets, mean: np.ndarray, std: np.ndarray, env: Any, args: Any, info: dict
) -> DeepSetsPolicy:
    """The numpy policy with the network's weights (torch Linear: y = x Wᵀ + b)."""
    task = task_of(env)[0]

    def layers(seq: nn.Sequential) -> tuple[list, list]:
        lin = [m for m in seq if isinstance(m, nn.Linear)]
        return (
            [m.weight.detach().numpy().T.copy() for m in lin],
            [m.bias.detach().numpy().copy() for m in lin],
        )

    return DeepSetsPolicy(
        layers(net.phi),
        layers(net.rho),
        mean,
        std,
        task.act_low,
        task.act_high,
        observations=REQUIRED_OBSERVATIONS,
        controls=CONTROLS,
        dim=task.dim,
        k_neighbours=args.k_neighbours,
        sensing_radius=float(task.sensing_radius),
        env_kwargs=env_kwargs(args),
        info=info,
        name=Path(args.out).stem,
    )


def env_kwargs(args: Any) -> dict[str, Any]:
    """The Coverage-v2 settings the policy is trained for (the v2 defaults spelt out)."""
    return {
        "observations": list(REQUIRED_OBSERVATIONS),
        "controls": list(CONTROLS),
        "n_agents": args.n_agents,
        "k_neighbours": args.k_neighbours,
        # (the shipped policy was trained on the exact pair-sum density estimate)
        "sensing_method": "exact",
        "streams": "engine",
        "dt": None,
        "max_steps": None,
        "reward": "difference",
    }


def collect(
    args: Any, field: str, policy: DeepSetsPolicy | None, beta: float, rng: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """One round on ``field``: (own features, blocks, teacher actions), final TV/floor."""
    kw = env_kwargs(args)
    kw.pop("max_steps")
    env = gym.make_vec(
        "swarm_envs/Coverage-v2",
        num_envs=args.swarms,
        max_steps=args.steps + 1,
        **{**kw, "field": field},
    )
    task = task_of(env)[0]
    teacher = DensityFeedbackLaw.for_env(env)
    acting = policy.for_env(env) if policy is not None else None
    f_min = field_min_of(task)
    lo, hi = task.act_low, task.act_high
    o, info = env.reset(seed=int(rng.integers(1 << 31)))
    owns, blks, acts = [], [], []
    for _ in range(args.steps):
        flat = o.reshape(-1, o.shape[-1])
        teach = teacher(flat)
        keep = rng.choice(len(flat), size=min(args.keep * args.swarms, len(flat)))
        sub = flat[keep].astype(np.float64)
        parts = task.obs_layout.split(sub)
        owns.append(own_features(parts, f_min, 0.2))
        off, mask = neighbour_blocks(sub, task.obs_layout, task.dim)
        blks.append(
            np.concatenate(
                [off / task.sensing_radius, mask[..., None].astype(np.float32)], 2
            )
        )
        acts.append(targets(teach[keep], lo, hi))
        use_net = acting is not None and rng.random() >= beta
        a = acting(flat) if use_net else teach
        o, _, _, _, info = env.step(a.reshape(args.swarms, args.n_agents, -1))
    tv = float(np.mean(info["distance"]) / np.mean(info["floor"]))
    env.close()
    return (
        np.concatenate(owns).astype(np.float32),
        np.concatenate(blks).astype(np.float32),
        np.concatenate(acts).astype(np.float32),
        tv,
    )


def targets(actions: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The network's targets: the actions affinely in [−1, 1] (the bounds)."""
    return (actions - 0.5 * (lo + hi)) / (0.5 * (hi - lo))


def main(argv: list[str] | None = None) -> None:
    """Collect, fit, repeat; export the numpy policy."""
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    data: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    net: DeepSets | None = None
    policy: DeepSetsPolicy | None = None
    log = []
    mean = std = w_out = None
    for rnd in range(args.rounds):
        field = f"random:{rnd}"
        beta = 1.0 if rnd == 0 else args.beta / 2 ** (rnd - 1)
        own, blk, act, tv = collect(args, field, policy, beta, rng)
        print(
            f"round {rnd}: {field}, beta {beta:.2f}, {len(own)} samples, "
            f"TV/floor at the end {tv:.2f} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        data.append((own, blk, act))
        own_all = np.concatenate([d[0] for d in data])
        blk_all = torch.from_numpy(np.concatenate([d[1] for d in data]))
        act_all = torch.from_numpy(np.concatenate([d[2] for d in data]))
        if mean is None:
            mean = own_all.mean(0).astype(np.float64)
            std = np.maximum(own_all.std(0), 1e-6).astype(np.float64)
            w_out = torch.from_numpy(1.0 / np.maximum(act.var(0), 1e-6))
            env0 = gym.make_vec(
                "swarm_envs/Coverage-v2", num_envs=1, **env_kwargs(args)
            )
            net = DeepSets(
                env0.task.dim, own.shape[1], act.shape[1], args.phi, args.hidden
            )
            opt = torch.optim.Adam(net.parameters(), lr=args.lr)
        assert net is not None and w_out is not None
        own_t = torch.from_numpy(((own_all - mean) / std).astype(np.float32))
        n = len(own_t)
        for ep in range(args.epochs):
            perm = torch.randperm(n)
            total = 0.0
            for i in range(0, n, args.batch):
                j = perm[i : i + args.batch]
                pred = net(own_t[j], blk_all[j])
                loss = (((pred - act_all[j]) ** 2) * w_out).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += loss.item() * len(j)
            log.append({"round": rnd, "epoch": ep, "loss": total / n})
        print(f"  loss {log[-1]['loss']:.4f}", flush=True)
        info = {
            "script": "baselines/train_deepsets.py",
            "args": vars(args),
            "teacher": "DensityFeedbackLaw",
            "fields": [f"random:{r}" for r in range(rnd + 1)],
            "samples": n,
            "wall_s": round(time.perf_counter() - t0, 1),
            "command": " ".join(
                ["python", "baselines/train_deepsets.py", *sys.argv[1:]]
            ),
        }
        policy = to_numpy(net, mean, std, env0, args, info)
    assert policy is not None
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    policy.save(args.out)
    with open(Path(args.out).with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["round", "epoch", "loss"])
        w.writeheader()
        w.writerows(log)
    print(json.dumps({"out": args.out, **policy.info}, default=str))


if __name__ == "__main__":
    main()
