"""Generate the docs pages that come from the code: one page per environment.

Gymnasium's site does the same (its ``docs/_scripts`` write a page per env from the
env's class docstring): the docstrings are the single source, written in Markdown
with fixed headings (Description, Dynamics, Action Space, Observation Space,
Rewards, Starting State, Episode End, Arguments, Version History). Each page here
renders the docstrings of every face of one env, with the ids registered for it.
Also copies the notebooks into the source tree (Sphinx reads only below ``docs/``)
and lists the client pages other parts of the project may add.

Run by ``docs/conf.py`` at every build; ``python docs/gen_pages.py OUT`` runs it
alone.
"""

from __future__ import annotations

import inspect
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class EnvPage:
    """One env's page: its title, the faces (import paths) and the id prefixes."""

    slug: str
    title: str
    faces: tuple[tuple[str, str], ...]
    ids: tuple[str, ...]


PAGES = (
    EnvPage(
        "coverage",
        "Coverage",
        (
            ("Gymnasium Env", "swarm_envs.envs.coverage:CoverageEnv"),
            ("Gymnasium VectorEnv", "swarm_envs.envs.coverage:CoverageVectorEnv"),
            ("PettingZoo", "swarm_envs.envs.coverage_parallel:CoverageParallelEnv"),
        ),
        ("swarm_envs/Coverage-", "swarm_envs/coverage-"),
    ),
    EnvPage(
        "graph_coverage",
        "GraphCoverage",
        (
            ("Gymnasium Env", "swarm_envs.envs.graph_coverage:GraphCoverageEnv"),
            (
                "Gymnasium VectorEnv",
                "swarm_envs.envs.graph_coverage:GraphCoverageVectorEnv",
            ),
            (
                "PettingZoo",
                "swarm_envs.envs.graph_coverage:GraphCoverageParallelEnv",
            ),
        ),
        ("swarm_envs/GraphCoverage-", "swarm_envs/graph_coverage-"),
    ),
    EnvPage(
        "field_estimation",
        "FieldEstimation",
        (
            (
                "Gymnasium Env",
                "swarm_envs.envs.field_estimation:FieldEstimationEnv",
            ),
        ),
        ("swarm_envs/FieldEstimation-",),
    ),
    EnvPage(
        "field_identification",
        "FieldIdentification",
        (
            (
                "Gymnasium Env",
                "swarm_envs.envs.field_identification:FieldIdentificationEnv",
            ),
        ),
        ("swarm_envs/FieldIdentification-",),
    ),
    EnvPage(
        "agent_vec_env",
        "AgentVecEnv (Stable-Baselines3)",
        (("SB3 VecEnv", "swarm_envs.wrappers.agent_vec_env:AgentVecEnv"),),
        (),
    ),
)

#: Pages that client integrations add to ``docs/`` (linked when present).
CLIENT_PAGES = ("clients", "rllib", "torchrl")

_ROLE = re.compile(r":(class|func|meth|mod|attr|data|exc|obj):`([^`]+)`")


def load(path: str) -> Any:
    """The object at ``module:qualname``."""
    import importlib

    module, _, name = path.partition(":")
    obj: Any = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def page_of(obj: Any) -> str | None:
    """The generated page (docname) that renders ``obj``'s docstring, if any."""
    for page in PAGES:
        for _, path in page.faces:
            if load(path) is obj:
                return f"_generated/envs/{page.slug}"
    return None


def to_myst(doc: str, cls: Any = None) -> str:
    """A Gymnasium-style Markdown docstring as a MyST section one level down.

    reST roles (``:class:`x```) become MyST roles (``{py:class}`x```), so they
    cross-reference (and fail the nitpicky build when broken); ``## Heading``
    becomes ``### Heading`` under the face's ``##`` heading.
    """
    text = inspect.cleandoc(doc)

    def role(m: re.Match[str]) -> str:
        kind, target = m.group(1), m.group(2)
        if cls is not None and "." not in target and hasattr(cls, target):
            target = f"~{cls.__name__}.{target}"  # a member of the documented class
        return f"{{py:{kind}}}`{target}`"

    text = _ROLE.sub(role, text)
    out = []
    fence = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        if not fence and re.match(r"#{2,5} ", line):
            line = "#" + line
        out.append(line)
    return "\n".join(out)


def registered_ids(prefixes: tuple[str, ...]) -> list[tuple[str, str, str]]:
    """(id, API, entry point) of every registered id starting with a prefix."""
    import gymnasium as gym

    import swarm_envs  # noqa: F401 (registers the ids)

    rows = []
    for env_id, spec in sorted(gym.registry.items()):
        if env_id.startswith(prefixes):
            rows.append((env_id, "`gymnasium.make`", str(spec.entry_point)))
            if spec.vector_entry_point is not None:
                rows.append(
                    (env_id, "`gymnasium.make_vec`", str(spec.vector_entry_point))
                )
    try:
        from pettingzoo import aec_registry, parallel_registry
    except ImportError:  # a PettingZoo without registries
        return rows
    for api, registry in (("parallel", parallel_registry), ("aec", aec_registry)):
        for env_id, spec in sorted(registry.items()):
            if env_id.startswith(prefixes):
                rows.append(
                    (env_id, f'`pettingzoo.make("{api}", …)`', str(spec.entry_point))
                )
    return rows


def env_page(page: EnvPage) -> str:
    """The Markdown source of one env's page."""
    first = load(page.faces[0][1])
    summary = inspect.cleandoc(first.__doc__ or "").splitlines()[0]
    lines = [f"# {page.title}", "", summary, ""]
    rows = registered_ids(page.ids) if page.ids else []
    if rows:
        lines += [
            "## Registered ids",
            "",
            "| id | made by | entry point |",
            "|---|---|---|",
            *[f"| `{i}` | {api} | `{ep}` |" for i, api, ep in rows],
            "",
        ]
    for face, path in page.faces:
        obj = load(path)
        module, _, name = path.partition(":")
        lines += [
            f"## {face}: `{name}`",
            "",
            f"```{{py:currentmodule}} {module}",
            "```",
            "",
            f"{{py:class}}`{module}.{name}`",
            "",
            to_myst(obj.__doc__ or "", obj),
            "",
        ]
    return "\n".join(lines)


def generate(out: Path) -> None:
    """Write the env pages, the notebook copies and the client toctree to ``out``."""
    envs = out / "envs"
    envs.mkdir(parents=True, exist_ok=True)
    for page in PAGES:
        text = env_page(page)
        path = envs / f"{page.slug}.md"
        if not path.exists() or path.read_text() != text:  # keep mtimes for Sphinx
            path.write_text(text)
    nbs = out / "notebooks"
    nbs.mkdir(exist_ok=True)
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        dest = nbs / nb.name
        if not dest.exists() or dest.read_bytes() != nb.read_bytes():
            shutil.copyfile(nb, dest)
    present = [p for p in CLIENT_PAGES if (ROOT / "docs" / f"{p}.md").exists()]
    toc = ["```{toctree}", ":maxdepth: 1", ":caption: Client integrations", ""]
    toc += [f"/{p}" for p in present] + ["```", ""]
    links = ["## Client integrations", ""]
    links += [f"* {{doc}}`/{p}`" for p in present] + [""]
    for name, lines in (("clients_toc.inc", toc), ("clients_links.inc", links)):
        inc = out / name
        text = "\n".join(lines) if present else ""
        if not inc.exists() or inc.read_text() != text:
            inc.write_text(text)


if __name__ == "__main__":
    generate(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "_generated")
