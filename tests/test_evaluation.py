"""Monte Carlo evaluation: fixed seeds (same results across runs and process counts), the tables
of known policies, the CLI, provenance, and bad input."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs
from spacegc_envs.cli import main as cli_main
from spacegc_envs.evaluation import (
    ConstantPolicy,
    ZemZevPolicy,
    evaluate,
    provenance,
    resolve_policy,
    sample_seed,
    to_json_dict,
    to_markdown,
)
from spacegc_envs.evaluation.tables import nominal_rows
from spacegc_envs.scenarios import DAY_S, EARTH_MARS

COAST = ConstantPolicy((-1.0, 0.0, 0.0, 0.0), name="coast")
KINDS = ("nominal", "IC", "ZOH", "OD", "EX")


def _comparable(result):
    return [r.as_dict() for r in result.results]


@pytest.fixture(scope="module")
def zemzev_serial():
    return evaluate(ZemZevPolicy(), "SpaceGC/EarthMars-v0", samples=3, processes=1, progress=False)


def test_seeds_give_identical_results_across_runs_and_process_counts(zemzev_serial):
    again = evaluate("zemzev", "earth_mars", samples=3, processes=1, progress=False)
    parallel = evaluate("zemzev", "earth_mars", samples=3, processes=2, progress=False)
    assert _comparable(zemzev_serial) == _comparable(again) == _comparable(parallel)
    assert parallel.processes == 2
    for a, b in zip(zemzev_serial.of_kind("IC"), parallel.of_kind("IC"), strict=True):
        np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_seeds_are_fixed_and_documented(zemzev_serial):
    assert [r.kind for r in zemzev_serial.results] == ["nominal"] + [
        k for k in KINDS[1:] for _ in range(3)
    ]
    assert [r.seed for r in zemzev_serial.of_kind("OD")] == [
        sample_seed(20250101, "OD", i) for i in range(3)
    ]
    # Kinds and samples get distinct seeds; the same policy-independent ones every time.
    seeds = [r.seed for r in zemzev_serial.results]
    assert len(set(seeds)) == len(seeds)
    assert (
        sample_seed(20250101, "IC", 0) == sample_seed(20250101, "IC", 0) != sample_seed(1, "IC", 0)
    )


def test_zemzev_reference_policy_on_earth_mars(zemzev_serial):
    nominal = zemzev_serial.of_kind("nominal")[0]
    # The reference law reaches Mars' sphere of influence but too fast (velocity residual above
    # c_v = 1000 m/s): converged in position only, as in every sample of every kind here.
    assert nominal.outcome == "target_event"
    assert nominal.converged_position and not nominal.converged
    # Recomputed: the same law flown by hand on a plain environment at the preset's 1-day action
    # interval gives the runner's episode exactly.
    env = gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S)
    law = ZemZevPolicy().build(env.unwrapped.scenario)
    observation, info = env.reset(seed=nominal.seed)
    steps = 0
    while True:
        action = law(observation, {"time_of_flight_s": info["time_of_flight_s"]})
        action = np.clip(
            np.asarray(action, np.float32), env.action_space.low, env.action_space.high
        )
        observation, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    assert (steps, info["outcome"]) == (nominal.steps, nominal.outcome)
    assert nominal.time_of_flight_s == info["time_of_flight_s"]
    assert nominal.final_mass_fraction == info["final_mass_fraction"]
    # ZEM/ZEV burns hard on this transfer: more propellant than the optimum (m_f/m0 0.6279).
    assert 0.3 < nominal.final_mass_fraction < EARTH_MARS.reference_final_mass_fraction
    for kind in KINDS[1:]:
        assert zemzev_serial.convergence_percent(kind) == (100.0, 0.0)
    # The nominal trajectory is the ZOH one at the preset's 1-day interval.
    assert len(nominal.trajectory) == nominal.steps + 1


def test_trajectories_are_kept_for_the_kinds_asked(zemzev_serial):
    # Default (True): the nominal and IC kinds only, for the bundle plots.
    assert [r.kind for r in zemzev_serial.results if r.trajectory is not None] == ["nominal"] + [
        "IC"
    ] * 3
    result = evaluate(
        COAST,
        "earth_mars",
        kinds=("OD", "EX"),
        samples=1,
        processes=1,
        progress=False,
        record_trajectories=("od",),
    )
    od, ex = result.results
    assert (od.kind, ex.kind) == ("OD", "EX") and ex.trajectory is None
    # The true states (below the orbit-determination error): the coast from the nominal start.
    assert len(od.trajectory) == od.steps + 1
    start, _ = gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S).reset(seed=0)
    np.testing.assert_array_equal(od.trajectory[0], np.asarray(start, dtype=np.float32))
    none = evaluate(
        COAST,
        "earth_mars",
        kinds=("IC",),
        samples=1,
        processes=1,
        progress=False,
        record_trajectories=False,
    )
    assert none.results[0].trajectory is None


def test_known_policy_gives_the_expected_table():
    result = evaluate(COAST, "SpaceGC/EarthMars-v0", samples=4, processes=1, progress=False)
    # Coasting from Earth never reaches Mars: the time limit, all propellant left, 0 % converged.
    rows = nominal_rows(result)
    assert rows[0]["approach"] == "Reference optimum" and rows[0]["final_mass_fraction"] == 0.6279
    row = rows[1]
    assert row["outcome"] == "time_limit"
    assert row["time_of_flight"] == pytest.approx(348.79)
    assert row["final_mass_fraction"] == 1.0
    assert row["optimality_residual_kg"] == pytest.approx((0.6279 - 1.0) * 1000.0)
    assert row["optimality_residual_percent"] == pytest.approx(100 * (0.6279 - 1.0) / 0.6279)
    markdown = to_markdown(result)
    assert (
        "| Earth-Mars | Mass | Reference optimum | 348.7900 | 0.6279 | - | - | - | - | - |"
        in markdown
    )
    assert "|  |  | coast | 348.7900 | 1.0000 | -372.10 | -59.26 |" in markdown
    assert (
        "| Earth-Mars | Mass | coast | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 |" in markdown
    )
    data = json.loads(json.dumps(to_json_dict(result)))
    assert [row["kind"] for row in data["stochastic"]] == ["IC", "ZOH", "OD", "EX"]
    assert len(data["samples"]) == 1 + 4 * 4


def test_callable_policy_and_reference_override():
    def coast(observation):
        return np.array([-1.0, 0.0, 0.0, 0.0], dtype=np.float32)

    result = evaluate(
        coast,
        "SpaceGC/EarthMars-v0",
        kinds=["nominal"],
        samples=1,
        processes=1,
        progress=False,
        reference_final_mass_fraction=0.5,
    )
    assert result.kinds == ("nominal",)
    assert nominal_rows(result)[1]["optimality_residual_kg"] == pytest.approx(-500.0)


def test_sb3_model_policy():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", gym.make("SpaceGC/EarthMars-v0"), seed=0, device="cpu")
    spec = resolve_policy(model)
    assert spec.describe()["sha256"] and spec.describe()["algorithm"] == "PPO"
    result = evaluate(
        spec, "SpaceGC/EarthMars-v0", kinds=["nominal"], samples=1, processes=1, progress=False
    )
    episode = result.of_kind("nominal")[0]
    # The same model flown by hand, deterministically, at the preset's 1-day interval.
    env = gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S)
    observation, _ = env.reset(seed=episode.seed)
    steps, done = 0, False
    while not done:
        action, _ = model.predict(observation, deterministic=True)
        observation, _, terminated, truncated, info = env.step(action)
        steps, done = steps + 1, terminated or truncated
    assert (episode.steps, episode.outcome) == (steps, info["outcome"])
    assert episode.final_mass_fraction == info["final_mass_fraction"]


def test_cli_writes_tables_plot_and_provenance(tmp_path, capsys):
    out = tmp_path / "em"
    code = cli_main(
        [
            "evaluate",
            "--env",
            "earth_mars",
            "--policy",
            "zemzev",
            "--samples",
            "2",
            "--kinds",
            "nominal,IC,EX",
            "--processes",
            "1",
            "--no-progress",
            "--output-dir",
            str(out),
        ]
    )
    assert code == 0
    assert "## Stochastic" in capsys.readouterr().out
    assert {"results.md", "results.json", "ic_bundle.png"} <= set(os.listdir(out))
    data = json.loads((out / "results.json").read_text())
    record = data["provenance"]
    assert record["package_version"] == spacegc_envs.__version__
    assert record["environment"]["id"] == "SpaceGC/EarthMars-v0"
    assert record["environment"]["kwargs"]["action_interval_s"] == DAY_S
    assert record["environment"]["scenario"]["name"] == "earth_mars"
    assert record["seeds"]["per_kind"]["IC"] == [sample_seed(20250101, "IC", i) for i in range(2)]
    assert record["presets"]["thrust_execution"]["thrust_error_fraction"] == 0.1
    assert record["policy"]["name"] == "ZEM/ZEV"
    assert (out / "ic_bundle.png").stat().st_size > 10_000


def test_provenance_hashes_policy_files(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    path = tmp_path / "model.zip"
    PPO("MlpPolicy", gym.make("SpaceGC/GTOC11-v0"), seed=0, device="cpu").save(path)
    spec = resolve_policy(str(path))
    result = evaluate(
        spec,
        "gtoc11",
        kinds=["nominal"],
        samples=1,
        processes=1,
        progress=False,
        env_kwargs={"episode_step_limit": 3},
    )
    record = provenance(result)
    import hashlib

    assert record["policy"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize(
    "call, error, message",
    [
        (
            lambda: evaluate(COAST, "earth_mars", kinds=["XY"], progress=False),
            ValueError,
            "unknown evaluation kind 'XY'",
        ),
        (
            lambda: evaluate(COAST, "earth_mars", samples=0, progress=False),
            ValueError,
            "samples must be a positive int, got 0",
        ),
        (
            lambda: evaluate(COAST, "earth_mars", processes=0, progress=False),
            ValueError,
            "processes must be a positive int",
        ),
        (
            lambda: evaluate(COAST, "venus", progress=False),
            ValueError,
            "unknown environment 'venus'",
        ),
        (lambda: resolve_policy("bogus"), ValueError, "unknown policy 'bogus'"),
        (lambda: resolve_policy("missing.zip"), ValueError, "does not exist"),
        (lambda: resolve_policy("gcnet:missing.npz"), ValueError, "does not exist"),
    ],
)
def test_bad_input(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_cli_reports_bad_policy(capsys):
    assert cli_main(["evaluate", "--env", "gtoc11", "--policy", "bogus", "--no-progress"]) == 2
    assert "unknown policy 'bogus'" in capsys.readouterr().err


def test_presets_are_used_by_default():
    result = evaluate(
        COAST, "earth_mars", kinds=["nominal"], samples=1, processes=1, progress=False
    )
    assert result.scenario.action_interval_s == DAY_S
    assert result.presets.scenario == EARTH_MARS.name


def test_od_is_refused_in_integrated_mode():
    with pytest.raises(ValueError, match="kind 'OD' cannot act"):
        evaluate(
            COAST, "gtoc11", kinds=["OD"], env_kwargs={"control_mode": "integrated"}, progress=False
        )


def test_fork_start_method_is_refused():
    with pytest.raises(ValueError, match="start_method must be 'spawn' or 'forkserver'"):
        evaluate(COAST, "earth_mars", start_method="fork", progress=False)


@pytest.mark.parametrize(
    "env_id, mass_error", [("SpaceGC/67P-v0", 0.05), ("SpaceGC/Psyche-v0", 0.10)]
)
def test_landing_with_mass_error(env_id, mass_error):
    import gymnasium as gym

    from spacegc_envs.wrappers import make_uncertain_env

    try:
        env = make_uncertain_env(env_id, "IC")
    except FileNotFoundError as error:  # the surface model is not shipped (yet)
        pytest.skip(str(error))
    scenario = env.unwrapped.scenario
    masses = [env.reset(seed=s)[0][6] for s in range(200)]
    assert max(abs(m - 1.0) for m in masses) <= mass_error + 1e-6
    assert max(abs(m - 1.0) for m in masses) > 0.9 * mass_error
    assert isinstance(env, gym.Wrapper) and scenario.action_interval_s in (15.0, 60.0)
    result = evaluate(
        "zemzev", env_id, kinds=["nominal", "IC"], samples=2, processes=1, progress=False
    )
    assert result.of_kind("nominal")[0].outcome == "target_event"
    assert "| hours" not in to_markdown(result) and "[hours]" in to_markdown(result)


def test_saved_gcnet_policy_flies_the_network(tmp_path):
    """A saved G&CNET evaluates as its own output at each observation, held for the step."""
    from spacegc_envs.gcnet import GCNet, save_gcnet

    net = GCNet.for_rl(7, 4)
    flat = net.initial_parameters(seed=3)
    path = tmp_path / "net.npz"
    save_gcnet(path, net, flat, {"scenario": "earth_mars"})
    spec = resolve_policy(f"gcnet:{path}")
    policy = spec.build(EARTH_MARS)
    observation = np.array([1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 1.0], dtype=np.float32)
    np.testing.assert_allclose(
        policy(observation, {}), net.numpy_forward(observation, flat), atol=1e-7
    )
    result = evaluate(spec, "earth_mars", kinds=["nominal"], samples=1, processes=1, progress=False)
    record = provenance(result)
    assert (
        record["policy"]["sha256"] == spec.describe()["sha256"]
        and len(record["policy"]["sha256"]) == 64
    )
    assert result.results[0].as_dict()["outcome"] in {
        "target_event",
        "time_limit",
        "crash",
        "escape",
    }
