"""The N + D reward redistribution inside stable-baselines3's on-policy rollout collection.

Use (stable-baselines3 is imported only when these functions are called)::

    env = RedistributionRecorder(gymnasium.make("SpaceGC/GTOC11-v0"))
    algorithm_kwargs, callback = sb3_n_plus_d(rule="closest_approach")
    model = PPO("MlpPolicy", env, n_steps=..., **algorithm_kwargs)
    model.learn(total_timesteps, callback=callback)

How: the callback hands each step's ``info`` (see :data:`RECORD_KEYS`) and ``done`` to the rollout
buffer, which keeps, per environment, the buffer position of every step of the running episode.
When an episode ends, its N + D redistribution is computed (:func:`redistribute_episode`); when the
rollout ends, before the advantages are computed, the buffer overwrites the rewards of that
episode's steps with the redistributed ones (this also replaces stable-baselines3's value bootstrap
of truncated episodes: N + D retroactively terminates the episode at N), marks the step after N as
an episode start (so GAE does not bootstrap across the cut) and leaves the D discarded steps out
of every minibatch. Steps of an episode still running when the rollout ends (their rewards are not
known yet) are left out of that update too; choose ``n_steps`` to hold whole episodes, as the
paper does (batches of 25 episodes), or that data is wasted.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from spacegc_envs.wrappers.redistribution import RECORD_KEYS, redistribute_episode

_BUFFER_CLASS = None


def n_plus_d_rollout_buffer_class():
    """The ``RolloutBuffer`` subclass that applies the N + D redistribution (built on first use)."""
    global _BUFFER_CLASS
    if _BUFFER_CLASS is not None:
        return _BUFFER_CLASS
    from stable_baselines3.common.buffers import RolloutBuffer

    class NPlusDRolloutBuffer(RolloutBuffer):
        """A rollout buffer whose rewards are redistributed N + D and whose discarded steps are masked."""

        def __init__(self, *args: Any, rule: str | Callable = "closest_approach", **kwargs: Any):
            self.rule = rule
            self._running: list[list[tuple[int | None, dict[str, float]]]] | None = None
            self._finished: list[tuple[int, list[int | None], Any]] = []
            super().__init__(*args, **kwargs)

        def reset(self) -> None:
            super().reset()
            self.kept = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
            if self._running is None:
                self._running = [[] for _ in range(self.n_envs)]
            # Steps stored in the previous rollout are gone from the buffer: keep their record
            # (the episode's redistribution needs it), not their position.
            self._running = [[(None, rec) for _, rec in steps] for steps in self._running]
            self._finished = []

        def record_step(self, infos, dones) -> None:
            """Called once per vectorised step, before the step is added (at position ``pos``)."""
            for env_index, (info, done) in enumerate(zip(infos, dones, strict=True)):
                missing = [k for k in RECORD_KEYS if k not in info]
                if missing:
                    raise KeyError(
                        f"step info lacks {missing}: wrap the environment in RedistributionRecorder"
                    )
                steps = self._running[env_index]
                steps.append((self.pos, {k: float(info[k]) for k in RECORD_KEYS}))
                if done:
                    record = {k: np.array([rec[k] for _, rec in steps]) for k in RECORD_KEYS}
                    result = redistribute_episode(record, self.rule)
                    self._finished.append((env_index, [p for p, _ in steps], result))
                    self._running[env_index] = []

        def compute_returns_and_advantage(self, last_values, dones) -> None:
            for env_index, positions, result in self._finished:
                last_kept = result.kept_steps - 1
                for k, position in enumerate(positions):
                    if position is None:
                        continue
                    self.rewards[position, env_index] = result.rewards[k]
                    self.kept[position, env_index] = bool(result.kept[k])
                    if k == last_kept and position + 1 < self.buffer_size:
                        # The episode ends at N: no bootstrap from the discarded step after it.
                        self.episode_starts[position + 1, env_index] = 1.0
            super().compute_returns_and_advantage(last_values, dones)

        def get(self, batch_size: int | None = None):
            assert self.full, ""
            kept = self.swap_and_flatten(self.kept).reshape(-1)
            if not kept.any():
                # SB3's update loop would fail on an unbound loss; say what is wrong instead.
                raise RuntimeError(
                    "N + D: no step of this rollout is kept (no episode whose first N steps lie "
                    "in it has ended), so there is nothing to train on; make n_steps "
                    f"({self.buffer_size}) at least twice the longest episode"
                )
            # The legacy global generator, as SB3's own buffer: SB3's set_random_seed seeds it.
            indices = np.random.permutation(np.flatnonzero(kept))  # noqa: NPY002
            if not self.generator_ready:
                for name in (
                    "observations",
                    "actions",
                    "values",
                    "log_probs",
                    "advantages",
                    "returns",
                ):
                    self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
                self.generator_ready = True
            if batch_size is None:
                batch_size = max(len(indices), 1)
            for start in range(0, len(indices), batch_size):
                yield self._get_samples(indices[start : start + batch_size])

    _BUFFER_CLASS = NPlusDRolloutBuffer
    return NPlusDRolloutBuffer


def n_plus_d_callback():
    """The callback that feeds each step's ``info`` to :func:`n_plus_d_rollout_buffer_class`'s buffer."""
    from stable_baselines3.common.callbacks import BaseCallback

    class NPlusDCallback(BaseCallback):
        """Hands each step's info and done flags to the N + D rollout buffer."""

        def _on_step(self) -> bool:
            buffer = self.locals["rollout_buffer"]
            if not hasattr(buffer, "record_step"):
                raise TypeError(
                    "the algorithm's rollout buffer is not the N + D buffer; pass the keyword "
                    "arguments returned by sb3_n_plus_d() to the algorithm"
                )
            buffer.record_step(self.locals["infos"], self.locals["dones"])
            return True

    return NPlusDCallback()


def sb3_n_plus_d(rule: str | Callable = "closest_approach") -> tuple[dict[str, Any], Any]:
    """(keyword arguments for an SB3 on-policy algorithm, the callback for ``learn``)."""
    kwargs = {
        "rollout_buffer_class": n_plus_d_rollout_buffer_class(),
        "rollout_buffer_kwargs": {"rule": rule},
    }
    return kwargs, n_plus_d_callback()
