"""The ``swarm-envs`` command.

Subcommands:

* ``swarm-envs demo``: the main job on its defaults (what ``make demo`` runs): the
  paper's Fig. 1 on the core, then a quick benchmark.
* ``swarm-envs benchmark``: analytic laws vs shipped learned policies vs baselines on
  the coverage env (table, CSV, figures).
* ``swarm-envs coverage``: the paper's coverage experiment on the simulator core: the
  diffusion law with N agents on a field, the distance to μ_F over time against the
  sampling floor and the mean-field prediction, and the paper's Fig. 1 (density at
  three times next to the field).

Bad input never ends in a traceback: every option is checked when it is parsed (type
functions that name the option and what is wrong), the settings together before
anything runs, and a top-level handler turns the errors of bad input that only show
later (a policy file, an ``--out`` folder) into the same one line,
``swarm-envs: error: <message>``, with exit status 2. ``--debug`` shows the
traceback instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from swarm_envs.core import CoverageMetric, Swarm, as_field
from swarm_envs.policies import DiffusionLaw
from swarm_envs.tasks.config import CoverageConfig, TaskConfig


def run_coverage(
    field: str = "case1",
    n_agents: int = 3000,
    d_max: float = 1.0,
    step_rms: float = 0.05,
    horizon: float = 6.0,
    metric: str = "tv",
    metric_grid: int = 8,
    seed: int = 0,
    out: str | Path = "results/coverage",
    reports: int = 12,
) -> dict[str, object]:
    """Run the diffusion law on the core and report distance vs floor and mean field.

    Args:
        field: Field preset (2-D).
        n_agents: Swarm size N.
        d_max: Actuation bound; the law is c = d_max · sqrt(min F).
        step_rms: RMS step at the fastest point, sqrt(2 dt) d_max; sets dt.
        horizon: Simulated time in units of 1 / spectral gap.
        metric: Distance (see ``swarm_envs.core.metrics``).
        metric_grid: Cells per axis of the metric.
        seed: Seed.
        out: Folder for the figure.
        reports: Number of printed rows.

    Returns:
        A summary dict (times, distances, floor, gap, figure path, wall time).
    """
    t_start = time.perf_counter()
    f = as_field(field, dim=2)
    law = DiffusionLaw.from_bounds(f, d_max=d_max)
    mf = law.mean_field(f, 64)
    gap = mf.spectral_gap()
    dt = step_rms**2 / (2 * d_max**2)
    t_end = horizon / gap
    n_steps = int(np.ceil(t_end / dt))
    metric_obj = CoverageMetric(f, metric_grid, metric)
    floor = metric_obj.floor(n_agents)
    rng = np.random.default_rng(seed)
    box = f.domain
    swarm = Swarm(box, box.sample_gaussian(rng, (1, n_agents)), dtype=np.float32)
    table = f.table(1024)
    report_steps = np.unique(np.linspace(0, n_steps, reports).astype(int))
    report_at = set(report_steps.tolist())
    snap_at = {0, n_steps // 20, n_steps}
    # Mean field from the same initial law (many samples of the initial Gaussian).
    y0 = mf.initial(
        mf.grid.counts(
            box.sample_gaussian(np.random.default_rng(seed + 1), (1, 1_000_000))
        )[0]
    )
    # Mean-field distance at the report times (one incremental expm_multiply pass).
    factor = 64 // metric_grid
    y_mf = mf.evolve(y0, report_steps * dt, method="implicit", dt=t_end / 2000)
    q_mf = (
        mf.grid.to_array(y_mf)
        .reshape(-1, metric_grid, factor, metric_grid, factor)
        .sum((2, 4))
    )
    d_mf_all = (
        metric_obj.from_fractions(q_mf.reshape(len(report_steps), -1))
        if metric_obj.is_cell_metric and 64 % metric_grid == 0
        else np.full(len(report_steps), np.nan)
    )
    d_mf_at = dict(zip(report_steps.tolist(), np.atleast_1d(d_mf_all).tolist()))
    times, dists, snaps = [], [], []
    print(
        f"Diffusion law D = c/sqrt(F), c = {law.c:.4g} (D ≤ {d_max}), field {f.name}, N = {n_agents}"
    )
    print(
        f"spectral gap (64² finite volumes) = {gap:.4f}; dt = {dt:.3g}, {n_steps} steps to t = {t_end:.3g}"
    )
    print(
        f"metric: {metric} on {metric_grid}² cells; sampling floor at N = {n_agents}: {floor:.4f}\n"
    )
    print(f"{'step':>6} {'time':>8} {'distance':>9} {'/floor':>7} {'mean field':>11}")
    for i in range(n_steps + 1):
        if i in report_at or i in snap_at:
            x = swarm.positions[0]
            d = float(metric_obj(x))
            t = i * dt
            if i in report_at:
                d_mf = d_mf_at[i]
                print(f"{i:6d} {t:8.3f} {d:9.4f} {d / floor:7.2f} {d_mf:11.4f}")
                times.append(t)
                dists.append(d)
            if i in snap_at:
                snaps.append((t, x.astype(np.float64).copy()))
        if i == n_steps:
            break
        fx = table.value(swarm.positions)
        swarm.step(rng, dt, law.c / np.sqrt(fx), check=False)
    out = Path(out)
    fig_path: Path | None = out / f"fig1_{f.name}.png"
    try:
        from swarm_envs.render.plots import density_snapshots

        density_snapshots(
            f,
            snaps,
            fig_path,
            bins=32,
            title=f"Diffusion law, {n_agents} agents: density at three times and μ_F",
        )
    except ImportError as e:  # pragma: no cover - needs the render extra missing
        print(f"(no figure: {e})")
        fig_path = None
    wall = time.perf_counter() - t_start
    print(
        f"\nfinal distance {dists[-1]:.4f} = {dists[-1] / floor:.2f} × floor; wall time {wall:.1f} s"
    )
    if fig_path:
        print(f"figure: {fig_path}")
    return {
        "times": times,
        "distances": dists,
        "floor": floor,
        "gap": gap,
        "figure": fig_path,
        "wall": wall,
    }


#: Exit status for bad input (argparse's).
EXIT_BAD_INPUT = 2


class CLIParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors read ``swarm-envs: error: <message>``.

    argparse would name the subcommand (``swarm-envs benchmark: error: ...``); one
    prefix for every error of the command, exit status 2.
    """

    def error(self, message: str) -> NoReturn:
        """Print the usage and ``swarm-envs: error: <message>``; exit with 2."""
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"swarm-envs: error: {message}\n")


def _scalar(text: str) -> int | float | str:
    """An option value: an integer, else a number, else the text."""
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _mapping(text: str) -> dict[str, Any]:
    """A dict option: a JSON object, or ``key=value`` pairs separated by commas.

    ``'{"door_width": 0.1}'`` or ``door_width=0.1,resolution=32`` (values as
    :func:`_scalar` reads them).
    """
    text = text.strip()
    if text.startswith("{"):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as e:
            raise argparse.ArgumentTypeError(f"not a JSON object ({e})") from None
        if not isinstance(value, dict):
            raise argparse.ArgumentTypeError("not a JSON object")
        return value
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, eq, val = part.partition("=")
        if not eq or not key.strip():
            raise argparse.ArgumentTypeError(
                f"expected key=value pairs (door_width=0.1,resolution=32) or a JSON "
                f"object, got {text!r}"
            )
        out[key.strip()] = _scalar(val.strip())
    if not out:
        raise argparse.ArgumentTypeError("expected at least one key=value pair")
    return out


def int_option(low: int, high: int | None = None) -> Callable[[str], int]:
    """A type function: an integer in [low, high] (argparse names the option)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer, got {text!r}"
            ) from None
        if v < low or (high is not None and v > high):
            rng = f"≥ {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"expected an integer {rng}, got {v}")
        return v

    parse.__name__ = "integer"
    return parse


def float_option(low: float = 0.0) -> Callable[[str], float]:
    """A type function: a finite number > low."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a number, got {text!r}"
            ) from None
        if not math.isfinite(v) or v <= low:
            raise argparse.ArgumentTypeError(
                f"expected a finite number > {low:g}, got {text!r}"
            )
        return v

    parse.__name__ = "number"
    return parse


def out_dir(text: str) -> str:
    """A type function: a folder that exists and is writable, or can be made.

    Refuses a path that is a file, or under a file, or in a folder this user cannot
    write to (nothing is created here).
    """
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file, not a folder")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is under the file {str(probe)!r}")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{str(probe)!r} is not writable")
    return text


def field_option(text: str) -> str:
    """A type function: a field preset name or ``random:SEED``."""
    from swarm_envs.core.fields import parse_random_spec, preset_names

    try:
        if parse_random_spec(text) is not None or text in preset_names():
            return text
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    raise argparse.ArgumentTypeError(
        f"unknown field {text!r}; known: {preset_names()} or random:SEED"
    )


def policy_option(text: str) -> str:
    """A type function: a benchmark policy name, ``learned:<name>`` or an ``.npz``."""
    from swarm_envs.benchmark import KINEMATIC_LAWS, default_policies
    from swarm_envs.policies import available_policies

    if text.endswith(".npz"):
        if not Path(text).is_file():
            raise argparse.ArgumentTypeError(f"no policy file {text!r}")
        return text  # (its contents are checked by load_policy, before the run)
    known = default_policies() + list(KINEMATIC_LAWS)
    if text in known or (
        text.startswith("learned:") and text.split(":", 1)[1] in available_policies()
    ):
        return text
    raise argparse.ArgumentTypeError(
        f"unknown policy {text!r}; known: {known} or a path to an .npz"
    )


def fields_option(text: str) -> str:
    """A type function: ``random:K`` or comma-separated field names."""
    from swarm_envs.benchmark import field_specs

    try:
        field_specs(text)
    except (ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _config_value(
    config_class: type[TaskConfig], name: str, parse: Callable[[str], Any]
) -> Callable[[str], Any]:
    """A type function for a config field: parsed, then checked by the config alone.

    Checks that involve other fields (``t2 > t1``, options of a domain preset)
    come when the settings are put together (:func:`config_kwargs_from_args`).
    """
    multi = name in ("controls", "observations", "metric_grid", "grid")

    def check(text: str) -> Any:
        value = parse(text)
        if multi or name in ("domain_options", "graph_options", "dynamics", "walls"):
            # (checked as a whole, with the other fields: a kinematic model needs
            # the engine's streams, slide walls a kinematic model)
            return value
        try:
            config_class(**{name: value})
        except (ValueError, TypeError) as e:
            if name in str(e) or f"{name} " in str(e):
                raise argparse.ArgumentTypeError(str(e)) from None
            # (an error of another field's default combined with this value: left
            # for the check of the whole settings)
        return value

    check.__name__ = name
    return check


def add_config_options(
    p: argparse.ArgumentParser,
    config_class: type[TaskConfig] = CoverageConfig,
    skip: Sequence[str] = (),
) -> None:
    """One ``--option`` per config field, with the field's help text.

    Tuple fields take several values (``--controls diffusion drift``); options not
    given stay None, meaning the config's default. Generated from the dataclass, so
    a new field is a new option and the help never drifts from the defaults.
    """
    for f in dataclasses.fields(config_class):
        if f.name in skip or f.name == "graph_options":
            continue
        opt = "--" + f.name.replace("_", "-")
        help_text = f"{f.metadata.get('doc', '')} (default: {f.default!r})"
        if f.name == "domain_options":
            help_text += " as a JSON object or key=value,key=value"
        help_text = help_text.replace("%", "%%")
        parse = _mapping if f.name == "domain_options" else _scalar
        kind = _config_value(config_class, f.name, parse)
        if isinstance(f.default, tuple) or f.name in ("metric_grid", "grid"):
            p.add_argument(opt, nargs="+", type=kind, default=None, help=help_text)
        else:
            p.add_argument(opt, type=kind, default=None, help=help_text)


def config_kwargs_from_args(
    args: argparse.Namespace, config_class: type[TaskConfig] = CoverageConfig
) -> dict[str, Any]:
    """The config keywords the user set on the command line (validated).

    Raises:
        ValueError: On a bad value, naming the option.
    """
    kw: dict[str, Any] = {}
    for name in config_class.names():
        v = getattr(args, name, None)
        if v is None:
            continue
        if isinstance(v, list):
            v = tuple(v)
            if name in ("metric_grid", "grid") and len(v) == 1:
                v = v[0]
        kw[name] = v
    config_class(**kw)  # validate now, with the field names in the message
    return kw


def add_env_options(p: argparse.ArgumentParser) -> None:
    """Coverage-env options shared by ``benchmark`` and ``baselines/evaluate.py``."""
    add_config_options(
        p,
        CoverageConfig,
        skip=("controls", "observations", "reward", "init", "init_std"),
    )


def env_kwargs_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The coverage-env keywords the user set (absent means: the env default)."""
    return config_kwargs_from_args(args, CoverageConfig)


def _parser() -> CLIParser:
    """The ``swarm-envs`` parser: every option with a type function that checks it."""
    ap = CLIParser(prog="swarm-envs", description="Diffusive swarm environments.")
    debug = "show the Python traceback of an error instead of one line"
    ap.add_argument("--debug", action="store_true", help=debug)
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=CLIParser)
    seeds, seed, out = int_option(1, 10**6), int_option(0), out_dir
    p = sub.add_parser(
        "demo", help="quick benchmark + the paper's Fig. 1 (what `make demo` runs)"
    )
    p.add_argument("--seeds", type=seeds, default=4)
    p.add_argument("--out", type=out, default="results/demo")
    p.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help=debug
    )
    p = sub.add_parser(
        "benchmark", help="analytic vs learned vs baseline policies on one task"
    )
    add_env_options(p)
    p.add_argument(
        "--policies",
        nargs="*",
        type=policy_option,
        default=None,
        help="names (default: all); learned:<name> or a .npz path",
    )
    p.add_argument("--seeds", type=seeds, default=8, help="swarms per policy")
    p.add_argument("--seed", type=seed, default=0, help="batch seed")
    p.add_argument("--out", type=out, default="results/benchmark")
    p.add_argument("--no-figure", action="store_true")
    p.add_argument(
        "--fields",
        type=fields_option,
        default=None,
        help="benchmark over several fields: 'random:K' (K held-out seeded random "
        "fields, seeds from --field-seed) or comma-separated field names (presets, "
        "random:SEED); a table per field and the learned/analytic aggregate",
    )
    p.add_argument(
        "--field-seed",
        type=seed,
        default=None,
        help="first seed of --fields random:K (default 10000, the held-out range)",
    )
    p.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help=debug
    )
    p = sub.add_parser(
        "coverage", help="the paper's coverage run on the simulator core (Fig. 1)"
    )
    p.add_argument("--field", type=field_option, default="case1")
    p.add_argument("--n-agents", type=int_option(1, 10**8), default=3000)
    p.add_argument("--d-max", type=float_option(), default=1.0)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", type=out, default="results/coverage")
    p.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help=debug
    )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarm-envs`` command.

    Returns:
        0, or 2 after printing ``swarm-envs: error: <message>`` for bad input
        (argparse exits with 2 itself for an option it refuses).
    """
    ap = _parser()
    args = ap.parse_args(argv)
    try:
        return _run(args, ap)
    except (ValueError, TypeError, OSError) as e:  # bad input found after parsing
        if args.debug:
            raise
        print(f"swarm-envs: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _check_policies(names: Sequence[str] | None) -> None:
    """Load the ``.npz`` policies once before the run (a bad file fails now)."""
    from swarm_envs.policies import load_policy

    for name in names or ():
        if name.endswith(".npz"):
            load_policy(name)


def _make_out(out: str) -> None:
    """Make the output folder before the run (an unusable one fails now)."""
    Path(out).mkdir(parents=True, exist_ok=True)


def _run(args: argparse.Namespace, ap: CLIParser) -> int:
    """Run the parsed command; bad input raises ``ValueError``/``TypeError``/``OSError``."""
    if args.cmd == "coverage":
        _make_out(args.out)
        run_coverage(
            field=args.field,
            n_agents=args.n_agents,
            d_max=args.d_max,
            seed=args.seed,
            out=args.out,
        )
    elif args.cmd == "benchmark" and args.fields is not None:
        from swarm_envs.benchmark import HELD_OUT_FIELD_SEED, run_field_benchmark

        kw = env_kwargs_from_args(args)
        if "field" in kw:
            ap.error("--field and --fields exclude each other")
        _check_policies(args.policies)
        _make_out(args.out)
        run_field_benchmark(
            args.policies,
            fields=args.fields,
            field_seed=HELD_OUT_FIELD_SEED
            if args.field_seed is None
            else args.field_seed,
            seeds=args.seeds,
            seed=args.seed,
            env_kwargs=kw,
            out=args.out,
        )
        print(f"\nwrote {args.out}/fields.csv, aggregate.csv")
    elif args.cmd == "benchmark":
        from swarm_envs.benchmark import run_benchmark

        if args.field_seed is not None:
            ap.error("--field-seed needs --fields random:K")
        kw = env_kwargs_from_args(args)
        _check_policies(args.policies)
        _make_out(args.out)
        run_benchmark(
            args.policies,
            seeds=args.seeds,
            seed=args.seed,
            env_kwargs=kw,
            out=args.out,
            figure=not args.no_figure,
        )
        print(
            f"\nwrote {args.out}/benchmark.csv, curves.csv"
            + ("" if args.no_figure else ", benchmark.png, snapshots.png")
        )
    else:  # demo
        from swarm_envs.benchmark import run_benchmark

        _make_out(args.out)
        t0 = time.perf_counter()
        print(
            "== 1. The paper's coverage experiment on the simulator core (Fig. 1) ==\n"
        )
        run_coverage(out=args.out)
        print(
            "\n== 2. The benchmark on the default coverage env (quick: few seeds) ==\n"
        )
        run_benchmark(None, seeds=args.seeds, out=args.out)
        print(
            f"\nwrote {args.out}/: fig1_case1.png, benchmark.csv, curves.csv, benchmark.png, snapshots.png"
        )
        print(f"demo finished in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
