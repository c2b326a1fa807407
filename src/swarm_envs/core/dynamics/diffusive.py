"""The paper's diffusive agents: diffusion, drift and active/passive switching.

One step of length dt with the controls held over it (clipped actions: diffusion
coefficient D, drift velocity a, active→passive rate H; the passive→active rate k
is a parameter):

* the switch time: an agent's rate is H if active, k if passive; with the uniform
  U (variate d of the agent) its switch time is τ = −log U / rate, a switch within
  the step when τ < dt, i.e. log U > −rate·dt (probability 1 − exp(−rate dt));
* the agent moves for the part of the step it is active: the fraction w = 1 (an
  active agent that stays active), τ/dt (one that switches off), 1 − τ/dt (a
  passive one that switches on) or 0 (one that stays passive);
* the move, in float64 from the float32 position, with the normals Z_a (variates
  0 … d − 1):  y_a = x_a + (sqrt(2 dt) · D · sqrt(w) · Z_a + a_a · (dt · w))
  (Itô: D² is the diffusivity, the stationary law of pure diffusion ∝ 1/D²);
* specular reflection at the walls (a box: mirror, else the exact fold; other
  domains: their ``reflect_segment``), rounded to float32 once;
* the switch: the flag flips where τ < dt.

With D and H held the step is exact in law for each agent; what the held control
costs is a stationary bias first order in dt (the envs' defaults bound it below the
sampling floor). One switch per agent and step is simulated (a second one has
probability O(H k dt²)).

:meth:`Diffusive.step_reference` is the specification (numpy over all agents);
:meth:`Diffusive.step_fast` is its numba twin over chunks on every core, the same
bits (tested), for box domains.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

import swarm_envs.core.engine.backend as backend
import swarm_envs.core.engine.streams as streams
from swarm_envs.core.engine.model import (
    Dynamics,
    NonFiniteActions,
    StepJob,
    clip_actions,
)
from swarm_envs.core.engine.walls import reflect_box, reflect_segments

__all__ = ["Diffusive"]


class Diffusive(Dynamics):
    """Diffusion–drift–switching agents (the paper's SDE), reflected at the walls.

    Args:
        k: The passive→active rate, ≥ 0.
    """

    name: ClassVar[str] = "diffusive"
    controls: ClassVar[tuple[str, ...]] = ("diffusion", "drift", "switching")

    def __init__(self, k: float = 0.0) -> None:
        k = float(k)
        if not (math.isfinite(k) and k >= 0):
            raise ValueError(f"k must be ≥ 0 and finite, got {k!r}")
        self.k = k

    @classmethod
    def from_config(cls, config: Any) -> Diffusive:  # noqa: D102 - see the base class
        return cls(k=config.k)

    def variates(self, dim: int) -> int:
        """D normals (variates 0 … d − 1) and the switching uniform (variate d)."""
        return dim + 1

    # ------------------------------------------------------------ reference
    def step_reference(self, job: StepJob) -> None:
        """The step of every agent in numpy (see the module docstring)."""
        x, on = job.x, job.active
        total, d = x.shape
        ctl = clip_actions(job.actions, job.bounds)
        cols = job.columns
        agent = np.arange(total, dtype=np.int64)
        swarm = agent // job.n_agents
        agent -= swarm * job.n_agents
        head = streams.head_block(job.key, swarm, agent, job.step, 0)
        zeros = np.zeros(total)
        diff = (
            ctl[:, cols["diffusion"]].astype(np.float64)
            if "diffusion" in cols
            else zeros
        )
        h = (
            ctl[:, cols["switching"]].astype(np.float64)
            if "switching" in cols
            else zeros
        )
        rate = np.where(on, h, self.k)
        w = on.astype(np.float64)
        flip = np.zeros(total, dtype=bool)
        can = np.flatnonzero(rate > 0.0)
        if can.size:
            e = streams.log_unit(streams.uniform_open(head[d, can]))
            q = -rate[can] * job.dt
            switch = e > q
            sel = can[switch]
            flip[sel] = True
            frac = e[switch] / q[switch]
            w[sel] = np.where(on[sel], frac, 1.0 - frac)
        job.x_out[...] = x
        np.not_equal(on, flip, out=job.active_out)
        mv = np.flatnonzero(w > 0.0)
        if not mv.size:
            return
        amp = math.sqrt(2.0 * job.dt) * diff[mv]
        amp = amp * np.sqrt(w[mv])
        dtw = job.dt * w[mv]
        y = np.empty((mv.size, d))
        for a in range(d):  # axes (≤ 3), not agents
            z = streams.normals(
                job.key, swarm[mv], agent[mv], job.step, a, first=head[a, mv]
            ).astype(np.float64)
            xa = x[mv, a].astype(np.float64)
            if "drift" in cols:
                v = ctl[mv, cols["drift"] + a].astype(np.float64)
                y[:, a] = xa + (amp * z + v * dtw)
            else:
                y[:, a] = xa + amp * z
        if job.walls is not None:
            for a in range(d):
                job.x_out[mv, a] = reflect_box(y[:, a], job.walls, a)
        else:
            job.x_out[mv] = reflect_segments(job.domain, x[mv], y)

    # ----------------------------------------------------------------- fast
    def step_fast(self, job: StepJob) -> bool:
        """The numba twin, for box domains (False elsewhere or without numba)."""
        if job.walls is None or not backend.fast_enabled():
            return False
        from swarm_envs.core.dynamics import _diffusive_numba as fast

        cols = job.columns
        lookup = job.lookup
        actions = job.actions
        if not actions.flags.writeable:  # (one compiled signature: writable arrays)
            actions = actions.copy()
        args = fast.Args(
            job.x,
            job.active,
            job.x_out,
            job.active_out,
            actions,
            actions.view(np.uint32).reshape(-1),
            job.bounds,
            cols.get("diffusion", -1),
            cols.get("drift", -1),
            cols.get("switching", -1),
            self.k,
            float(job.dt),
            math.sqrt(2.0 * job.dt),
            np.uint32(job.key[0]),
            np.uint32(job.key[1]),
            np.uint32(job.step & 0xFFFFFFFF),
            job.n_agents,
            job.walls,
            lookup if lookup is not None else backend.no_lookup(job.x.shape[1]),
            lookup is not None,
            job.cells,
            job.gathered,
            job.counts,
            streams.ZIG_KI,
            streams.ZIG_WI,
            streams.ZIG_FI,
        )
        if not backend.run_parts(fast.run_range, args, job):
            raise NonFiniteActions("the actions hold NaN or inf (nothing moved)")
        return True
