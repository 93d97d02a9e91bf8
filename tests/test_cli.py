"""The command line: one name resolver, --version, help texts, user errors without a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
import types

import pytest

import spacegc_envs
from spacegc_envs import cli
from spacegc_envs._registration import env_ids
from spacegc_envs.scenarios import ENV_IDS, get_scenario, resolve_env_id, resolve_scenario_name

SPELLINGS = {
    "SpaceGC/GTOC11-v0": ["gtoc11", "GTOC11", "spacegc/gtoc11-v0", "GTOC11-v0"],
    "SpaceGC/EarthMars-v0": ["earth_mars", "earthmars", "Earth-Mars", "SPACEGC/EARTHMARS-V0"],
    "SpaceGC/Psyche-v0": ["psyche", "Psyche", " psyche ", "SpaceGC/Psyche-v0"],
    "SpaceGC/67P-v0": ["67p", "67P", "spacegc/67p-v0"],
}
SCENARIOS = {
    "SpaceGC/GTOC11-v0": "gtoc11",
    "SpaceGC/EarthMars-v0": "earth_mars",
    "SpaceGC/Psyche-v0": "psyche",
    "SpaceGC/67P-v0": "67p",
}


def test_every_spelling_resolves_to_the_id_and_the_scenario():
    assert sorted(SPELLINGS) == sorted(env_ids()) == sorted(ENV_IDS.values())
    assert {ENV_IDS[scenario]: scenario for scenario in ENV_IDS} == SCENARIOS
    for env_id, spellings in SPELLINGS.items():
        for name in spellings:
            assert resolve_env_id(name) == env_id, name
            assert resolve_scenario_name(name) == SCENARIOS[env_id], name
            assert get_scenario(name).name == SCENARIOS[env_id], name


@pytest.mark.parametrize("name", ["psych", "SpaceGC/Psyche-v1", "mars", ""])
def test_an_unknown_name_gets_the_list_of_valid_names(name):
    for resolve in (resolve_env_id, resolve_scenario_name):
        with pytest.raises(ValueError) as error:
            resolve(name)
        for valid in [*env_ids(), *SCENARIOS.values()]:
            assert valid in str(error.value)


def test_other_registered_ids_pass_through_as_registered():
    import gymnasium

    assert resolve_env_id("CartPole-v1") == "CartPole-v1"
    assert "CartPole-v1" in gymnasium.registry
    with pytest.raises(ValueError):
        resolve_env_id("cartpole-v1")  # only the SpaceGC names are case-insensitive
    with pytest.raises(ValueError):
        resolve_env_id("CartPole-v1", other_registered=False)


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"spacegc-envs {spacegc_envs.__version__}"


def test_version_of_the_installed_command():
    script = os.path.join(os.path.dirname(sys.executable), "spacegc-envs")
    command = [script] if os.path.exists(script) else [sys.executable, "-m", "spacegc_envs"]
    result = subprocess.run(
        [*command, "--version"], capture_output=True, text=True, timeout=60, check=True
    )
    assert result.stdout.strip() == f"spacegc-envs {spacegc_envs.__version__}"


@pytest.mark.parametrize("command", [None, *cli.COMMANDS])
def test_help_texts(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--help"] if command is None else [command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert "issue" not in text.lower()  # no references to the project's tracker
    if command in ("evaluate", "generate", "fit-surface"):
        (line,) = [line for line in text.splitlines() if line.strip().startswith("--seed")]
        assert len(line.split()) > 2, f"--seed has no help text in {command}"
    if command is None:
        assert "--version" in text and "psyche" in text


def usage_error(capsys, argv: list[str]) -> str:
    """Run a command that must stop at argument parsing: exit 2, argparse's message."""
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def run_error(capsys, argv: list[str]) -> str:
    """Run a command that fails while running on what the user gave: exit 2, one message."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize(
    "argv",
    [
        ["compile", "--env", "psych"],
        ["compile", "--env", "psyche", "nonsense"],
        ["evaluate", "--env", "SpaceGC/Psyche-v9", "--policy", "zemzev"],
        ["generate", "mars", "--out", "unused"],
    ],
)
def test_a_bad_environment_name_is_a_usage_error(argv, capsys):
    err = usage_error(capsys, argv)
    assert err.splitlines()[-1].startswith(f"spacegc-envs {argv[0]}: error: argument ")
    assert "SpaceGC/Psyche-v0" in err and "psyche" in err and "67p" in err


def test_compile_takes_scenario_names_and_ids(monkeypatch, capsys):
    import gymnasium

    built = []

    class Built:
        def close(self):
            pass

    monkeypatch.setattr(gymnasium, "make", lambda env_id, **kwargs: built.append(env_id) or Built())
    assert cli.main(["compile", "--env", "psyche", "Earth_Mars", "SpaceGC/67P-v0"]) == 0
    assert built == ["SpaceGC/Psyche-v0", "SpaceGC/EarthMars-v0", "SpaceGC/67P-v0"]
    assert "SpaceGC/Psyche-v0: environment built" in capsys.readouterr().out


def test_compile_reports_a_bad_option_value(capsys):
    err = run_error(capsys, ["compile", "--env", "psyche", "--tolerance", "5"])
    assert err.strip() == "spacegc-envs compile: error: tolerance must be in (0, 1), got 5.0"
    usage_error(capsys, ["compile", "--control-mode", "warp"])
    usage_error(capsys, ["compile", "--num-envs", "0"])


def test_evaluate_reports_a_bad_env_keyword(capsys):
    err = run_error(
        capsys,
        [
            *["evaluate", "--env", "psyche", "--policy", "zemzev", "--env-kwarg", "warp_drive=1"],
            *["--samples", "1", "--processes", "1", "--no-progress"],
        ],
    )
    assert err.startswith("spacegc-envs evaluate: error: ")
    assert "unexpected keyword argument 'warp_drive'" in err and "valid options" in err


def test_evaluate_reports_a_missing_model_file(capsys, tmp_path):
    missing = str(tmp_path / "missing.zip")
    err = run_error(capsys, ["evaluate", "--env", "psyche", "--policy", missing])
    assert err.startswith("spacegc-envs evaluate: error: ") and "missing.zip" in err


def test_generate_takes_ids_and_reports_a_bad_file(capsys, tmp_path):
    from spacegc_envs.expert.generate_cli import _scenario_or_file

    assert _scenario_or_file("SpaceGC/EarthMars-v0") == "earth_mars"
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert _scenario_or_file(str(bad)) == str(bad)
    err = run_error(capsys, ["generate", str(bad), "--out", str(tmp_path / "out")])
    assert err.startswith("spacegc-envs generate: error: ") and "bad.json" in err
    err = run_error(capsys, ["generate", "psyche", "--out", str(tmp_path / "o"), "--count", "0"])
    assert err.strip() == "spacegc-envs generate: error: --count must be >= 1, got 0"


def test_fit_surface_reports_a_missing_mesh(capsys, tmp_path):
    err = run_error(
        capsys, ["fit-surface", str(tmp_path / "none.obj"), "--unit", "km", "--out", "x.npz"]
    )
    assert err.startswith("spacegc-envs fit-surface: error: ") and "none.obj" in err


def test_a_bug_keeps_its_traceback_and_ctrl_c_is_quiet(monkeypatch, capsys):
    def failing(error):
        module = types.ModuleType("failing_command")
        module.add_arguments = lambda parser: None

        def run(args):
            raise error

        module.run = run
        return module

    monkeypatch.setitem(cli.COMMANDS, "boom", ("failing_command", "test command"))
    monkeypatch.setitem(sys.modules, "failing_command", failing(RuntimeError("a bug")))
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["boom"])
    monkeypatch.setitem(sys.modules, "failing_command", failing(TypeError("a bug")))
    with pytest.raises(TypeError, match="a bug"):
        cli.main(["boom"])
    monkeypatch.setitem(sys.modules, "failing_command", failing(KeyboardInterrupt()))
    assert cli.main(["boom"]) == 130
    assert capsys.readouterr().err.strip() == "spacegc-envs boom: interrupted"
    monkeypatch.setitem(sys.modules, "failing_command", failing(PermissionError(13, "denied", "f")))
    assert cli.main(["boom"]) == 2
    assert capsys.readouterr().err.strip() == "spacegc-envs boom: error: f: denied"
