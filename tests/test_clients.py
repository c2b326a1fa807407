"""The clients' stock scripts (baselines/clients/, docs/clients.md) in a tiny mode.

Each runs as a user would run it (a subprocess, sizes from environment variables) and
must end with its ``SWARM_RESULT`` line and result file: the trained policy's, the
diffusion law's and random actions' final distances, finite and in (0, 2], and the
training's curve with one finite entry per iteration.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = ROOT / "baselines" / "clients"


def run_client(script: str, env: dict[str, str], result: Path) -> dict:
    """Runs a client script; checks its printed result equals its result file."""
    out = subprocess.run(
        [sys.executable, str(CLIENTS / script)],
        capture_output=True,
        text=True,
        timeout=240,
        env={
            **os.environ,
            "MPLBACKEND": "Agg",
            "OMP_NUM_THREADS": "1",
            "RESULT": str(result),
            **env,
        },
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    line = [x for x in out.stdout.splitlines() if x.startswith("SWARM_RESULT ")]
    assert line, out.stdout[-2000:]
    printed = json.loads(line[-1].split(" ", 1)[1])
    assert json.loads(result.read_text()) == printed
    for key in ("policy", "policy_sampled", "law", "random"):
        assert 0 < printed[key] <= 2, printed
    assert np.isfinite(printed["halfway"]), printed
    assert printed["train_wall_s"] > 0 and printed["train_cpu_s"] > 0, printed
    return printed


def test_benchmarl_stock_experiment_runs_and_reports(tmp_path):
    """BenchMARL's stock entry (MAPPO, its default configs) on the package's task."""
    pytest.importorskip("benchmarl")
    res = run_client(
        "benchmarl_mappo.py",
        {
            "N_AGENTS": "20",
            "MAX_STEPS": "20",
            "FRAMES_PER_BATCH": "20",
            "N_ITERS": "2",
            "MINIBATCH_ITERS": "1",
            "SAVE_FOLDER": str(tmp_path / "bm"),
        },
        tmp_path / "result.json",
    )
    assert res["algorithm"] == "mappo" and res["task"] == "yaml"
    assert len(res["curve"]) == 2 and np.isfinite(res["curve"]).all(), res


def test_sb3_ppo_defaults_run_and_report(tmp_path):
    """SB3's PPO("MlpPolicy", env) on AgentVecEnv, log features, tiny rollouts."""
    pytest.importorskip("stable_baselines3")
    res = run_client(
        "sb3_ppo.py",
        {
            "N_AGENTS": "20",
            "MAX_STEPS": "20",
            "N_STEPS": "16",
            "TOTAL_TIMESTEPS": str(2 * 16 * 20),
            "EVAL_SWARMS": "1",
            "FEATURES": "log",
            "SWARM_KWARGS": '{"controls": ["diffusion"]}',
        },
        tmp_path / "result.json",
    )
    assert res["timesteps"] == 2 * 16 * 20, res
    assert len(res["curve"]) == 2 and np.isfinite(res["curve"]).all(), res
