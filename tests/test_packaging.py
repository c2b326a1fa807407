"""The package as users get it: version, citation, env ids, wheel, docs.

Fast tests check the metadata (one version everywhere, the citation, the changelog)
and every registered Gymnasium id (``check_env``, and a version-history entry for
its version in the env's docstring). Slow tests build the sdist and wheel
(``python -m build``, ``twine check``), install the wheel without extras into a
throwaway venv and run the README's core, PettingZoo and Gymnasium snippets there,
and build the documentation with warnings as errors.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import subprocess
import sys
import tarfile
import textwrap
import warnings
import zipfile
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import pytest

import swarm_envs

ROOT = Path(__file__).resolve().parents[1]
IDS = sorted(k for k in gym.registry if k.startswith("swarm_envs/"))
#: The shipped policies must stay small (they are in every wheel).
MAX_POLICY_BYTES = 100_000


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert out.returncode == 0, (
        f"{' '.join(map(str, cmd))} failed ({out.returncode}):\n"
        f"{out.stdout[-4000:]}\n{out.stderr[-4000:]}"
    )
    return out


# ---------------------------------------------------------------- metadata
def test_version_is_single_sourced():
    try:
        import tomllib
    except ImportError:  # Python 3.10
        tomllib = pytest.importorskip("tomli")
    assert metadata.version("swarm-envs") == swarm_envs.__version__
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in pyproject["project"], "a second version"
    assert pyproject["project"]["dynamic"] == ["version"]
    dynamic = pyproject["tool"]["setuptools"]["dynamic"]["version"]
    assert dynamic == {"attr": "swarm_envs.__version__"}


def test_citation_names_the_package_version_and_the_paper():
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    assert str(cff["version"]) == swarm_envs.__version__
    paper = cff["preferred-citation"]
    assert paper["doi"] == "10.1109/CDC.2016.7798980"
    assert paper["year"] == 2016
    assert [a["family-names"] for a in paper["authors"]] == [
        "Elamvazhuthi",
        "Adams",
        "Berman",
    ]


def test_changelog_has_the_current_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    versions = re.findall(r"^## \[(\d+\.\d+\.\d+)\]", text, re.M)
    assert versions[0] == swarm_envs.__version__
    assert "0.1.0" in versions


# ------------------------------------------------------------- env versions
def test_ids_are_the_expected_ones():
    assert IDS == [
        "swarm_envs/Coverage-v0",
        "swarm_envs/Coverage-v1",
        "swarm_envs/Coverage-v2",
        "swarm_envs/FieldEstimation-v0",
        "swarm_envs/FieldIdentification-v0",
        "swarm_envs/GraphCoverage-v0",
        "swarm_envs/GraphCoverage-v1",
    ]


@pytest.mark.parametrize("env_id", [i for i in IDS if gym.spec(i).version > 0])
def test_a_newer_version_is_registered_with_its_own_settings(env_id):
    """A bumped id must pass what makes it differ (the registry's kwargs)."""
    spec = gym.spec(env_id)
    old = gym.spec(env_id.rsplit("-v", 1)[0] + "-v0")
    assert spec.kwargs != old.kwargs, f"{env_id} is registered exactly as v0"


def _entry_class(entry_point: str):
    module, _, name = entry_point.partition(":")
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize("env_id", IDS)
def test_every_registered_id_passes_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():  # an old version is out of date: expected
        warnings.filterwarnings("ignore", "(?s).*is out of date", DeprecationWarning)
        env = gym.make(env_id)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # any checker warning fails
            check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_version_history_names_the_registered_version(env_id):
    spec = gym.spec(env_id)
    for entry in (spec.entry_point, spec.vector_entry_point):
        if entry is None:
            continue
        doc = inspect.getdoc(_entry_class(entry)) or ""
        _, _, history = doc.partition("## Version History")
        assert history, f"{entry} has no '## Version History' section"
        assert re.search(rf"^\* v{spec.version}\b", history.strip(), re.M), (
            f"{entry}'s version history has no entry for v{spec.version}"
        )


def test_shipped_policies_are_small_package_data():
    from importlib import resources

    weights = resources.files("swarm_envs.policies") / "weights"
    files = [p for p in weights.iterdir() if p.name.endswith(".npz")]
    from swarm_envs.policies import available_policies

    names = available_policies()
    assert {"all_controls", "diffusion_field", "diffusion_switching"} <= set(names)
    assert sorted(p.name for p in files) == sorted(f"{n}.npz" for n in names)
    for p in files:
        assert len(p.read_bytes()) < MAX_POLICY_BYTES, p.name


# ----------------------------------------------------- wheel, sdist, venv
def readme_snippets() -> str:
    """The README's core, PettingZoo, config, Gymnasium, sensing and kinematics snippets."""
    text = (ROOT / "README.md").read_text()
    code = []
    for heading in (
        "### The simulator core",
        "### PettingZoo",
        "### One config for every face",
        "### Gymnasium",
        "### Agents that sense each other",
        "### Robots with kinematics",
    ):
        start = text.index(heading)
        block = re.search(r"```python\n(.*?)```", text[start:], re.S)
        assert block is not None, f"no code under {heading!r}"
        code.append(block.group(1))
    return "\n".join(code)


def without_render_extra(code: str) -> str:
    """The snippets for a core install: each ``render()`` line runs without matplotlib.

    ``rgb_array`` frames are drawn in numpy (the raster renderer); only ``human``
    windows and figures need the ``render`` extra. After each render line the
    script checks that matplotlib was not imported.
    """
    out = []
    for line in code.splitlines():
        out.append(line)
        if ".render()" in line:
            indent = line[: len(line) - len(line.lstrip())]
            out.append(
                f"{indent}assert 'matplotlib' not in __import__('sys').modules, "
                "'an rgb_array frame imported matplotlib'"
            )
    return "\n".join(out)


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    run([sys.executable, "-m", "build", "--outdir", str(out), str(ROOT)])
    return out


@pytest.mark.slow
def test_sdist_and_wheel_pass_twine_check(dist):
    files = sorted(p.name for p in dist.iterdir())
    v = swarm_envs.__version__
    assert files == [f"swarm_envs-{v}-py3-none-any.whl", f"swarm_envs-{v}.tar.gz"]
    run([sys.executable, "-m", "twine", "check", "--strict", *map(str, dist.iterdir())])
    with tarfile.open(dist / f"swarm_envs-{v}.tar.gz") as tar:
        names = {n.split("/", 1)[-1] for n in tar.getnames()}
    for f in ("CITATION.cff", "CHANGELOG.md", "LICENSE", "src/swarm_envs/py.typed"):
        assert f in names, f"{f} is not in the sdist"


@pytest.mark.slow
def test_wheel_holds_the_policies_and_the_type_marker(dist):
    (whl,) = dist.glob("*.whl")
    with zipfile.ZipFile(whl) as z:
        sizes = {i.filename: i.file_size for i in z.infolist()}
    assert "swarm_envs/py.typed" in sizes
    from swarm_envs.policies import available_policies

    npz = {k: s for k, s in sizes.items() if k.endswith(".npz")}
    assert sorted(npz) == sorted(
        f"swarm_envs/policies/weights/{n}.npz" for n in available_policies()
    )
    assert all(s < MAX_POLICY_BYTES for s in npz.values()), npz
    assert not any(k.startswith(("tests/", "docs/", "baselines/")) for k in sizes)


@pytest.mark.slow
def test_wheel_installs_without_extras_and_the_readme_runs(dist, tmp_path):
    """A fresh venv, the wheel alone (its dependencies from the package index)."""
    (whl,) = dist.glob("*.whl")
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", str(venv)])
    py = venv / ("Scripts" if os.name == "nt" else "bin") / "python"
    run([str(py), "-m", "pip", "install", "-q", str(whl)])
    installed = run([str(py), "-m", "pip", "list", "--format=freeze"]).stdout.lower()
    for extra in ("torch", "matplotlib", "stable-baselines3", "networkx"):
        assert f"{extra}==" not in installed, f"{extra} came with the core install"
    script = tmp_path / "readme.py"
    script.write_text(
        textwrap.dedent(
            """\
            import swarm_envs, pathlib, sys
            here = pathlib.Path(swarm_envs.__file__).resolve()
            assert pathlib.Path(sys.prefix).resolve() in here.parents, here
            """
        )
        + without_render_extra(readme_snippets())
    )
    # Run outside the repository so that only the installed wheel is importable.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run([str(py), str(script)], cwd=tmp_path, env=env, timeout=600)


# -------------------------------------------------------------------- docs
@pytest.mark.slow
def test_docs_build_with_warnings_as_errors(tmp_path):
    pytest.importorskip("sphinx")
    out = run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-b",
            "html",
            "-n",
            "-W",
            "--keep-going",
            "-q",
            "-d",
            str(tmp_path / "doctrees"),
            str(ROOT / "docs"),
            str(tmp_path / "html"),
        ],
        timeout=900,
    )
    assert "WARNING" not in out.stderr
    html = tmp_path / "html"
    for page in (
        "index",
        "science",
        "entry_points",
        "results",
        "_generated/envs/coverage",
        "_generated/envs/graph_coverage",
        "_generated/envs/field_estimation",
        "_generated/envs/field_identification",
        "_generated/notebooks/01_coverage",
        "api/tasks",
    ):
        assert (html / f"{page}.html").is_file(), page
    env_page = (html / "_generated/envs/coverage.html").read_text()
    for heading in ("Action Space", "Observation Space", "Rewards", "Version History"):
        assert heading in env_page, heading
