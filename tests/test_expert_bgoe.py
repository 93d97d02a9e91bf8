"""BGOE: a quick generation, its on-disk format, optimality of what it generates, the CLI."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from spacegc_envs.expert.bgoe import (
    Bundle,
    Generator,
    generate,
    load_arrays,
    nominal_at_initial_mass,
    read_manifest,
    torch_dataset,
)
from spacegc_envs.expert.shooting import Shooter
from spacegc_envs.expert.solutions import load_solution
from spacegc_envs.scenarios import get_scenario


@pytest.fixture(scope="module")
def psyche_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("bgoe_psyche")
    bundles = (Bundle(5e-5, 1.0, 30), Bundle(1e-4, 1.001, 20))
    manifest = generate("psyche", out, bundles=bundles, seed=1, chunk_size=32, progress=False)
    return out, manifest


def test_quick_generation_writes_documented_chunks(psyche_dataset):
    out, manifest = psyche_dataset
    assert manifest == read_manifest(out)
    assert [c["rows"] for c in manifest["chunks"]] == [32, 18]
    assert [b["accepted"] for b in manifest["bundles"]] == [30, 20]
    for b in manifest["bundles"]:
        assert b["accepted"] <= b["qualified"] <= b["attempted"]
    for chunk in manifest["chunks"]:
        with np.load(out / chunk["file"], allow_pickle=False) as data:
            assert data["state"].dtype == np.float32
            assert data["state"].shape == (chunk["rows"], 100, 7)
            assert data["direction"].shape == (chunk["rows"], 100, 3)
            assert data["initial_state"].dtype == np.float64
    arrays = load_arrays(out)
    assert arrays["state"].shape[0] == 50
    np.testing.assert_allclose(np.linalg.norm(arrays["direction"], axis=-1), 1.0, atol=1e-6)
    assert np.all((arrays["throttle"] >= 0) & (arrays["throttle"] <= 1))
    # Time to go runs from the time of flight down to 0.
    np.testing.assert_allclose(arrays["time_to_go"][:, 0], arrays["time_of_flight"], rtol=1e-6)
    assert np.all(arrays["time_to_go"][:, -1] == 0)
    assert np.all(np.diff(arrays["time_to_go"], axis=1) < 0)


def test_generated_starts_lie_in_the_initial_condition_box(psyche_dataset):
    out, manifest = psyche_dataset
    arrays = load_arrays(out)
    generator = Generator("psyche")
    x0 = generator.problem.x0
    dr, dv = manifest["box"]["dr"], manifest["box"]["dv"]
    start = arrays["initial_state"]
    assert np.all(np.abs(start[:, :3] - x0[:3]) <= dr)
    assert np.all(np.abs(start[:, 3:6] - x0[3:6]) <= dv)
    # Every trajectory ends on the target (rendezvous).
    target = generator.problem.target_state(0.0)
    np.testing.assert_allclose(arrays["state"][:, -1, :6], np.tile(target, (50, 1)), atol=1e-6)


def test_hamiltonian_is_constant_along_generated_trajectories(psyche_dataset):
    out, _ = psyche_dataset
    arrays = load_arrays(out)
    # |H| is small here (costates ~ 1/c): compare with the size of its terms, c_m ~ 0.09.
    assert np.all(arrays["hamiltonian_spread"] < 1e-9)
    # Recomputed, not read back: a few trajectories integrated again from their stored final
    # costates on a scalar integrator (the generator uses a batch one), backwards from the
    # nominal end, reach their stored starts and states, and H stays constant along them.
    solution = load_solution("psyche")
    problem, n = solution.problem, solution.problem.n
    ta = problem.integrator()
    tf = solution.time_of_flight
    for k in (0, 17, 41):
        duration = float(arrays["time_of_flight"][k])
        ta.time = tf
        ta.state[:] = np.concatenate([solution.final_state, arrays["final_costates"][k]])
        ta.pars[0] = solution.epsilon
        grid = np.linspace(tf, tf - duration, 9)
        z = ta.propagate_grid(grid)[-1]
        # The generator integrates at tolerance 1e-9 (bgoe.DEFAULT_TOLERANCE): starts agree to
        # a few 1e-9 over the whole descent (measured 2.6e-9).
        np.testing.assert_allclose(z[-1, :n], arrays["initial_state"][k], rtol=0, atol=2e-8)
        h = problem.evaluate(z, solution.epsilon, with_rhs=False)["hamiltonian"]
        assert np.ptp(h) < 1e-9
        assert abs(float(np.mean(h)) - float(arrays["hamiltonian"][k])) < 1e-9


def test_time_optimal_bgoe_keeps_h_zero_and_the_right_sign():
    generator = Generator("gtoc11")
    rng = np.random.default_rng(0)
    lam = generator.perturbed_final_costates(4e-6, 8, rng)
    z, ok = generator.integrate(lam, generator.solution.time_of_flight)
    assert ok.all()
    ev = generator.problem.evaluate(z)
    # H = l0 + l.f = 0 with l0 = 1 > 0: a minimum-time (not maximum-time) extremal.
    assert np.max(np.abs(ev["hamiltonian"])) < 1e-9
    assert np.all(np.sum(z[..., 6:] * ev["rhs"][..., :6], axis=-1) < 0)


def test_a_generated_trajectory_is_the_optimum_from_its_start(psyche_dataset):
    out, _ = psyche_dataset
    arrays = load_arrays(out)
    solution = load_solution("psyche")
    i = int(np.argmax(arrays["bundle"]))  # one with tf != nominal
    start = arrays["initial_state"][i]
    tf = float(arrays["time_of_flight"][i])
    target = solution.problem.target_state(0.0)
    shooter = Shooter(solution.problem, initial_state=start, final_target=target)
    guess = solution.initial_costates / shooter.scale
    result = shooter.solve(guess, solution.epsilon, tf, tol=1e-9)
    assert result.success
    np.testing.assert_allclose(result.final[7:], arrays["final_costates"][i], rtol=1e-4, atol=1e-9)
    assert abs(result.final_mass - arrays["state"][i, -1, 6]) < 1e-6


def test_torch_dataset(psyche_dataset):
    torch = pytest.importorskip("torch")
    out, _ = psyche_dataset
    dataset = torch_dataset(out)
    assert len(dataset) == 50 * 100
    state, target = dataset[5]
    assert state.shape == (7,) and target.shape == (4,)
    assert state.dtype == torch.float32


def test_manifest_is_plain_json_and_checked(tmp_path, psyche_dataset):
    out, _ = psyche_dataset
    data = json.loads((out / "manifest.json").read_text())
    assert data["format"] == "spacegc-envs/bgoe" and data["samples"] == 100
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "x", "version": 1}))
    with pytest.raises(ValueError, match="format"):
        read_manifest(tmp_path)


def test_bad_bundles_are_refused():
    with pytest.raises(ValueError, match="perturbation"):
        Bundle(-1.0, 1.0, 10)
    with pytest.raises(ValueError, match="tf_factor"):
        Bundle(0.1, 0.0, 10)
    with pytest.raises(ValueError, match="count"):
        Bundle(0.1, 1.0, 0)
    with pytest.raises(ValueError, match="initial_mass_fraction"):
        Bundle(0.1, 1.0, 10, initial_mass_fraction=0.1)


def test_bundles_about_another_initial_mass_are_optimal_examples(tmp_path):
    """A bundle with initial_mass_fraction: generated about the extremal from the nominal start
    with that initial mass (found by continuation), so its starts carry the mass errors that the
    initial-condition preset draws (10 % on Psyche), and each is the optimum from its start."""
    solution = load_solution("psyche")
    heavy = nominal_at_initial_mass(solution, 1.05, step=0.05)
    assert heavy.initial_state[6] == pytest.approx(1.05, abs=1e-15)
    np.testing.assert_array_equal(heavy.initial_state[:6], solution.initial_state[:6])
    assert heavy.residual < 1e-9 and heavy.final_costates[6] == pytest.approx(0.0, abs=1e-9)
    target = solution.problem.target_state(0.0)
    np.testing.assert_allclose(heavy.final_state[:6], target, atol=1e-8)
    # A heavier start lands heavier but spends more propellant (thrust / mass is lower).
    assert heavy.final_state[6] > solution.final_state[6]
    assert 1.05 - heavy.final_state[6] > 1.0 - solution.final_state[6]

    generator = Generator("psyche").about(heavy)
    bundle = Bundle(5e-5, 1.0, 12, initial_mass_fraction=1.05)
    parts = [arrays for arrays, _ in generator.bundle(bundle, np.random.default_rng(3))]
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    assert len(arrays["state"]) == 12
    np.testing.assert_allclose(arrays["initial_state"][:, 6], 1.05, atol=2e-3)
    assert np.all(arrays["hamiltonian_spread"] < 1e-9)
    shooter = Shooter(solution.problem, initial_state=arrays["initial_state"][0])
    result = shooter.solve(
        heavy.initial_costates / shooter.scale,
        solution.epsilon,
        float(arrays["time_of_flight"][0]),
        tol=1e-9,
    )
    assert result.success
    np.testing.assert_allclose(result.final[7:], arrays["final_costates"][0], rtol=1e-4, atol=1e-9)
    with pytest.raises(ValueError, match="no mass"):
        nominal_at_initial_mass(load_solution("gtoc11"), 1.05)


def test_cli_quick(tmp_path, capsys):
    from spacegc_envs.expert import generate_cli

    parser = argparse.ArgumentParser()
    generate_cli.add_arguments(parser)
    plot = ["--plot", str(tmp_path / "d.png")]
    args = parser.parse_args(
        ["psyche", "--out", str(tmp_path / "d"), "--count", "5", "--no-progress", *plot]
    )
    assert generate_cli.run(args) == 0
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"
    manifest = read_manifest(tmp_path / "d")
    assert len(manifest["bundles"]) == 7
    assert sum(c["rows"] for c in manifest["chunks"]) == 35
    printed = capsys.readouterr().out
    assert "35 trajectories" in printed and f"wrote {tmp_path / 'd.png'}" in printed
    args = parser.parse_args(["psyche", "--out", str(tmp_path / "e"), "--count", "0"])
    with pytest.raises(ValueError, match="--count"):
        generate_cli.run(args)
    args = parser.parse_args(
        ["earth_mars", "--out", str(tmp_path / "f"), "--count", "3", "--box-filling", "4"]
    )
    assert generate_cli.run(args) == 0
    manifest = read_manifest(tmp_path / "f")
    assert manifest["bundles"][-1]["start_box_fraction"] == 1.0
    assert manifest["bundles"][-1]["accepted"] == 4
    assert "box-filling x 1, tf x 1: 4 kept" in capsys.readouterr().out
    args = parser.parse_args(["psyche", "--out", str(tmp_path / "g"), "--box-filling", "-1"])
    with pytest.raises(ValueError, match="--box-filling"):
        generate_cli.run(args)


def test_the_bundle_figure_draws_every_bundle_and_the_starts_in_the_box(psyche_dataset, tmp_path):
    pytest.importorskip("matplotlib")
    from spacegc_envs.expert.bgoe_plot import dataset_figure, plot_dataset

    out, manifest = psyche_dataset
    figure = dataset_figure(out, per_bundle=7)
    starts, controls = figure.axes[2:4]
    # 7 drawn of each of the two bundles (30 and 20 rows): 14 throttle curves, 14 starts.
    assert len(controls.lines) == 14
    points = np.concatenate([line.get_xydata() for line in starts.lines[:-1]])
    assert points.shape == (14, 2)
    # Position x against velocity x, in the box's half-widths: every start inside the frame.
    frame = starts.lines[-1]
    np.testing.assert_array_equal(np.abs(frame.get_xydata()), 1.0)
    assert np.abs(points).max() <= 1.0
    units = manifest["units"]
    arrays = load_arrays(out)
    first = arrays["initial_state"][arrays["bundle"] == 0][0]
    scenario = get_scenario("psyche")
    dr_m = manifest["box"]["dr"] * units["length_m"]
    expected_x = (first[0] * units["length_m"] - scenario.initial_position_m[0]) / dr_m
    assert points[0, 0] == pytest.approx(expected_x)
    assert "(x - x0) / " in starts.get_xlabel() and "m/s" in starts.get_ylabel()
    labels = [text.get_text() for text in figure.legends[0].get_texts()]
    assert (
        "0: perturbation 5e-05, T x 1" in labels and "1: perturbation 0.0001, T x 1.001" in labels
    )
    path = plot_dataset(out, tmp_path / "bundles.png", per_bundle=3)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_generated_time_optimal_trajectory_is_the_optimum_from_its_start():
    generator = Generator("gtoc11")
    rng = np.random.default_rng(2)
    lam = generator.perturbed_final_costates(2e-6, 16, rng)
    duration = generator.solution.time_of_flight
    z, ok = generator.integrate(lam, duration)
    i = int(np.nonzero(ok & generator.in_box(z))[0][0])
    solution = generator.solution
    shooter = Shooter(solution.problem, initial_state=z[i, 0, :6])
    guess = solution.initial_costates / np.linalg.norm(solution.initial_costates)
    result = shooter.solve(np.concatenate([guess, [solution.time_of_flight]]))
    assert result.success
    assert abs(result.tf - duration) < 1e-7  # the generated time of flight is the minimum
    np.testing.assert_allclose(result.final[6:], lam[i], rtol=1e-5)


def test_box_filling_bundles_spread_the_starts_over_the_whole_box():
    """Random costate perturbations put the starts on a thin sheet of the initial-condition box;
    a box-filling bundle aims them uniformly (mass included) and solves for the final costates
    and final mass. Its trajectories are extremals (H constant, l_m(tf) = 0) that end at the
    target with their own final mass, and the optimum from a start is the stored trajectory."""
    generator = Generator("earth_mars")
    rng = np.random.default_rng(0)
    sheet = generator.in_box(
        generator.integrate(
            generator.perturbed_final_costates(2e-5, 96, rng), generator.solution.time_of_flight
        )[0]
    )
    random_parts = [a for a, _ in generator.bundle(Bundle(2e-5, 1.0, 64), rng)]
    filling_parts = [
        a for a, _ in generator.bundle(Bundle(0.0, 1.0, 64, start_box_fraction=1.0), rng)
    ]
    assert sheet.any()
    dr, dv = generator.box
    half = np.array([dr] * 3 + [dv] * 3)

    def spread(parts):
        starts = np.concatenate([p["initial_state"] for p in parts])
        z = (starts[:, :6] - generator.problem.x0[:6]) / half
        return np.linalg.svd(z - z.mean(0), compute_uv=False) / np.sqrt(len(z)), starts

    random_spread, _ = spread(random_parts)
    filling_spread, starts = spread(filling_parts)
    assert len(starts) == 64
    # Uniform in a box of half-width 1: 0.577 per direction. The sheet's thinnest directions
    # are two orders of magnitude below; the filled box's are all near uniform.
    assert random_spread.min() < 0.02
    assert filling_spread.min() > 0.35
    # Earth-Mars draws no mass error: every start has the nominal initial mass.
    np.testing.assert_allclose(starts[:, 6], generator.problem.x0[6], atol=1e-6)
    arrays = {k: np.concatenate([p[k] for p in filling_parts]) for k in filling_parts[0]}
    assert np.all(arrays["hamiltonian_spread"] < 1e-9)
    np.testing.assert_array_equal(arrays["final_costates"][:, 6], 0.0)
    np.testing.assert_allclose(
        arrays["final_state"][:, :6], np.tile(generator.solution.final_state[:6], (64, 1))
    )
    assert np.ptp(arrays["final_state"][:, 6]) > 1e-4  # each its own final mass
    # The stored trajectory is the optimum from its start: shooting from it returns its costates.
    solution = generator.solution
    k = int(np.argmax(np.abs(starts[:, 3] - generator.problem.x0[3])))
    shooter = Shooter(solution.problem, initial_state=starts[k])
    result = shooter.solve(
        solution.initial_costates / shooter.scale,
        solution.epsilon,
        float(arrays["time_of_flight"][k]),
        tol=1e-9,
    )
    assert result.success
    np.testing.assert_allclose(result.final[7:13], arrays["final_costates"][k, :6], rtol=1e-4)
    assert abs(result.final_mass - arrays["final_state"][k, 6]) < 1e-6


def test_box_filling_in_the_time_optimal_case_solves_for_the_duration():
    """GTOC11 has no mass: the unknowns are the final costates (|l_v| fixed by H(tf) = 0) and
    the duration, so the starts fill the box with durations of their own, on H = 0 extremals."""
    generator = Generator("gtoc11")
    parts = [
        a
        for a, _ in generator.bundle(
            Bundle(0.0, 1.0, 48, start_box_fraction=1.0), np.random.default_rng(1)
        )
    ]
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    dr, dv = generator.box
    z = (arrays["initial_state"] - generator.problem.x0) / np.array([dr] * 3 + [dv] * 3)
    assert np.all(np.abs(z) <= 1.0)
    assert (np.linalg.svd(z - z.mean(0), compute_uv=False) / np.sqrt(len(z))).min() > 0.35
    durations = arrays["time_of_flight"]
    assert np.ptp(durations) > 1e-3 * generator.solution.time_of_flight
    np.testing.assert_allclose(arrays["time_to_go"][:, 0], durations, rtol=1e-6)
    z_full, ok = generator.integrate(
        arrays["final_costates"][:4],
        0.0,
        generator.solution.time_of_flight - arrays["time_to_go"][:4].astype(float),
    )
    assert ok.all()
    assert np.max(np.abs(generator.problem.evaluate(z_full)["hamiltonian"])) < 1e-9


def test_box_filling_needs_a_positive_fraction():
    with pytest.raises(ValueError, match="start_box_fraction"):
        Bundle(0.0, 1.0, 10, start_box_fraction=0.0)


def test_the_generator_box_is_the_initial_condition_preset():
    """bgoe keeps its own copy of the IC box and mass error (the expert layer does not import the
    wrappers); it must be the presets' values."""
    from spacegc_envs.expert.bgoe import IC_BOX_SI, IC_MASS_FRACTION
    from spacegc_envs.wrappers.presets import get_presets

    for name, (dr, dv) in IC_BOX_SI.items():
        preset = get_presets(name).initial_conditions
        assert (dr, dv) == (preset.position_error_m, preset.velocity_error_m_s)
        mass = IC_MASS_FRACTION[name]
        assert (preset.mass_error_fraction or 0.0) == (mass or 0.0)
        assert (mass is None) == (not get_scenario(name).has_mass)


def test_bundles_holding_the_hamiltonian_end_every_trajectory_at_the_nominal_h(tmp_path):
    """hold_hamiltonian: each perturbed final costate is corrected so that H is the nominal's,
    and H stays there along the whole backward integration (the trajectories are extremals of
    one autonomous problem), where the free bundle's H spreads by about 1e-2 relative on 67P."""
    generator = Generator("67p")
    nominal = np.concatenate([generator.solution.final_state, generator.solution.final_costates])
    h_nominal = float(
        generator.problem.evaluate(nominal, generator.solution.epsilon)["hamiltonian"]
    )
    free = generator.perturbed_final_costates(2e-3, 16, np.random.default_rng(0))
    held = generator.with_nominal_hamiltonian(free)
    assert not np.isnan(held).any()
    np.testing.assert_array_equal(held[:, :3], free[:, :3])  # only l_v moves
    assert np.all(held[:, 6] == 0.0)  # free final mass
    z_free, ok_free = generator.integrate(free, generator.solution.time_of_flight)
    z_held, ok_held = generator.integrate(held, generator.solution.time_of_flight)
    assert ok_free.all() and ok_held.all()
    eps = generator.solution.epsilon
    h_free = generator.problem.evaluate(z_free, eps)["hamiltonian"]
    h_held = generator.problem.evaluate(z_held, eps)["hamiltonian"]
    assert np.max(np.abs(h_free - h_nominal)) > 1e-3 * abs(h_nominal)
    assert np.max(np.abs(h_held - h_nominal)) < 1e-6 * abs(h_nominal)
    # Through generate: the manifest records the key, every stored H is the nominal's.
    bundles = (Bundle(1e-3, 1.0, 12, hold_hamiltonian=True),)
    manifest = generate("67p", tmp_path, bundles=bundles, seed=0, progress=False)
    assert manifest["bundles"][0]["hold_hamiltonian"] is True
    stored = load_arrays(tmp_path)["hamiltonian"]
    assert len(stored) == 12 and np.max(np.abs(stored - h_nominal)) < 1e-6 * abs(h_nominal)
    with pytest.raises(ValueError, match="time-optimal"):
        Generator("gtoc11").with_nominal_hamiltonian(np.zeros((1, 6)))
    with pytest.raises(ValueError, match="box-filling"):
        Bundle(0.0, 1.0, 4, start_box_fraction=1.0, hold_hamiltonian=True)
