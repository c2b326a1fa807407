"""The CLI without tracebacks (issue 27): ``swarm-envs: error: <message>``, exit 2."""

import subprocess
import sys

import pytest

from swarm_envs.cli import main


@pytest.fixture
def paths(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    return {"FILE": str(afile), "UNDER": str(afile / "x"), "JUNK": str(junk)}


BAD = [
    (["benchmark", "--policies", "nope"], "unknown policy 'nope'"),
    (["benchmark", "--policies", "learned:nope"], "unknown policy"),
    (["benchmark", "--seed", "-3"], "argument --seed: expected an integer ≥ 0"),
    (["benchmark", "--seeds", "0"], "argument --seeds"),
    (["benchmark", "--n-agents", "abc"], "n_agents must be an integer, got 'abc'"),
    (["benchmark", "--dt", "nan"], "dt must be finite"),
    (["benchmark", "--threads", "0"], "threads must be an integer in"),
    (["benchmark", "--domain", "room"], "did you mean 'rooms'"),
    (
        ["benchmark", "--domain-options", "{bad"],
        "argument --domain-options: not a JSON",
    ),
    (["benchmark", "--domain-options", "wide"], "key=value pairs"),
    (["benchmark", "--domain-options", "door_width=0.1"], "without a domain"),
    (
        ["benchmark", "--domain", "rooms", "--domain-options", "door=0.1"],
        "'door'",
    ),
    (["benchmark", "--out", "FILE"], "is a file, not a folder"),
    (["benchmark", "--out", "UNDER"], "is under the file"),
    (["benchmark", "--policies", "JUNK"], "not an .npz archive"),
    (["benchmark", "--fields", "random:0"], "needs K ≥ 1"),
    (["benchmark", "--field-seed", "3"], "--field-seed needs --fields"),
    (["benchmark", "--metric", "emd"], "unknown metric 'emd'"),
    (["coverage", "--field", "nope"], "unknown field 'nope'"),
    (["coverage", "--d-max", "-1"], "argument --d-max"),
    (["coverage", "--n-agents", "1e3"], "argument --n-agents"),
    (["demo", "--seeds", "x"], "argument --seeds"),
    (["demo", "--out", "FILE"], "is a file"),
    (["nope"], "invalid choice"),
]


@pytest.mark.parametrize(("argv", "match"), BAD)
def test_bad_arguments_print_one_line_and_exit_2(argv, match, paths, capsys):
    argv = [paths.get(a, a) for a in argv]
    try:
        code = main(argv)
    except SystemExit as e:  # refused by argparse
        code = e.code
    err = capsys.readouterr().err
    assert code == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("swarm-envs: error: ") and match in last, err
    assert "Traceback" not in err


def test_debug_shows_the_traceback(paths):
    with pytest.raises(ValueError, match=r"not an \.npz archive"):
        main(["--debug", "benchmark", "--policies", paths["JUNK"]])
    with pytest.raises(ValueError, match="without a domain"):
        main(["benchmark", "--debug", "--domain-options", "door_width=0.1"])


def test_the_installed_command_exits_2_without_a_traceback():
    out = subprocess.run(
        [sys.executable, "-m", "swarm_envs.cli", "benchmark", "--seed", "-3"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 2
    assert "swarm-envs: error: argument --seed" in out.stderr
    assert "Traceback" not in out.stderr


def test_domain_options_parse_as_json_or_pairs():
    import argparse

    from swarm_envs.cli import add_config_options, config_kwargs_from_args
    from swarm_envs.tasks import CoverageConfig

    p = argparse.ArgumentParser()
    add_config_options(p, CoverageConfig)
    for text in (
        '{"door_width": 0.25, "resolution": 32}',
        "door_width=0.25,resolution=32",
    ):
        args = p.parse_args(["--domain", "rooms", "--domain-options", text])
        kw = config_kwargs_from_args(args)
        assert kw["domain_options"] == {"door_width": 0.25, "resolution": 32}
