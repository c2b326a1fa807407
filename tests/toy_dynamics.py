"""A toy dynamics model written against the engine's interface alone (for the tests).

Uniform jumps of size D·sqrt(dt) per axis, reflected at the walls: not the diffusive
model, so a trajectory that uses it cannot pass for a diffusive one.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from swarm_envs.core.engine import Dynamics, StepJob, clip_actions, streams
from swarm_envs.core.engine.walls import reflect_box, reflect_segments


class Hop(Dynamics):
    """A toy model written against the engine only: uniform jumps of D·sqrt(dt)."""

    name: ClassVar[str] = "toy_hop"
    controls: ClassVar[tuple[str, ...]] = ("diffusion",)

    def variates(self, dim: int) -> int:
        return dim

    def step_reference(self, job: StepJob) -> None:
        total, d = job.x.shape
        ctl = clip_actions(job.actions, job.bounds)
        agent = np.arange(total, dtype=np.int64)
        swarm = agent // job.n_agents
        agent -= swarm * job.n_agents
        head = streams.head_block(job.key, swarm, agent, job.step, 0)
        size = ctl[:, job.columns["diffusion"]].astype(np.float64) * np.sqrt(job.dt)
        job.active_out[...] = job.active
        y = np.empty((total, d))
        for a in range(d):
            y[:, a] = job.x[:, a] + size * (streams.uniform_open(head[a]) - 0.5)
        if job.walls is None:
            job.x_out[...] = reflect_segments(job.domain, job.x, y)
        else:
            for a in range(d):
                job.x_out[:, a] = reflect_box(y[:, a], job.walls, a)
