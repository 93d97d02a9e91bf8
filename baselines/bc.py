"""Behavioural cloning of a SIREN G&CNET from backward-generated optimal examples (BGOE).

    python baselines/bc.py --scenario psyche --count 5000 --epochs 300 --out runs/bc_psyche
    python baselines/bc.py --quick                         # small data, few epochs: the pipeline

Writes under ``./runs`` by default (``--out``; ``runs/`` is git-ignored). ``--quick`` runs the
whole pipeline (data, training, one integrated episode) in about half a minute on a 2-core CPU.

The examples come from our own indirect solutions (``spacegc_envs.expert``): ``--data DIR`` reuses
a dataset made by ``spacegc-envs generate``, otherwise one is generated (``--count`` trajectories
per bundle). The network is the paper's BC G&CNET (3 x 32 sine hidden layers, tanh output, the
environments' action meaning), trained with Adam (lr 5e-5, batch 4096, 80/20 split, learning rate
x 0.9 after 10 epochs without validation improvement) on the loss
``(throttle - throttle*)^2 + (1 - cos(u, u*))`` (the paper prints the cosine term with a typo:
see docs/deviations.md).
The trained network is saved for ``spacegc-envs evaluate --policy gcnet:PATH`` and flown once
inside the dynamics (integrated mode) from the nominal start.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.expert.bgoe import DEFAULT_BUNDLES, generate, torch_dataset
from spacegc_envs.expert.solutions import load_solution
from spacegc_envs.gcnet import GCNet, save_gcnet

ENV_IDS = {
    "gtoc11": "SpaceGC/GTOC11-v0",
    "earth_mars": "SpaceGC/EarthMars-v0",
    "psyche": "SpaceGC/Psyche-v0",
    "67p": "SpaceGC/67P-v0",
}


def bc_loss(outputs: torch.Tensor, targets: torch.Tensor, fuel_optimal: bool) -> torch.Tensor:
    """Throttle squared error plus 1 - cos between the thrust directions (per-sample mean)."""
    if fuel_optimal:
        throttle = 0.5 * (outputs[:, 0] + 1.0)
        throttle_error = (throttle - targets[:, 0]) ** 2
        direction, target_direction = outputs[:, 1:], targets[:, 1:]
    else:
        throttle_error = torch.zeros(outputs.shape[0], dtype=outputs.dtype)
        direction, target_direction = outputs, targets
    cosine = torch.nn.functional.cosine_similarity(direction, target_direction, dim=1)
    return (throttle_error + 1.0 - cosine).mean()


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


def train(dataset, network: GCNet, epochs: int, lr: float, batch_size: int, seed: int):
    torch.manual_seed(seed)
    module = network.torch_module(network.initial_parameters(seed)).float()
    n_valid = max(1, len(dataset) // 5)
    # The 80/20 split of torch.utils.data.random_split with this generator.
    indices = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(seed))
    train_indices, valid_indices = (
        indices[: len(dataset) - n_valid],
        indices[len(dataset) - n_valid :],
    )
    states, targets = dataset.states, dataset.targets
    valid_x, valid_y = states[valid_indices], targets[valid_indices]
    optimizer = torch.optim.Adam(module.parameters(), lr=lr)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=0.9, patience=10)
    fuel = network.n_outputs == 4
    best, best_state = float("inf"), None
    for epoch in range(epochs):
        for batch in epoch_batches(train_indices, batch_size):
            optimizer.zero_grad()
            loss = bc_loss(module(states[batch]), targets[batch], fuel)
            loss.backward()
            optimizer.step()
        with torch.no_grad():
            valid = float(bc_loss(module(valid_x), valid_y, fuel))
        scheduler.step(valid)
        if valid < best:
            best, best_state = valid, [p.detach().clone() for p in module.parameters()]
        if epoch % max(1, epochs // 10) == 0 or epoch == epochs - 1:
            print(
                f"epoch {epoch:5d}  validation loss {valid:.3e}  lr {optimizer.param_groups[0]['lr']:.2e}"
            )
    flat = np.concatenate([p.double().numpy().ravel() for p in best_state])
    return flat, best


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="psyche", choices=sorted(ENV_IDS))
    parser.add_argument("--data", type=Path, default=None, help="an existing BGOE dataset")
    parser.add_argument("--count", type=int, default=5000, help="trajectories per bundle")
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--lr", type=float, default=5e-5)
    parser.add_argument("--batch-size", type=int, default=4096)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/bc"),
        help="output directory (default runs/bc; runs/ is git-ignored)",
    )
    parser.add_argument(
        "--quick", action="store_true", help="200 trajectories per bundle, 20 epochs"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.count, args.epochs, args.lr = 200, 20, 1e-3

    start = time.perf_counter()
    data = args.data
    if data is None:
        data = Path(tempfile.mkdtemp(prefix="bgoe_"))
        bundles = tuple(replace(b, count=args.count) for b in DEFAULT_BUNDLES[args.scenario])
        generate(
            load_solution(args.scenario), data, bundles=bundles, seed=args.seed, progress=False
        )
    dataset = torch_dataset(data)
    print(f"{len(dataset)} state-control samples from {data} ({time.perf_counter() - start:.1f} s)")

    env = gym.make(ENV_IDS[args.scenario])
    network = GCNet.for_bc(env.observation_space.shape[0], env.action_space.shape[0])
    flat, best = train(dataset, network, args.epochs, args.lr, args.batch_size, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    save_gcnet(
        args.out / "gcnet.npz", network, flat, {"trained_with": "BC", "scenario": args.scenario}
    )

    flown = gym.make(
        ENV_IDS[args.scenario], control_mode="integrated", network=network, network_parameters=flat
    )
    flown.reset(seed=0)
    while True:
        *_, terminated, truncated, info = flown.step(flown.unwrapped.network_action())
        if terminated or truncated:
            break
    reference = env.unwrapped.scenario.reference_final_mass_fraction
    print(
        f"best validation loss {best:.3e}; integrated episode: {info['outcome']}, "
        f"t = {info['time_of_flight_s'] / 3600:.4f} h, e_r = {info['position_error_m']:.4g} m, "
        f"e_v = {info['velocity_error_m_s']:.4g} m/s, m_f/m0 = {info['final_mass_fraction']:.6f} "
        f"(optimum {reference}); saved {args.out / 'gcnet.npz'}"
    )


if __name__ == "__main__":
    main()
