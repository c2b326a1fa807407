"""Helpers of the kinematic models: sine and cosine, and walls that turn headings.

Numpy references, written like the engine's streams (:mod:`swarm_envs.core.engine.
streams`): only ``+ - * /``, ``floor`` and ``sqrt`` (each one IEEE-754 operation),
no platform ``libm`` and no SIMD loop of numpy's, so a model's trajectory is the
same on every machine and a compiled twin can give the same bits.

* :func:`sincos`: sine and cosine of float64 angles (Cody–Waite reduction by π/2,
  Taylor polynomials on [−π/4, π/4]; within a few ulp of ``numpy.sin``/``cos``);
* :func:`box_walls`: the end of a straight move in a box, with the walls' effect on
  a direction: ``"specular"`` reflects the position (the engine's exact fold,
  :func:`~swarm_envs.core.engine.walls.reflect_box`) and flips the direction's
  component once per reflection; ``"slide"`` stops the move at the wall on the
  axes that reach it (the robot slides along the wall, its heading kept);
* :func:`domain_walls`: the same on occupancy arrays and polygons, through the
  domain's exact ``reflect_segment``: the direction after the path's reflections
  is that of the path's last part (see the function).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

import swarm_envs.core.engine.backend as backend
from swarm_envs.core.engine.model import BoxWalls, Lookup, NonFiniteActions, StepJob
from swarm_envs.core.engine.walls import reflect_box, reflect_segments

__all__ = [
    "WALLS",
    "box_walls",
    "domain_walls",
    "run_twin",
    "sincos",
    "twin_actions",
    "twin_lookup",
]

#: The wall rules of the kinematic models.
WALLS = ("specular", "slide")

# π/2 in two parts (fdlibm's): the first has 33 bits, so k · _PIO2_1 is exact for
# |k| < 2**20 (angles below 1.6e6 rad, far beyond a step's turn).
_PIO2_1 = 1.57079632673412561417e00
_PIO2_1T = 6.07710050650619224932e-11
_TWO_OVER_PI = 2.0 / math.pi
# Taylor coefficients (each a correctly rounded quotient: the same everywhere).
_SIN = tuple((-1.0) ** j / math.factorial(2 * j + 1) for j in range(1, 8))
_COS = tuple((-1.0) ** j / math.factorial(2 * j) for j in range(1, 9))


def _poly(z: NDArray[np.float64], coefs: tuple[float, ...]) -> NDArray[np.float64]:
    """c0 + z (c1 + z (c2 + …)) by Horner's rule."""
    acc = np.full_like(z, coefs[-1])
    for c in coefs[-2::-1]:
        acc = acc * z + c
    return acc


def sincos(
    t: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sine and cosine of float64 angles ``t`` (|t| < 1.6e6), elementwise.

    Returns:
        (sin t, cos t), float64 arrays of the shape of ``t``.
    """
    t = np.asarray(t, dtype=np.float64)
    k = np.floor(t * _TWO_OVER_PI + 0.5)
    r = (t - k * _PIO2_1) - k * _PIO2_1T
    z = r * r
    s = r + (r * z) * _poly(z, _SIN)
    c = 1.0 + z * _poly(z, _COS)
    q = (k - 4.0 * np.floor(k * 0.25)).astype(np.int64)  # k mod 4, in 0..3
    sin = np.where(q == 0, s, np.where(q == 1, c, np.where(q == 2, -s, -c)))
    cos = np.where(q == 0, c, np.where(q == 1, -s, np.where(q == 2, -c, s)))
    return sin, cos


def box_walls(
    y: NDArray[np.float64],
    walls: BoxWalls,
    rule: str,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.bool_]]:
    """A box's walls on unconstrained ends ``y`` (n, d) float64 of straight moves.

    Returns:
        (positions (n, d) float32 in the box, flip (n, d): whether each axis's
        direction component changes sign (specular: an odd number of
        reflections on that axis; slide: never), hit (n, d): whether the move
        reached a wall on that axis).
    """
    n, d = y.shape
    out = np.empty((n, d), dtype=np.float32)
    flip = np.zeros((n, d), dtype=bool)
    hit = np.zeros((n, d), dtype=bool)
    for a in range(d):  # axes (≤ 3), not agents
        lo, hi = walls.low[a], walls.high[a]
        ya = y[:, a]
        hit[:, a] = (ya < lo) | (ya > hi)
        if rule == "specular":
            span = hi - lo
            k = np.floor((ya - lo) / span)  # reflections: |k| (odd k: one flip)
            flip[:, a] = (k - 2.0 * np.floor(k * 0.5)) != 0.0
            out[:, a] = reflect_box(ya.copy(), walls, a)
        else:
            r = np.clip(ya, lo, hi).astype(np.float32)
            np.clip(r, walls.low32[a], walls.high32[a], out=r)
            out[:, a] = r
    return out, flip, hit


def domain_walls(
    domain: Any,
    x: NDArray[np.float32],
    y: NDArray[np.float64],
    rule: str,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float64] | None]:
    """The walls of an occupancy array or polygons on straight moves ``x → y``.

    ``"specular"``: the domain's exact ``reflect_segment``. The direction after
    the reflections is that of the reflected path's last part, the difference of
    the reflected ends of the whole move and of the move shortened by a fraction
    h (h = 1e-3, then 1e-6 and 1e-9 where a reflection fell within that part, so
    the difference was not h times the move's length); exact unless a wall is
    hit within the last 1e-9 of the move. ``"slide"``: a move that meets a wall
    is not made (the agent stays where it was, heading kept): on these domains
    the robot stops at the wall instead of sliding along it (only the box's
    axis-aligned walls slide exactly).

    Returns:
        (positions (n, d) float32 in the free space, hit (n,): whether the move
        met a wall, directions (n, d) float64: the unit direction of the last
        part of the path where ``hit`` (specular), else None).
    """
    end = reflect_segments(domain, x, y)
    hit = np.any(end != y.astype(np.float32), axis=1)
    if rule == "slide":
        end[hit] = x[hit]
        return end, hit, None
    direction = np.zeros(y.shape)
    idx = np.flatnonzero(hit)
    if idx.size:
        xs = x[idx].astype(np.float64)
        disp = y[idx] - xs
        length = np.sqrt((disp * disp).sum(axis=1))
        full = np.empty(disp.shape)
        domain.reflect_segment(x[idx], y[idx], out=full)
        todo = np.arange(idx.size)
        for h in (1e-3, 1e-6, 1e-9):
            short = np.empty((todo.size, disp.shape[1]))
            domain.reflect_segment(
                x[idx[todo]], xs[todo] + (1.0 - h) * disp[todo], out=short
            )
            leg = full[todo] - short
            size = np.sqrt((leg * leg).sum(axis=1))
            good = np.abs(size - h * length[todo]) <= 1e-3 * h * length[todo]
            done = todo[good] if h != 1e-9 else todo
            ok = good if h != 1e-9 else np.ones(todo.size, dtype=bool)
            with np.errstate(invalid="ignore", divide="ignore"):
                direction[idx[done]] = leg[ok] / size[ok, None]
            todo = todo[~good]
            if not todo.size:
                break
        bad = ~np.isfinite(direction[idx]).all(axis=1)  # (a zero move: no turn)
        direction[idx[bad]] = 0.0
    return end, hit, direction


def twin_actions(job: StepJob) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """A step's actions as the fast twins take them, and their bits (the NaN check).

    A read-only action array is copied: the twins' arguments are always writable
    arrays, so each twin compiles one signature.
    """
    actions = job.actions
    if not actions.flags.writeable:
        actions = actions.copy()
    return actions, actions.view(np.uint32).reshape(-1)


def twin_lookup(job: StepJob) -> tuple[Lookup, bool, NDArray, NDArray, NDArray]:
    """The lookup arguments of a fast twin.

    The lookup (or the engine's empty one), whether there is one, and the cells,
    gathered values and counts the twin writes.
    """
    lookup = job.lookup
    if lookup is None:
        lookup_arg = backend.no_lookup(job.x.shape[1])
    else:
        lookup_arg = lookup
    return lookup_arg, lookup is not None, job.cells, job.gathered, job.counts


def run_twin(run_range: Any, args: Any, job: StepJob) -> bool:
    """Run a twin's parts on the engine's threads; NaN/inf actions raise, moving nothing.

    Raises:
        NonFiniteActions: When a part found NaN or inf actions.
    """
    if not backend.run_parts(run_range, args, job):
        raise NonFiniteActions("the actions hold NaN or inf (nothing moved)")
    return True
