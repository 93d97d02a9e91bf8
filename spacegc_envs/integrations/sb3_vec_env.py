"""The batched vector env as a stable-baselines3 ``VecEnv``: all lanes in one heyoka batch
integrator, behind the API that SB3's algorithms step.

Use (stable-baselines3 is imported only when this function is called)::

    env = batched_sb3_vec_env("SpaceGC/Psyche-v0", n_envs=8, seed=0, control_mode="integrated")
    model = PPO("MlpPolicy", env, ...)
    env.env_method("set_network_parameters", weights)  # into the batch integrator, no recompile

It behaves as SB3's ``DummyVecEnv`` of the same environments: episodes reset as they end, the
step's ``info`` holds ``terminal_observation`` and ``TimeLimit.truncated`` then, reset infos go to
``reset_infos``, and seeds (``seed()``) and options (``set_options()``) apply at the next
``reset()``, per lane. SB3 wrappers (``VecNormalize``, ``VecMonitor``, ...) wrap it as usual;
the package's uncertainty and reward wrappers go on the lanes with ``lane_wrappers=[...]``; other
per-environment Gymnasium wrappers need ``DummyVecEnv`` / ``SubprocVecEnv``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from spacegc_envs.envs.batched_vector_env import BatchedVectorEnv


def batched_sb3_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None, **env_kwargs: Any):
    """An SB3 ``VecEnv`` of ``n_envs`` lanes of ``env_id`` (keywords go to every environment)."""
    import gymnasium as gym

    vector = gym.make_vec(
        env_id,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        **env_kwargs,
    )
    env = batched_sb3_vec_env_class()(vector)
    if seed is not None:
        env.seed(seed)
    return env


_CLASS = None


def batched_sb3_vec_env_class():
    """The ``VecEnv`` subclass (built on first use, so that importing this module needs no SB3)."""
    global _CLASS
    if _CLASS is not None:
        return _CLASS
    from stable_baselines3.common.vec_env import VecEnv

    class BatchedSB3VecEnv(VecEnv):
        """SB3's ``VecEnv`` API over a :class:`BatchedVectorEnv` in ``SAME_STEP`` autoreset mode."""

        def __init__(self, vector: BatchedVectorEnv) -> None:
            if vector.autoreset_mode is not AutoresetMode.SAME_STEP:
                raise ValueError("the batched vector env must use AutoresetMode.SAME_STEP")
            self.vector = vector
            self.render_mode = vector.render_mode
            super().__init__(
                vector.num_envs, vector.single_observation_space, vector.single_action_space
            )
            self._actions: np.ndarray | None = None

        def reset(self):
            for i in range(self.num_envs):
                options = self._options[i] or None
                _, self.reset_infos[i] = self.vector.reset_lane(i, self._seeds[i], options)
            self._reset_seeds()
            self._reset_options()
            return self.vector.observations.copy()

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self):
            if self._actions is None:
                raise RuntimeError("step_wait() called without step_async()")
            rewards, terminated, truncated, lane_infos, finals, array_infos = (
                self.vector.step_lanes(self._actions)
            )
            self._actions = None
            infos: list[dict] = [{} for _ in range(self.num_envs)]
            array_lanes, array_values = array_infos
            if len(array_lanes):
                # SB3 wants one dict per environment: built from the array path's columns.
                keys = list(array_values)
                columns = zip(*(array_values[key].tolist() for key in keys), strict=True)
                for i, row in zip(array_lanes.tolist(), columns, strict=True):
                    infos[i] = dict(zip(keys, row, strict=True))
            for i, info in lane_infos:
                infos[i] = dict(info)
            for i, final_observation, final_info in finals:
                self.reset_infos[i] = infos[i]
                infos[i] = {
                    **final_info,
                    "terminal_observation": final_observation,
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                }
            for i in range(self.num_envs):
                infos[i].setdefault("TimeLimit.truncated", False)
            # float32 rewards, as DummyVecEnv's buffers hold them
            dones = terminated | truncated
            return self.vector.observations.copy(), rewards.astype(np.float32), dones, infos

        def close(self) -> None:
            self.vector.close()

        def get_attr(self, attr_name: str, indices=None) -> list[Any]:
            lanes = self.vector.envs
            return [lanes[i].get_wrapper_attr(attr_name) for i in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            for i in self._get_indices(indices):
                self.vector.envs[i].set_wrapper_attr(attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
            lanes = self.vector.envs
            return [
                lanes[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)
            ]

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            from stable_baselines3.common.env_util import is_wrapped

            return [
                is_wrapped(self.vector.envs[i], wrapper_class) for i in self._get_indices(indices)
            ]

        def get_images(self):
            return list(self.vector.render())

    _CLASS = BatchedSB3VecEnv
    return _CLASS
