"""The benchmark protocol: seed splits, G&CNETs flown inside the dynamics, backends."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from spacegc_envs.evaluation.protocol import (
    PAPER_V1,
    SPLITS,
    TRAINING_SEED_LIMIT,
    get_protocol,
)
from spacegc_envs.evaluation.runner import evaluate
from spacegc_envs.gcnet import GCNet, save_gcnet


def test_the_splits_are_disjoint_and_above_the_training_seeds():
    seeds = {split: PAPER_V1.seeds(split) for split in SPLITS}
    flat = {split: [s for kind in seeds[split].values() for s in kind] for split in SPLITS}
    for split in SPLITS:
        assert len(flat[split]) == 1 + 4 * PAPER_V1.samples
        assert len(set(flat[split])) == len(flat[split])  # no repeated seed within a split
        assert min(flat[split]) >= TRAINING_SEED_LIMIT
        assert max(flat[split]) < 2**32
    assert not set(flat["dev"]) & set(flat["test"])
    # Stable: a change here is a new protocol version.
    assert PAPER_V1.seed("test", "IC", 0) == PAPER_V1.seed("test", "IC", 0)
    assert PAPER_V1.seed("test", "IC", 0) != PAPER_V1.seed("dev", "IC", 0)


def test_bad_protocol_inputs_are_refused():
    with pytest.raises(ValueError, match="split"):
        PAPER_V1.seed("train", "IC", 0)
    with pytest.raises(ValueError, match="kind"):
        PAPER_V1.seed("test", "XX", 0)
    with pytest.raises(ValueError, match="protocol"):
        get_protocol("paper-v0")


def _network_file(tmp_path, n_inputs, n_outputs, scale):
    network = GCNet.for_rl(n_inputs, n_outputs)
    weights = network.initial_parameters() * scale
    path = tmp_path / "net.npz"
    save_gcnet(path, network, weights)
    return path, network, weights


@pytest.mark.parametrize(
    ("env_id", "n_inputs", "n_outputs"),
    [("SpaceGC/Psyche-v0", 7, 4), ("SpaceGC/GTOC11-v0", 6, 3)],
)
def test_a_gcnet_under_the_protocol_flies_as_by_hand_in_integrated_mode(
    tmp_path, env_id, n_inputs, n_outputs
):
    path, network, weights = _network_file(tmp_path, n_inputs, n_outputs, 1.3)
    result = evaluate(
        f"gcnet:{path}",
        env_id,
        kinds=("nominal", "IC"),
        samples=2,
        processes=1,
        progress=False,
        integrated_kinds=PAPER_V1.integrated_kinds,
        sample_seeds=lambda kind, i: PAPER_V1.seed("dev", kind, i),
    )
    assert result.flight_modes == {"nominal": "integrated", "IC": "integrated"}
    for sample in result.results:
        env = gym.make(
            env_id,
            control_mode="integrated",
            network=network,
            network_parameters=weights,
            action_interval_s=result.env_kwargs["action_interval_s"],
        )
        if sample.kind == "IC":
            from spacegc_envs.wrappers import wrap_uncertainty

            env = wrap_uncertainty(env, "IC", result.presets.of_kind("IC"))
        observation, _ = env.reset(seed=sample.seed)
        states = [np.array(observation, dtype=float)]
        while True:
            observation, *_, terminated, truncated, info = env.step(env.unwrapped.network_action())
            states.append(np.array(observation, dtype=float))
            if terminated or truncated:
                break
        np.testing.assert_array_equal(sample.trajectory, np.array(states, dtype=np.float32))
        assert sample.outcome == info["outcome"]
        assert sample.position_error_m == info["position_error_m"]
        assert sample.time_of_flight_s == info["time_of_flight_s"]


def test_integrated_env_kwarg_flies_the_files_weights_not_the_defaults(tmp_path):
    path, _, _ = _network_file(tmp_path, 7, 4, 1.3)
    kwargs = {"control_mode": "integrated"}
    with_file = evaluate(
        f"gcnet:{path}",
        "psyche",
        kinds=("nominal",),
        processes=1,
        progress=False,
        env_kwargs=kwargs,
    )
    (tmp_path / "defaults").mkdir()
    default_path, _, _ = _network_file(tmp_path / "defaults", 7, 4, 1.0)
    with_defaults = evaluate(
        f"gcnet:{default_path}",
        "psyche",
        kinds=("nominal",),
        processes=1,
        progress=False,
        env_kwargs=kwargs,
    )
    assert with_file.flight_modes == {"nominal": "integrated"}
    assert with_file.results[0].position_error_m != with_defaults.results[0].position_error_m


def test_a_policy_without_a_network_flies_the_integrated_kinds_in_zero_order_hold():
    result = evaluate(
        "zemzev",
        "psyche",
        kinds=("nominal",),
        processes=1,
        progress=False,
        integrated_kinds=("nominal", "IC"),
    )
    assert result.flight_modes == {"nominal": "zoh"}
    with pytest.raises(ValueError, match="has no network"):
        evaluate("zemzev", "psyche", kinds=("nominal",), env_kwargs={"control_mode": "integrated"})


def test_the_ray_backend_gives_the_process_backends_episodes():
    ray = pytest.importorskip("ray")
    common = {
        "kinds": ("nominal", "ZOH", "EX"),
        "samples": 3,
        "progress": False,
        "sample_seeds": lambda kind, i: PAPER_V1.seed("dev", kind, i),
    }
    by_process = evaluate("zemzev", "psyche", processes=2, **common)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        by_ray = evaluate("zemzev", "psyche", backend="ray", **common)
    finally:
        ray.shutdown()
    assert by_ray.backend == "ray"
    assert [r.as_dict() for r in by_ray.results] == [r.as_dict() for r in by_process.results]


BAD_BENCHMARK_INPUTS = {
    "unknown policy prefix": ["--policy", "pkl:net.pkl"],
    "missing file": ["--policy", "gcnet:/nonexistent/net.npz"],
    "malformed file": ["--policy", "gcnet:{malformed}"],
    "network of the wrong size": ["--policy", "gcnet:{wrong_size}", "--env", "gtoc11"],
    "unknown environment": ["--policy", "zemzev", "--env", "mercury"],
    "unknown split": ["--policy", "zemzev", "--split", "train"],
    "no samples": ["--policy", "zemzev", "--samples", "0"],
    "unknown module": ["--policy", "module:no_such_module:policy"],
}


@pytest.mark.parametrize("case", sorted(BAD_BENCHMARK_INPUTS))
def test_bad_benchmark_input_gets_one_line_and_status_2(case, tmp_path, capsys):
    from spacegc_envs.cli import main

    malformed = tmp_path / "malformed.npz"
    malformed.write_text("not a network")
    wrong_size, _, _ = _network_file(tmp_path, 7, 4, 1.0)  # Psyche's shape, flown on GTOC11
    arguments = [
        a.format(malformed=malformed, wrong_size=wrong_size) for a in BAD_BENCHMARK_INPUTS[case]
    ]
    if "--env" not in arguments:
        arguments += ["--env", "psyche"]
    output = tmp_path / "record.json"
    try:
        status = main(["benchmark", *arguments, "--output", str(output), "--quiet"])
    except SystemExit as exit_:  # argparse's own usage errors (usage line, then the error)
        status = exit_.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) >= 1 and err[-1].startswith("spacegc-envs benchmark: error:"), err
    assert "Traceback" not in "\n".join(err)
    assert not output.exists()
