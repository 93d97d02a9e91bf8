"""Behavioural cloning of a SIREN G&CNET from backward-generated optimal examples (BGOE).

    python baselines/bc.py --scenario psyche --out runs/bc          # the committed recipe
    python baselines/bc.py --scenario all --out runs/bc             # every case, one after another
    python baselines/bc.py --quick                                  # small data, few epochs

Each case's training is configuration, committed in ``baselines/bc_recipes/<scenario>.json``
(``--recipe FILE`` uses another): the BGOE bundles (costate perturbation size, time of flight as a
factor of the nominal one, trajectory count), the network, the loss, the optimiser and the epochs.
``--count``, ``--epochs``, ``--lr``, ``--seed`` and ``--data`` override single entries (the card
records the recipe as it was run). Writes under ``./runs`` by default (``runs/`` is git-ignored):
``gcnet.npz`` (for ``spacegc-envs evaluate --policy gcnet:PATH``) and ``card.json``, its model card
(command, git commit, seeds, data sizes, samples seen, wall time, machine and the nominal result
flown inside the dynamics); with ``--scenario all`` one subdirectory per case. ``--quick`` runs
the whole pipeline (data, training, one integrated episode) in about half a minute on a 2-core CPU.

The examples come from our own indirect solutions (``spacegc_envs.expert``): ``--data DIR`` reuses
a dataset made by ``spacegc-envs generate``, otherwise one is generated with the recipe's bundles
into ``OUT/bgoe_data`` (replaced on a re-run, reusable with ``--data``). The bundles are made about
the scenario's stored nominal extremal, or, with ``data.aim_point_fraction`` f (Earth-Mars), about
the extremal that stops f c_r inside the event sphere (``spacegc_envs.expert.aim_point``: it
crosses the sphere slower than the nominal, leaving the network a margin under c_v), and with
``data.thrust_fraction`` f (the mass cases) about the extremal planned for f times the maximum
thrust (``spacegc_envs.expert.thrust_margin``: planned with thrust in reserve for outages; on
Psyche it did not pay, docs/benchmarks.md, session 17).
The network is the paper's BC G&CNET (3 x 32 sine hidden layers, tanh output, the environments'
action meaning). Its inputs are standardised with the training data's per-component mean and
standard deviation, and that affine map is folded into the first layer's weights and biases when
the network is saved: the saved network *is* the plain :class:`~spacegc_envs.gcnet.GCNet`, so
torch, heyoka and numpy evaluate the same function (tests/test_bc.py checks it to 1e-12).

Loss, per sample (weights from the recipe): ``w_t (throttle - throttle*)^2 + w_c (1 - cos(d, u*))
+ w_n (|d| - 1)^2``. The first two terms are the paper's (it prints the cosine term with a typo:
see docs/deviations.md). The third keeps the direction output d near unit norm: the environments'
coast rule (spacegc_envs/control.py) fades the thrust out as |d| approaches eps = 0.05, and a
network trained on the cosine alone leaves |d| free (measured: it fell to 0.128 on Psyche's path,
where the rule took 2.9 % of the thrust and the landing missed c_v). Adam, 80/20 split, batch
4096; the learning rate follows the recipe's schedule ("plateau": the paper's x 0.9 after 10
epochs without validation improvement; "cosine": cosine annealing from ``lr`` to ``lr_final``).
The weights of the best validation epoch are kept.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.expert.aim_point import aim_inside_sphere
from spacegc_envs.expert.bgoe import Bundle, generate, read_manifest, torch_dataset
from spacegc_envs.expert.solutions import Solution, load_solution
from spacegc_envs.expert.thrust_margin import with_thrust_margin
from spacegc_envs.gcnet import GCNet, save_gcnet
from spacegc_envs.scenarios import ENV_IDS, get_scenario, resolve_scenario_name

ROOT = Path(__file__).resolve().parents[1]
RECIPES = Path(__file__).resolve().parent / "bc_recipes"
# Seeds below this are the training scripts' (spacegc_envs.evaluation.protocol.TRAINING_SEED_LIMIT);
# the benchmark's seeds lie above it.
TRAINING_SEED_LIMIT = 2**30
QUICK = {"count": 200, "epochs": 20}
SCHEDULES = ("plateau", "cosine", "constant")
# The paper's BC, nominal (for the cards' comparison).
PAPER_BC_NOMINAL = {
    "gtoc11": {"time_of_flight_yr": 4.4946, "velocity_error_m_s": 386.0, "residual_percent": 0.30},
    "earth_mars": {"time_of_flight_d": 329.30, "final_mass_fraction": 0.6488, "converged": False},
    "psyche": {
        "time_of_flight_h": 0.787306,
        "final_mass_fraction": 0.958558,
        "residual_percent": 0.22,
        "position_error_m": 1431.0,
        "velocity_error_m_s": 22.7,
    },
    "67p": {
        "time_of_flight_h": 15.4617,
        "final_mass_fraction": 0.998006,
        "position_error_m": 102.0,
        "velocity_error_m_s": 0.119,
        "converged": False,
    },
}


# ------------------------------------------------------------------------------------- recipes
def recipe_path(scenario: str) -> Path:
    return RECIPES / f"{resolve_scenario_name(scenario)}.json"


def load_recipe(source: str | Path) -> dict:
    """A validated recipe: a scenario name or id (its committed recipe) or a JSON file."""
    path = Path(source)
    if not (path.suffix == ".json" and path.is_file()):
        path = recipe_path(str(source))
    recipe = json.loads(path.read_text())
    recipe["scenario"] = resolve_scenario_name(recipe["scenario"])
    for section in ("data", "network", "loss", "training"):
        if not isinstance(recipe.get(section), dict):
            raise ValueError(f"{path}: the recipe has no [{section}] table")
    data, training = recipe["data"], recipe["training"]
    bundles = [
        Bundle(
            float(b["perturbation"]),
            float(b["tf_factor"]),
            int(b["count"]),
            float(b.get("initial_mass_fraction", 1.0)),
            None if b.get("start_box_fraction") is None else float(b["start_box_fraction"]),
            bool(b.get("hold_hamiltonian", False)),
        )
        for b in data["bundles"]
    ]
    for b in data["bundles"]:
        unknown = set(b) - {
            "perturbation",
            "tf_factor",
            "count",
            "initial_mass_fraction",
            "start_box_fraction",
            "hold_hamiltonian",
        }
        if unknown:
            raise ValueError(f"{path}: unknown bundle keys {sorted(unknown)}")
    if not bundles:
        raise ValueError(f"{path}: data.bundles is empty")
    aim = data.get("aim_point_fraction")
    if aim is not None:
        scenario = get_scenario(recipe["scenario"])
        if not (isinstance(aim, float) and 0.0 < aim < 1.0):
            raise ValueError(f"{path}: data.aim_point_fraction must lie in (0, 1), got {aim!r}")
        if scenario.target_motion == "fixed":
            raise ValueError(
                f"{path}: data.aim_point_fraction is for a moving target's fixed-time "
                f"rendezvous (Earth-Mars), not {scenario.name!r}"
            )
    margin = data.get("thrust_fraction")
    if margin is not None:
        number = isinstance(margin, int | float) and not isinstance(margin, bool)
        if not (number and 0.0 < margin <= 1.0):
            raise ValueError(f"{path}: data.thrust_fraction must lie in (0, 1], got {margin!r}")
        if get_scenario(recipe["scenario"]).objective != "mass":
            raise ValueError(
                f"{path}: data.thrust_fraction is for the mass-optimal cases (a throttle to "
                f"hold in reserve), not the time-optimal {recipe['scenario']!r}"
            )
    data["bundles"] = [asdict(b) for b in bundles]
    for where, key in ((data, "seed"), (training, "seed")):
        if not (isinstance(where[key], int) and 0 <= where[key] < TRAINING_SEED_LIMIT):
            raise ValueError(f"{path}: seed {where[key]!r} is not in [0, 2**30) (training seeds)")
    if training.get("schedule", "plateau") not in SCHEDULES:
        raise ValueError(f"{path}: training.schedule must be one of {SCHEDULES}")
    network_of(recipe)  # validates the architecture
    recipe["source"] = str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
    return recipe


def network_of(recipe: dict) -> GCNet:
    scenario = get_scenario(recipe["scenario"])
    n_inputs, n_outputs = (7, 4) if scenario.objective == "mass" else (6, 3)
    spec = recipe["network"]
    clock = spec.get("time_input", False)
    if not isinstance(clock, bool):
        raise ValueError(f"network.time_input must be true or false, got {clock!r}")
    return GCNet(
        n_inputs + int(clock),
        n_outputs,
        tuple(spec.get("hidden_sizes", (32, 32, 32))),
        spec.get("hidden_activation", "sine"),
        spec.get("output_activation", "tanh"),
        float(spec.get("sine_frequency", 30.0)),
        clock,
    )


def with_clock(dataset, scenario: str):
    """``dataset`` with the clock network's last input appended to its states: the time flown on
    the nominal extremal's schedule when the sample's time to go is left, tf - t_go
    (non-dimensional; tf is the time of flight of the extremal the BGOE bundles are made about,
    ``load_solution(scenario)``, so the nominal start has the clock 0 as in the environment). A
    bundle's trajectory with tf_factor f < 1 that starts in the initial-condition box is then a
    flight that starts (1 - f) tf late: examples a clock network learns lateness from."""
    tf = load_solution(scenario).time_of_flight
    clock = (tf - dataset.time_to_go.double()).float()[:, None]
    dataset.states = torch.cat([dataset.states, clock], dim=1)
    return dataset


# ----------------------------------------------------------------------------- loss, training
def bc_loss(
    outputs: torch.Tensor,
    targets: torch.Tensor,
    fuel_optimal: bool,
    weights: dict | None = None,
    pre_activation: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per-sample mean of w_t (throttle - throttle*)^2 + w_c (1 - cos(d, u*)) + w_n (|d| - 1)^2.

    ``weights``: ``throttle``, ``cosine`` (default 1) and ``direction_norm`` (default 0: the
    paper's loss). With ``switching_scale`` (targets (throttle, direction, S), 5 columns, and the
    throttle output's ``pre_activation`` q given) the throttle term is instead w_t (q + S / s)^2,
    s = ``switching_std``: the network regresses the switching function in units of its spread,
    -s q = S (see :func:`train` for the scaling that makes it the throttle law). With
    ``smoothing_scale`` s0 (targets with S) the throttle's target is (1 - tanh(S / s0)) / 2:
    Pontryagin's bang-bang law smoothed over |S| < s0, whose half-way point is S = 0 exactly.
    """
    weights = weights or {}
    if fuel_optimal:
        if weights.get("switching_scale"):
            fitted = pre_activation[:, 0] + targets[:, 4] / weights["switching_std"]
            loss = weights.get("throttle", 1.0) * fitted**2
        else:
            if weights.get("smoothing_scale"):
                target = 0.5 * (1.0 - torch.tanh(targets[:, 4] / weights["smoothing_scale"]))
            else:
                target = targets[:, 0]
            throttle = 0.5 * (outputs[:, 0] + 1.0)
            loss = weights.get("throttle", 1.0) * (throttle - target) ** 2
        direction, target_direction = outputs[:, 1:4], targets[:, 1:4]
    else:
        loss = torch.zeros(outputs.shape[0], dtype=outputs.dtype)
        direction, target_direction = outputs, targets
    cosine = torch.nn.functional.cosine_similarity(direction, target_direction, dim=1)
    loss = loss + weights.get("cosine", 1.0) * (1.0 - cosine)
    w_norm = weights.get("direction_norm", 0.0)
    if w_norm:
        loss = loss + w_norm * (direction.norm(dim=1) - 1.0) ** 2
    return loss.mean()


def loss_weights(recipe: dict) -> dict:
    spec = recipe["loss"]
    weights = {
        "throttle": float(spec.get("throttle_weight", 1.0)),
        "cosine": float(spec.get("cosine_weight", 1.0)),
        "direction_norm": float(spec.get("direction_norm_weight", 0.0)),
    }
    target = throttle_target(recipe)
    if target == "switching":
        weights["switching_scale"] = float(spec["switching_scale"])
    elif target == "smoothed":
        weights["smoothing_scale"] = float(spec["smoothing_scale"])
    return weights


# loss.throttle_target: the cloned throttle ("throttle", the paper's), the switching function
# regressed ("switching", with switching_scale), or the bang-bang law smoothed over |S| <
# smoothing_scale ("smoothed"). A step target fitted by a smooth network moves the switch where
# the switching function crosses zero slowly: 67P's burns ended 100-160 s early (session 13).
_THROTTLE_TARGETS = {
    "throttle": None,
    "switching": "switching_scale",
    "smoothed": "smoothing_scale",
}


def throttle_target(recipe: dict) -> str:
    """The recipe's ``loss.throttle_target``, checked with its scale."""
    target = recipe["loss"].get("throttle_target", "throttle")
    if target not in _THROTTLE_TARGETS:
        raise ValueError(
            f"loss.throttle_target must be one of {sorted(_THROTTLE_TARGETS)}, got {target!r}"
        )
    scale = _THROTTLE_TARGETS[target]
    if scale is not None and not float(recipe["loss"].get(scale, 0.0)) > 0.0:
        raise ValueError(f"loss.throttle_target {target!r} needs loss.{scale} > 0")
    return target


def uses_switching(recipe: dict) -> bool:
    """Whether the recipe's throttle target needs the switching function in the data."""
    return throttle_target(recipe) != "throttle"


def epoch_batches(train_indices: torch.Tensor, batch_size: int):
    """One epoch's shuffled minibatches of ``train_indices``, as index tensors.

    The same batches, from the same draws of torch's global generator, as a shuffling
    ``DataLoader`` over the training subset gives (it draws a base seed, then its sampler's seed),
    without its per-sample indexing and collation, which cost most of a quick run's time.
    """
    torch.empty((), dtype=torch.int64).random_()  # the DataLoader's base seed (unused here)
    generator = torch.Generator()
    generator.manual_seed(int(torch.empty((), dtype=torch.int64).random_().item()))
    order = torch.randperm(len(train_indices), generator=generator)
    return train_indices[order].split(batch_size)


def input_statistics(states: torch.Tensor, enabled: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per-component mean and standard deviation of the inputs (0 and 1 when disabled)."""
    n = states.shape[1]
    if not enabled:
        return np.zeros(n), np.ones(n)
    x = states.double()
    mean = x.mean(dim=0).numpy()
    std = x.std(dim=0).numpy()
    return mean, np.where(std > 0, std, 1.0)


def fold_input_normalisation(
    network: GCNet, flat: np.ndarray, mean: np.ndarray, std: np.ndarray
) -> np.ndarray:
    """The flat parameters of ``x -> net((x - mean) / std)`` as a plain network of the same
    architecture: W_0' = W_0 / std (per input column), b_0' = b_0 - W_0 (mean / std)."""
    flat = network.validate_parameters(flat).copy()
    n_in, n_out = network.layer_shapes[0]
    weights = flat[: n_in * n_out].reshape(n_out, n_in)
    bias = flat[n_in * n_out : n_in * n_out + n_out]
    new_bias = bias - weights @ (mean / std)
    flat[: n_in * n_out] = (weights / std[None, :]).ravel()
    flat[n_in * n_out : n_in * n_out + n_out] = new_bias
    return flat


def unfold_input_normalisation(
    network: GCNet, flat: np.ndarray, mean: np.ndarray, std: np.ndarray
) -> np.ndarray:
    """The inverse of :func:`fold_input_normalisation`: the parameters of the network on
    standardised inputs, W_0 = W_0' std, b_0 = b_0' + W_0' mean (to fine-tune a saved network in
    the coordinates it was trained in)."""
    flat = network.validate_parameters(flat).copy()
    n_in, n_out = network.layer_shapes[0]
    weights = flat[: n_in * n_out].reshape(n_out, n_in)
    bias = flat[n_in * n_out : n_in * n_out + n_out]
    flat[n_in * n_out : n_in * n_out + n_out] = bias + weights @ mean
    flat[: n_in * n_out] = (weights * std[None, :]).ravel()
    return flat


def input_noise(recipe: dict, n_inputs: int, std: np.ndarray) -> torch.Tensor | None:
    """Half-widths of the training-input noise in standardised units, or None without one.

    ``training.input_noise`` = ``{"position_m": dr, "velocity_m_s": dv, "fraction": f}``: a
    fraction f of each batch sees its positions and velocities moved by errors uniform in
    +-dr, +-dv per component (the orbit-determination wrapper's law) and keeps the expert's
    label at the true state. The network learns the action of the state it is in from a noisy
    estimate of it, which is what it must do under orbit-determination errors; BC on exact
    states alone learns a function that the paper's OD errors (25 m on Psyche, where the late
    descent's examples are metres apart) already take outside its data.
    """
    spec = recipe["training"].get("input_noise")
    if not spec:
        return None
    scenario = get_scenario(recipe["scenario"])
    units = scenario.units
    dr = float(spec.get("position_m", 0.0)) / units.length_m
    dv = float(spec.get("velocity_m_s", 0.0)) / units.velocity_m_s
    if not (dr >= 0 and dv >= 0 and 0 < float(spec.get("fraction", 0.5)) <= 1):
        raise ValueError(f"training.input_noise must have sizes >= 0 and 0 < fraction <= 1: {spec}")
    half_width = np.zeros(n_inputs)
    half_width[:3], half_width[3:6] = dr, dv
    return torch.from_numpy(half_width / std).float()


def perturb_inputs(inputs: torch.Tensor, half_width: torch.Tensor, fraction: float) -> torch.Tensor:
    """``inputs`` with uniform errors of ``half_width`` on a random ``fraction`` of the rows."""
    errors = (2.0 * torch.rand(inputs.shape) - 1.0) * half_width
    rows = (torch.rand(inputs.shape[0], 1) < fraction).float()
    return inputs + rows * errors


def train(
    dataset,
    network: GCNet,
    recipe: dict,
    log=print,
    initial: np.ndarray | None = None,
    statistics: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """Train on ``dataset`` by ``recipe``; returns the folded flat parameters and a summary.

    ``initial``: start from these (folded, as saved) parameters instead of a fresh network, and
    ``statistics``: standardise the inputs with this (mean, std), e.g. those of the card of the
    network being fine-tuned, instead of the training data's."""
    spec = recipe["training"]
    seed, epochs = int(spec["seed"]), int(spec["epochs"])
    lr, batch_size = float(spec["lr"]), int(spec.get("batch_size", 4096))
    schedule = spec.get("schedule", "plateau")
    torch.manual_seed(seed)
    n_valid = max(1, round(len(dataset) * float(spec.get("validation_fraction", 0.2))))
    # The split of torch.utils.data.random_split with this generator.
    indices = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(seed))
    train_indices, valid_indices = indices[: len(dataset) - n_valid], indices[-n_valid:]
    if statistics is None:
        mean, std = input_statistics(
            dataset.states[train_indices], recipe["network"].get("input_normalisation", True)
        )
    else:
        mean, std = (np.asarray(a, dtype=float) for a in statistics)
    if initial is None:
        start_parameters = network.initial_parameters(seed)
    else:
        start_parameters = unfold_input_normalisation(network, initial, mean, std)
    module = network.torch_module(start_parameters).float()
    states = ((dataset.states.double() - torch.from_numpy(mean)) / torch.from_numpy(std)).float()
    targets = dataset.targets
    valid_x, valid_y = states[valid_indices], targets[valid_indices]
    optimizer = torch.optim.Adam(
        module.parameters(), lr=lr, weight_decay=float(spec.get("weight_decay", 0.0))
    )
    if schedule == "plateau":
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer,
            factor=float(spec.get("plateau_factor", 0.9)),
            patience=int(spec.get("plateau_patience", 10)),
        )
    elif schedule == "cosine":
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=epochs, eta_min=float(spec.get("lr_final", 0.0))
        )
    else:
        scheduler = None
    fuel = network.n_outputs == 4
    weights = loss_weights(recipe)
    target_name = throttle_target(recipe)
    if target_name != "throttle" and (not fuel or targets.shape[1] != 5):
        raise ValueError(
            f"loss.throttle_target {target_name!r} needs a mass case and targets with the "
            "switching function (torch_dataset(..., with_switching=True))"
        )
    switching = target_name == "switching"
    if switching:
        weights["switching_std"] = float(targets[train_indices, 4].double().std())
        body = module[:-1]  # the network up to its output tanh

    def batch_loss(inputs: torch.Tensor, batch_targets: torch.Tensor) -> torch.Tensor:
        if switching:  # the throttle term needs the output layer's pre-activation
            pre = body(inputs)
            return bc_loss(torch.tanh(pre), batch_targets, fuel, weights, pre)
        return bc_loss(module(inputs), batch_targets, fuel, weights)

    noise = input_noise(recipe, dataset.states.shape[1], std)
    noise_fraction = float(spec.get("input_noise", {}).get("fraction", 0.5))
    best, best_epoch, best_state = float("inf"), -1, None
    history = []
    start = time.perf_counter()
    for epoch in range(epochs):
        module.train()
        for batch in epoch_batches(train_indices, batch_size):
            optimizer.zero_grad()
            inputs = states[batch]
            if noise is not None:
                inputs = perturb_inputs(inputs, noise, noise_fraction)
            loss = batch_loss(inputs, targets[batch])
            loss.backward()
            optimizer.step()
        with torch.no_grad():
            valid = float(batch_loss(valid_x, valid_y))
        if schedule == "plateau":
            scheduler.step(valid)
        elif scheduler is not None:
            scheduler.step()
        if valid < best:
            best, best_epoch = valid, epoch
            best_state = [p.detach().clone() for p in module.parameters()]
        history.append(valid)
        if epoch % max(1, epochs // 10) == 0 or epoch == epochs - 1:
            log(
                f"epoch {epoch:5d}  validation loss {valid:.3e}  "
                f"lr {optimizer.param_groups[0]['lr']:.2e}  ({time.perf_counter() - start:.0f} s)"
            )
    if switching:
        # The regression -s q = S becomes the throttle law: the output layer's throttle row is
        # scaled by s / sigma, so that p = -S_fit / sigma and (tanh(p) + 1) / 2 is bang-bang
        # smoothed over |S| < sigma, switching on the zero set of the smooth fit S_fit.
        gain = weights["switching_std"] / weights["switching_scale"]
        best_state[-2][0] *= gain
        best_state[-1][0] *= gain
    raw = np.concatenate([p.double().numpy().ravel() for p in best_state])
    return {
        "parameters": fold_input_normalisation(network, raw, mean, std),
        "best_validation_loss": best,
        "best_epoch": best_epoch,
        "epochs": epochs,
        "training_samples": len(train_indices),
        "validation_samples": int(n_valid),
        "samples_seen": len(train_indices) * epochs,
        "input_mean": mean.tolist(),
        "input_std": std.tolist(),
        "final_lr": float(optimizer.param_groups[0]["lr"]),
        "training_wall_s": time.perf_counter() - start,
    }


def combined_dataset(original, arrays: dict, share: float):
    """The original examples plus the relabelled ones, repeated to make up ``share`` of them."""

    class Combined(torch.utils.data.Dataset):
        def __init__(self, states, targets) -> None:
            self.states, self.targets = states, targets

        def __len__(self) -> int:
            return int(self.states.shape[0])

        def __getitem__(self, index):
            return self.states[index], self.targets[index]

    if not len(arrays["state"]):
        return original
    n = original.states.shape[1]
    if n == arrays["state"].shape[-1] + 1:  # a clock network's inputs: the time flown appended
        if "clock" not in arrays or len(arrays["clock"]) != len(arrays["state"]):
            raise ValueError("the relabelled examples have no clock for a clock network")
        arrays = {
            **arrays,
            "state": np.concatenate([arrays["state"], arrays["clock"][..., None]], axis=-1),
        }
    states = torch.from_numpy(arrays["state"].reshape(-1, n).astype(np.float32))
    direction = torch.from_numpy(arrays["direction"].reshape(-1, 3).astype(np.float32))
    if original.targets.shape[1] == 3:  # time-optimal: the direction only
        targets = direction
    else:
        throttle = torch.from_numpy(arrays["throttle"].reshape(-1, 1).astype(np.float32))
        targets = torch.cat([throttle, direction], dim=1)
        if original.targets.shape[1] == 5:  # with the switching function
            if "switching" not in arrays:
                raise ValueError("the relabelled examples have no switching function")
            switching = torch.from_numpy(arrays["switching"].reshape(-1, 1).astype(np.float32))
            targets = torch.cat([targets, switching], dim=1)
    repeats = max(1, round(share / (1.0 - share) * len(original) / len(states)))
    return Combined(
        torch.cat([original.states, states.repeat(repeats, 1)]),
        torch.cat([original.targets, targets.repeat(repeats, 1)]),
    )


# ------------------------------------------------------------------------------- evaluation
def fly_nominal(scenario: str, network: GCNet, parameters: np.ndarray) -> dict:
    """The nominal episode with the network inside the dynamics (integrated mode), scored as the
    benchmark's nominal kind: errors, convergence and the optimality residual against the
    scenario's reference optimum (``reference_*``, at the target) and against the reference
    extremal where it crosses the event (spacegc_envs.evaluation.reference)."""
    from spacegc_envs.envs.spacecraft_env import SPHERE_EVENT_SLACK

    env_id = ENV_IDS[scenario]
    env = gym.make(
        env_id, control_mode="integrated", network=network, network_parameters=parameters
    )
    env.reset(seed=0)
    start = time.perf_counter()
    while True:
        *_, terminated, truncated, info = env.step(env.unwrapped.network_action())
        if terminated or truncated:
            break
    s = env.unwrapped.scenario
    e_r, e_v = float(info["position_error_m"]), float(info["velocity_error_m_s"])
    tof, m_f = float(info["time_of_flight_s"]), float(info["final_mass_fraction"])
    converged_r = e_r <= s.convergence_position_m * (1.0 + SPHERE_EVENT_SLACK)
    result = {
        "control_mode": "integrated",
        "outcome": info["outcome"],
        "time_of_flight_s": tof,
        "position_error_m": e_r,
        "velocity_error_m_s": e_v,
        "final_mass_fraction": m_f,
        "converged_position": bool(converged_r),
        "converged": bool(converged_r and e_v <= s.convergence_velocity_m_s),
        "convergence_position_m": s.convergence_position_m,
        "convergence_velocity_m_s": s.convergence_velocity_m_s,
        "flight_wall_s": time.perf_counter() - start,
    }
    result.update(residuals(scenario, tof, m_f))
    env.close()
    return result


def residuals(scenario: str, tof: float, m_f: float) -> dict:
    from spacegc_envs.evaluation.reference import reference_episode

    s = get_scenario(scenario)
    at_event = reference_episode(ENV_IDS[scenario], at_event=True)
    if s.objective == "time":
        ref, ref_event, value = s.reference_time_of_flight_s, at_event["time_of_flight_s"], tof

        def residual(r):
            return 100.0 * (value - r) / r
    else:
        ref, ref_event, value = (
            s.reference_final_mass_fraction,
            at_event["final_mass_fraction"],
            m_f,
        )

        def residual(r):
            return 100.0 * (r - value) / r

    key = "time_of_flight_s" if s.objective == "time" else "final_mass_fraction"
    return {
        "residual_percent": residual(ref),
        "residual_reference": {key: ref, "source": "Scenario.reference_* (at the target)"},
        "residual_at_event_percent": residual(ref_event),
        "reference_at_event": {
            k: at_event[k]
            for k in (
                "time_of_flight_s",
                "final_mass_fraction",
                "position_error_m",
                "velocity_error_m_s",
            )
        },
    }


# ------------------------------------------------------------------------------------- cards
def git_commit(training_code=("baselines/bc.py", "baselines/bc_recipes")) -> dict:
    """The commit, and whether ``training_code`` (paths under the repository) differed from it."""

    def run(*args):
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, check=False
        ).stdout.strip()

    mine = list(training_code)
    return {
        "commit": run("rev-parse", "HEAD") or None,
        # Whether the training code differed from that commit when it ran.
        "training_code_modified": bool(run("status", "--porcelain", "--", *mine)),
    }


def machine() -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
    }


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def data_summary(directory: Path) -> dict:
    manifest = read_manifest(directory)
    trajectories = sum(c["rows"] for c in manifest["chunks"])
    return {
        "trajectories": trajectories,
        "samples_per_trajectory": manifest["samples"],
        "sample_times": manifest.get("sample_times", "even"),
        "box_scale": manifest.get("box_scale", 1.0),
        "state_control_pairs": trajectories * manifest["samples"],
        "seed": manifest["seed"],
        "bundles": manifest["bundles"],
    }


# -------------------------------------------------------------------------------------- main
def recipe_solution(recipe: dict) -> Solution:
    """The extremal the recipe's BGOE bundles are made about: the scenario's nominal; with
    ``data.aim_point_fraction`` f the one that stops f c_r inside the event sphere
    (:func:`spacegc_envs.expert.aim_point.aim_inside_sphere`); with ``data.thrust_fraction`` f
    the one planned for f T_max (:func:`spacegc_envs.expert.thrust_margin.with_thrust_margin`)."""
    solution = load_solution(recipe["scenario"])
    fraction = recipe["data"].get("aim_point_fraction")
    if fraction is not None:
        solution = aim_inside_sphere(solution, fraction)
    margin = recipe["data"].get("thrust_fraction")
    return solution if margin is None else with_thrust_margin(solution, float(margin))


def generate_recipe_data(recipe: dict, directory: Path) -> Path:
    """Write the recipe's BGOE dataset to ``directory`` (beside a run's other outputs, reusable
    with ``--data``; an earlier one there is replaced) and return it."""
    shutil.rmtree(directory, ignore_errors=True)
    data = recipe["data"]
    generate(
        recipe_solution(recipe),
        directory,
        bundles=tuple(Bundle(**b) for b in data["bundles"]),
        seed=data["seed"],
        progress=False,
        samples=int(data.get("samples", 100)),
        jitter=bool(data.get("jitter", False)),
        box_scale=float(data.get("box_scale", 1.0)),
    )
    return directory


def run_case(
    recipe: dict,
    out: Path,
    data: Path | None,
    command: str,
    log=print,
    relabelled: Path | None = None,
    relabelled_share: float = 0.1,
) -> dict:
    scenario = recipe["scenario"]
    start = time.perf_counter()
    provenance = git_commit()
    if data is None:
        data = generate_recipe_data(recipe, Path(out) / "bgoe_data")
    data_wall = time.perf_counter() - start
    dataset = torch_dataset(data, with_switching=uses_switching(recipe))
    log(f"{scenario}: {len(dataset)} state-control samples from {data} ({data_wall:.1f} s)")
    network = network_of(recipe)
    if network.time_input:
        if relabelled is not None:
            raise ValueError(
                "--relabelled with a clock network: fine-tune it with baselines/dagger.py, whose "
                "relabelled examples keep their clock"
            )
        dataset = with_clock(dataset, scenario)
    n_relabelled = 0
    if relabelled is not None:
        with np.load(relabelled) as extra:
            arrays = {
                k: extra[k] for k in ("state", "throttle", "direction", "switching") if k in extra
            }
        dataset = combined_dataset(dataset, arrays, relabelled_share)
        n_relabelled = len(arrays["state"])
        log(
            f"with {len(arrays['state'])} relabelled examples ({relabelled}): {len(dataset)} samples"
        )
    trained = train(dataset, network, recipe, log=log)
    flat = trained.pop("parameters")
    out.mkdir(parents=True, exist_ok=True)
    npz = out / "gcnet.npz"
    save_gcnet(npz, network, flat, {"trained_with": "BC", "scenario": scenario})
    nominal = fly_nominal(scenario, network, flat)
    total = time.perf_counter() - start
    card = {
        "format": "spacegc-envs policy card",
        "format_version": 1,
        "method": "bc",
        "scenario": scenario,
        "env_id": ENV_IDS[scenario],
        "network_file": npz.name,
        "sha256": sha256(npz),
        "architecture": asdict(network),
        "n_parameters": network.n_parameters,
        "command": command,
        "git": provenance,
        "recipe": recipe,
        "seeds": {"data": recipe["data"]["seed"], "training": recipe["training"]["seed"]},
        "data": data_summary(data),
        "relabelled": None
        if relabelled is None
        else {"file": str(relabelled), "examples": n_relabelled, "share": relabelled_share},
        "training": trained,
        "wall_time_s": {"data": data_wall, "training": trained["training_wall_s"], "total": total},
        "machine": machine(),
        "nominal": nominal,
        "paper_bc_nominal": PAPER_BC_NOMINAL[scenario],
        "input_normalisation": "standardised by the training inputs' mean and std, folded into "
        "the first layer (the saved network is a plain GCNet on the raw observation)",
    }
    (out / "card.json").write_text(json.dumps(card, indent=1) + "\n")
    log(
        f"best validation loss {trained['best_validation_loss']:.3e}; integrated episode: "
        f"{nominal['outcome']}, t = {nominal['time_of_flight_s'] / 3600:.4f} h, "
        f"e_r = {nominal['position_error_m']:.4g} m, e_v = {nominal['velocity_error_m_s']:.4g} m/s, "
        f"m_f/m0 = {nominal['final_mass_fraction']:.6f}, converged {nominal['converged']}, "
        f"residual {nominal['residual_percent']:.3f} % (at the event "
        f"{nominal['residual_at_event_percent']:.3f} %); saved {npz} ({total:.0f} s)"
    )
    return card


def ship(
    run_dir: Path, method: str = "bc", target: Path | None = None, extra: dict | None = None
) -> Path:
    """Copy a trained run (``gcnet.npz`` + ``card.json``) into spacegc_envs/policies/ as
    ``<method>_<scenario>.npz`` and ``.json``; checks the card's sha256 first. ``run_dir`` may
    also be a card file itself (a checkpoint's ``update_NNNNN.json``), its network beside it."""
    run_dir = Path(run_dir)
    card_path = run_dir if run_dir.suffix == ".json" else run_dir / "card.json"
    run_dir = card_path.parent
    card = json.loads(card_path.read_text())
    if card["method"] != method:
        raise ValueError(f"{card_path} is a {card['method']!r} card, not {method!r}")
    npz = run_dir / card["network_file"]
    if sha256(npz) != card["sha256"]:
        raise ValueError(f"{npz}: sha256 does not match {card_path}")
    stem = f"{method}_{card['scenario']}"
    target = ROOT / "spacegc_envs" / "policies" if target is None else Path(target)
    (target / f"{stem}.npz").write_bytes(npz.read_bytes())
    card["network_file"] = f"{stem}.npz"
    card.update(extra or {})  # e.g. how the shipped network was chosen among candidates
    (target / f"{stem}.json").write_text(json.dumps(card, indent=1) + "\n")
    return target / f"{stem}.npz"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario",
        default="psyche",
        help="scenario name or env id (gtoc11, earth_mars, psyche, 67p), or 'all'",
    )
    parser.add_argument("--recipe", type=Path, default=None, help="a recipe JSON file")
    parser.add_argument("--data", type=Path, default=None, help="an existing BGOE dataset")
    parser.add_argument(
        "--relabelled",
        type=Path,
        default=None,
        help="relabelled.npz of baselines/dagger.py: its examples join the BGOE data",
    )
    parser.add_argument(
        "--relabelled-share",
        type=float,
        default=0.1,
        help="the relabelled examples' share of each epoch (repeated to make it up)",
    )
    parser.add_argument("--count", type=int, default=None, help="trajectories per bundle")
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--lr", type=float, default=None)
    parser.add_argument("--seed", type=int, default=None, help="data and training seed")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/bc"),
        help="output directory (default runs/bc; runs/ is git-ignored)",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (default 1: on a shared 2-core machine two threads ran 75x slower)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK['count']} trajectories per bundle, {QUICK['epochs']} epochs",
    )
    parser.add_argument(
        "--ship",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="copy a trained run (gcnet.npz, card.json) into spacegc_envs/policies/ and exit",
    )
    args = parser.parse_args(argv)
    if args.ship is not None:
        print(f"shipped {ship(args.ship)}")
        return
    torch.set_num_threads(max(1, args.threads))
    argv = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "baselines/bc.py", *map(str, argv)])
    if args.scenario == "all":
        if args.recipe is not None or args.data is not None:
            parser.error("--recipe and --data name one case: use them with one --scenario")
        cases = [(load_recipe(name), args.out / name) for name in ENV_IDS]
    else:
        try:
            recipe = load_recipe(args.recipe or args.scenario)
        except (ValueError, FileNotFoundError) as error:
            parser.error(str(error))
        cases = [(recipe, args.out)]
    if args.quick:
        args.count = args.count or QUICK["count"]
        args.epochs = args.epochs or QUICK["epochs"]
    for recipe, out in cases:
        if args.count is not None:
            for bundle in recipe["data"]["bundles"]:
                bundle["count"] = args.count
        if args.epochs is not None:
            recipe["training"]["epochs"] = args.epochs
        if args.lr is not None:
            recipe["training"]["lr"] = args.lr
        if args.seed is not None:
            if not 0 <= args.seed < TRAINING_SEED_LIMIT:
                parser.error("--seed must lie in [0, 2**30) (the training seeds)")
            recipe["data"]["seed"] = recipe["training"]["seed"] = args.seed
        run_case(
            recipe,
            out,
            args.data,
            command,
            relabelled=args.relabelled,
            relabelled_share=args.relabelled_share,
        )


if __name__ == "__main__":
    main()
