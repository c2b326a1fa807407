"""Run-and-tumble robots: straight runs at a chosen speed, tumbles at a chosen rate.

One step of length dt with the controls held over it (clipped actions: speed
v ∈ [0, speed_max], tumble rate λ ∈ [0, tumble_max]), 2-D:

* the move along the heading e, with the walls, exactly as the unicycle's
  (:mod:`swarm_envs.core.dynamics.unicycle`);
* the tumble, at the end of the step: with the uniform U (variate 0) the agent
  tumbles when log U > −λ dt (probability 1 − exp(−λ dt)); a tumbling agent's new
  heading is (cos φ, sin φ) with φ = 2π U' (U', variate 1), by the package's own
  sine and cosine;
* ``wall_contact`` is 1 where the move met a wall.

The heading law stays uniform under tumbles, so with v = c/F the density ∝ F,
uniform in heading, is stationary for any tumble rate (docs/kinematics.md); a
tumble rate ∝ v keeps the run length constant.

:meth:`RunAndTumble.step_reference` is the specification (numpy over all agents);
:meth:`RunAndTumble.step_fast` is its numba twin on boxes, the same bits (tested).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

import swarm_envs.core.engine.backend as backend
import swarm_envs.core.engine.streams as streams
from swarm_envs.core.dynamics._kinematics import (
    run_twin,
    sincos,
    twin_actions,
    twin_lookup,
)
from swarm_envs.core.dynamics.unicycle import HeadingDynamics
from swarm_envs.core.engine.model import StepJob, clip_actions

__all__ = ["RunAndTumble"]


class RunAndTumble(HeadingDynamics):
    """Run-and-tumble robots: speed and tumble rate.

    Args:
        walls: ``"specular"`` or ``"slide"``.
    """

    name: ClassVar[str] = "run_and_tumble"
    controls: ClassVar[tuple[str, ...]] = ("speed", "tumble")
    default_controls: ClassVar[tuple[str, ...]] = ("speed", "tumble")

    @classmethod
    def from_config(cls, config: Any) -> RunAndTumble:  # noqa: D102
        return cls(walls=config.walls)

    def variates(self, dim: int) -> int:
        """Two uniforms: the tumble (variate 0) and the new heading (variate 1)."""
        return 2

    def step_reference(self, job: StepJob) -> None:
        """The step of every agent in numpy (see the module docstring)."""
        ctl = clip_actions(job.actions, job.bounds)
        cols = job.columns
        speed = ctl[:, cols["speed"]].astype(np.float64)
        assert job.state is not None
        e, contact = self._move(job, speed, job.state[:, :2].astype(np.float64))
        if "tumble" in cols:
            rate = ctl[:, cols["tumble"]].astype(np.float64)
            can = np.flatnonzero(rate > 0.0)
            if can.size:
                swarm, agent = self._agents(job)
                head = streams.head_block(job.key, swarm[can], agent[can], job.step, 0)
                u = streams.log_unit(streams.uniform_open(head[0]))
                sel = u > -rate[can] * job.dt
                go = can[sel]
                phi = (2.0 * math.pi) * streams.uniform_open(head[1][sel])
                s, c = sincos(phi)
                e[go, 0] = c
                e[go, 1] = s
        self._store(job, e, contact)

    def step_fast(self, job: StepJob) -> bool:
        """The numba twin, for 2-D boxes (False elsewhere or without numba)."""
        if job.walls is None or not backend.fast_enabled():
            return False
        from swarm_envs.core.dynamics import _run_and_tumble_numba as fast
        from swarm_envs.core.dynamics import _unicycle_numba as uni

        assert job.state is not None and job.state_out is not None
        cols = job.columns
        actions, bits = twin_actions(job)
        lookup, has_lookup, cells, gathered, counts = twin_lookup(job)
        args = fast.Args(
            job.x,
            job.state,
            job.x_out,
            job.state_out,
            job.active_out,
            actions,
            bits,
            job.bounds,
            cols["speed"],
            cols.get("tumble", -1),
            float(job.dt),
            self.walls == "specular",
            np.uint32(job.key[0]),
            np.uint32(job.key[1]),
            np.uint32(job.step & 0xFFFFFFFF),
            job.n_agents,
            job.walls,
            lookup,
            has_lookup,
            cells,
            gathered,
            counts,
            uni._S,
            uni._C,
        )
        return run_twin(fast.run_range, args, job)
