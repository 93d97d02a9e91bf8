"""Ray RLlib (new API stack) pieces for a G&CNET: an RLModule, an env runner, an env creator.

Use (needs ``spacegc-envs[rllib]``; importing this module does not, the two classes are built on
first access)::

    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from spacegc_envs.integrations.rllib_module import (
        ENV_NAME, GCNetEnvRunner, GCNetPPOTorchRLModule, register_spacegc_env)

    register_spacegc_env()
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config={"env_id": "SpaceGC/Psyche-v0",
                                           "control_mode": "integrated"})
        .env_runners(env_runner_cls=GCNetEnvRunner, gym_env_vectorize_mode="vector_entry_point")
        .rl_module(rl_module_spec=RLModuleSpec(module_class=GCNetPPOTorchRLModule))
    )

``baselines/ppo_rllib.py`` is the whole recipe. :func:`make_spacegc_env` (the env creator) builds
an env runner's batched vector env with the lane wrappers its ``env_config`` asks for (the IC
preset, the N + D recorder); it and the ``on_sample_end`` callbacks (:func:`n_plus_d_on_sample_end`,
:func:`scale_rewards_on_sample_end`) live here, in the installed package, because env runners on
other nodes import them by name.

:class:`GCNetPPOTorchRLModule` is PPO's actor-critic with the paper's actor: the action mean is
the G&CNET's own torch module (:meth:`GCNet.torch_module`, 3 x 32 softplus, tanh output, float64),
so its ``parameters()`` are the flat layout the environments take; the log-std is a separate
state-independent parameter (initial std 0.1) and the critic a separate 64 x 64 tanh network. The
action distribution is RLlib's diagonal Gaussian.

:class:`GCNetEnvRunner` is RLlib's single-agent env runner that, in integrated mode, loads the
module's G&CNET weights into all of its environments (``set_network_parameters``, no
recompilation) whenever its module's weights change: after every ``set_state`` (the algorithm's
weight broadcast before each sampling round, and any pull from a state server) and when its module
or environments are (re)built. The environments therefore integrate exactly the network whose
mean the module computes, and only the exploration perturbation is held over each step. In
zero-order-hold mode it behaves as RLlib's own. The module's ``get_state`` / ``set_state`` keep
float64 (RLlib's defaults cast the broadcast weights to float32), so the weights flown are the
learner's bit for bit.
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.gcnet import GCNet, flat_parameters

#: the name :func:`register_spacegc_env` registers :func:`make_spacegc_env` under
ENV_NAME = "spacegc-rllib"

__all__ = [  # noqa: F822  (the two classes are built on first access)
    "ENV_NAME",
    "GCNetEnvRunner",
    "GCNetPPOTorchRLModule",
    "envs_network_parameters",
    "make_spacegc_env",
    "n_plus_d_on_sample_end",
    "register_spacegc_env",
    "scale_rewards_on_sample_end",
]

# The classes subclass RLlib's, so they are built on first access (module __getattr__): importing
# this module needs neither Ray nor torch (the test suite's doctest collection imports it).
_BUILT: dict[str, type] = {}


def __getattr__(name: str):
    if name in ("GCNetPPOTorchRLModule", "GCNetEnvRunner"):
        if not _BUILT:
            _build()
        return _BUILT[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# -- environments (module level: env runners on other nodes import them by name) -----------------------------------------------------------------------------
def lane_wrappers(config: dict[str, Any]) -> list:
    """The per-lane wrappers of ``config`` (IC preset, N + D recorder). The reward scale is
    applied on the sampled episodes instead (:func:`scale_rewards_on_sample_end`): a lane with no
    wrapper keeps the batched vector env's array path."""
    from spacegc_envs.wrappers import RedistributionRecorder
    from spacegc_envs.wrappers.presets import get_preset, scenario_name_of_env_id

    wrappers: list = []
    if config.get("initial_conditions", "nominal") == "IC":
        preset = get_preset(scenario_name_of_env_id(config["env_id"]), "IC")
        wrappers.append(preset.wrap)
    if config.get("reward", "step") == "n+d":
        wrappers.append(RedistributionRecorder)
    return wrappers


def make_spacegc_env(config: dict[str, Any]):
    """RLlib's env creator: the batched vector env of ``config["num_envs"]`` lanes (RLlib's
    ``gym_env_vectorize_mode="vector_entry_point"``), or one wrapped environment without it."""
    kwargs = {"control_mode": config.get("control_mode", "integrated")}
    wrappers = lane_wrappers(config)
    if "num_envs" in config:
        return gym.make_vec(
            config["env_id"],
            num_envs=int(config["num_envs"]),
            vectorization_mode="vector_entry_point",
            lane_wrappers=wrappers,
            **kwargs,
        )
    env = gym.make(config["env_id"], **kwargs)
    for wrap in wrappers:
        env = wrap(env)
    return env


# -- N + D on the env runners -----------------------------------------------------------------
def n_plus_d_on_sample_end(*, env_runner=None, metrics_logger=None, samples=None, **_: Any):
    """``on_sample_end``: replace each finished episode by its first N steps with the N + D
    rewards, terminated at N (so that GAE does not bootstrap across the cut); the D discarded steps
    are left out. Episodes still running (none in ``complete_episodes`` mode) are dropped."""
    from spacegc_envs.wrappers.redistribution import episode_records, redistribute_episode

    scale = float((env_runner.config.env_config or {}).get("reward_scale", 1.0))
    kept = []
    for episode in samples:
        if not episode.is_done or len(episode) == 0:
            continue
        infos = episode.get_infos()[1:]  # infos[0] is the reset's
        result = redistribute_episode(episode_records(infos), "closest_approach")
        n = int(result.kept_steps)
        cut = episode if n == len(episode) else episode.slice(slice(0, n))
        cut.set_rewards(new_data=np.asarray(result.rewards[:n] * scale, dtype=np.float32))
        cut.is_terminated, cut.is_truncated = True, False
        kept.append(cut)
    samples[:] = kept


def scale_rewards_on_sample_end(*, env_runner=None, metrics_logger=None, samples=None, **_: Any):
    """``on_sample_end``: multiply the sampled episodes' rewards by ``env_config["reward_scale"]``
    (what the learner sees; RLlib's episode-return metrics stay in the environment's units)."""
    scale = float((env_runner.config.env_config or {}).get("reward_scale", 1.0))
    if scale == 1.0:
        return
    for episode in samples:
        if len(episode) > 0:
            rewards = np.asarray(episode.get_rewards(), dtype=np.float64) * scale
            episode.set_rewards(new_data=rewards.astype(np.float32))


def register_spacegc_env() -> None:
    """Register :func:`make_spacegc_env` with Ray Tune's registry as :data:`ENV_NAME`."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_spacegc_env)


def _vector_env(env_runner):
    """The Gymnasium vector env under RLlib's wrappers (``DictInfoToList``)."""
    return None if env_runner.env is None else env_runner.env.unwrapped


def envs_network_parameters(env_runner) -> list[np.ndarray]:
    """The flat network parameters each of an env runner's environments integrates."""
    return list(_vector_env(env_runner).call("network_parameters"))


def _build() -> None:
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
    from ray.rllib.core.rl_module.torch import TorchRLModule
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from ray.rllib.models.torch.torch_distributions import TorchDiagGaussian
    from torch import nn

    class GCNetPPOTorchRLModule(TorchRLModule, ValueFunctionAPI):
        """PPO actor-critic whose action mean is the paper's RL G&CNET (float64 throughout).

        ``model_config`` keys: ``initial_std`` (0.1), ``critic_hiddens`` ((64, 64)), ``seed`` (0:
        the G&CNET's initial weights, :meth:`GCNet.initial_parameters`), ``initial_parameters`` (a flat
        array to start from instead, e.g. a behavioural-cloning network).
        """

        def setup(self) -> None:
            config = dict(self.model_config or {})
            n_inputs = int(self.observation_space.shape[0])
            n_outputs = int(self.action_space.shape[0])
            self.network = GCNet.for_rl(n_inputs, n_outputs)
            initial = config.get("initial_parameters")
            if initial is None:
                initial = self.network.initial_parameters(int(config.get("seed", 0)))
            self.pi = self.network.torch_module(initial)
            initial_std = float(config.get("initial_std", 0.1))
            self.log_std = nn.Parameter(
                torch.full((n_outputs,), math.log(initial_std), dtype=torch.float64)
            )
            layers: list[nn.Module] = []
            width = n_inputs
            for hidden in config.get("critic_hiddens", (64, 64)):
                layers += [nn.Linear(width, int(hidden), dtype=torch.float64), nn.Tanh()]
                width = int(hidden)
            layers.append(nn.Linear(width, 1, dtype=torch.float64))
            self.vf = nn.Sequential(*layers)
            self.action_dist_cls = TorchDiagGaussian

        # -- the G&CNET ---------------------------------------------------------------------------
        def gcnet_parameters(self) -> np.ndarray:
            """The action mean's weights in the G&CNET flat layout (``self.pi.parameters()`` order)."""
            return flat_parameters(self.pi)

        def _observations(self, batch: dict[str, Any]) -> torch.Tensor:
            return batch[Columns.OBS].to(torch.float64)

        # -- RLModule -----------------------------------------------------------------------------
        # RLlib's own get_state / set_state go through convert_to_numpy (whose reduce_type
        # casts float64 to float32) and convert_to_torch_tensor (which casts to float32 again):
        # the env runners' modules, and so their environments, would fly the learner's weights
        # rounded to float32 (~1e-8 off). These two keep float64 from end to end.
        def get_state(self, components=None, *, not_components=None, **kwargs) -> dict:
            return {
                key: value.detach().cpu().numpy().copy() for key, value in self.state_dict().items()
            }

        def set_state(self, state: dict[str, Any]) -> None:
            tensors = {
                key: value if torch.is_tensor(value) else torch.as_tensor(np.asarray(value))
                for key, value in state.items()
            }
            missing, _ = self.load_state_dict(tensors, strict=False)
            if self.inference_only and missing:
                raise ValueError(f"the state lacks {list(missing)} (another architecture?)")

        def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
            mean = self.pi(self._observations(batch))
            log_std = self.log_std.expand_as(mean)
            return {Columns.ACTION_DIST_INPUTS: torch.cat([mean, log_std], dim=-1)}

        def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
            return self.vf(self._observations(batch)).squeeze(-1)

    class GCNetEnvRunner(SingleAgentEnvRunner):
        """RLlib's env runner, loading the module's G&CNET into its environments when it changes."""

        #: number of weight loads so far and the seconds they took (for docs/scaling.md)
        network_loads: int = 0
        network_load_seconds: float = 0.0

        def _integrated(self) -> bool:
            env_config = self.config.env_config or {}
            return env_config.get("control_mode", "zoh") == "integrated"

        def sync_network_into_envs(self) -> None:
            """Load the module's current G&CNET weights into every environment of this runner."""
            if not self._integrated() or self.env is None or getattr(self, "module", None) is None:
                return
            start = time.perf_counter()
            _vector_env(self).call("set_network_parameters", self.module.gcnet_parameters())
            self.network_load_seconds += time.perf_counter() - start
            self.network_loads += 1

        def set_state(self, state: dict[str, Any]) -> None:
            super().set_state(state)
            self.sync_network_into_envs()

        def make_env(self) -> None:
            super().make_env()
            self.sync_network_into_envs()

        def make_module(self) -> None:
            super().make_module()
            self.sync_network_into_envs()

        def network_load_stats(self) -> tuple[int, float]:
            """``(loads, seconds)`` of the weight loads so far (for remote ``foreach_env_runner``)."""
            return self.network_loads, self.network_load_seconds

    for cls in (GCNetPPOTorchRLModule, GCNetEnvRunner):
        # Importable by name, so that Ray pickles them by reference.
        cls.__qualname__ = cls.__name__
        cls.__module__ = __name__
        _BUILT[cls.__name__] = cls
        globals()[cls.__name__] = cls
