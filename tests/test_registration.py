"""Registration, in fresh interpreters, in every supported form (needs the package pip-installed)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

IDS = ["SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0", "SpaceGC/67P-v0"]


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
    out = run_fresh(
        """
        import sys
        print(sorted(m for m in ("numpy", "gymnasium", "heyoka", "spacegc_envs") if m in sys.modules))
        """
    )
    assert out == "['spacegc_envs']"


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


@pytest.mark.parametrize(
    "code",
    [
        "import spacegc_envs\nimport gymnasium\ngymnasium.make('SpaceGC/GTOC11-v0')",
        "import gymnasium\nimport spacegc_envs\ngymnasium.make('SpaceGC/GTOC11-v0')",
        "import gymnasium, spacegc_envs\ngymnasium.register_envs(spacegc_envs)\ngymnasium.make('SpaceGC/GTOC11-v0')",
        "import gymnasium\ngymnasium.make('spacegc_envs:SpaceGC/GTOC11-v0')",
    ],
    ids=["import-first", "import-after-gymnasium", "register_envs", "module-prefix"],
)
def test_explicit_forms_work_with_autoregistration_off(code):
    run_fresh(code + "\nprint('ok')", autoregister=False)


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
