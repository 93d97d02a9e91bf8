"""The N + D reward redistribution applied to TorchRL trajectory batches.

Use (torch and tensordict are imported only when a batch is processed)::

    env = GymWrapper(RedistributionRecorder(gymnasium.make("SpaceGC/GTOC11-v0")))
    env.set_info_dict_reader(torchrl_info_reader())
    redistribute = TorchRLNPlusD(rule="closest_approach")
    for batch in collector:             # shape [T] or [B, T], time last
        learner_batch = redistribute(batch)   # shape [M]: kept steps of finished episodes only

The output holds only the N kept steps of every episode that has finished (discarded steps and the
steps of still-running episodes never reach the loss), with the rewards redistributed and
``done``/``terminated`` set (and ``truncated`` cleared) at each kept step N, so a value estimator
(GAE) stops there. An episode that started in an earlier batch is completed from the record this
object keeps (as in :mod:`spacegc_envs.integrations.sb3_n_plus_d`, its steps in earlier batches were
held back, not trained on). Keep one instance per collector.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from spacegc_envs.wrappers.redistribution import RECORD_KEYS, redistribute_episode


def torchrl_info_reader():
    """A TorchRL info reader for the :data:`RECORD_KEYS` written by ``RedistributionRecorder``."""
    from torchrl.envs.gym_like import default_info_dict_reader

    return default_info_dict_reader(list(RECORD_KEYS))


class TorchRLNPlusD:
    """Redistribute TorchRL batches N + D (see the module docstring); ``rule`` picks N."""

    def __init__(
        self,
        rule: str | Callable = "closest_approach",
        *,
        reward_key: Any = ("next", "reward"),
        done_key: Any = ("next", "done"),
        terminated_key: Any = ("next", "terminated"),
        truncated_key: Any = ("next", "truncated"),
        info_prefix: tuple[str, ...] = ("next",),
    ) -> None:
        self.rule = rule
        self.reward_key = reward_key
        self.done_key = done_key
        self.terminated_key = terminated_key
        self.truncated_key = truncated_key
        self.info_prefix = tuple(info_prefix)
        # Per batch row: the records of the episode still running at the end of the last batch.
        self._running: dict[int, list[dict[str, float]]] = {}

    def __call__(self, batch):
        import torch

        if batch.ndim not in (1, 2):
            raise ValueError(f"expected a batch of shape [T] or [B, T], got {tuple(batch.shape)}")
        rows = batch.unsqueeze(0) if batch.ndim == 1 else batch
        n_rows, n_steps = rows.shape
        done = rows.get(self.done_key).reshape(n_rows, n_steps).cpu().numpy()
        info = {
            k: rows.get((*self.info_prefix, k)).reshape(n_rows, n_steps).cpu().double().numpy()
            for k in RECORD_KEYS
        }
        rewards = rows.get(self.reward_key).detach().clone()
        reward_shape = rewards.shape
        rewards = rewards.reshape(n_rows, n_steps)
        kept = np.zeros((n_rows, n_steps), dtype=bool)
        last_kept = np.zeros((n_rows, n_steps), dtype=bool)
        for row in range(n_rows):
            steps: list[tuple[int | None, dict[str, float]]] = [
                (None, rec) for rec in self._running.pop(row, [])
            ]
            for t in range(n_steps):
                steps.append((t, {k: float(info[k][row, t]) for k in RECORD_KEYS}))
                if done[row, t]:
                    record = {k: np.array([rec[k] for _, rec in steps]) for k in RECORD_KEYS}
                    result = redistribute_episode(record, self.rule)
                    for k, position in enumerate(steps):
                        t_k = position[0]
                        if t_k is None:
                            continue
                        rewards[row, t_k] = float(result.rewards[k])
                        kept[row, t_k] = result.kept[k]
                        last_kept[row, t_k] = k == result.kept_steps - 1
                    steps = []
            if steps:
                self._running[row] = [rec for _, rec in steps]
        out = rows.clone()
        out.set(self.reward_key, rewards.reshape(reward_shape))
        end = torch.as_tensor(last_kept)
        for key, value in (
            (self.done_key, True),
            (self.terminated_key, True),
            (self.truncated_key, False),
        ):
            if key in out.keys(include_nested=True):
                flags = out.get(key).clone()
                shaped = end.reshape(flags.shape)
                flags[shaped] = value
                out.set(key, flags)
        return out[torch.as_tensor(kept)]
