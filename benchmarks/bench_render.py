"""Cost of an ``rgb_array`` frame: the numpy raster renderer against matplotlib.

Run: ``.venv/bin/python benchmarks/bench_render.py`` (``--n`` the swarm sizes,
``--rounds`` the rounds, ``--frames`` frames per timing). Figures in
docs/rendering.md.

Setting: ``swarm_envs/Coverage-v2`` defaults (2-D, case-1 field), the swarm after
20 steps of its upper-bound actions (spread over the box, some agents passive).
For each N, in one process and interleaved round by round (machine load hits
every row alike), the median over ``--rounds`` rounds of the mean time of
``--frames`` calls:

* ``step``: ``env.step`` alone (the reference: a video recorded at step speed);
* ``raster``: ``env.render()`` with the default renderer (numpy, cached field
  and walls), also with the ``rooms`` and ``maze`` domains, in 1-D and 3-D,
  with heading arrows (an (N, 2) array of unit vectors handed to the renderer:
  what a task with headings costs to draw) and with 8 sensing circles;
* ``matplotlib``: ``env.render()`` with ``render_backend="matplotlib"`` (the
  ``rgb_array`` renderer before; fewer frames, it is slow); ``human (Agg)``: a
  step of a ``render_mode="human"`` env, which draws its matplotlib window
  (here on the Agg backend, so no window is shown);
* ``graph raster`` / ``graph matplotlib``: a ``swarm_envs/GraphCoverage-v1`` frame
  (``grid`` and ``geometric`` graphs) with each renderer;
* ``step + raster``: a step then a frame, what ``RecordVideo`` does per step
  before encoding (moviepy; ``--video`` also times ``RecordVideo`` itself when
  moviepy is installed).

Prints a Markdown table: ms per call and the calls per second it sustains.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the ids)
from swarm_envs.render import RasterRenderer

ID = "swarm_envs/Coverage-v2"


def _env(n: int, **kw: object) -> gym.Env:
    env = gym.make(ID, n_agents=n, render_mode="rgb_array", **kw)
    env.reset(seed=0)
    high = env.action_space.high
    for _ in range(20):
        env.step(high)
    env.render()  # the renderer and its background are built outside the timing
    return env


def _timer(fn: Callable[[], object], frames: int) -> Callable[[], float]:
    def run() -> float:
        t0 = time.perf_counter()
        for _ in range(frames):
            fn()
        return (time.perf_counter() - t0) / frames

    return run


def _cases(n: int, frames: int) -> dict[str, Callable[[], float]]:
    cases: dict[str, Callable[[], float]] = {}
    env = _env(n)
    zero = np.zeros(env.action_space.shape, np.float32)
    env.unwrapped.task.max_steps = 10**9  # never truncated while timing steps
    cases["step"] = _timer(lambda: env.step(zero), frames)
    cases["raster"] = _timer(env.render, frames)

    def step_render() -> None:
        env.step(zero)
        env.render()

    cases["step + raster"] = _timer(step_render, frames)
    for dom in ("rooms", "maze"):
        e = _env(n, domain=dom)
        cases[f"raster, {dom}"] = _timer(e.render, frames)
    for dim in (1, 3):
        e = _env(n, dim=dim)
        cases[f"raster, {dim}-D"] = _timer(e.render, frames)
    task = env.unwrapped.task
    rng = np.random.default_rng(0)
    h = rng.normal(size=(n, 2))
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    r = RasterRenderer(task.field, domain=task.domain)
    x, act = task.swarm.positions[0], task.swarm.active[0]
    hist = task.history[0]
    cases["raster, headings"] = _timer(
        lambda: r.draw(x, act, distances=hist, headings=h), frames
    )
    cases["raster, sensing"] = _timer(
        lambda: r.draw(x, act, distances=hist, sensing_radius=0.05), frames
    )
    for graph in ("grid", "geometric"):
        g = gym.make(
            "swarm_envs/GraphCoverage-v1",
            n_agents=n,
            graph=graph,
            render_mode="rgb_array",
        )
        g.reset(seed=0)
        g.render()
        cases[f"graph raster, {graph}"] = _timer(g.render, frames)
        gm = gym.make(
            "swarm_envs/GraphCoverage-v1",
            n_agents=n,
            graph=graph,
            render_mode="rgb_array",
            render_backend="matplotlib",
        )
        gm.reset(seed=0)
        cases[f"graph matplotlib, {graph}"] = _timer(gm.render, max(2, frames // 10))
    mpl = _env(n, render_backend="matplotlib")
    cases["matplotlib"] = _timer(mpl.render, max(2, frames // 10))
    # human mode on the Agg backend (no window): matplotlib's draw, as in a window.
    import matplotlib

    matplotlib.use("Agg")
    human = gym.make(ID, n_agents=n, render_mode="human")
    human.reset(seed=0)
    human.unwrapped.task.max_steps = 10**9
    cases["human (Agg): step + draw"] = _timer(
        lambda: human.step(zero), max(2, frames // 10)
    )
    return cases


def _video(n: int, steps: int, backend: str | None = None) -> float | None:
    """Steps per second through ``RecordVideo``, encoding included (None: no moviepy)."""
    try:
        import moviepy  # noqa: F401
    except ImportError:
        return None
    with tempfile.TemporaryDirectory() as d:
        kw = {} if backend is None else {"render_backend": backend}
        env = gym.make(ID, n_agents=n, render_mode="rgb_array", max_steps=steps, **kw)
        env = gym.wrappers.RecordVideo(env, d, episode_trigger=lambda _: True)
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, np.float32)
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(zero)
        env.close()  # (encodes the video)
        return steps / (time.perf_counter() - t0)


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=[300, 3000, 30000])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--video", action="store_true", help="time RecordVideo (moviepy)")
    args = p.parse_args()
    for n in args.n:
        cases = _cases(n, args.frames)
        times: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(args.rounds):
            for k, run in cases.items():
                times[k].append(run())
        print(f"\nN = {n}\n")
        print("| case | ms per call | calls/s |")
        print("|---|---:|---:|")
        for k, ts in times.items():
            med = statistics.median(ts)
            print(f"| {k} | {1e3 * med:.2f} | {1 / med:.0f} |")
        if args.video:
            raster = _video(n, 200)
            if raster is None:
                print("\nRecordVideo: moviepy is not installed")
            else:
                mpl_sps = _video(n, 20, "matplotlib")
                print(
                    f"\nRecordVideo, encoding included: {raster:.1f} steps/s (raster, "
                    f"200 steps), {mpl_sps:.1f} steps/s (matplotlib, 20 steps)"
                )


if __name__ == "__main__":
    main()
