"""BGOE datasets as Minari datasets (spacegc_envs.expert.minari_export): the round trip, the
replay of stored actions through the environment, the command line and bad input.

The replay tolerances come from the zero-order hold. Over a step of length dt the expert's thrust
acceleration a(t) = a0 tau(t) n(t) / m(t) varies; the replay holds a_k, its value at the step's
start. When the control moves monotonically across the step (at most one bang-bang switch, or a
turning direction), |a(t) - a_k| <= |a_(k+1) - a_k|, so one replayed step from the stored state x_k
misses x_(k+1) by at most

    |dv| <= dt |a_(k+1) - a_k|,   |dr| <= dt^2 |a_(k+1) - a_k|,   |dm| <= mdot dt |tau_(k+1) - tau_k|

plus the float32 rounding of the stored states and the coast rule's 6e-6 thrust loss (together
about 1 cm and 1e-4 m/s here). The environment's event must fire in the episode's last step. Over a whole episode those velocity defects B_k grow through the
dynamics. With point-mass gravity, |grad g| <= 2 mu / r^3, and in the rotating frame the
centrifugal term adds Omega^2 while the Coriolis term, perpendicular to the velocity error, does
not change its size; so |e_r|, |e_v| stay below the solution p, q of p' = q, q' = w^2 p + |da|
with w^2 = 2 mu / r_min^3 + Omega^2: a defect B_k at t_k adds B_k sinh(w (t - t_k)) / w to p and
B_k cosh(w (t - t_k)) to q. The replayed mass differs too (|dm| accumulates), which changes the
held acceleration by a0 tau_k |dm| / m^2: added to B_k.

Measured (Psyche, 4 trajectories, 100 samples, dt = 29.9 s, seed 0): one step misses by at most
0.73 of its bound, where the float32 rounding dominates it (coasting); at the braking burn's
switch 3.4 m/s against 6.8 m/s, at full thrust 0.05 m/s against 0.1 m/s (a turning direction
gives half the endpoint difference). Whole episodes end 5.6-8.3 km and 2.7-4.0 m/s off, at most
0.57 (position) and 0.64 (velocity) of the bound at any sample; the bound is loosest late, where
cosh(w t) ~ 40 multiplies the first burn's defect.
"""

from __future__ import annotations

import json
import math
import shutil

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("h5py")

import minari

from spacegc_envs import cli
from spacegc_envs.control import thrust_of_direction
from spacegc_envs.expert.bgoe import Bundle, generate, load_arrays
from spacegc_envs.expert.minari_export import expert_actions, export

ENV_ID = "SpaceGC/Psyche-v0"
DATASET_ID = "spacegc/psyche-bgoe-v0"
EPS32 = float(np.finfo(np.float32).eps)
# Minari asks for contact details and a code link; the tests leave them out.
pytestmark = pytest.mark.filterwarnings("ignore:`(author_email|code_permalink)` is set to None")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny BGOE dataset, its arrays and its Minari export (root, dataset)."""
    base = tmp_path_factory.mktemp("minari")
    source = base / "bgoe"
    generate("psyche", source, bundles=(Bundle(5e-5, 1.0, 4),), progress=False)
    root = base / "datasets"
    dataset = export(source, DATASET_ID, root=root)
    return source, load_arrays(source), root, dataset


@pytest.fixture()
def loaded(exported, monkeypatch):
    _, arrays, root, _ = exported
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return arrays, minari.load_dataset(DATASET_ID)


def replay_env(hold_s: float):
    return gym.make(ENV_ID, action_interval_s=hold_s)


def test_round_trip_keeps_the_states_the_actions_and_the_environment(loaded):
    arrays, dataset = loaded
    env = gym.make(ENV_ID)
    base = env.unwrapped
    assert dataset.total_episodes == len(arrays["state"]) == 4
    assert dataset.env_spec.id == ENV_ID and dataset.env_spec.kwargs == {}
    assert dataset.observation_space == env.observation_space
    assert dataset.action_space == env.action_space
    assert dataset.recover_environment().unwrapped.scenario == base.scenario
    c = base.scenario.exhaust_velocity_m_s
    events = base.terminal_events
    length_m = base.units.length_m
    metadata = list(dataset.storage.get_episode_metadata(range(dataset.total_episodes)))
    for i, episode in enumerate(dataset.iterate_episodes()):
        k = len(episode)
        states = arrays["state"][i]
        # The stored states, bit for bit, up to the environment's event.
        np.testing.assert_array_equal(episode.observations, states[: k + 1])
        assert episode.observations.dtype == env.observation_space.dtype
        # The episode ends at the first sample at or below the 1 km event level.
        altitude = events.surface_model.altitude(states[k - 1 : k + 1, :3].astype(float) * length_m)
        assert altitude[0] > events.surface_level_m >= altitude[1]
        assert k < states.shape[0] - 1
        # Actions: 2 tau - 1 and the unit direction.
        np.testing.assert_allclose(
            episode.actions[:, 0], 2 * arrays["throttle"][i, :k] - 1, atol=1e-7
        )
        np.testing.assert_allclose(episode.actions[:, 1:], arrays["direction"][i, :k], atol=1e-7)
        assert np.all(np.abs(episode.actions) <= 1.0)
        assert episode.terminations[-1] and not episode.terminations[:-1].any()
        assert not episode.truncations.any()
        # The environment's per-step reward c log(m_(k+1) / m_k), which sums to c log(m_K / m_0);
        # the last step adds a Lambert penalty r_x <= 0.
        mass = episode.observations[:, 6].astype(float)
        np.testing.assert_allclose(episode.rewards[:-1], c * np.log(mass[1:-1] / mass[:-2]))
        r_x = episode.rewards[-1] - c * math.log(mass[-1] / mass[-2])
        assert np.isfinite(r_x) and r_x < 0
        # Info: the time since the start, T / (S - 1) per step.
        dt = np.diff(episode.infos["time_of_flight_s"])
        hold = arrays["time_of_flight"][i] * base.units.time_s / (states.shape[0] - 1)
        np.testing.assert_allclose(dt, hold, rtol=1e-12)
        # The reset options restart the environment at the float64 first state.
        options = metadata[i]["options"]
        obs, _ = env.reset(options=options)
        np.testing.assert_allclose(obs, states[0], rtol=2 * EPS32, atol=0)
        assert metadata[i]["bgoe_row"] == i


def control_acceleration(episode, thrust_acceleration):
    """a_k = a0 tau_k n_k / m_k at the episode's samples but the last (non-dimensional), and tau."""
    tau = (episode.actions[:, 0].astype(float) + 1.0) / 2.0
    mass = episode.observations[:-1, 6].astype(float)
    return thrust_acceleration * tau[:, None] * episode.actions[:, 1:] / mass[:, None], tau


def test_one_step_replays_miss_the_next_state_by_at_most_the_hold_error(loaded):
    """From every stored state, one environment step with the stored action (module doc)."""
    _, dataset = loaded
    coast_loss = 1.0 - thrust_of_direction(1.0, 0.0, 0.0)[0]
    for episode in dataset.iterate_episodes():
        hold_s = float(np.diff(episode.infos["time_of_flight_s"])[0])
        env = replay_env(hold_s)
        base = env.unwrapped
        u, constants = base.units, base.constants
        dt = hold_s / u.time_s
        a, tau = control_acceleration(episode, constants.thrust_acceleration)
        da = np.linalg.norm(np.diff(a, axis=0), axis=1)
        x = episode.observations.astype(float)
        r, v = np.linalg.norm(x[:, :3], axis=1), np.linalg.norm(x[:, 3:6], axis=1)
        ended = []
        for k in range(len(episode)):
            start = x[k]
            env.reset(
                options={
                    "initial_position_m": start[:3] * u.length_m,
                    "initial_velocity_m_s": start[3:6] * u.velocity_m_s,
                    "initial_mass_kg": start[6] * u.mass_kg,
                }
            )
            obs, reward, terminated, truncated, info = env.step(episode.actions[k])
            if terminated or truncated:
                ended.append((k, info["outcome"]))
            if terminated or truncated or k == len(episode) - 1:
                continue  # no stored state to compare with: the environment stops at the event
            step = da[k] + constants.thrust_acceleration * tau[k] * coast_loss / start[6]
            rounding_r = 2 * EPS32 * (r[k + 1] + v[k] * dt)
            rounding_v = 2 * EPS32 * (v[k + 1] + dt / r[k] ** 2)
            got = obs.astype(float)
            assert np.linalg.norm(got[:3] - x[k + 1, :3]) <= dt * dt * step + rounding_r, k
            assert np.linalg.norm(got[3:6] - x[k + 1, 3:6]) <= dt * step + rounding_v, k
            dm = constants.mass_flow * dt * (abs(tau[k + 1] - tau[k]) + tau[k] * coast_loss)
            assert abs(got[6] - x[k + 1, 6]) <= dm + 2 * EPS32 * x[k + 1, 6], k
            # The environment's reward for the replayed step: c log of its own mass ratio.
            c = base.scenario.exhaust_velocity_m_s
            assert abs(reward - episode.rewards[k]) <= c * (dm + 2 * EPS32) / x[k + 1, 6] * 1.01
        # The event fires in the stored episode's last step, and in no earlier one.
        assert ended == [(len(episode) - 1, "target_event")]


def test_replaying_an_episode_stays_within_the_hold_error_grown_by_the_dynamics(loaded):
    """The whole episode's actions from its reset options (module doc: the p, q bound)."""
    _, dataset = loaded
    metadata = list(dataset.storage.get_episode_metadata(range(dataset.total_episodes)))
    coast_loss = 1.0 - thrust_of_direction(1.0, 0.0, 0.0)[0]
    for episode, meta in zip(dataset.iterate_episodes(), metadata, strict=True):
        times_s = episode.infos["time_of_flight_s"]
        env = replay_env(float(np.diff(times_s)[0]))
        base = env.unwrapped
        u, constants = base.units, base.constants
        t = times_s / u.time_s
        dt = np.diff(t)
        observations = [env.reset(options=meta["options"])[0]]
        for action in episode.actions[:-1]:
            obs, _, terminated, truncated, _ = env.step(action)
            assert not (terminated or truncated)
            observations.append(obs)
        got = np.array(observations, dtype=float)
        x = episode.observations[: len(got)].astype(float)
        e_r = np.linalg.norm(got[:, :3] - x[:, :3], axis=1)
        e_v = np.linalg.norm(got[:, 3:6] - x[:, 3:6], axis=1)
        a, tau = control_acceleration(episode, constants.thrust_acceleration)
        steps = len(got) - 1  # replayed steps: all but the last, in which the event fires
        dt = dt[:steps]
        # The replayed mass: each step's one-step bound, accumulated.
        dm = constants.mass_flow * dt * (np.abs(np.diff(tau)) + tau[:-1] * coast_loss)
        mass_bound = np.concatenate([[0.0], np.cumsum(dm)])
        assert np.all(np.abs(got[:, 6] - x[:, 6]) <= mass_bound + 2 * EPS32 * x[:, 6])
        m_min = x[:, 6].min() - mass_bound.max()
        defect = dt * (
            np.linalg.norm(np.diff(a, axis=0), axis=1)
            + constants.thrust_acceleration
            * tau[:-1]
            * (coast_loss / m_min + mass_bound[:-1] / m_min**2)
        )
        radius = np.minimum(np.linalg.norm(got[:, :3], axis=1), np.linalg.norm(x[:, :3], axis=1))
        omega = base.scenario.rotation_rate_rad_s * u.time_s
        w = math.sqrt(2.0 / (radius.min() - e_r.max()) ** 3 + omega**2)
        p = np.zeros(len(got))
        q = np.zeros(len(got))
        for k in range(1, len(got)):
            elapsed = t[k] - t[:k]
            p[k] = np.sum(defect[:k] * np.sinh(w * elapsed) / w)
            q[k] = np.sum(defect[:k] * np.cosh(w * elapsed))
        p += EPS32 * np.linalg.norm(x[:, :3], axis=1)
        q += EPS32 * np.linalg.norm(x[:, 3:6], axis=1)
        assert np.all(e_r <= p), np.max(e_r / p)
        assert np.all(e_v <= q), np.max(e_v / q)
        # Not vacuous: the hold error is kilometres here (measured 6-8 km at the end).
        assert e_r.max() * u.length_m > 100.0


def test_the_command_line_writes_a_loadable_minari_dataset(tmp_path, monkeypatch, capsys):
    root = tmp_path / "datasets"
    argv = ["generate", "psyche", "--out", str(tmp_path / "bgoe"), "--count", "2"]
    argv += ["--no-progress", "--format", "minari", "--minari-root", str(root)]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    arrays = load_arrays(tmp_path / "bgoe")
    count = len(arrays["state"])
    assert count > 7  # two per bundle asked, seven bundles
    assert f"wrote Minari dataset spacegc/psyche-bgoe-v0: {count} episodes" in out
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    dataset = minari.load_dataset("spacegc/psyche-bgoe-v0")
    assert dataset.total_episodes == count
    first = dataset[0]
    np.testing.assert_array_equal(first.observations, arrays["state"][0, : len(first) + 1])
    # The id is the user's to choose, and options of the Minari format need it.
    assert cli.main([*argv[:4], "--format", "npz", "--dataset-id", "a/b-v0"]) == 2
    assert "go with --format minari" in capsys.readouterr().err


def test_bad_input_is_refused_with_the_bad_value_named(exported, tmp_path):
    source, _, root, _ = exported
    with pytest.raises(ValueError, match=r"no manifest\.json"):
        export(tmp_path, "spacegc/x-v0", root=root)
    with pytest.raises(ValueError, match=r"dataset id 'psyche bgoe' is not of Minari's form"):
        export(source, "psyche bgoe", root=root)
    with pytest.raises(ValueError, match="already exists"):
        export(source, DATASET_ID, root=root)
    # A dataset in other units than the environment observes in.
    other = tmp_path / "other"
    shutil.copytree(source, other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["units"]["length_m"] = 1000.0
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"units length_m=1000\.0, but the environment"):
        export(other, "spacegc/other-v0", root=root)
    manifest["scenario"] = "mars"
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="manifest scenario 'mars' is none of"):
        export(other, "spacegc/other-v0", root=root)


def test_expert_actions_follow_the_action_meaning():
    direction = np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0000001]])
    fuel = expert_actions(np.array([0.0, 1.0]), direction, fuel_optimal=True)
    np.testing.assert_array_equal(fuel, np.float32([[-1.0, 0.6, 0.8, 0.0], [1.0, 0.0, 0.0, 1.0]]))
    assert fuel.dtype == np.float32
    time = expert_actions(np.array([1.0, 1.0]), direction, fuel_optimal=False)
    np.testing.assert_array_equal(time, np.float32([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]))


def test_torchrl_reads_the_dataset_as_it_is(exported, tmp_path, monkeypatch):
    """TorchRL's Minari replay buffer, from the local dataset (no download)."""
    datasets = pytest.importorskip("torchrl.data.datasets")
    _, _, root, dataset = exported
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    buffer = datasets.MinariExperienceReplay(
        DATASET_ID, batch_size=8, root=tmp_path / "torchrl", load_from_local_minari=True
    )
    assert len(buffer) == dataset.total_steps
    data = buffer[:]
    assert tuple(data["observation"].shape) == (dataset.total_steps, 7)
    assert tuple(data["action"].shape) == (dataset.total_steps, 4)
    if not data["observation"].abs().sum():
        # TorchRL 0.14-0.15 allocates its memory-mapped copy (memmap_like, contentless) after
        # filling the episodes in: every field reads zero. docs/datasets.md gives the way round.
        pytest.xfail("TorchRL's MinariExperienceReplay loads zeros (its memmap_like bug)")
    first = dataset[0]
    np.testing.assert_array_equal(
        data["observation"][: len(first)].numpy(), first.observations[:-1]
    )
