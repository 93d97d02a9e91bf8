"""spacegc_envs.policies: every shipped network loads, matches its card and flies its nominal case
as the card says (converged, but for the one named in NOT_CONVERGED)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs import policies
from spacegc_envs.envs.spacecraft_env import SPHERE_EVENT_SLACK
from spacegc_envs.gcnet import GCNet
from spacegc_envs.scenarios import ENV_IDS, get_scenario

SHIPPED = policies.available()
CARD_KEYS = (
    "method",
    "scenario",
    "env_id",
    "network_file",
    "sha256",
    "command",
    "git",
    "recipe",
    "seeds",
    "training",
    "wall_time_s",
    "machine",
    "nominal",
)


def test_something_is_shipped():
    assert SHIPPED and {m for m, _ in SHIPPED} <= {"bc", "ppo"}


@pytest.mark.parametrize("method, scenario", SHIPPED)
def test_card_describes_its_file(method, scenario):
    policy = policies.load(method, scenario)
    card = policy.card
    assert set(CARD_KEYS) <= set(card)
    assert (card["method"], card["scenario"], card["env_id"]) == (
        method,
        scenario,
        ENV_IDS[scenario],
    )
    assert policy.path.name == card["network_file"] == f"{method}_{scenario}.npz"
    assert policies.sha256(policy.path) == card["sha256"]
    assert len(card["git"]["commit"]) == 40
    assert 0 <= card["seeds"]["training"] < 2**30
    assert card["training"]["samples_seen"] > 0 and card["wall_time_s"]["total"] > 0
    if method == "bc":  # cloned from optimal examples: the data are part of the recipe
        assert 0 <= card["seeds"]["data"] < 2**30 and card["data"]["trajectories"] > 0
    else:  # learnt from its own episodes: the updates are
        assert card["training"]["algorithm"] in ("stable-baselines3 PPO", "TorchRL PPO")
        assert card["training"]["updates"] > 0
    assert isinstance(policy.network, GCNet)
    assert policy.parameters.shape == (policy.network.n_parameters,)
    # Loading by env id gives the same network; each load gets its own copy of the weights.
    again = policies.load(method, ENV_IDS[scenario].lower())
    np.testing.assert_array_equal(again.parameters, policy.parameters)
    again.parameters[0] += 1.0
    assert policies.load(method, scenario).parameters[0] == policy.parameters[0]


# The shipped network that does not converge on its nominal case, as the paper's BC network
# did not either: no 67P BC recipe measured here lands within c_r = 5 m (its card, the recipe's
# notes and the README say so). Every other shipped network converges.
NOT_CONVERGED = {("bc", "67p")}


@pytest.mark.parametrize("method, scenario", SHIPPED)
def test_nominal_flown_inside_the_dynamics_converges_as_its_card_says(method, scenario):
    policy = policies.load(method, scenario)
    env = gym.make(
        ENV_IDS[scenario],
        control_mode="integrated",
        network=policy.network,
        network_parameters=policy.parameters,
    )
    env.reset(seed=0)
    while True:
        *_, terminated, truncated, info = env.step(env.unwrapped.network_action())
        if terminated or truncated:
            break
    env.close()
    s = get_scenario(scenario)
    assert info["outcome"] == "target_event"
    converges = (method, scenario) not in NOT_CONVERGED
    assert converges == (
        info["position_error_m"] <= s.convergence_position_m * (1 + SPHERE_EVENT_SLACK)
        and info["velocity_error_m_s"] <= s.convergence_velocity_m_s
    )
    nominal = policy.card["nominal"]
    assert nominal["converged"] is converges
    for key in ("time_of_flight_s", "position_error_m", "velocity_error_m_s"):
        assert info[key] == pytest.approx(nominal[key], rel=1e-6), key
    assert info["final_mass_fraction"] == pytest.approx(nominal["final_mass_fraction"], rel=1e-9)


def test_load_errors_name_what_is_shipped():
    with pytest.raises(ValueError, match=r"unknown method 'dagger'.*shipped networks: 'bc' for"):
        policies.load("dagger", "psyche")
    with pytest.raises(ValueError, match="scenario"):
        policies.load("bc", "jupiter")
    missing = [s for s in ENV_IDS if ("bc", s) not in SHIPPED]
    if missing:
        with pytest.raises(ValueError, match=f"no 'bc' network is shipped for '{missing[0]}'"):
            policies.load("bc", missing[0])


def test_a_changed_network_file_is_refused(tmp_path, monkeypatch):
    method, scenario = SHIPPED[0]
    card = policies.load(method, scenario).card
    (tmp_path / card["network_file"]).write_bytes(
        (policies.POLICY_DIR / card["network_file"]).read_bytes() + b"\0"
    )
    (tmp_path / f"{method}_{scenario}.json").write_text(json.dumps(card))
    monkeypatch.setattr(policies, "POLICY_DIR", tmp_path)
    policies._cards.cache_clear()
    policies._read.cache_clear()
    try:
        assert policies.available() == [(method, scenario)]
        with pytest.raises(ValueError, match="does not match its card"):
            policies.load(method, scenario)
    finally:
        monkeypatch.undo()
        policies._cards.cache_clear()
        policies._read.cache_clear()
