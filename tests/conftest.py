"""Test-suite hooks.

One hook, which acts only under mutation testing (docs/mutation.md), and one file left out of
collection (below). mutmut 3 runs the test
subset once in its main process (the stats and clean runs) and forks each mutant's worker from
that process, so the workers inherit its per-process caches of compiled objects: the integrator
templates, the network and Lagrange cfuncs, the event bounding radii. Code that runs only while
such an object is built (the equations of motion, the control expressions, the event
expressions) would then never run under a mutant, and its mutants would "survive" unreached.
mutmut sets ``MUTANT_UNDER_TEST`` in the processes it runs tests in (``"stats"`` for the stats
run, the mutant's name in a worker); while it is set and not empty, these caches are emptied: in
the stats run before each test (so that each test is mapped to the code it reaches while
building), in a worker once, before its first test (its tests all run under the same mutant, so
what they build there can be shared). In a normal test run the variable is not set and nothing
here does anything.
"""

from __future__ import annotations

import os
import sys

import pytest

# A script for the mutation survey (docs/mutation.md), not a test: it imports mutmut, which the
# test extra does not install, so --doctest-modules must not import it.
collect_ignore = ["mutation_astro_difference.py"]


def _clear_compiled_caches() -> None:
    # Only modules already imported: nothing is imported (or built) here.
    modules = sys.modules
    env = modules.get("spacegc_envs.envs.spacecraft_env")
    if env is not None:
        env._INTEGRATOR_TEMPLATES.clear()
    control_modes = modules.get("spacegc_envs.envs.control_modes")
    if control_modes is not None:
        control_modes._pre_activation_cfunc.cache_clear()
    events = modules.get("spacegc_envs.envs.events")
    if events is not None:
        events._bounding_radius_cached.cache_clear()
    astro = modules.get("spacegc_envs.astro")
    if astro is not None:
        astro._LAGRANGE_CFUNC.clear()


# (process id, mutant) for which the caches were last emptied.
_emptied_for: tuple[int, str] | None = None


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    # Before the item's fixtures, so that module-scoped ones rebuild too.
    global _emptied_for
    mutant = os.environ.get("MUTANT_UNDER_TEST")
    if not mutant:
        return
    key = (os.getpid(), mutant)
    if mutant == "stats" or key != _emptied_for:
        _clear_compiled_caches()
        _emptied_for = key
