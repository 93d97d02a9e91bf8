"""Registration of the SpaceGC environment ids with Gymnasium.

This module must stay import-light: the ``spacegc_envs_autoregister.pth`` hook imports it at
interpreter start-up in every Python process (through the package's light ``__init__``), so it
imports neither gymnasium, numpy nor heyoka (nor importlib.util or re: milliseconds each).

Ways to get the ids registered, all supported:

* nothing at all, after ``pip install``: the ``.pth`` hook registers them when Gymnasium loads,
  however it is first found (``import gymnasium``, ``importlib.import_module``,
  ``importlib.util.find_spec`` then import, as TorchRL does, ``importlib.reload``); turn it off
  with the environment variable ``SPACEGC_ENVS_NO_AUTOREGISTER=1``;
* ``import spacegc_envs`` (then optionally ``gymnasium.register_envs(spacegc_envs)``);
* ``gymnasium.make("spacegc_envs:SpaceGC/Psyche-v0")``;
* ``spacegc_envs.register_envs()``, which always registers what is missing;
* the ``gymnasium.envs`` entry point, for Gymnasium versions that still load plugins.

The start-up hook leaves only a finder on ``sys.meta_path``, not the package in ``sys.modules``
(:func:`start_up`): the explicit forms above then run the package's ``__init__`` as a first import
does, and so register even where something had kept the hook from doing it.
"""

import sys

NAMESPACE = "SpaceGC"
VERSION = 0

# id name -> environment class in ``spacegc_envs.envs.scenario_envs`` (scenarios.ENV_IDS: the same)
ENVIRONMENTS: dict[str, str] = {
    "GTOC11": "GTOC11Env",
    "EarthMars": "EarthMarsEnv",
    "Psyche": "PsycheEnv",
    "67P": "Comet67PEnv",
}


def env_ids() -> list[str]:
    return [f"{NAMESPACE}/{name}-v{VERSION}" for name in ENVIRONMENTS]


def register_envs() -> None:
    """Register the four ids with Gymnasium; a second call does nothing (and warns nothing)."""
    from gymnasium.envs.registration import register, registry

    for name, class_name in ENVIRONMENTS.items():
        env_id = f"{NAMESPACE}/{name}-v{VERSION}"
        if env_id in registry:
            continue
        # No max_episode_steps here: the environment truncates itself at its scenario's step
        # limit, so the limit is reported in ``info`` and identical with or without ``make``.
        # ``gymnasium.make_vec(env_id, num_envs)`` gives the batched vector env (one heyoka batch
        # integrator for all lanes), as CartPole's vector entry point does; "sync" and "async"
        # modes remain available (and are needed for per-env wrappers).
        register(
            id=env_id,
            entry_point=f"spacegc_envs.envs.scenario_envs:{class_name}",
            vector_entry_point=(
                f"spacegc_envs.envs.batched_vector_env:{class_name.removesuffix('Env')}VectorEnv"
            ),
        )


class _RegisterAfterGymnasiumLoads:
    """Meta-path finder that makes Gymnasium's loader register the ids right after it runs.

    It stays on ``sys.meta_path`` and answers every lookup of ``gymnasium`` (a bare
    ``importlib.util.find_spec`` included, which must not use it up), so registration follows
    every execution of Gymnasium's ``__init__``: the first import, a re-import after the module
    was dropped from ``sys.modules``, ``importlib.reload``. Lookups of any other name cost one
    string comparison. Not derived from ``importlib.abc.MetaPathFinder``: importing that costs
    milliseconds of start-up.
    """

    spacegc_envs_hook = True  # how a second copy of this module recognises an installed finder

    def __init__(self) -> None:
        self._searching = False

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium" or self._searching:
            return None
        # Ask the real finders (site-packages, editable installs) directly: importlib.util would
        # cost milliseconds of start-up. The flag guards against a finder that asks sys.meta_path.
        self._searching = True
        try:
            spec = None
            for finder in list(sys.meta_path):
                if getattr(finder, "spacegc_envs_hook", False):
                    continue
                find_spec = getattr(finder, "find_spec", None)
                spec = find_spec(fullname, path, target) if find_spec is not None else None
                if spec is not None:
                    break
        finally:
            self._searching = False
        loader = getattr(spec, "loader", None)
        exec_module = getattr(loader, "exec_module", None)
        if exec_module is None or getattr(exec_module, "spacegc_envs_hook", False):
            return spec

        def exec_module_then_register(module):
            exec_module(module)
            if getattr(module, "__name__", None) == "gymnasium":  # a loader may be shared
                register_envs()

        exec_module_then_register.spacegc_envs_hook = True
        try:
            loader.exec_module = exec_module_then_register
        except (AttributeError, TypeError):  # a loader that takes no attributes: no hook there
            pass
        return spec


def register_when_gymnasium_loads() -> None:
    """Register now if Gymnasium is loaded, and again whenever it is (re)imported."""
    if not any(getattr(finder, "spacegc_envs_hook", False) for finder in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasiumLoads())
    gymnasium = sys.modules.get("gymnasium")
    # A Gymnasium still in its own __init__ (this import reached from there) is left to the hook.
    if gymnasium is not None and not getattr(gymnasium.__spec__, "_initializing", False):
        register_envs()


def start_up() -> None:
    """The ``.pth`` hook: install the finder, then leave ``sys.modules`` as it was.

    Dropping the package from ``sys.modules`` keeps the documented explicit forms effective:
    ``import spacegc_envs`` and ``make("spacegc_envs:...")`` run ``__init__`` as on a first
    import, so they register whatever happened before. (The finder's methods keep their globals.)
    """
    register_when_gymnasium_loads()
    for name in [name for name in sys.modules if name.partition(".")[0] == "spacegc_envs"]:
        del sys.modules[name]
