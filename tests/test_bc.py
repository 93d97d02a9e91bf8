"""baselines/bc.py: the committed recipes, the folded input normalisation, the loss, a quick run."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import heyoka as hy
import numpy as np
import pytest

from spacegc_envs.gcnet import GCNet, load_gcnet
from spacegc_envs.scenarios import ENV_IDS, get_scenario

torch = pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "baselines" / "bc.py"


@pytest.fixture(scope="module")
def bc():
    spec = importlib.util.spec_from_file_location("_bc_under_test", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("scenario", sorted(ENV_IDS))
def test_every_case_has_a_recipe_that_loads(bc, scenario):
    recipe = bc.load_recipe(scenario)
    assert recipe["scenario"] == scenario
    assert recipe["source"] == f"baselines/bc_recipes/{scenario}.json"
    assert recipe["data"]["bundles"] and all(b["count"] >= 1 for b in recipe["data"]["bundles"])
    net = bc.network_of(recipe)
    assert (net.n_inputs, net.n_outputs) == ((6, 3) if scenario == "gtoc11" else (7, 4))
    # The paper's 3 x 32 SIREN; 67P's recipe is 3 x 64, which landed closest (its recipe's notes).
    width = 64 if scenario == "67p" else 32
    assert net.hidden_sizes == (width,) * 3 and net.hidden_activation == "sine"
    # Seeds are training seeds (below the protocol's splits).
    from spacegc_envs.evaluation.protocol import TRAINING_SEED_LIMIT

    assert bc.TRAINING_SEED_LIMIT == TRAINING_SEED_LIMIT
    assert recipe["data"]["seed"] < TRAINING_SEED_LIMIT > recipe["training"]["seed"]
    # An env id names the same recipe.
    assert bc.load_recipe(ENV_IDS[scenario])["data"] == recipe["data"]


def test_a_bad_recipe_is_refused(bc, tmp_path):
    recipe = json.loads((ROOT / "baselines" / "bc_recipes" / "psyche.json").read_text())
    recipe["training"]["seed"] = 2**30
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(recipe))
    with pytest.raises(ValueError, match="2\\*\\*30"):
        bc.load_recipe(path)
    with pytest.raises(ValueError, match="scenario"):
        bc.load_recipe("jupiter")


def test_folded_normalisation_is_the_same_function_in_torch_heyoka_and_numpy(bc):
    net = GCNet.for_bc(7, 4)
    rng = np.random.default_rng(1)
    raw_parameters = net.initial_parameters(seed=2)
    mean = rng.normal(size=7)
    std = rng.uniform(0.01, 2.0, size=7)
    inputs = mean + std * rng.normal(size=(32, 7))
    with torch.no_grad():
        expected = net.torch_module(raw_parameters)(torch.as_tensor((inputs - mean) / std))
    folded = bc.fold_input_normalisation(net, raw_parameters, mean, std)
    ours = net.numpy_forward(inputs, folded)
    variables = hy.make_vars(*[f"x{i}" for i in range(7)])
    compiled = hy.cfunc(net.heyoka_outputs(variables), list(variables), compact_mode=True)
    via_heyoka = np.array([compiled(row, pars=folded) for row in inputs])
    with torch.no_grad():
        via_torch = net.torch_module(folded)(torch.as_tensor(inputs)).numpy()
    assert np.abs(ours).max() > 0.05
    np.testing.assert_allclose(ours, expected.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(via_heyoka, ours, rtol=0, atol=1e-12)
    np.testing.assert_allclose(via_torch, ours, rtol=0, atol=1e-12)


def test_loss_terms(bc):
    unit = torch.tensor([[0.0, 0.6, 0.8, 0.0]], dtype=torch.float64)  # throttle 0.5, |d| = 1
    target = torch.tensor([[0.5, 0.6, 0.8, 0.0]], dtype=torch.float64)
    weights = {"direction_norm": 1.0}
    assert float(bc.bc_loss(unit, target, True, weights)) == pytest.approx(0.0, abs=1e-15)
    short = unit * torch.tensor([1.0, 0.5, 0.5, 0.5], dtype=torch.float64)  # same cos, |d| = 0.5
    assert float(bc.bc_loss(short, target, True)) == pytest.approx(0.0, abs=1e-15)  # the paper's
    assert float(bc.bc_loss(short, target, True, weights)) == pytest.approx(0.25)
    # Time-optimal: no throttle; opposite direction costs 2.
    assert float(bc.bc_loss(-unit[:, 1:], target[:, 1:], False)) == pytest.approx(2.0)


def test_quick_run_writes_a_network_and_its_card(bc, tmp_path, capsys):
    bc.main(["--quick", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "integrated episode:" in out
    network, _, metadata = load_gcnet(tmp_path / "gcnet.npz")
    assert metadata["scenario"] == "psyche" and network.n_inputs == 7
    card = json.loads((tmp_path / "card.json").read_text())
    assert card["sha256"] == bc.sha256(tmp_path / "gcnet.npz")
    assert card["command"].startswith("python baselines/bc.py --quick")
    assert card["recipe"]["training"]["epochs"] == bc.QUICK["epochs"]
    assert card["training"]["samples_seen"] == card["training"]["training_samples"] * 20
    assert (
        card["data"]["trajectories"] == len(card["recipe"]["data"]["bundles"]) * bc.QUICK["count"]
    )
    nominal = card["nominal"]
    assert nominal["control_mode"] == "integrated" and nominal["outcome"]
    for key in ("time_of_flight_s", "position_error_m", "velocity_error_m_s", "residual_percent"):
        assert np.isfinite(nominal[key])
    assert card["git"]["commit"] is None or len(card["git"]["commit"]) == 40
    # Shipping copies both files under the method's name and keeps the checksum valid.
    shipped = bc.ship(tmp_path, target=tmp_path)
    assert shipped.name == "bc_psyche.npz"
    shipped_card = json.loads((tmp_path / "bc_psyche.json").read_text())
    assert shipped_card["network_file"] == "bc_psyche.npz"
    assert shipped_card["sha256"] == bc.sha256(shipped)


def test_training_seeds_stay_below_the_protocol_splits(bc, tmp_path):
    with pytest.raises(SystemExit):
        bc.main(["--seed", str(2**30), "--quick", "--out", str(tmp_path)])


def test_jittered_bgoe_samples_lie_in_their_slots_on_the_trajectory(tmp_path):
    """The recipes' jittered sample times: each interior sample within its own slot, the start and
    tf kept, and the states consistent with those times (finite differences of the position match
    the velocity as closely as on the even grid)."""
    from spacegc_envs.expert.bgoe import Bundle, generate, load_arrays

    errors = {}
    for jitter in (False, True):
        out = tmp_path / str(jitter)
        manifest = generate("psyche", out, bundles=(Bundle(5e-5, 1.0, 16),), jitter=jitter)
        assert manifest["sample_times"] == ("jittered" if jitter else "even")
        arrays = load_arrays(out)
        tof = arrays["time_of_flight"][:, None]
        elapsed = tof - arrays["time_to_go"].astype(float)
        slot = elapsed / tof * 99
        assert np.all(np.abs(slot - np.arange(100)) <= 0.5 + 1e-4)
        assert np.all(np.diff(elapsed, axis=1) > 0) and np.all(arrays["time_to_go"][:, -1] == 0)
        np.testing.assert_allclose(elapsed[:, 0], 0.0, atol=1e-6)
        if jitter:
            assert np.abs(slot - np.arange(100)).max() > 0.3
        state = arrays["state"].astype(float)
        dt = np.diff(elapsed, axis=1)[..., None]
        velocity = np.diff(state[:, :, :3], axis=1) / dt
        mean = 0.5 * (state[:, 1:, 3:6] + state[:, :-1, 3:6])
        errors[jitter] = np.abs(velocity - mean).max() / np.abs(mean).max()
    assert errors[True] < 4 * errors[False] < 0.1, errors


def test_input_noise_moves_a_fraction_of_the_rows_within_the_orbit_determination_law(bc):
    """training.input_noise: the half-widths in standardised units (SI / unit / std), applied to
    about the given fraction of the rows, each component within its half-width, mass untouched."""
    import torch

    from spacegc_envs.scenarios import PSYCHE

    recipe = bc.load_recipe("psyche")
    # The committed Psyche recipe trains on the OD preset's law; without the key, no noise.
    law = {"position_m": 25.0, "velocity_m_s": 1.0, "fraction": 0.5}
    assert recipe["training"].pop("input_noise") == law
    assert bc.input_noise(recipe, 7, np.ones(7)) is None
    recipe["training"]["input_noise"] = law
    std = np.array([0.2, 0.1, 0.01, 0.2, 0.1, 0.03, 0.01])
    half_width = bc.input_noise(recipe, 7, std).numpy()
    units = PSYCHE.units
    expected = np.array([25.0 / units.length_m] * 3 + [1.0 / units.velocity_m_s] * 3 + [0.0]) / std
    np.testing.assert_allclose(half_width, expected, rtol=1e-6)
    torch.manual_seed(0)
    inputs = torch.zeros(20_000, 7)
    moved = bc.perturb_inputs(inputs, torch.from_numpy(half_width).float(), 0.5)
    changed = (moved != 0).any(dim=1).float().mean().item()
    assert 0.47 < changed < 0.53
    assert torch.all(moved.abs() <= torch.from_numpy(half_width).float() * (1 + 1e-6))
    assert torch.all(moved[:, 6] == 0)
    recipe["training"]["input_noise"]["fraction"] = 0.0
    with pytest.raises(ValueError, match="input_noise"):
        bc.input_noise(recipe, 7, std)


def test_switching_target_makes_a_throttle_law_switching_on_the_fitted_zero_set(bc):
    """Trained on S = a . x (a known plane), the saved network's throttle is
    (tanh(-S_fit / sigma) + 1) / 2: 1/2 on the plane, full thrust where S < -3 sigma, off where
    S > 3 sigma; the stored switching function agrees with the stored throttle's side."""

    class Planar(torch.utils.data.Dataset):
        def __init__(self) -> None:
            rng = np.random.default_rng(0)
            x = rng.uniform(-1.0, 1.0, size=(4096, 7))
            s = 0.3 * x[:, 0] - 0.2 * x[:, 1] + 0.05
            direction = np.tile([0.0, 0.0, 1.0], (len(x), 1))
            throttle = (s < 0).astype(float)
            self.states = torch.from_numpy(x).float()
            self.targets = torch.from_numpy(np.column_stack([throttle, direction, s])).float()

        def __len__(self) -> int:
            return len(self.states)

    recipe = json.loads((ROOT / "baselines" / "bc_recipes" / "psyche.json").read_text())
    sigma = 3e-2
    recipe["loss"].update({"throttle_target": "switching", "switching_scale": sigma})
    recipe["network"].update({"hidden_activation": "tanh", "hidden_sizes": [16]})
    recipe["training"].update({"epochs": 60, "lr": 1e-2, "lr_final": 1e-4, "batch_size": 512})
    network = bc.network_of(recipe)
    trained = bc.train(Planar(), network, recipe, log=lambda *_: None)
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.9, 0.9, size=(2000, 7))
    s = 0.3 * x[:, 0] - 0.2 * x[:, 1] + 0.05
    throttle = 0.5 * (network.numpy_forward(x, trained["parameters"])[:, 0] + 1.0)
    assert np.all(throttle[s < -5 * sigma] > 0.99) and np.all(throttle[s > 5 * sigma] < 0.01)
    # On the plane the smoothed law is half way: the fit's zero set is the plane to << sigma.
    near = np.abs(s) < 0.2 * sigma
    assert near.sum() > 5 and np.all(np.abs(throttle[near] - 0.5) < 0.25)
    # A mass-optimal recipe without a positive scale is refused.
    recipe["loss"]["switching_scale"] = 0.0
    with pytest.raises(ValueError, match="switching_scale"):
        bc.loss_weights(recipe)


def test_smoothed_target_is_the_bang_bang_law_smoothed_about_the_switching_zero(bc):
    """loss.throttle_target 'smoothed': the throttle's target is (1 - tanh(S / s0)) / 2, so that
    a loss on labels that are exactly that law is zero, the labels of the clone's usual throttle
    (a step) are not, and a scale that is not positive is refused."""
    recipe = json.loads((ROOT / "baselines" / "bc_recipes" / "67p.json").read_text())
    s0 = 2e-5
    recipe["loss"].update({"throttle_target": "smoothed", "smoothing_scale": s0})
    weights = bc.loss_weights(recipe)
    assert weights["smoothing_scale"] == s0 and bc.uses_switching(recipe)
    s = torch.linspace(-5 * s0, 5 * s0, 101, dtype=torch.float64)
    direction = torch.tensor([[0.0, 0.6, 0.8]], dtype=torch.float64).repeat(len(s), 1)
    smoothed = 0.5 * (1.0 - torch.tanh(s / s0))
    targets = torch.column_stack([(s < 0).double(), direction, s])
    outputs = torch.column_stack([2.0 * smoothed - 1.0, direction])
    assert float(bc.bc_loss(outputs, targets, True, weights)) == pytest.approx(0.0, abs=1e-15)
    step = torch.column_stack([2.0 * targets[:, 0] - 1.0, direction])
    assert float(bc.bc_loss(step, targets, True, weights)) > 1e-3
    # On S = 0 the target is half way: an output of 0 there costs nothing.
    at_zero = torch.tensor([[0.0, 0.0, 0.6, 0.8]], dtype=torch.float64)
    label = torch.tensor([[1.0, 0.0, 0.6, 0.8, 0.0]], dtype=torch.float64)
    assert float(bc.bc_loss(at_zero, label, True, weights)) == pytest.approx(0.0, abs=1e-15)
    recipe["loss"]["smoothing_scale"] = 0.0
    with pytest.raises(ValueError, match="smoothing_scale"):
        bc.loss_weights(recipe)
    recipe["loss"]["throttle_target"] = "sigmoid"
    with pytest.raises(ValueError, match="throttle_target"):
        bc.loss_weights(recipe)


def test_clock_input_is_the_schedules_time_of_flight(bc):
    recipe = bc.load_recipe("earth_mars")
    recipe["network"]["time_input"] = True
    net = bc.network_of(recipe)
    assert (net.n_inputs, net.time_input) == (8, True)
    recipe["network"]["time_input"] = "yes"
    with pytest.raises(ValueError, match="time_input must be true or false"):
        bc.network_of(recipe)

    # 67P: its BGOE bundles are made about an 11.4 h extremal, its scenario's reference is 13 h.
    from spacegc_envs.expert.solutions import load_solution

    tf = load_solution("67p").time_of_flight
    scenario = get_scenario("67p")
    assert abs(tf * scenario.units.time_s - scenario.reference_time_of_flight_s) > 3600

    class Samples:
        states = torch.zeros((3, 7))
        time_to_go = torch.tensor([tf, tf / 2, 0.0])

    clocked = bc.with_clock(Samples(), "67p")
    # The nominal start has the clock 0, as an episode's start has.
    np.testing.assert_allclose(clocked.states[:, 7].numpy(), [0.0, tf / 2, tf], atol=1e-5)
    assert torch.all(clocked.states[:, :7] == 0.0)


def test_the_earth_mars_clock_recipe_is_the_earth_mars_recipe_with_the_clock(bc):
    clock = bc.load_recipe(ROOT / "baselines" / "bc_recipes" / "earth_mars_clock.json")
    plain = bc.load_recipe("earth_mars")
    assert bc.network_of(clock).n_inputs == 8 and clock["network"].pop("time_input") is True
    for recipe in (clock, plain):
        del recipe["notes"], recipe["source"], recipe["network"]["notes"]
    assert clock == plain


def test_the_earth_mars_aim_recipe_is_the_clock_recipe_aimed_inside_the_sphere(bc):
    recipes = ROOT / "baselines" / "bc_recipes"
    aim = bc.load_recipe(recipes / "earth_mars_aim.json")
    clock = bc.load_recipe(recipes / "earth_mars_clock.json")
    assert aim["data"].pop("aim_point_fraction") == 0.6
    for recipe in (aim, clock):
        del recipe["notes"], recipe["source"]
    assert aim == clock
    # The bundles' extremal: the nominal without the key, the aimed one with it.
    assert bc.recipe_solution(clock).target_offset is None
    aim["data"]["aim_point_fraction"] = 0.6
    offset = bc.recipe_solution(aim).target_offset
    radius = get_scenario("earth_mars").event.radius_m / get_scenario("earth_mars").units.length_m
    assert np.linalg.norm(offset[:3]) == pytest.approx(0.6 * radius) and not offset[3:].any()


@pytest.mark.parametrize(
    ("key", "scenario", "value"),
    [
        ("aim_point_fraction", "earth_mars", 1.5),
        ("aim_point_fraction", "psyche", 0.5),  # a fixed target: no sphere to aim inside
        ("thrust_fraction", "psyche", 1.2),
        ("thrust_fraction", "psyche", 0),
        ("thrust_fraction", "gtoc11", 0.9),  # time-optimal: always full thrust
    ],
)
def test_a_data_option_the_recipe_cannot_have_is_refused(bc, tmp_path, key, scenario, value):
    recipe = json.loads((ROOT / "baselines" / "bc_recipes" / f"{scenario}.json").read_text())
    recipe["data"][key] = value
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(recipe))
    with pytest.raises(ValueError, match=key):
        bc.load_recipe(path)


def test_a_thrust_margin_recipe_makes_its_bundles_about_the_weaker_engine(bc, tmp_path):
    recipe = json.loads((ROOT / "baselines" / "bc_recipes" / "psyche.json").read_text())
    assert bc.recipe_solution(bc.load_recipe("psyche")).thrust_fraction == 1.0
    recipe["data"]["thrust_fraction"] = 0.9
    path = tmp_path / "margin.json"
    path.write_text(json.dumps(recipe))
    solution = bc.recipe_solution(bc.load_recipe(path))
    assert solution.thrust_fraction == 0.9 and solution.label.endswith("0.9 T_max")
