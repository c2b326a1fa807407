"""Sphinx configuration of the swarm_envs documentation site (``make docs``).

Sphinx with the furo theme (the look of the Gymnasium and PettingZoo sites), MyST
Markdown for the pages and myst-nb for the notebooks. The build needs only packages
from the package index and never the network: no intersphinx, no remote images,
no web fonts. ``make docs`` builds with warnings as errors (``-W``) and nitpicky
cross-references, so a reference to a swarm_envs object that does not exist or is
not documented fails the build.

Generated at build time into ``docs/_generated/`` (git-ignored):

* one page per environment from its Gymnasium-style class docstrings, with its
  registered ids (``docs/gen_pages.py``);
* copies of the notebooks, rendered by myst-nb. ``SWARM_ENVS_DOCS_EXECUTE=1``
  executes them at small size (``SWARM_ENVS_SMALL=1``) so their figures appear;
  by default they are rendered as committed, without outputs (the test suite
  executes them separately).
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from pathlib import Path
from typing import Any, TypeVar

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import gen_pages  # noqa: E402 (docs/gen_pages.py, beside this file)
from sphinx.ext.napoleon import Config as NapoleonConfig  # noqa: E402
from sphinx.ext.napoleon.docstring import GoogleDocstring  # noqa: E402
from sphinx.util import logging as sphinx_logging  # noqa: E402

import swarm_envs  # noqa: E402

project = "swarm_envs"
author = "swarm_envs developers"
copyright = "swarm_envs developers (MIT)"
release = swarm_envs.__version__
version = release

extensions = ["sphinx.ext.autodoc", "myst_nb"]

# ------------------------------------------------------------------- sources
EXECUTE = os.environ.get("SWARM_ENVS_DOCS_EXECUTE", "0") == "1"
gen_pages.generate(HERE / "_generated")

exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "README.md"]
root_doc = "index"
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3
# The notebooks: rendered as committed (no outputs), or executed at small size.
nb_execution_mode = "force" if EXECUTE else "off"
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_merge_streams = True
if EXECUTE:  # the kernels inherit it (figures: the kernel's inline backend)
    os.environ["SWARM_ENVS_SMALL"] = "1"

# --------------------------------------------------------------------- theme
html_theme = "furo"
html_title = f"swarm_envs {release}"
html_static_path: list[str] = []
html_theme_options = {"source_repository": "", "navigation_with_keys": True}

# ------------------------------------------------------------------- autodoc
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"show-inheritance": True}
# Google-style sections, parsed by napoleon in `_docstring` below (not loaded as an
# extension: an attribute's or property's first line is its summary here, never
# napoleon's "type: description").
NAPOLEON = NapoleonConfig(
    napoleon_use_rtype=False, napoleon_use_ivar=True, napoleon_numpy_docstring=False
)

# Every cross-reference must resolve (see `_resolve` below for what may not).
nitpicky = True
# The included README results start at level 3 under the page's title; these
# pages are read as they are written in the README.
suppress_warnings = ["myst.header"]


# ------------------------------------------------- cross-references, offline
def _lookup(path: str, context: str | None) -> Any:
    """The Python object a reference target names, or None.

    Args:
        path: ``a.b.C`` or a short name.
        context: ``module`` or ``module:Class`` the reference was written in.
    """
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            break
        return obj
    # A short name: look it up in the referring class, its module, then the
    # packages above it (which re-export their modules' public names).
    scopes = []
    module, _, cls = (context or "").partition(":")
    if module and cls:
        scopes.append((module, [*cls.split("."), *parts]))
    while module:
        scopes.append((module, parts))
        module = module.rpartition(".")[0]
    for module, names in scopes:
        try:
            obj = importlib.import_module(module)
            for attr in names:
                obj = getattr(obj, attr)
        except (ImportError, AttributeError):
            continue
        return obj
    return None


def _home(obj: Any) -> str:
    mod = getattr(obj, "__module__", None) or getattr(obj, "__name__", "")
    if not isinstance(mod, str) and hasattr(obj, "__origin__"):
        mod = getattr(obj.__origin__, "__module__", "")
    return mod if isinstance(mod, str) else ""


def _resolve(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    """Resolve what Sphinx's Python domain could not, offline.

    * A swarm_envs object documented under another of its public names (a class
      re-exported by a package, a short name in its own module): link to where it
      is documented.
    * An object outside swarm_envs (numpy, gymnasium, typing, …): there is no
      offline inventory to link to, so show the name as code, without a warning;
      the same for private names (``_x``), which the reference does not document.
    * Anything else (a swarm_envs name that does not exist or is documented
      nowhere, a typo): left unresolved, so the nitpicky build fails.
    """
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    if any(part.startswith("_") for part in target.split(".")):
        return contnode  # private names are not documented: shown as code
    context = node.get("py:module") or ""
    if context and node.get("py:class"):
        context += ":" + node["py:class"]
    obj = _lookup(target, context)
    if obj is None:
        if target.split(".")[0] in _EXTERNAL_ROOTS:
            return contnode
        return None
    home = _home(obj)
    if not home.startswith("swarm_envs") or isinstance(obj, TypeVar):
        return contnode
    domain = env.get_domain("py")
    index = _documented(env)
    name = index.get(id(getattr(obj, "__func__", obj)))
    if name is None:
        return None
    objtype = domain.objects[name].objtype
    role = {"function": "func", "method": "meth", "attribute": "attr"}.get(
        objtype, "class" if objtype in ("class", "exception") else "obj"
    )
    return domain.resolve_xref(
        env, node["refdoc"], app.builder, role, name, node, contnode
    )


#: Roots of annotation names that are not importable as written (typing aliases
#: kept as strings under ``from __future__ import annotations``).
_EXTERNAL_ROOTS = {"np", "NDArray", "ArrayLike", "npt", "gym", "sp", "spla", "plt"}
_INDEX: dict[int, str] = {}


def _documented(env: Any) -> dict[int, str]:
    if not _INDEX:
        for name in env.get_domain("py").objects:
            obj = _lookup(name, None)
            if obj is not None and not isinstance(obj, (int, float, str, bool)):
                _INDEX.setdefault(id(getattr(obj, "__func__", obj)), name)
    return _INDEX


_LOG = sphinx_logging.getLogger("swarm_envs.docs")
_LITERAL = re.compile(r"(``.+?``|`[^`]+`)")
_BORDER = re.compile(r"^\s*=+( +=+)+\s*$")


def _plain_bars(line: str) -> str:
    """|x| as written in the docstrings (absolute values), not a substitution.

    Outside literals and line starts, "|" becomes "∣" (U+2223, the same width, so
    simple tables keep their columns).
    """
    stripped = line.lstrip()
    if stripped == "|" or stripped.startswith("| ") or "|" not in line:
        return line  # a line block (or a Markdown table row)
    parts = _LITERAL.split(line)
    return "".join(
        p if i % 2 else p.replace("|", "\u2223") for i, p in enumerate(parts)
    )


def _lone_stars(line: str) -> str:
    """``(*shape, d)``: a lone "*" before a name is an unpacking star, not emphasis."""
    if line.replace("**", "").count("*") % 2 == 0:
        return line
    return re.sub(r"(?<=[\s(\[])\*(?=\w)", r"\\*", line)


def _table_overflows(rows: list[str], border: str) -> bool:
    gaps = [
        i
        for i, c in enumerate(border)
        if c == " " and i > len(border) - len(border.lstrip())
    ]
    return any(
        i < len(row) and row[i] != " " and row[i - 1] != " "
        for row in rows
        for i in gaps
    )


def _simple_tables(lines: list[str], where: str) -> list[str]:
    """Simple tables whose text overruns a column, as preformatted text.

    Such a table would fail the build; it is shown as written (and logged, to be
    widened in the source).
    """
    out: list[str] = []
    i = 0
    while i < len(lines):
        if _BORDER.match(lines[i]):
            j = i + 1
            borders = [i]
            while j < len(lines) and len(borders) < 3:
                if _BORDER.match(lines[j]):
                    borders.append(j)
                j += 1
            if len(borders) == 3:
                block = lines[i : borders[2] + 1]
                rows = [r for r in block if not _BORDER.match(r)]
                if _table_overflows(rows, lines[i]):
                    _LOG.info(
                        "docs: preformatted table (a column overflows) in %s", where
                    )
                    indent = " " * (len(lines[i]) - len(lines[i].lstrip()))
                    out += (
                        [indent + "::", ""]
                        + [indent + "    " + r for r in block]
                        + [""]
                    )
                    i = borders[2] + 1
                    continue
        out.append(lines[i])
        i += 1
    return out


def _docstring(
    app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    """Docstrings as reST.

    Markdown env docstrings link to their page; Google sections go through
    napoleon (not for attributes, data and properties).
    """
    if what == "class" and any(line.startswith("## ") for line in lines):
        # The env classes' docstrings are Markdown (Gymnasium's style): their env
        # page renders them; the API reference keeps the summary and links there.
        page = gen_pages.page_of(obj)
        summary = lines[0] if lines else ""
        lines[:] = [summary, ""]
        if page:
            lines.append(
                f"Spaces, rewards, arguments, version history: :doc:`/{page}`."
            )
        return
    text = _simple_tables([_lone_stars(_plain_bars(x)) for x in lines], name)
    if what not in ("attribute", "data", "property"):
        text = GoogleDocstring(text, NAPOLEON, app, what, name, obj, options).lines()
    lines[:] = text


def setup(app: Any) -> None:
    """Connect the docstring and cross-reference handlers."""
    app.connect("missing-reference", _resolve)
    app.connect("autodoc-process-docstring", _docstring)
