"""spacegc-envs: Gymnasium environments for spacecraft guidance and control networks.

``import spacegc_envs`` registers the ids ``SpaceGC/GTOC11-v0``, ``SpaceGC/EarthMars-v0``,
``SpaceGC/Psyche-v0`` and ``SpaceGC/67P-v0`` (at once if Gymnasium is loaded, otherwise when it
loads). The import is light on purpose (it does not load numpy, Gymnasium or heyoka); the heavy
parts load on first use.
"""

from spacegc_envs._registration import env_ids, register_envs, register_when_gymnasium_loads

__version__ = "0.1.0"
__all__ = ["__version__", "env_ids", "register_envs"]

register_when_gymnasium_loads()
