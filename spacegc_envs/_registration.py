"""Registration of the SpaceGC environment ids with Gymnasium.

This module must stay import-light: it is imported at interpreter start-up by the
``spacegc_envs_autoregister.pth`` hook (through the package's light ``__init__``), so it imports neither gymnasium, numpy nor heyoka itself.
Registration happens when Gymnasium is imported (or at once, if it already is), through an
import hook that runs after ``gymnasium`` has finished loading.

Ways to get the ids registered, all supported:

* nothing at all, after ``pip install``: the ``.pth`` hook registers them when Gymnasium loads
  (turn off with the environment variable ``SPACEGC_ENVS_NO_AUTOREGISTER=1``);
* ``import spacegc_envs`` (then optionally ``gymnasium.register_envs(spacegc_envs)``);
* ``gymnasium.make("spacegc_envs:SpaceGC/Psyche-v0")``;
* the ``gymnasium.envs`` entry point, for Gymnasium versions that still load plugins.
"""

from __future__ import annotations

import sys

NAMESPACE = "SpaceGC"
VERSION = 0

# id name -> environment class in ``spacegc_envs.envs.scenario_envs``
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
    """Meta-path finder that wraps Gymnasium's loader so that registration runs right after it.

    Not derived from ``importlib.abc.MetaPathFinder``: importing it costs 20 ms of start-up.
    """

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium":
            return None
        # Step aside and let the real finders (site-packages, editable installs) locate Gymnasium;
        # asked directly, because importlib.util would cost milliseconds of start-up.
        sys.meta_path.remove(self)
        spec = None
        for finder in sys.meta_path:
            find_spec = getattr(finder, "find_spec", None)
            spec = find_spec(fullname, path, target) if find_spec is not None else None
            if spec is not None:
                break
        if spec is None or spec.loader is None:
            return spec
        original_exec = spec.loader.exec_module

        def exec_module(module):
            original_exec(module)
            register_envs()

        spec.loader.exec_module = exec_module
        return spec


def register_when_gymnasium_loads() -> None:
    """Register now if Gymnasium is loaded, otherwise as soon as it is imported."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(finder, _RegisterAfterGymnasiumLoads) for finder in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasiumLoads())
