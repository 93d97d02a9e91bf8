"""The batched vector env: lanes of one heyoka batch integrator behave as independent envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import spacegc_envs
from spacegc_envs.dynamics import integrator_build_count
from spacegc_envs.envs import SpacecraftGuidanceEnv
from spacegc_envs.envs.batched_vector_env import BatchedVectorEnv
from spacegc_envs.guidance import ZemZevGuidance
from spacegc_envs.wrappers import RedistributionRecorder, ThrustExecutionError, wrap_uncertainty

FINAL_KEYS = ("position_error_m", "velocity_error_m_s", "mass_kg", "time_of_flight_s")


def random_actions(space_shape, n_envs, n_steps, seed=0):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n_steps, n_envs, *space_shape))


def test_make_vec_gives_the_batched_env_and_sync_stays_available():
    for env_id in spacegc_envs.env_ids():
        vector = gym.make_vec(env_id, num_envs=2)
        assert isinstance(vector, BatchedVectorEnv)
        assert vector.spec.id == env_id
        assert vector.observation_space.shape == (2, *vector.single_observation_space.shape)
        vector.close()
    sync = gym.make_vec("SpaceGC/Psyche-v0", num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)


@pytest.mark.parametrize(
    ("scenario", "mode", "n_steps"),
    [
        ("gtoc11", "integrated", 150),
        ("earth_mars", "integrated", 150),
        ("psyche", "integrated", 300),
        ("67p", "integrated", 120),
        ("psyche", "zoh", 300),
        ("earth_mars", "impulsive", 150),
    ],
)
def test_lanes_equal_independent_scalar_envs(scenario, mode, n_steps):
    """Same actions, same episodes (outcomes and every state) as scalar envs, to rounding; the
    landings' lanes cross into and out of the near-surface stage with random actions."""
    n = 3
    vector = BatchedVectorEnv(
        n, scenario=scenario, control_mode=mode, autoreset_mode=AutoresetMode.SAME_STEP
    )
    scalars = [SpacecraftGuidanceEnv(scenario, control_mode=mode) for _ in range(n)]
    vector.reset(seed=5)
    for i, env in enumerate(scalars):
        env.reset(seed=5 + i)
    worst, ends, stage_changes = 0.0, 0, 0
    stages = [0] * n
    # Landings fly ZEM/ZEV plus noise, so that lanes reach the surface.
    guidance = ZemZevGuidance(vector.envs[0].scenario) if scenario in ("psyche", "67p") else None
    rng = np.random.default_rng(0)
    observations, flight_times = vector.envs[0]._observation()[None].repeat(n, 0), np.zeros(n)
    for actions in random_actions(vector.single_action_space.shape, n, n_steps):
        if guidance is not None:
            actions = np.clip(
                [guidance(observations[i], flight_times[i]) for i in range(n)]
                + rng.normal(0.0, 0.3, actions.shape),
                -1.0,
                1.0,
            )
        observations, rewards, terminated, truncated, infos = vector.step(actions)
        flight_times = np.where(terminated | truncated, 0.0, infos["time_of_flight_s"])
        for i, env in enumerate(scalars):
            _, reward, term, trunc, info = env.step(actions[i])
            assert (terminated[i], truncated[i]) == (term, trunc)
            assert rewards[i] == pytest.approx(reward, rel=1e-9, abs=1e-12)
            if term or trunc:
                ends += 1
                assert infos["final_info"]["outcome"][i] == info["outcome"]
                for key in FINAL_KEYS:
                    final = infos["final_info"][key][i]
                    worst = max(worst, abs(final - info[key]) / max(abs(info[key]), 1.0))
                env.reset()
            lane = vector.envs[i]
            worst = max(worst, float(np.abs(np.array(lane._state) - env._state).max()))
            stage_changes += lane._stage != stages[i]
            stages[i] = lane._stage
    assert ends >= 1
    assert worst < 1e-11
    if scenario in ("psyche", "67p"):
        assert stage_changes >= 1


def lane_trajectory(vector, lane, actions):
    vector.reset(seed=0)
    states = []
    for a in actions:
        vector.step(a)
        states.append(np.array(vector.envs[lane]._state))
    return np.array(states)


def test_a_lane_does_not_depend_on_the_other_lanes_bit_for_bit():
    vector = BatchedVectorEnv(3, scenario="psyche", control_mode="integrated")
    actions = random_actions(vector.single_action_space.shape, 3, 150)
    other = actions.copy()
    other[:, 1:] = random_actions(vector.single_action_space.shape, 3, 150, seed=9)[:, 1:]
    first = lane_trajectory(vector, 0, actions)
    second = lane_trajectory(vector, 0, other)
    assert np.array_equal(first, second)
    # and the other lanes did differ (the test means something)
    assert not np.array_equal(
        lane_trajectory(vector, 1, actions), lane_trajectory(vector, 1, other)
    )


@pytest.mark.parametrize("kinds", [(), ("IC", "ZOH", "EX")])
def test_same_seed_same_episodes_bit_for_bit(kinds):
    results = []
    for _ in range(2):
        vector = gym.make_vec(
            "SpaceGC/EarthMars-v0",
            num_envs=2,
            control_mode="integrated",
            lane_wrappers=[stacked(*kinds)] if kinds else [],
        )
        observations, _ = vector.reset(seed=1)
        trace = [observations]
        for a in random_actions(vector.single_action_space.shape, 2, 60, seed=3):
            observations, rewards, *_ = vector.step(a)
            trace += [observations, rewards]
        results.append(trace)
    assert all(np.array_equal(a, b) for a, b in zip(*results, strict=True))


def test_next_step_autoreset_returns_the_reset_observation_with_zero_reward():
    vector = BatchedVectorEnv(2, scenario="gtoc11", time_of_flight_limit_s=80 * 86400.0)
    start, _ = vector.reset(seed=0)
    actions = np.zeros((2, 3))
    actions[:, 0] = 1.0
    for _ in range(3):  # 30-day steps: the third one is cut short at the 80-day limit
        _, _, terminated, truncated, infos = vector.step(actions)
    assert truncated.all() and not terminated.any()
    assert set(infos["outcome"]) == {"time_limit"}
    observations, rewards, terminated, truncated, infos = vector.step(actions)
    assert np.array_equal(observations, start)
    assert (rewards == 0).all() and not (terminated | truncated).any()


def test_disabled_autoreset_needs_a_masked_reset():
    vector = BatchedVectorEnv(
        2,
        scenario="gtoc11",
        time_of_flight_limit_s=30 * 86400.0,
        autoreset_mode=AutoresetMode.DISABLED,
    )
    vector.reset(seed=0)
    actions = np.tile([1.0, 0.0, 0.0], (2, 1))
    vector.step(actions)
    with pytest.raises(RuntimeError, match="finished episode"):
        vector.step(actions)
    with pytest.raises(ValueError, match="reset_mask"):
        vector.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    vector.reset(options={"reset_mask": np.array([True, True])})
    vector.step(actions)


def test_weights_through_call_update_the_batch_without_recompiling():
    vector = BatchedVectorEnv(2, scenario="earth_mars", control_mode="integrated")
    net = vector.envs[0]._control.network
    weights = net.initial_parameters(seed=42)
    builds = integrator_build_count()
    vector.call("set_network_parameters", weights)
    assert integrator_build_count() == builds
    fresh = BatchedVectorEnv(
        2, scenario="earth_mars", control_mode="integrated", network_parameters=weights
    )
    for env in (vector, fresh):
        env.reset(seed=0)
    for _ in range(20):
        means = np.array(vector.call("network_action"))
        assert np.array_equal(means, np.array(fresh.call("network_action")))
        a, b = vector.step(means), fresh.step(means)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert np.array_equal(vector.call("network_parameters")[1], weights)


def test_bad_actions_get_a_clear_error():
    vector = BatchedVectorEnv(2, scenario="psyche", control_mode="integrated")
    vector.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        vector.step(np.zeros((3, 4)))
    bad = np.zeros((2, 4))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        vector.step(bad)
    with pytest.raises(ValueError, match="num_envs"):
        BatchedVectorEnv(0, scenario="psyche")
    with pytest.raises(ValueError, match="got 3 seeds for num_envs=2"):
        vector.reset(seed=[1, 2, 3])


def test_attributes_and_a_lane_stepped_alone():
    vector = BatchedVectorEnv(2, scenario="psyche")
    assert vector.get_attr("control_mode") == ("zoh", "zoh")
    vector.set_attr("marker", [1, 2])
    assert vector.get_attr("marker") == (1, 2)
    vector.reset(seed=0)
    # A sub-environment stepped on its own integrates its lane alone, the others held.
    scalar = SpacecraftGuidanceEnv("psyche")
    scalar.reset(seed=0)
    action = np.array([1.0, 0.0, 0.0, 1.0])
    vector.envs[0].step(action)
    scalar.step(action)
    assert np.array(vector.envs[0]._state) == pytest.approx(scalar._state, abs=1e-13)
    assert vector.envs[1]._integrator.time == 0.0


def test_torchrl_wraps_the_batched_env_and_resets_finished_lanes():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper

    vector = gym.make_vec(
        "SpaceGC/GTOC11-v0",
        num_envs=3,
        control_mode="integrated",
        time_of_flight_limit_s=100 * 86400.0,
        autoreset_mode=AutoresetMode.DISABLED,
    )
    env = GymWrapper(vector)
    assert tuple(env.batch_size) == (3,)
    env.set_seed(0)
    rollout = env.rollout(12, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    # 100 days in 30-day steps: every lane ends at its 4th step, is reset, and ends again.
    assert done.sum(dim=1).tolist() == [3, 3, 3]
    assert np.isfinite(rollout["next", "reward"].numpy()).all()


def test_compile_command_builds_ahead_of_time(capsys):
    from spacegc_envs.cli import main as cli_main

    code = cli_main(
        ["compile", "--env", "SpaceGC/GTOC11-v0", "--control-mode", "zoh", "--num-envs", "2"]
    )
    out = capsys.readouterr().out
    assert code == 0
    assert "SpaceGC/GTOC11-v0: environment built" in out
    assert "batched vector env of 2 built" in out and "heyoka disk cache" in out


def stacked(*kinds):
    def wrap(env):
        for kind in kinds:
            env = wrap_uncertainty(env, kind)
        return env

    return wrap


@pytest.mark.parametrize(
    ("scenario", "mode", "kinds", "n_steps"),
    [
        ("earth_mars", "zoh", ("IC",), 80),
        ("earth_mars", "zoh", ("ZOH",), 80),
        ("earth_mars", "zoh", ("OD",), 80),
        ("earth_mars", "zoh", ("EX",), 80),
        ("psyche", "integrated", ("IC", "ZOH", "EX"), 200),
    ],
)
def test_lane_wrappers_give_the_episodes_of_wrapped_scalar_envs(scenario, mode, kinds, n_steps):
    """The paper's uncertainties on the lanes: same seeds, same realisations and episodes as
    the same wrappers on scalar environments (SAME_STEP autoreset, unseeded resets included)."""
    n, wrap = 3, stacked(*kinds)
    kwargs = {"control_mode": mode}
    vector = BatchedVectorEnv(
        n,
        scenario=scenario,
        autoreset_mode=AutoresetMode.SAME_STEP,
        lane_wrappers=[wrap, RedistributionRecorder],
        **kwargs,
    )
    scalars = [
        RedistributionRecorder(wrap(SpacecraftGuidanceEnv(scenario, **kwargs))) for _ in range(n)
    ]
    observations, _ = vector.reset(seed=5)
    for i, env in enumerate(scalars):
        assert np.allclose(env.reset(seed=5 + i)[0], observations[i], rtol=1e-6)
    info_keys = {"IC": None, "ZOH": "missed_thrust", "OD": "orbit_determination_error"}
    info_keys["EX"] = "thrust_execution_error"
    keys = [info_keys[k] for k in kinds if info_keys[k]] + ["terminal_reward_if_stopped"]
    ends = 0
    for actions in random_actions(vector.single_action_space.shape, n, n_steps, seed=2):
        observations, rewards, terminated, truncated, infos = vector.step(actions)
        for i, env in enumerate(scalars):
            observation, reward, term, trunc, info = env.step(actions[i])
            assert (terminated[i], truncated[i]) == (term, trunc)
            assert rewards[i] == pytest.approx(reward, rel=1e-9, abs=1e-9)
            lane_info = infos["final_info"] if term or trunc else infos
            for key in keys:
                assert np.allclose(lane_info[key][i], info[key], rtol=1e-9, atol=1e-9), key
            if term or trunc:
                ends += 1
                observation, _ = env.reset()
            assert np.allclose(observations[i], observation, rtol=1e-6, atol=1e-9)
    assert ends >= 1


def test_a_wrapper_that_does_not_split_its_step_is_refused_on_the_lanes():
    with pytest.raises(TypeError, match="TransformReward does not split its step"):
        BatchedVectorEnv(
            2,
            scenario="gtoc11",
            lane_wrappers=[lambda env: gym.wrappers.TransformReward(env, lambda r: 2 * r)],
        )


def test_make_vec_passes_lane_wrappers_and_calls_reach_through_them():
    vector = gym.make_vec(
        "SpaceGC/GTOC11-v0", num_envs=2, lane_wrappers=[lambda env: wrap_uncertainty(env, "EX")]
    )
    assert isinstance(vector.envs[0], ThrustExecutionError)
    assert vector.call("control_mode") == ("zoh", "zoh")  # an attribute of the base env
    vector.reset(seed=0)
    _, _, _, _, infos = vector.step(np.tile([1.0, 0.0, 0.0], (2, 1)))
    assert infos["thrust_execution_error"].shape == (2, 3)


def _fly_lanes(vector, n_steps, seed=0, guided=False):
    """Every step's (observations, rewards, terminated, truncated, infos) with mixed actions:
    random, near-zero directions, exact zeros and ZEM/ZEV plus noise (landings reach the
    surface, episodes end and autoreset)."""
    n, shape = vector.num_envs, vector.single_action_space.shape
    rng = np.random.default_rng(seed)
    scenario = vector.envs[0].unwrapped.scenario
    guidance = ZemZevGuidance(scenario) if guided else None
    observations, _ = vector.reset(seed=11)
    flight_times = np.zeros(n)
    out = []
    for step in range(n_steps):
        actions = rng.uniform(-1.0, 1.0, (n, *shape))
        if guidance is not None:
            actions = np.clip(
                [guidance(observations[i], flight_times[i]) for i in range(n)]
                + rng.normal(0.0, 0.3, actions.shape),
                -1.0,
                1.0,
            )
        if step % 5 == 0:
            actions[0, -3:] = 1e-7 * rng.choice([-1.0, 1.0], 3)
        if step % 7 == 0:
            actions[-1] = 0.0
        result = vector.step(actions)
        observations = result[0]
        flight_times = np.where(result[2] | result[3], 0.0, result[4]["time_of_flight_s"])
        out.append(result)
    return out


def _assert_same_info(a, b):
    assert a.keys() == b.keys()
    for key, value in b.items():
        if isinstance(value, dict):
            _assert_same_info(a[key], value)
        elif value.dtype == object:  # final_obs: one array (or None) per lane
            for x, y in zip(a[key], value, strict=True):
                np.testing.assert_array_equal(x, y, err_msg=key)
        else:
            np.testing.assert_array_equal(a[key], value, err_msg=key)


def _assert_same_steps(fast, slow):
    for a, b in zip(fast, slow, strict=True):
        for part_a, part_b in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(part_a, part_b)
        _assert_same_info(a[4], b[4])


@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize(
    ("env_id", "mode", "n_steps", "guided"),
    [
        ("SpaceGC/GTOC11-v0", "zoh", 120, False),
        ("SpaceGC/EarthMars-v0", "zoh", 120, False),
        ("SpaceGC/Psyche-v0", "zoh", 250, True),
        ("SpaceGC/67P-v0", "zoh", 120, True),
        ("SpaceGC/EarthMars-v0", "integrated", 80, False),
        ("SpaceGC/Psyche-v0", "integrated", 150, True),
    ],
)
def test_the_array_path_steps_bit_for_bit_as_lane_by_lane(env_id, mode, n_steps, guided, autoreset):
    """The array path (no per-lane Python for the lanes that go on) against the same batched env
    stepped lane by lane through each environment's own _begin_step / _finish_step."""
    runs = []
    for array_path in (True, False):
        vector = gym.make_vec(env_id, num_envs=5, control_mode=mode, autoreset_mode=autoreset)
        vector._array_path = array_path
        runs.append(_fly_lanes(vector, n_steps, guided=guided))
    _assert_same_steps(*runs)
    ended = sum(int((r[2] | r[3]).sum()) for r in runs[0])
    assert ended > 0  # episodes ended and were reset on the way


# ---------------------------------------------------------------------------------------------
# The array step (issue 14): equal to scalar environments over whole episodes, no per-lane
# Python on the steps that end no episode, the near-surface pool.


def _scalar_twins(vector, scenario, mode, wrap=None):
    envs = [SpacecraftGuidanceEnv(scenario, control_mode=mode) for _ in range(vector.num_envs)]
    return [wrap(env) for env in envs] if wrap else envs


@pytest.mark.parametrize("scenario", ["gtoc11", "earth_mars", "psyche", "67p"])
@pytest.mark.parametrize("mode", ["zoh", "integrated"])
def test_next_step_autoreset_episodes_equal_scalar_episodes(scenario, mode):
    """Every scenario, both array-path modes, NEXT_STEP autoreset: the same rewards, outcomes and
    states as scalar environments fed the same actions and reset when the lane resets (the
    landings fly ZEM/ZEV plus noise, so that lanes cross into the near-surface stage and land)."""
    n = 4
    vector = BatchedVectorEnv(n, scenario=scenario, control_mode=mode)
    scalars = _scalar_twins(vector, scenario, mode)
    observations, _ = vector.reset(seed=2)
    for i, env in enumerate(scalars):
        np.testing.assert_array_equal(env.reset(seed=2 + i)[0], observations[i])
    guidance = ZemZevGuidance(vector.envs[0].scenario) if scenario in ("psyche", "67p") else None
    rng = np.random.default_rng(1)
    done = np.zeros(n, dtype=bool)
    flight_times = np.zeros(n)
    worst, ends, near_steps = 0.0, 0, 0
    n_steps = {"gtoc11": 120, "earth_mars": 120, "psyche": 260, "67p": 160}[scenario]
    for _ in range(n_steps):
        actions = rng.uniform(-1.0, 1.0, (n, *vector.single_action_space.shape))
        if guidance is not None:
            guided = [guidance(observations[i], flight_times[i]) for i in range(n)]
            actions = np.clip(np.array(guided) + rng.normal(0.0, 0.3, actions.shape), -1, 1)
        observations, rewards, terminated, truncated, infos = vector.step(actions)
        for i, env in enumerate(scalars):
            if done[i]:  # the lane's reset step: its action is ignored
                np.testing.assert_array_equal(env.reset()[0], observations[i])
                assert rewards[i] == 0.0 and not (terminated[i] or truncated[i])
                continue
            _, reward, term, trunc, info = env.step(actions[i])
            assert (terminated[i], truncated[i]) == (term, trunc)
            assert rewards[i] == pytest.approx(reward, rel=1e-9, abs=1e-12)
            if term or trunc:
                ends += 1
                assert infos["outcome"][i] == info["outcome"]
                assert infos["steps"][i] == info["steps"]
            lane = vector.envs[i]
            worst = max(worst, float(np.abs(np.array(lane._state) - env._state).max()))
            near_steps += lane._stage == 1
        done = terminated | truncated
        flight_times = np.where(done, 0.0, infos.get("time_of_flight_s", flight_times))
    assert ends >= 1
    # Batch and scalar integrators differ by vectorised elementary functions (~1e-14).
    assert worst < 1e-11
    if scenario in ("psyche", "67p"):
        assert near_steps >= 5


def _lane_run(vector, actions, lane):
    """Lane ``lane``'s states and near-surface pool column at every step."""
    vector.reset(seed=0)
    guidance = ZemZevGuidance(vector.envs[0].scenario)
    states, columns = [], []
    observations, flight_times = vector.observations.copy(), np.zeros(vector.num_envs)
    for noise in actions:
        guided = np.array([guidance(o, t) for o, t in zip(observations, flight_times, strict=True)])
        observations, _, terminated, truncated, infos = vector.step(
            np.clip(guided + noise, -1.0, 1.0)
        )
        flight_times = np.where(terminated | truncated, 0.0, infos["time_of_flight_s"])
        states.append(np.array(vector.envs[lane]._state))
        columns.append((int(vector._table.pool_batch[lane]), int(vector._table.pool_column[lane])))
    return np.array(states), columns


def test_near_stage_width_follows_the_lane_count():
    from spacegc_envs.envs.batched_vector_env import near_stage_width

    widths = [near_stage_width(n) for n in (1, 8, 12, 16, 32, 64, 256)]
    assert widths == [1, 1, 2, 2, 4, 8, 8]


def test_a_lane_in_the_near_surface_pool_does_not_depend_on_the_other_lanes_bit_for_bit():
    """Lane 0 flies the same noise in both runs, the other lanes different noise: they enter
    and leave the near-surface stage at other times, so lane 0 takes other pool columns (in
    batches of 2 columns), and its states are the same bit for bit."""
    vector = BatchedVectorEnv(16, scenario="psyche")
    assert vector._pool.width == 2
    shape = (200, 16, 4)
    noise = np.random.default_rng(0).normal(0.0, 0.3, shape)
    other = noise.copy()
    other[:, 1:] = np.random.default_rng(7).normal(0.0, 0.3, shape)[:, 1:]
    first_states, first_columns = _lane_run(vector, noise, 0)
    second_states, second_columns = _lane_run(vector, other, 0)
    assert np.array_equal(first_states, second_states)
    near = [c for c in first_columns if c[0] >= 0]
    assert len(near) >= 5  # lane 0 did fly in the near stage
    assert first_columns != second_columns  # ... in other columns (the test means something)


@pytest.mark.parametrize("n", [9, 32])
def test_every_lane_in_the_near_stage_at_once(n):
    """Lanes that all start inside the bounding sphere fill the pool (9 lanes: 9 batches of one
    column; 32: 8 batches of 4): they step as scalar environments started there."""
    vector = BatchedVectorEnv(n, scenario="67p")
    first = vector.envs[0]
    events = first.terminal_events
    target = np.array(first.scenario.target_position_m)
    radius_m = 0.5 * (np.linalg.norm(target) + events.bounding_radius * first.units.length_m)
    start = {"initial_position_m": target / np.linalg.norm(target) * radius_m}
    vector.reset(seed=0, options=start)
    table = vector._table
    assert (table.stage == 1).all()
    places = set(zip(table.pool_batch.tolist(), table.pool_column.tolist(), strict=True))
    assert len(places) == n and len(set(table.pool_batch.tolist())) == len(vector._pool.batches)
    scalars = _scalar_twins(vector, "67p", "zoh")
    for env in scalars:
        env.reset(options=start)
    rng = np.random.default_rng(0)
    for _ in range(8 if n > 9 else 15):
        actions = rng.uniform(-1.0, 1.0, (n, 4))
        _, rewards, terminated, truncated, _ = vector.step(actions)
        for i, env in enumerate(scalars):
            if env._needs_reset:
                continue
            _, reward, term, trunc, _ = env.step(actions[i])
            assert (terminated[i], truncated[i]) == (term, trunc)
            assert rewards[i] == pytest.approx(reward, rel=1e-9, abs=1e-12)
            np.testing.assert_allclose(vector.envs[i]._state, env._state, rtol=0, atol=1e-11)


@pytest.mark.parametrize(
    ("env_id", "mode"), [("SpaceGC/GTOC11-v0", "zoh"), ("SpaceGC/EarthMars-v0", "integrated")]
)
def test_steps_that_end_no_episode_run_no_per_lane_environment_code(env_id, mode, monkeypatch):
    """The lanes' own step code (_begin_step, _finish_step, _enter_stage) is not called on the
    array path while no episode ends; it is, lane by lane, without it (the count can fail)."""
    calls = []
    for name in ("_begin_step", "_finish_step", "_enter_stage"):
        original = getattr(SpacecraftGuidanceEnv, name)

        def counted(self, *args, _original=original, _name=name, **kwargs):
            calls.append(_name)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(SpacecraftGuidanceEnv, name, counted)
    for array_path in (True, False):
        vector = gym.make_vec(env_id, num_envs=8, control_mode=mode)
        vector._array_path = array_path
        vector.reset(seed=0)
        calls.clear()
        actions = np.zeros((8, *vector.single_action_space.shape))
        actions[:, -1] = 1.0
        for _ in range(3):
            _, _, terminated, truncated, _ = vector.step(actions)
            assert not (terminated | truncated).any()
        assert (len(calls) == 0) == array_path, calls


WRAPPED = {
    "IC+recorder": lambda: [stacked("IC"), RedistributionRecorder],
    "ZOH+EX": lambda: [stacked("ZOH", "EX")],
    "OD": lambda: [stacked("OD")],
}


@pytest.mark.parametrize("wrappers", sorted(WRAPPED))
@pytest.mark.parametrize(
    ("env_id", "mode", "n_steps", "guided"),
    [("SpaceGC/Psyche-v0", "zoh", 200, True), ("SpaceGC/EarthMars-v0", "integrated", 80, False)],
)
def test_wrapped_lanes_on_the_array_path_step_bit_for_bit_as_lane_by_lane(
    env_id, mode, n_steps, guided, wrappers
):
    """Lane wrappers (their halves per lane, their actuator faults through the lane table)
    around the array step: the results of the same lanes stepped one by one, bit for bit."""
    runs = []
    for array_path in (True, False):
        vector = gym.make_vec(
            env_id,
            num_envs=4,
            control_mode=mode,
            autoreset_mode=AutoresetMode.SAME_STEP,
            lane_wrappers=WRAPPED[wrappers](),
        )
        vector._array_path = array_path
        runs.append(_fly_lanes(vector, n_steps, guided=guided))
    _assert_same_steps(*runs)
    assert sum(int((r[2] | r[3]).sum()) for r in runs[0]) > 0
