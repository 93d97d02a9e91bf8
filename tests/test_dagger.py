"""baselines/dagger.py: relabelling from visited states, the unfolded normalisation, a quick run.

The relabelling solver is checked against Bellman's principle of optimality, which it does not
use: the tail of an optimal trajectory is optimal, so the free-time extremal from a point of one
(reached by continuation from another extremal's point) must be that trajectory's own tail, with
its costates and its time to go.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from spacegc_envs.gcnet import GCNet, load_gcnet

torch = pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"_{name}_under_test", ROOT / "baselines" / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def dagger():
    return load("dagger.py")


def test_unfolding_inverts_the_folded_normalisation(dagger):
    bc = dagger.bc
    network = GCNet.for_bc(7, 4)
    rng = np.random.default_rng(3)
    raw = network.initial_parameters(1)
    mean, std = rng.normal(size=7), rng.uniform(0.1, 2.0, size=7)
    folded = bc.fold_input_normalisation(network, raw, mean, std)
    np.testing.assert_allclose(
        bc.unfold_input_normalisation(network, folded, mean, std), raw, rtol=1e-12, atol=1e-12
    )
    # And the unfolded network on standardised inputs is the folded one on raw inputs.
    x = rng.normal(size=(5, 7))
    np.testing.assert_allclose(
        network.numpy_forward((x - mean) / std, raw),
        network.numpy_forward(x, folded),
        rtol=1e-10,
        atol=1e-12,
    )


# Where the continuation starts: the nominal start (Psyche: 11 samples, the tail from the 5th),
# or for GTOC11's 4.6-year transfer the extremal's previous sample point (101 samples, the tail
# from the 41st; the straight path in state space between points months apart passes through
# states no extremal near it reaches, and dagger.py starts from the nearest known point too).
@pytest.mark.parametrize(
    ("scenario", "samples", "k", "from_index"), [("psyche", 11, 4, None), ("gtoc11", 101, 40, 39)]
)
def test_relabelling_from_a_point_of_an_extremal_gives_its_tail(
    dagger, scenario, samples, k, from_index
):
    from spacegc_envs.expert.shooting import Shooter
    from spacegc_envs.expert.solutions import load_solution

    solution = load_solution(scenario)  # mass-optimal (eps > 0) and time-optimal (no eps)
    problem, n = solution.problem, solution.problem.n
    shooter = Shooter(problem, free_time=True)
    # The free-time extremal from the nominal start, continued from the stored solution.
    start = (solution.initial_state, solution.initial_costates, solution.time_of_flight)
    whole = dagger.solve_from(shooter, start, solution.initial_state, solution.epsilon)
    assert whole is not None and whole.residual < 1e-9
    integrator = problem.integrator()
    arc = dagger.label_arc(
        problem, integrator, solution.initial_state, whole, samples, np.random.default_rng(0)
    )
    times, z, throttle, direction, _switching = arc
    assert times[0] == 0.0 and times[-1] == whole.tf and np.all(np.diff(times) > 0)
    assert np.all((throttle >= 0) & (throttle <= 1))
    np.testing.assert_allclose(np.linalg.norm(direction, axis=1), 1.0, rtol=1e-9)
    # The state at 40 % of the flight, reached by continuation from another point.
    if from_index is not None:
        start = (z[from_index, :n], z[from_index, n:], whole.tf - times[from_index])
    tail = dagger.solve_from(shooter, start, z[k, :n], solution.epsilon)
    assert tail is not None
    assert abs(tail.tf - (whole.tf - times[k])) < 1e-7 * whole.tf
    np.testing.assert_allclose(
        tail.costates0, z[k, n:], rtol=1e-5, atol=1e-7 * np.abs(z[k, n:]).max()
    )


def test_visited_states_include_the_start_and_stop_at_the_time_limit(dagger):
    units = SimpleNamespace(time_s=10.0)
    trajectory = np.arange(11.0)[:, None] * np.ones((1, 7))  # 11 states, 1 per 10 s
    run = SimpleNamespace(trajectory=trajectory, time_of_flight_s=100.0, kind="IC", seed=5)
    picked = dagger.visited_states(SimpleNamespace(results=[run]), 3, time_limit=6.0, units=units)
    # Steps 0, 3 and 6 (time limit 6 non-dimensional = 60 s = step 6).
    assert [p[2][0] for p in picked] == [0.0, 3.0, 6.0]
    assert all(p[:2] == ("IC", 5) for p in picked)


def test_fixed_time_relabelling_from_a_point_of_the_earth_mars_extremal_gives_its_tail(dagger):
    """Earth-Mars (Mars moves, T fixed): from the nominal extremal's state at elapsed time t,
    continued from its point one sample earlier, the fixed-time extremal lasting T - t to Mars'
    state at T has the nominal's costates there (Bellman's principle again)."""
    from spacegc_envs.expert.shooting import Shooter
    from spacegc_envs.expert.solutions import load_solution, propagate_solution

    solution = load_solution("earth_mars")
    problem, n, T = solution.problem, solution.problem.n, solution.time_of_flight
    shooter = Shooter(problem, final_target=problem.target_state(T))
    t, z = propagate_solution(solution, 101)
    k = 40
    start = (z[k - 1, :n], z[k - 1, n:], T - t[k - 1])
    tail = dagger.solve_from(shooter, start, z[k, :n], solution.epsilon, time_to_go=T - t[k])
    assert tail is not None and tail.residual < 1e-9
    assert tail.tf == pytest.approx(T - t[k], rel=1e-15)
    np.testing.assert_allclose(
        tail.costates0, z[k, n:], rtol=1e-5, atol=1e-7 * np.abs(z[k, n:]).max()
    )


def test_visited_states_with_the_action_interval_have_exact_elapsed_times(dagger):
    units = SimpleNamespace(time_s=10.0)
    trajectory = np.arange(12.0)[:, None] * np.ones((1, 7))  # 11 full 10 s steps, a short last
    run = SimpleNamespace(trajectory=trajectory, time_of_flight_s=104.0, kind="ZOH", seed=1)
    picked = dagger.visited_states(
        SimpleNamespace(results=[run]), 3, time_limit=20.0, units=units, step_s=10.0
    )
    # The short last step is never picked; elapsed times are k steps of 1 (non-dimensional).
    assert [(p[2][0], p[3]) for p in picked] == [(0.0, 0.0), (5.0, 5.0), (10.0, 10.0)]


def test_tube_states_lie_in_the_od_box_about_the_extremal_before_the_time_limit(dagger):
    from spacegc_envs.scenarios import get_scenario
    from spacegc_envs.wrappers.presets import get_preset

    units, od = get_scenario("psyche").units, get_preset("psyche", "OD")
    times = np.linspace(0.0, 10.0, 11)
    z = np.tile(np.arange(14.0), (11, 1)) + times[:, None]  # a made-up extremal, 7 + 7 columns
    picked = dagger.tube_states(times, z, 4.5, "psyche", 2.0, 300, np.random.default_rng(1))
    assert len(picked) == 300 and {p[:2] for p in picked} == {("tube", -1)}
    elapsed = np.array([p[3] for p in picked])
    assert set(elapsed) == {0.0, 1.0, 2.0, 3.0, 4.0}  # every sample time below 4.5, none after
    offset = np.array([p[2] for p in picked]) - z[elapsed.astype(int), :7]
    dr, dv = (
        2.0 * od.position_error_m / units.length_m,
        2.0 * od.velocity_error_m_s / units.velocity_m_s,
    )
    assert np.all(np.abs(offset[:, :3]) <= dr) and np.abs(offset[:, :3]).max() > 0.9 * dr
    assert np.all(np.abs(offset[:, 3:6]) <= dv) and np.abs(offset[:, 3:6]).max() > 0.9 * dv
    assert np.all(offset[:, 6] == 0.0)  # the mass is not displaced


def test_dagger_smallest_run(dagger, tmp_path, capsys):
    dagger.main(
        [
            "--rounds",
            "1",
            "--count",
            "20",
            "--epochs",
            "2",
            "--kinds",
            "EX",
            "--episodes",
            "1",
            "--states",
            "2",
            "--dev-samples",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    history = json.loads((tmp_path / "history.json").read_text())
    assert [entry["round"] for entry in history] == [0, 1]
    tally = history[1]["states"]
    assert tally["picked"] == 2
    assert tally["picked"] == sum(
        tally[k] for k in ("too_far", "failed", "below_surface", "solved")
    )
    # The EX episode starts at the nominal start: that state at least is relabelled.
    assert tally["solved"] >= 1 and history[1]["relabelled_examples"] == 100 * tally["solved"]
    network, parameters, _ = load_gcnet(tmp_path / "round_1" / "gcnet.npz")
    assert network.n_inputs == 7 and np.isfinite(parameters).all()
    card = json.loads((tmp_path / "round_1" / "card.json").read_text())
    assert (card["method"], card["variant"]) == ("bc", "bc+dagger") and card["nominal"]["outcome"]
    # The original examples were generated beside the run, with the --count the card records.
    manifest = json.loads((tmp_path / "bgoe_data" / "manifest.json").read_text())
    assert [b["accepted"] for b in manifest["bundles"]] == [20] * len(manifest["bundles"])
    assert all(b["count"] == 20 for b in card["recipe"]["data"]["bundles"])
    # A complete policy card (bc.py --ship copies it into the package), whose samples seen count
    # the shipped network's own training before the round's.
    policy_tests = importlib.util.spec_from_file_location(
        "_policy_tests", ROOT / "tests" / "test_policies.py"
    )
    card_keys = importlib.util.module_from_spec(policy_tests)
    policy_tests.loader.exec_module(card_keys)
    assert set(card_keys.CARD_KEYS) <= set(card)
    shipped = json.loads((ROOT / "spacegc_envs" / "policies" / "bc_psyche.json").read_text())
    start = shipped["training"]["samples_seen"]
    assert card["started_from"]["samples_seen"] == start > 0
    assert card["training"]["samples_seen"] == start + card["training"]["round_samples_seen"]
    assert card["data"]["relabelled_examples"] == history[1]["relabelled_examples"]
    assert "round 1:" in capsys.readouterr().out


def test_dagger_relabels_tube_states_without_flying(dagger, tmp_path):
    """--episodes 0 --tube-states N: no episode is flown (no flown rates), the N displaced points
    of the nominal are relabelled, and the round trains and scores as before."""
    options = "--rounds 1 --count 20 --epochs 1 --episodes 0 --tube-states 2 --tube-scale 0.5"
    dagger.main([*options.split(), "--dev-samples", "1", "--out", str(tmp_path)])
    entry = json.loads((tmp_path / "history.json").read_text())[1]
    assert entry["flown_training_seeds_x_percent"] == {} and entry["wall_s"]["fly"] < 1.0
    assert entry["states"]["picked"] == 2 and entry["states"]["solved"] >= 1
    assert entry["relabelled_examples"] == 100 * entry["states"]["solved"]


def test_dagger_refuses_a_round_with_nothing_to_relabel(dagger, tmp_path):
    with pytest.raises(SystemExit):
        dagger.main(["--episodes", "0", "--out", str(tmp_path)])


class ZeroExamples:
    """An original dataset of ``rows`` zero examples with ``inputs`` inputs (4 targets)."""

    def __init__(self, rows: int, inputs: int) -> None:
        self.states, self.targets = torch.zeros(rows, inputs), torch.zeros(rows, 4)

    def __len__(self):
        return len(self.states)


def relabelled_arrays() -> dict:
    """Two relabelled arcs of five examples each: states of ones, half throttle along +z."""
    return {
        "state": np.ones((2, 5, 7)),
        "throttle": np.full((2, 5), 0.5),
        "direction": np.tile([0.0, 0.0, 1.0], (2, 5, 1)),
    }


def test_relabelled_examples_make_up_their_share_of_the_epoch(dagger):
    bc = dagger.bc
    combined = bc.combined_dataset(ZeroExamples(1000, 7), relabelled_arrays(), 0.1)
    added = combined.states[1000:]
    # 10 relabelled rows repeated round(0.1 / 0.9 * 1000 / 10) = 11 times: 110 of 1110.
    assert len(combined) == 1110 and torch.all(added == 1.0)
    assert torch.all(combined.targets[1000:] == torch.tensor([0.5, 0.0, 0.0, 1.0]))
    empty = bc.combined_dataset(ZeroExamples(1000, 7), {"state": np.empty(0)}, 0.1)
    assert empty.states.shape[0] == 1000


@pytest.mark.parametrize("scenario", ["gtoc11", "psyche"])
def test_preset_starts_fill_the_initial_condition_box(dagger, scenario):
    from spacegc_envs.scenarios import get_scenario
    from spacegc_envs.wrappers.presets import get_preset

    s, preset = get_scenario(scenario), get_preset(scenario, "IC")
    u = s.units
    nominal = np.concatenate(
        [
            np.asarray(s.initial_position_m) / u.length_m,
            np.asarray(s.initial_velocity_m_s) / u.velocity_m_s,
            [1.0] if s.objective == "mass" else [],
        ]
    )
    starts = dagger.preset_starts(nominal, scenario, 400, np.random.default_rng(0))
    assert len(starts) == 400 and all(kind == "IC start" and t == 0 for kind, _, _, t in starts)
    offsets = np.array([state for _, _, state, _ in starts]) - nominal
    # In SI, per component: within the preset's half-widths, and reaching near their edges.
    half = [preset.position_error_m] * 3 + [preset.velocity_error_m_s] * 3
    scale = [u.length_m] * 3 + [u.velocity_m_s] * 3
    if s.objective == "mass":
        half.append(preset.mass_error_fraction)
        scale.append(1.0)
    reach = np.abs(offsets).max(axis=0) * np.array(scale) / np.array(half)
    assert np.all(reach <= 1.0) and np.all(reach > 0.98)


def test_relabelled_examples_of_a_clock_network_keep_their_clock(dagger):
    bc = dagger.bc
    arrays = {**relabelled_arrays(), "clock": np.tile(np.arange(5.0), (2, 1))}
    added = bc.combined_dataset(ZeroExamples(90, 8), arrays, 0.1).states[90:]
    assert added.shape == (10, 8) and torch.all(added[:, :7] == 1.0)
    np.testing.assert_array_equal(added[:, 7].numpy(), np.tile(np.arange(5.0), 2))
    with pytest.raises(ValueError, match="no clock"):
        bc.combined_dataset(ZeroExamples(90, 8), relabelled_arrays(), 0.1)


def test_dagger_smallest_run_of_an_earth_mars_clock_network(dagger, tmp_path):
    bc = dagger.bc
    recipe = ROOT / "baselines" / "bc_recipes" / "earth_mars_clock.json"
    start = tmp_path / "bc"
    bc.main(["--recipe", str(recipe), "--quick", "--out", str(start)])
    options = ["--episodes", "1", "--states", "2", "--dev-samples", "1", "--epochs", "1"]
    options += ["--count", "20", "--rounds", "1", "--kinds", "ZOH"]
    run = tmp_path / "dagger"
    dagger.main(
        [
            "--scenario",
            "earth_mars",
            "--init",
            str(start / "gcnet.npz"),
            *options,
            "--out",
            str(run),
        ]
    )
    history = json.loads((run / "history.json").read_text())
    assert history[1]["states"]["solved"] >= 1
    with np.load(run / "relabelled.npz") as relabelled:
        clock, states = relabelled["clock"], relabelled["state"]
    # The ZOH episode's first picked state is its start: its arc's clock runs from 0.
    assert clock.shape == states.shape[:-1] and clock[0] == 0.0 and np.all(np.diff(clock[:100]) > 0)
    network, _, _ = load_gcnet(run / "round_1" / "gcnet.npz")
    assert network.time_input and network.n_inputs == 8
