"""The environment class and its four scenario-specific registered subclasses."""

from spacegc_envs.envs.scenario_envs import (
    ENVIRONMENT_CLASSES,
    Comet67PEnv,
    EarthMarsEnv,
    GTOC11Env,
    PsycheEnv,
)
from spacegc_envs.envs.spacecraft_env import SpacecraftGuidanceEnv

__all__ = [
    "ENVIRONMENT_CLASSES",
    "Comet67PEnv",
    "EarthMarsEnv",
    "GTOC11Env",
    "PsycheEnv",
    "SpacecraftGuidanceEnv",
]
