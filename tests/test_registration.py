"""Registration, in fresh interpreters, in every supported form (needs the package pip-installed)."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

IDS = ["SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0", "SpaceGC/67P-v0"]
REPOSITORY_HOOK = Path(__file__).resolve().parents[1] / "spacegc_envs" / "autoregister.pth"


def run_fresh(code: str, *, autoregister: bool = True) -> str:
    env = dict(os.environ)
    env.pop("SPACEGC_ENVS_NO_AUTOREGISTER", None)
    if not autoregister:
        env["SPACEGC_ENVS_NO_AUTOREGISTER"] = "1"
    result = subprocess.run(
        [sys.executable, "-W", "error", "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=env,
        cwd=os.path.dirname(sys.executable),  # not the repository: the installed package is used
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_make_works_without_importing_the_package():
    out = run_fresh(
        """
        import gymnasium
        env = gymnasium.make("SpaceGC/GTOC11-v0")
        obs, info = env.reset(seed=0)
        print(sorted(k for k in gymnasium.registry if k.startswith("SpaceGC/")))
        """
    )
    assert out == str(sorted(IDS))


def test_start_up_hook_loads_neither_numpy_nor_gymnasium_nor_heyoka():
    # The hook leaves a finder and no module behind (not even the package: see start_up).
    out = run_fresh(
        """
        import sys
        print(sorted(m for m in sys.modules if m.partition(".")[0] in ("numpy", "gymnasium", "heyoka", "spacegc_envs")))
        print([type(f).__name__ for f in sys.meta_path if getattr(f, "spacegc_envs_hook", False)])
        """
    )
    assert out.splitlines() == ["[]", "['_RegisterAfterGymnasiumLoads']"]


def test_start_up_hook_imports_the_package_once():
    # CPython 3.11 runs a venv's .pth files twice; the second run must find the finder and stop.
    env = {k: v for k, v in os.environ.items() if k != "SPACEGC_ENVS_NO_AUTOREGISTER"}
    result = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "pass"],
        capture_output=True,
        text=True,
        env=env,
        cwd=os.path.dirname(sys.executable),
        timeout=60,
        check=True,
    )
    lines = [
        line for line in result.stderr.splitlines() if line.split("|")[-1].strip() == "spacegc_envs"
    ]
    assert len(lines) == 1, result.stderr


def test_installed_start_up_hook_is_the_repositorys():
    # An editable install copies autoregister.pth at install time: after a change, reinstall.
    installed = [
        os.path.join(directory, "spacegc_envs_autoregister.pth")
        for directory in {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
        if os.path.exists(os.path.join(directory, "spacegc_envs_autoregister.pth"))
    ]
    assert installed, "spacegc_envs_autoregister.pth is not installed (pip install -e .)"
    for path in installed:
        with open(path) as handle:
            text = handle.read()
        assert text.strip() == REPOSITORY_HOOK.read_text().strip(), (
            f"{path} is stale: reinstall the package (pip install -e .)"
        )


@pytest.mark.parametrize(
    "code",
    [
        "import importlib.util\nassert importlib.util.find_spec('gymnasium')\nimport gymnasium",
        "import importlib\ngymnasium = importlib.import_module('gymnasium')",
        "import gymnasium.spaces\nimport gymnasium",
        "from gymnasium.envs.registration import registry\nimport gymnasium",
        # dropped from sys.modules (registry included) and imported again
        "import sys, gymnasium\nfor m in [m for m in sys.modules if m.startswith('gymnasium')]: del sys.modules[m]\nimport gymnasium",
        "import importlib, gymnasium\ngymnasium = importlib.reload(gymnasium)",
        "import torchrl.envs\nimport gymnasium",
    ],
    ids=[
        "find_spec-then-import",
        "import_module",
        "submodule-first",
        "from-import",
        "re-import",
        "reload",
        "torchrl",
    ],
)
def test_start_up_hook_registers_however_gymnasium_is_found(code):
    code += "\ngymnasium.make('SpaceGC/Psyche-v0')"
    out = run_fresh(
        code + "\nprint(sorted(k for k in gymnasium.registry if k.startswith('SpaceGC/')))"
    )
    assert out == str(sorted(IDS))


def test_autoregistration_can_be_turned_off():
    out = run_fresh(
        """
        import sys
        import gymnasium
        print("spacegc_envs" in sys.modules, [k for k in gymnasium.registry if k.startswith("SpaceGC/")])
        """,
        autoregister=False,
    )
    assert out == "False []"


# Run first: the start-up hook ran, then Gymnasium was imported past it (the hook removed), so
# that only the explicit form can register the ids.
BYPASS_HOOK = (
    "import sys\n"
    "sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, 'spacegc_envs_hook', False)]\n"
    "import gymnasium\n"
    "assert 'SpaceGC/GTOC11-v0' not in gymnasium.registry\n"
)


@pytest.mark.parametrize("start", ["hook-off", "hook-on", "hook-bypassed"])
@pytest.mark.parametrize(
    "code",
    [
        "import spacegc_envs\nimport gymnasium\ngymnasium.make('SpaceGC/GTOC11-v0')",
        "import gymnasium\nimport spacegc_envs\ngymnasium.make('SpaceGC/GTOC11-v0')",
        "import gymnasium, spacegc_envs\ngymnasium.register_envs(spacegc_envs)\ngymnasium.make('SpaceGC/GTOC11-v0')",
        "import gymnasium\ngymnasium.make('spacegc_envs:SpaceGC/GTOC11-v0')",
        "import gymnasium\nimport spacegc_envs.envs\ngymnasium.make('SpaceGC/GTOC11-v0')",
    ],
    ids=["import-first", "import-after-gymnasium", "register_envs", "module-prefix", "subpackage"],
)
def test_explicit_forms_always_work(code, start):
    prefix = BYPASS_HOOK if start == "hook-bypassed" else ""
    assert run_fresh(prefix + code + "\nprint('ok')", autoregister=start != "hook-off") == "ok"


def test_registering_twice_neither_warns_nor_fails():
    # run_fresh turns every warning into an error.
    out = run_fresh(
        """
        import gymnasium, spacegc_envs
        spacegc_envs.register_envs()
        spacegc_envs.register_envs()
        import importlib
        importlib.reload(spacegc_envs)
        print(sum(k.startswith("SpaceGC/") for k in gymnasium.registry))
        """
    )
    assert out == "4"


def test_gymnasium_envs_entry_point_is_declared_for_older_gymnasium():
    out = run_fresh(
        """
        from importlib.metadata import entry_points
        (ep,) = [e for e in entry_points(group="gymnasium.envs") if e.value.startswith("spacegc_envs")]
        ep.load()()
        import gymnasium
        print(ep.value, "SpaceGC/Psyche-v0" in gymnasium.registry)
        """,
        autoregister=False,
    )
    assert out == "spacegc_envs._registration:register_envs True"
