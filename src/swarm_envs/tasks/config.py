"""Task configs: frozen, typed dataclasses, the single source of keywords and defaults.

Every face of a task (Gymnasium ``Env`` and ``VectorEnv``, PettingZoo parallel and
AEC, SB3 ``AgentVecEnv``, the CLI, the benchmark, the training scripts) takes the
same keywords, or one ``config=`` object, and they all go through these classes::

    cfg = CoverageConfig(n_agents=500, controls=("diffusion",))
    env = gymnasium.make("swarm_envs/Coverage-v0", config=cfg)
    env = gymnasium.make("swarm_envs/Coverage-v0", n_agents=500)  # same thing
    cfg2 = cfg.replace(dt=0.001)                                   # a new config

A config is validated once, in ``__post_init__`` (so also by ``from_dict`` and
``replace``): a misspelt field raises ``TypeError`` with the closest name, a bad value
``ValueError``/``TypeError`` naming the field and its allowed range. What needs the
built field (its box, its range) is checked when the task is built, before any state
exists. A config copies and freezes what it is given: arrays become read-only
copies, dicts immutable mappings (``types.MappingProxyType`` of a copy), lists
tuples, so mutating the caller's objects afterwards changes nothing; configs compare
field by field and hash consistently with that (``__hash__``). ``to_dict()`` /
``from_dict()`` round-trip through plain Python values (the training YAML and the
``.npz`` policy records use them); a field given as a ``ScalarField``, an array or
a callable is kept as that object.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, TypeVar

import numpy as np

from swarm_envs.core.fields import ScalarField, preset_names, real_values
from swarm_envs.core.layout import (
    CONTROL_NAMES,
    GRAPH_OBSERVATION_NAMES,
    KINEMATIC_CONTROL_NAMES,
    KINEMATIC_OBSERVATION_NAMES,
    OBSERVATION_NAMES,
)
from swarm_envs.core.metrics import METRICS
from swarm_envs.core.validate import (
    ArgumentTypeError,
    check_choice,
    check_float,
    check_int,
    check_int_tuple,
    check_keys,
    check_names,
)

__all__ = [
    "COVERAGE_REWARDS",
    "CoverageConfig",
    "FieldEstimationConfig",
    "GraphCoverageConfig",
    "TaskConfig",
]

C = TypeVar("C", bound="TaskConfig")

#: Reward names of the coverage tasks (box and graph).
COVERAGE_REWARDS = ("distance", "improvement", "difference")
#: Observations of the others (Coverage-v2 only; ``swarm_envs.core.sensing``).
SENSING_OBSERVATIONS = ("density", "density_gradient", "neighbours")
#: Largest swarm a config accepts (memory: 10⁸ agents × 3-D float32 = 1.2 GB).
MAX_AGENTS = 10**8


def _doc(text: str, **kw: Any) -> Any:
    """A dataclass field with help text (the CLI's option help)."""
    return dataclasses.field(metadata={"doc": text}, **kw)


def _check_dim(value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ArgumentTypeError(f"dim must be 1, 2 or 3 (an integer), got {value!r}")
    if value not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {value!r}")
    return int(value)


def _check_domain(domain: Any, options: Any) -> Any:
    """The checks of the ``domain`` / ``domain_options`` fields shared by the configs.

    The domain itself is built (and fully checked) by the task; here what can be
    told without the field: the kind of value (a preset name, a domain object, an
    occupancy array of booleans or 0/1 integers, polygons), a preset's name and
    its option names, and the options' type.

    Returns:
        The domain, array-likes as arrays (an occupancy array) or tuples of (k, 2)
        float arrays (polygons).
    """
    from swarm_envs.core.domain import Box
    from swarm_envs.core.domain_presets import DOMAIN_PRESETS
    from swarm_envs.core.occupancy import OccupancyDomain
    from swarm_envs.core.polygon import PolygonDomain

    if options is not None and not isinstance(options, Mapping):
        raise ArgumentTypeError(
            f"domain_options must be a dict, got {type(options).__name__}"
        )
    if isinstance(domain, str):
        check_choice("domain preset", domain, ("rooms", "obstacles", "maze"))
        if options:
            params = inspect.signature(DOMAIN_PRESETS[domain]).parameters
            check_keys(f"domain_options of the {domain!r} preset", options, params)
        return domain
    if options:
        given = "given without a domain" if domain is None else "given with a domain"
        raise ValueError(
            f"domain_options {given} preset: they are the parameters of a domain "
            f"preset (rooms, obstacles, maze), and domain is {type(domain).__name__}"
        )
    if domain is None or isinstance(domain, Box | OccupancyDomain | PolygonDomain):
        return domain
    if isinstance(domain, Mapping):  # {"outer": ring, "holes": [ring, ...]}
        check_keys("polygon domain key(s)", domain, ("outer", "holes"))
        if "outer" not in domain:
            raise ValueError("a polygon domain dict needs an 'outer' ring")
        return {
            "outer": _ring(domain["outer"], "domain['outer']"),
            "holes": tuple(
                _ring(r, f"domain['holes'][{i}]")
                for i, r in enumerate(domain.get("holes", ()))
            ),
        }
    if isinstance(domain, list | tuple) and domain and np.ndim(domain[0]) == 2:
        return tuple(_ring(r, f"domain[{i}]") for i, r in enumerate(domain))
    if isinstance(domain, bool) or np.isscalar(domain):
        raise ArgumentTypeError(
            "domain must be None, a Box, a domain object, an occupancy array over the "
            "box (booleans or 0/1 integers, True = free), polygons [outer, *holes] "
            f"or a preset name ('rooms', 'obstacles', 'maze'), got {domain!r}"
        )
    try:
        arr = np.asarray(domain)
    except (ValueError, TypeError):
        arr = np.asarray(domain, dtype=object)
    if arr.dtype != np.bool_ and not (
        arr.dtype.kind in "iu" and arr.size and np.isin(arr, (0, 1)).all()
    ):
        raise ArgumentTypeError(
            "domain must be None, a Box, a domain object, an occupancy array over the "
            "box (booleans or 0/1 integers, True = free), polygons [outer, *holes] "
            f"or a preset name; got {type(domain).__name__} of dtype {arr.dtype}"
        )
    if not 1 <= arr.ndim <= 3 or min(arr.shape) < 1:
        raise ValueError(
            f"an occupancy domain must have 1, 2 or 3 axes and ≥ 1 cell per axis, got "
            f"shape {arr.shape}"
        )
    return arr


def _ring(ring: Any, name: str) -> np.ndarray:
    """A polygon ring: a (k, 2) array of finite numbers, k ≥ 3."""
    try:
        arr = np.asarray(ring, dtype=np.float64)
    except (ValueError, TypeError):
        raise ArgumentTypeError(
            f"{name} must be a (k, 2) array of vertices, got {ring!r}"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
        raise ValueError(
            f"{name} must be a (k, 2) array of k ≥ 3 vertices, got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _freeze(value: Any) -> Any:
    """A read-only copy: arrays read-only, dicts immutable mappings, lists tuples."""
    if isinstance(value, np.ndarray):
        out = np.array(value, copy=True)
        out.setflags(write=False)
        return out
    if isinstance(value, Mapping):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    """Plain values for pickling and ``to_dict``: mappings as dicts (recursively)."""
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(_thaw(v) for v in value)
    return value


def _equal(a: Any, b: Any) -> bool:
    """Field equality: arrays by value, mappings and tuples item by item."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        try:
            return bool(np.array_equal(np.asarray(a), np.asarray(b)))
        except (ValueError, TypeError):
            return False
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    try:
        return bool(a == b)
    except (ValueError, TypeError):
        return a is b


def _hashable(value: Any) -> Any:
    """A hashable stand-in, equal for values that :func:`_equal` calls equal."""
    if isinstance(value, np.ndarray):
        return ("ndarray", value.shape)  # (equal arrays have equal shapes)
    if isinstance(value, Mapping):
        return ("mapping", frozenset((k, _hashable(v)) for k, v in value.items()))
    if isinstance(value, tuple):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, float) and math.isnan(value):
        return ("nan",)
    try:
        hash(value)
    except TypeError:  # mutable objects compare by identity
        return ("id", id(value))
    return value


def _check_dynamics(name: Any, streams: str) -> None:
    """A known dynamics model; one other than diffusive only on the engine's streams."""
    from swarm_envs.core.dynamics import dynamics_class

    dynamics_class(name)
    if name != "diffusive" and streams != "engine":
        raise ValueError(
            f"dynamics={name!r} needs streams='engine' (Coverage-v2); the numpy "
            f"streams of streams={streams!r} step the diffusive model only"
        )


def _check_field_spec(value: Any, name: str = "field") -> Any:
    """A preset name, a ScalarField, a callable or a finite numeric array."""
    if isinstance(value, str):
        if value.startswith("random:"):  # a seeded random field, "random:SEED"
            seed = value.split(":", 1)[1]
            if not seed.isdigit():
                raise ValueError(
                    f"{name} {value!r}: a random field is 'random:SEED' with an "
                    "integer SEED ≥ 0"
                )
            return value
        check_choice(f"{name} preset", value, preset_names())
        return value
    if isinstance(value, ScalarField) or callable(value):
        return value
    if isinstance(value, bool) or np.isscalar(value):
        raise ArgumentTypeError(
            f"{name} must be a preset name {preset_names()}, a ScalarField, a "
            f"callable F(x) or an array of grid values, got the scalar {value!r} "
            "(for a constant field use field='constant')"
        )
    try:
        arr = np.asarray(value)
    except Exception:  # ragged nested sequences and the like
        arr = np.asarray(value, dtype=object)
    if arr.dtype.kind == "c":
        real_values(arr, name)  # (raises: a field must be real)
    if arr.dtype.kind not in "fiu":
        raise ArgumentTypeError(
            f"{name} must be a preset name, a ScalarField, a callable or a numeric "
            f"array of grid values, got {type(value).__name__} of dtype {arr.dtype}"
        )
    if arr.ndim not in (1, 2, 3) or min(arr.shape) < 2:
        raise ValueError(
            f"{name} array must be 1-, 2- or 3-D with ≥ 2 values per axis, got shape "
            f"{arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} array contains NaN or inf")
    return arr


def _real_array(name: str, value: Any, what: str) -> np.ndarray:
    """``value`` as an array of real numbers (booleans and integers allowed)."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):  # ragged sequences
        arr = np.asarray(value, dtype=object)
    if arr.dtype.kind == "c":
        real_values(arr, name)  # (raises: complex values, named)
    if arr.dtype.kind not in "biuf":
        raise ArgumentTypeError(
            f"{name} must be {what} (an array of real numbers), got "
            f"{type(value).__name__} of dtype {arr.dtype}"
        )
    return arr


def _check_observed(obs: Any) -> tuple[Any, Any]:
    """``observed`` as (low, high): two numbers, or two points of 1-3 numbers."""
    try:
        pair = tuple(obs)
    except TypeError:
        raise ArgumentTypeError(
            f"observed must be (low, high) or a Box, got {obs!r}"
        ) from None
    if len(pair) != 2:
        raise ValueError(
            "observed must be a pair (low, high) — numbers in 1-D, points in "
            f"2-D — got {len(pair)} entries: {obs!r}"
        )
    ends = []
    for end in pair:
        try:
            a = np.asarray(end, dtype=np.float64)
        except (ValueError, TypeError):
            raise ArgumentTypeError(
                f"observed must be (low, high) of numbers (1-D) or of points, got "
                f"{obs!r}"
            ) from None
        if a.ndim > 1 or a.size not in (1, 2, 3) or not np.isfinite(a).all():
            raise ValueError(
                f"observed must be (low, high) of finite numbers (1-D) or points of 1-3 "
                f"numbers, got {obs!r}"
            )
        ends.append(a)
    lo, hi = ends
    if lo.shape != hi.shape or not (hi > lo).all():
        raise ValueError(
            f"observed must be (low, high) with high > low on every axis, got {obs!r}"
        )
    if lo.ndim == 0:
        return float(lo), float(hi)
    return tuple(lo.tolist()), tuple(hi.tolist())


def _check_cell_width(value: Any) -> float | tuple[float, ...]:
    """``cell_width``: one number > 0 or one per axis (1-3 of them)."""
    if isinstance(value, bool) or isinstance(value, str):
        raise ArgumentTypeError(
            f"cell_width must be a number > 0 or one per axis, got {value!r}"
        )
    try:
        a = np.asarray(value, dtype=np.float64)
    except (ValueError, TypeError):
        raise ArgumentTypeError(
            f"cell_width must be a number > 0 or one per axis, got {value!r}"
        ) from None
    if a.ndim > 1 or a.size not in (1, 2, 3) or (a.ndim == 1 and a.size == 0):
        raise ValueError(
            f"cell_width must be a number > 0 or one per axis (1-3), got {value!r}"
        )
    if not np.isfinite(a).all() or a.min() <= 0:
        raise ValueError(f"cell_width must be > 0 and finite, got {value!r}")
    return float(a) if a.ndim == 0 else tuple(a.tolist())


@dataclass(frozen=True, eq=False)
class TaskConfig:
    """Base of the task configs: replace, to_dict/from_dict, keyword checks."""

    #: Task name (``"coverage"``, ``"graph_coverage"``, ``"field_estimation"``).
    task: ClassVar[str] = ""

    def __post_init__(self) -> None:
        self._validate()
        for name in self.names():  # copies: the caller's objects stay the caller's
            self._set(name, _freeze(getattr(self, name)))

    def _validate(self) -> None:  # pragma: no cover - every subclass overrides
        raise NotImplementedError

    def _set(self, name: str, value: Any) -> None:
        """Store a normalised value (configs are frozen)."""
        object.__setattr__(self, name, value)

    #: Defaults of each env id version; v0 is the dataclass's own defaults.
    VERSIONS: ClassVar[dict[int, dict[str, Any]]] = {0: {}}

    # ------------------------------------------------------------- building
    @classmethod
    def defaults(cls: type[C], version: int = 0) -> C:
        """The config of an env id version (``Coverage-v1`` → ``defaults(1)``).

        Raises:
            ValueError: On a version this task does not have.
        """
        if version not in cls.VERSIONS:
            raise ValueError(
                f"{cls.__name__} has versions {sorted(cls.VERSIONS)}, got {version!r}"
            )
        return cls(**cls.VERSIONS[version])

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def make(
        cls: type[C],
        config: C | Mapping[str, Any] | None = None,
        version: int = 0,
        **kw: Any,
    ) -> C:
        """A config from ``config=`` and/or keywords (keywords override it).

        Without ``config`` the keywords apply to the defaults of the env id
        ``version`` (:meth:`defaults`).

        Raises:
            TypeError: On a misspelt keyword (with the closest name) or a
                ``config`` of another task.
        """
        check_keys(f"{cls.__name__} keyword(s)", kw, cls.names())
        if config is None:
            return cls.defaults(version).replace(**kw) if kw else cls.defaults(version)
        if isinstance(config, Mapping):
            return cls.from_dict({**config, **kw})
        if not isinstance(config, cls):
            raise ArgumentTypeError(
                f"config must be a {cls.__name__} (or a dict), got "
                f"{type(config).__name__}"
            )
        return config.replace(**kw) if kw else config

    def replace(self: C, **kw: Any) -> C:
        """A copy with some fields changed (validated again)."""
        check_keys(f"{type(self).__name__} field(s)", kw, self.names())
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict of plain values (tuples become lists, mappings dicts)."""
        out: dict[str, Any] = {}
        for name in self.names():
            v = _thaw(getattr(self, name))
            out[name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls: type[C], d: Mapping[str, Any]) -> C:
        """Inverse of :meth:`to_dict`, validated like the constructor.

        Raises:
            TypeError: On an unknown key (with the closest name) or a value of the
                wrong kind.
            ValueError: On a bad value, naming the field.
        """
        if not isinstance(d, Mapping):
            raise ArgumentTypeError(
                f"from_dict needs a mapping, got {type(d).__name__}"
            )
        check_keys(f"{cls.__name__} key(s)", d, cls.names())
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kw)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_equal(getattr(self, n), getattr(other, n)) for n in self.names())

    def __hash__(self) -> int:
        # Consistent with __eq__: arrays hash by shape, mappings by their items,
        # objects without a value hash (a networkx graph) by identity.
        return hash((type(self), *(_hashable(getattr(self, n)) for n in self.names())))

    def __getstate__(self) -> dict[str, Any]:
        # (immutable mappings do not pickle: dicts, frozen again when loaded)
        return {n: _thaw(getattr(self, n)) for n in self.names()}

    def __setstate__(self, state: Mapping[str, Any]) -> None:
        for name, value in state.items():
            self._set(name, _freeze(value))

    def __repr__(self) -> str:
        parts = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not _equal(v, f.default):
                r = (
                    repr(_thaw(v))
                    if not isinstance(v, np.ndarray)
                    else f"array{v.shape}"
                )
                parts.append(f"{f.name}={r}")
        return f"{type(self).__name__}({', '.join(parts)})"


@dataclass(frozen=True, eq=False, repr=False)
class CoverageConfig(TaskConfig):
    """Settings of the box coverage task (every coverage face takes these keywords).

    How the defaults were chosen (2-D, case-1 field) is in ``docs/science.md``
    ("Time step and sampling floor").
    """

    task: ClassVar[str] = "coverage"

    n_agents: int = _doc("N, agents per swarm", default=3000)
    field: Any = _doc(
        "target field: a preset name (case1, case2, sin, quadratic, "
        "gaussian_mixture, constant), a ScalarField, an array of grid values or a "
        "callable F(x)",
        default="case1",
    )
    dim: int | None = _doc(
        "dimension of a preset or callable field (default 2); must agree with a "
        "given field",
        default=None,
    )
    controls: tuple[str, ...] = _doc(
        "action layout: an ordered subset of diffusion, drift (d numbers), switching",
        default=CONTROL_NAMES,
    )
    observations: tuple[str, ...] = _doc(
        "observation layout: an ordered subset of field, gradient (d numbers), "
        "state, time, density, density_gradient (d numbers), neighbours (k·(d + 1) "
        "numbers)",
        default=("field",),
    )
    d_max: float = _doc(
        "bound of the diffusion coefficient D ∈ [0, d_max]", default=1.0
    )
    v_max: float = _doc(
        "bound of each drift component a ∈ [−v_max, v_max]", default=30.0
    )
    h_max: float = _doc("bound of the switching rate H ∈ [0, h_max]", default=100.0)
    k: float = _doc("passive→active rate (≥ 0)", default=10.0)
    dt: float = _doc("time step", default=0.002)
    max_steps: int = _doc(
        "steps per episode (then every agent is truncated)", default=600
    )
    metric: str = _doc(f"distance to μ_F, one of {list(METRICS)}", default="tv")
    metric_grid: int | tuple[int, ...] | None = _doc(
        "cells per axis of the metric grid (default 64 cells: 64, 8×8 or 4×4×4)",
        default=None,
    )
    reward: str = _doc(
        "distance (−distance), improvement (its decrease) or difference (per agent "
        "−(c_j/P_j − 1))",
        default="distance",
    )
    init: str = _doc("start: gaussian (the paper's) or uniform", default="gaussian")
    init_std: float = _doc(
        "std of the Gaussian start as a fraction of the box side, in (0, 3] (wider "
        "starts are uniform: use init='uniform')",
        default=0.1,
    )
    domain: Any = _doc(
        "the free space: None (the field's box), a Box, a boolean occupancy array over "
        "the box (True = free, first axis x), polygons [outer, *holes], or a preset "
        "(rooms, obstacles, maze)",
        default=None,
    )
    domain_options: Mapping[str, Any] | None = _doc(
        "options of a domain preset, e.g. {'door_width': 0.125}", default=None
    )
    streams: str = _doc(
        "random streams: single (one numpy stream, the v0 trajectories), chunked "
        "(numpy's per-chunk streams, the v1 trajectories) or engine (the engine's "
        "own counter-based streams, v2: trajectories do not depend on threads or "
        "on numba being installed)",
        default="single",
    )
    dynamics: str = _doc(
        "dynamics model of the agents (a name of swarm_envs.core.dynamics; models "
        "other than diffusive need streams='engine')",
        default="diffusive",
    )
    walls: str = _doc(
        "wall rule of the kinematic models: specular (position and heading or "
        "velocity reflected) or slide (stopped at the wall, heading kept)",
        default="specular",
    )
    speed_max: float = _doc(
        "bound of the speed of unicycle and run-and-tumble agents, v ∈ [0, speed_max]",
        default=30.0,
    )
    turn_max: float = _doc(
        "bound of the unicycle's turn rate ω ∈ [−turn_max, turn_max] (rad per time; "
        "turn_max·dt ≤ π: the default turns 3 rad in a step of 0.002, a robot can "
        "turn back from a wall in one step)",
        default=1500.0,
    )
    d_rot: float = _doc(
        "rotational diffusion D_r of unicycle agents (≥ 0)", default=1.0
    )
    tumble_max: float = _doc(
        "bound of the run-and-tumble rate λ ∈ [0, tumble_max]", default=100.0
    )
    force_max: float = _doc(
        "bound of each force component of second-order agents", default=300.0
    )
    friction: float = _doc("friction γ of second-order agents (> 0)", default=10.0)
    noise: float = _doc(
        "velocity noise σ of second-order agents (≥ 0; the default γ√2 makes the "
        "overdamped diffusivity σ²/2γ² equal 1)",
        default=14.142135623730951,
    )
    threads: int | None = _doc(
        "worker threads of the chunked step (default: the machine's cores)",
        default=None,
    )
    sensing_radius: float | None = _doc(
        "radius r of the agents' sensing of each other (the density, density_gradient "
        "and neighbours observations; default: the radius whose disk holds 32 agents "
        "of a uniform swarm)",
        default=None,
    )
    k_neighbours: int = _doc(
        "k, neighbours in the neighbours observation (the k nearest within "
        "sensing_radius, zero-padded, with a mask)",
        default=8,
    )
    agent_radius: float = _doc(
        "radius of an agent's body (≥ 0; used by collisions other than none)",
        default=0.0,
    )
    collisions: str = _doc(
        "none (point agents), soft (one repulsion pass per step: overlaps shrink) "
        "or hard (hard cores: no two agents overlap after a step); needs "
        "streams='engine' and agent_radius > 0",
        default="none",
    )
    render_sensing: bool = _doc(
        "draw each agent's sensing disk when rendering", default=False
    )
    sensing_method: str = _doc(
        "how the density observations are estimated: binned (a particle-mesh "
        "kernel estimate on a grid of spacing sensing_radius/4, O(N + cells)) or "
        "exact (the kernel sums over the pairs within sensing_radius)",
        default="binned",
    )

    #: Defaults of each env id version (``Coverage-v0``, ``Coverage-v1``).
    VERSIONS: ClassVar[dict[int, dict[str, Any]]] = {
        0: {},
        1: {"dt": None, "max_steps": None, "streams": "chunked"},
        # v2: the engine's own streams, and the per-agent difference reward (the
        # one stock learners train on) as every face's default.
        2: {
            "dt": None,
            "max_steps": None,
            "streams": "engine",
            "reward": "difference",
        },
    }

    def _validate(self) -> None:
        self._set("n_agents", check_int("n_agents", self.n_agents, 1, MAX_AGENTS))
        self._set("field", _check_field_spec(self.field))
        self._set("dim", _check_dim(self.dim))
        self._set(
            "controls",
            check_names(
                "controls", self.controls, CONTROL_NAMES + KINEMATIC_CONTROL_NAMES
            ),
        )
        self._set(
            "observations",
            check_names(
                "observations",
                self.observations,
                OBSERVATION_NAMES + KINEMATIC_OBSERVATION_NAMES,
            ),
        )
        for name in ("d_max", "v_max", "h_max"):
            self._set(name, check_float(name, getattr(self, name)))
        if self.dt is not None:
            self._set("dt", check_float("dt", self.dt))
        self._set("k", check_float("k", self.k, allow_low=True))
        if self.max_steps is not None:
            self._set("max_steps", check_int("max_steps", self.max_steps))
        check_choice("streams", self.streams, ("single", "chunked", "engine"))
        _check_dynamics(self.dynamics, self.streams)
        from swarm_envs.tasks.coverage_kinematics import check_kinematics

        check_kinematics(self)
        if self.threads is not None:
            self._set("threads", check_int("threads", self.threads, 1, 1024))
        self._set("domain", _check_domain(self.domain, self.domain_options))
        self._check_sensing()
        check_choice("metric", self.metric, list(METRICS))
        check_choice("reward", self.reward, COVERAGE_REWARDS)
        check_choice("init", self.init, ("gaussian", "uniform"))
        self._set("init_std", check_float("init_std", self.init_std, high=3.0))
        if self.metric_grid is not None:
            g = self.metric_grid
            if isinstance(g, list | tuple | np.ndarray):
                g = tuple(g)
                self._set("metric_grid", check_int_tuple("metric_grid", g, len(g)))
            else:
                self._set("metric_grid", check_int("metric_grid", g))

    def _check_sensing(self) -> None:
        """Sensing and collision fields; what needs the domain is checked by the task."""
        if self.sensing_radius is not None:
            self._set(
                "sensing_radius", check_float("sensing_radius", self.sensing_radius)
            )
        sensed = [n for n in self.observations if n in SENSING_OBSERVATIONS]
        if sensed and self.streams != "engine":
            raise ValueError(
                f"observations {sensed} need streams='engine' (Coverage-v2; the older "
                f"ids keep their spaces), got streams={self.streams!r}"
            )
        self._set("k_neighbours", check_int("k_neighbours", self.k_neighbours, 1))
        if "neighbours" in self.observations and self.k_neighbours > self.n_agents - 1:
            raise ValueError(
                f"k_neighbours must be ≤ n_agents − 1 = {self.n_agents - 1} (the other "
                f"agents), got {self.k_neighbours}"
            )
        self._set(
            "agent_radius",
            check_float("agent_radius", self.agent_radius, allow_low=True),
        )
        check_choice("collisions", self.collisions, ("none", "soft", "hard"))
        check_choice("sensing_method", self.sensing_method, ("binned", "exact"))
        # (the messages of these cross-field checks name the other field only, so
        # the CLI's per-option check lets --collisions through to the whole check)
        if self.collisions != "none":
            if self.agent_radius <= 0:
                raise ValueError(
                    f"agent_radius must be > 0 for {self.collisions} bodies, got "
                    f"{self.agent_radius!r}"
                )
            if self.streams != "engine":
                raise ValueError(
                    f"{self.collisions} bodies need streams='engine' (Coverage-v2), "
                    f"got streams={self.streams!r}"
                )
        if isinstance(
            self.render_sensing, int | np.integer
        ) and self.render_sensing in (
            0,
            1,
        ):
            self._set("render_sensing", bool(self.render_sensing))
        if not isinstance(self.render_sensing, bool | np.bool_):
            raise ArgumentTypeError(
                f"render_sensing must be True or False (or 1/0), got "
                f"{self.render_sensing!r}"
            )
        self._set("render_sensing", bool(self.render_sensing))


@dataclass(frozen=True, eq=False, repr=False)
class GraphCoverageConfig(TaskConfig):
    """Settings of the graph coverage task (the paper's Remark 1)."""

    task: ClassVar[str] = "graph_coverage"

    graph: Any = _doc(
        "graph: a preset name (grid, lattice, geometric), a networkx graph, an "
        "adjacency matrix or a Graph",
        default="grid",
    )
    field: Any = _doc(
        "node values, a callable on node positions, or a box field / preset "
        "evaluated at the node positions",
        default="case1",
    )
    n_agents: int = _doc("N, agents per swarm", default=1000)
    observations: tuple[str, ...] = _doc(
        "observation layout: an ordered subset of field, degree, time",
        default=("field",),
    )
    r_max: float = _doc("largest hop rate per neighbour", default=1.0)
    dt: float | None = _doc(
        "time step (default 1 / (r_max · max weighted degree))", default=None
    )
    max_steps: int = _doc("steps per episode", default=1000)
    metric: str = _doc("distance over nodes: tv, l2, hellinger, kl, chi2", default="tv")
    init: Any = _doc(
        "start: single (one random node), uniform, target, or node probabilities",
        default="single",
    )
    action_mode: str = _doc(
        "agent (each agent holds its rate for the step) or node (one rate per node, "
        "re-read after every jump: exact)",
        default="agent",
    )
    reward: str = _doc(
        "distance (shared −distance; 'shared' is its old name), improvement or "
        "difference (per agent −(q_j/p_j − 1))",
        default="distance",
    )
    graph_options: Mapping[str, Any] | None = _doc(
        "options of a graph preset, e.g. {'shape': 16}", default=None
    )

    #: GraphCoverage-v1: the exact node mode by default (the held rates of "agent"
    #: mode end at 2.9× the floor with 20 000 agents; docs/defaults.md).
    VERSIONS: ClassVar[dict[int, dict[str, Any]]] = {0: {}, 1: {"action_mode": "node"}}

    def _validate(self) -> None:
        if self.reward == "shared":  # the v0 name of the shared reward
            self._set("reward", "distance")
        self._set("n_agents", check_int("n_agents", self.n_agents, 1, MAX_AGENTS))
        self._set(
            "observations",
            check_names("observations", self.observations, GRAPH_OBSERVATION_NAMES),
        )
        self._set("r_max", check_float("r_max", self.r_max))
        if self.dt is not None:
            self._set("dt", check_float("dt", self.dt))
        self._set("max_steps", check_int("max_steps", self.max_steps))
        from swarm_envs.core.graph import GRAPH_METRICS

        check_choice("metric", self.metric, list(GRAPH_METRICS))
        check_choice("action_mode", self.action_mode, ("agent", "node"))
        check_choice("reward", self.reward, COVERAGE_REWARDS)
        if isinstance(self.init, str):
            check_choice("init", self.init, ("single", "uniform", "target"))
        else:
            self._set("init", _real_array("init", self.init, "node probabilities"))
        if self.graph_options is not None and not isinstance(
            self.graph_options, Mapping
        ):
            raise ArgumentTypeError(
                f"graph_options must be a dict, got {type(self.graph_options).__name__}"
            )
        if isinstance(self.field, bool) or (
            np.isscalar(self.field) and not isinstance(self.field, str)
        ):
            raise ArgumentTypeError(
                "field must be node values, a callable or a box field / preset name, "
                f"got the scalar {self.field!r}"
            )
        if isinstance(self.field, str):
            check_choice("field preset", self.field, preset_names())
        elif not (isinstance(self.field, ScalarField) or callable(self.field)):
            self._set("field", _real_array("field", self.field, "node values"))
        g = self.graph
        if type(g).__module__.split(".")[0] == "networkx":  # a copy, frozen
            import networkx as nx

            self._set("graph", nx.freeze(g.copy()))
        elif type(g).__module__.startswith("scipy.sparse"):
            self._set("graph", g.copy())  # (a sparse matrix: copied)
        elif not isinstance(g, str) and not hasattr(g, "n_nodes"):
            self._set("graph", _real_array("graph", g, "an adjacency matrix"))


@dataclass(frozen=True, eq=False, repr=False)
class FieldEstimationConfig(TaskConfig):
    """Settings of the field-estimation task (the paper's Problem 2)."""

    task: ClassVar[str] = "field_estimation"

    field: Any = _doc(
        "the unknown field (preset name, ScalarField, ...)", default="sin"
    )
    n_agents: int = _doc("N, agents", default=1000)
    observed: Any = _doc(
        "the observed sub-region O: (low, high) numbers in 1-D, ((x0, y0), (x1, y1)) "
        "or a Box in 2-D (default: the last 30 % of each axis)",
        default=None,
    )
    cell_width: Any = _doc(
        "width of the observed cells (a number or one per axis; default: 30 cells "
        "per axis of O in 1-D, 6 in 2-D)",
        default=None,
    )
    t1: float = _doc("end of the coverage phase (diffusion law)", default=0.5)
    t2: float = _doc("end of the dispersion phase (constant diffusivity)", default=1.5)
    diffusivity: float = _doc("diffusivity d of the dispersion phase", default=0.1)
    dt: float = _doc("integration step", default=1e-4)
    grid: int | tuple[int, ...] | None = _doc(
        "cells per axis of the reconstruction (default 50 in 1-D, 16×16 in 2-D)",
        default=None,
    )
    dim: int | None = _doc(
        "dimension of a preset field (default from observed or 1)", default=None
    )
    n_snapshots: int = _doc("observer snapshots in (t1, t2]", default=100)
    init: str = _doc(
        "start: gaussian, uniform or stationary (i.i.d. from μ_F, no phase 1)",
        default="gaussian",
    )
    init_std: float = _doc(
        "std of the Gaussian start (fraction of the side)", default=0.1
    )
    law_gain: float | None = _doc(
        "c of the phase-1 law D = c/√F (default: the paper's scale from the field)",
        default=None,
    )
    domain: Any = _doc(
        "the free space: None (the field's box), a Box, a boolean occupancy array over "
        "the box (True = free, first axis x), polygons [outer, *holes], or a preset "
        "(rooms, obstacles, maze); the observed cells must lie in it",
        default=None,
    )
    domain_options: Mapping[str, Any] | None = _doc(
        "options of a domain preset, e.g. {'door_width': 0.125}", default=None
    )

    def _validate(self) -> None:
        self._set("field", _check_field_spec(self.field))
        self._set("n_agents", check_int("n_agents", self.n_agents, 1, MAX_AGENTS))
        self._set("domain", _check_domain(self.domain, self.domain_options))
        self._set("t1", check_float("t1", self.t1, allow_low=True))
        self._set("t2", check_float("t2", self.t2))
        if self.t2 <= self.t1:
            raise ValueError(f"t2 must be > t1, got t1={self.t1}, t2={self.t2}")
        self._set("diffusivity", check_float("diffusivity", self.diffusivity))
        self._set("dt", check_float("dt", self.dt))
        if self.t2 / self.dt > 1e8:
            raise ValueError(
                f"t2 / dt = {self.t2 / self.dt:.3g} steps is too many (at most 1e8)"
            )
        self._set("dim", _check_dim(self.dim))
        self._set("n_snapshots", check_int("n_snapshots", self.n_snapshots, 1, 10**6))
        check_choice("init", self.init, ("gaussian", "uniform", "stationary"))
        self._set("init_std", check_float("init_std", self.init_std, high=3.0))
        if self.law_gain is not None:
            self._set("law_gain", check_float("law_gain", self.law_gain))
        if self.grid is not None:
            g = self.grid
            if isinstance(g, list | tuple | np.ndarray):
                g = tuple(g)
                self._set("grid", check_int_tuple("grid", g, len(g), low=2))
            else:
                self._set("grid", check_int("grid", g, 2, 10**6))
        obs = self.observed
        if isinstance(obs, str):
            raise ArgumentTypeError(
                f"observed must be (low, high) or a Box, got the string {obs!r}"
            )
        if obs is not None and not hasattr(obs, "dim"):
            self._set("observed", _check_observed(obs))
        if self.cell_width is not None:
            self._set("cell_width", _check_cell_width(self.cell_width))
