"""TorchRL's own Gymnasium wrapper, ``torchrl.envs.GymEnv``, on every id (no adapter of ours).

GymEnv passes ``frameskip=1`` to ``gymnasium.make`` and drops it only when the TypeError reads
Python's "unexpected keyword argument 'frameskip'"; ParallelEnv workers are fresh interpreters
(spawn) that find the ids through the start-up hook alone.
"""

from __future__ import annotations

import functools

import pytest

from spacegc_envs._registration import env_ids
from spacegc_envs.scenarios import get_scenario

torchrl_envs = pytest.importorskip("torchrl.envs")
from torchrl.envs.utils import check_env_specs  # noqa: E402


def test_an_unknown_option_is_reported_in_pythons_words():
    with pytest.raises(TypeError) as error:
        get_scenario("psyche").replace(frameskip=1, warp=2)
    message = str(error.value)
    assert "got an unexpected keyword argument 'frameskip'" in message
    assert "'warp'" in message and "valid options are [" in message and "'isp_s'" in message


@pytest.mark.parametrize("env_id", env_ids())
def test_gym_env_on_every_id(env_id):
    env = torchrl_envs.GymEnv(env_id)
    try:
        check_env_specs(env)
        rollout = env.rollout(3)
        assert rollout.batch_size[0] == 3
    finally:
        env.close()


def test_parallel_env_with_spawned_workers():
    # Two workers started with "spawn": seconds, most of it importing torch in each. A partial,
    # not a lambda: TorchRL would build a lambda's env in this process first, to read its specs,
    # and the workers then find the id through nothing but the start-up hook.
    make = functools.partial(torchrl_envs.GymEnv, "SpaceGC/Psyche-v0")
    env = torchrl_envs.ParallelEnv(2, make, mp_start_method="spawn")
    try:
        check_env_specs(env)
        rollout = env.rollout(4)
        assert tuple(rollout.batch_size) == (2, 4)
    finally:
        env.close()
