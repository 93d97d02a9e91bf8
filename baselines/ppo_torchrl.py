"""PPO (TorchRL) on a SpaceGC environment in integrated-policy mode, on the batched vector env.

    python baselines/ppo_torchrl.py --env SpaceGC/Psyche-v0 --iterations 200 --out runs/psyche
    python baselines/ppo_torchrl.py --quick        # a few iterations, to check the pipeline

The same algorithm as ``baselines/ppo_sb3.py``, written with TorchRL's components: the actor's
mean is the paper's RL G&CNET (3 x 32 softplus, tanh output; its layers are
:meth:`GCNet.torch_module`, so its ``parameters()`` are the flat layout the environments take),
with a state-independent Gaussian exploration (initial std 0.1); the critic is a separate 64 x 64
tanh network; ``ClipPPOLoss`` (clip 0.2) with GAE (gamma 0.99, lambda 0.95), Adam at 3e-4, 10
epochs per batch of about 25 episodes. The environments are ``--n-envs`` lanes of one heyoka batch
integrator (``gymnasium.make_vec``, wrapped by TorchRL's ``GymWrapper``), and before every batch
the actor's weights are loaded into them (``call("set_network_parameters", w)``, no
recompilation), so they integrate exactly the network being trained and only the exploration
perturbation is held over each step. Sampled actions are clipped to the action box on the way to
the environment (the stored action, and its log-probability, stay unclipped, as in SB3).

Writes ``gcnet.npz`` (the trained network, for ``spacegc-envs evaluate --policy gcnet:PATH``)
to ``--out`` (default under ``./runs``, which git ignores).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import (
    Compose,
    GymWrapper,
    RewardSum,
    Transform,
    TransformedEnv,
    VecNorm,
)
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.gcnet import GCNet, flat_parameters, save_gcnet


class ClipActionToBox(Transform):
    """Clip the action sent to the environment to [-1, 1]; the rollout keeps the sampled one."""

    def __init__(self) -> None:
        super().__init__(in_keys_inv=["action"], out_keys_inv=["action"])

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        return action.clamp(-1.0, 1.0)


class GaussianHead(nn.Module):
    """``(loc, scale)``: the G&CNET's tanh output as the mean, a learned state-independent std."""

    def __init__(self, mean_network: nn.Module, n_actions: int, initial_std: float) -> None:
        super().__init__()
        self.mean_network = mean_network
        self.log_std = nn.Parameter(torch.full((n_actions,), math.log(initial_std)))

    def forward(self, observation: torch.Tensor):
        loc = self.mean_network(observation)
        return loc, self.log_std.exp().expand_as(loc)


def make_env(env_id: str, n_envs: int, seed: int) -> TransformedEnv:
    warnings.filterwarnings("ignore", message="Support of VecNormV2 for containers")
    vector = gym.make_vec(
        env_id,
        num_envs=n_envs,
        control_mode="integrated",
        autoreset_mode=AutoresetMode.DISABLED,  # TorchRL resets finished lanes itself
    )
    # Episode returns are summed raw (RewardSum), then the learner's rewards are normalised by
    # running statistics (the mass objective's are in m/s, and a Lambert penalty can reach 1e5),
    # as SB3's baseline does with VecNormalize. Observations are not normalised: the network
    # inside the dynamics sees the raw non-dimensional state, so the actor must too.
    env = TransformedEnv(
        GymWrapper(vector),
        Compose(
            ClipActionToBox(),
            RewardSum(),
            VecNorm(in_keys=["reward"], new_api=True, reduce_batch_dims=True),
        ),
    )
    env.set_seed(seed)
    return env


def vector_env_of(env: TransformedEnv):
    """The batched vector env under the TorchRL wrappers (for ``call``)."""
    return env.base_env._env


def make_agent(n_inputs: int, n_actions: int, action_spec):
    network = GCNet.for_rl(n_inputs, n_actions)
    mean_network = network.torch_module().float()
    head = GaussianHead(mean_network, n_actions, initial_std=0.1)
    actor = ProbabilisticActor(
        TensorDictModule(head, in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=action_spec,
        in_keys=["loc", "scale"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    critic = ValueOperator(
        nn.Sequential(
            nn.Linear(n_inputs, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1)
        ),
        in_keys=["observation"],
    )
    return network, mean_network, actor, critic


def train(env_id: str, iterations: int, n_envs: int, seed: int, episodes_per_batch: int = 25):
    """Train; ``(network, mean_network, env, weights_synced_per_batch, seconds, returns)``."""
    torch.manual_seed(seed)
    env = make_env(env_id, n_envs, seed)
    scenario = vector_env_of(env).envs[0].unwrapped.scenario
    n_inputs = env.observation_spec["observation"].shape[-1]
    n_actions = env.action_spec.shape[-1]
    network, mean_network, actor, critic = make_agent(n_inputs, n_actions, env.action_spec)
    with torch.no_grad():
        actor(env.reset())  # materialises the modules on a real tensordict

    steps_per_episode = max(
        1, round(scenario.reference_time_of_flight_s / scenario.action_interval_s)
    )
    frames_per_batch = max(n_envs * 8, episodes_per_batch * steps_per_episode)
    frames_per_batch -= frames_per_batch % n_envs
    synced: list[np.ndarray] = []

    def sync_weights_into_envs() -> None:
        synced.append(flat_parameters(mean_network))
        vector_env_of(env).call("set_network_parameters", synced[-1])

    collector = Collector(
        env,
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * iterations,
        split_trajs=False,
        auto_register_policy_transforms=False,
        # Runs before every batch: the environments fly the actor as it is now.
        pre_collect_hook=sync_weights_into_envs,
    )
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0)
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-4)
    minibatch = min(256, frames_per_batch)

    start = time.perf_counter()
    returns = []
    for batch in collector:
        batch = batch.reshape(-1) if batch.batch_dims > 1 else batch
        done = batch["next", "done"].squeeze(-1)
        if done.any():
            returns.append(float(batch["next", "episode_reward"][done].mean()))
        for _ in range(10):
            with torch.no_grad():
                advantage(batch)
            for index in torch.randperm(batch.numel()).split(minibatch):
                losses = loss(batch[index])
                total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optimizer.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optimizer.step()
        collector.update_policy_weights_()
    seconds = time.perf_counter() - start
    collector.shutdown()
    sync_weights_into_envs()  # leave the environments flying the trained network
    return network, mean_network, env, synced, seconds, returns


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SpaceGC/Psyche-v0")
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/ppo_torchrl"),
        help="output directory (default runs/ppo_torchrl; runs/ is git-ignored)",
    )
    parser.add_argument("--quick", action="store_true", help="3 small iterations")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    iterations = 3 if args.quick else args.iterations
    network, mean_network, _, _, elapsed, returns = train(
        args.env, iterations, args.n_envs, args.seed, episodes_per_batch=2 if args.quick else 25
    )

    args.out.mkdir(parents=True, exist_ok=True)
    weights = flat_parameters(mean_network)
    save_gcnet(
        args.out / "gcnet.npz",
        network,
        weights,
        {"trained_with": "TorchRL PPO", "env": args.env, "iterations": iterations},
    )

    # One deterministic episode of the trained network, integrated in the dynamics.
    check = gym.make(args.env, control_mode="integrated", network_parameters=weights)
    check.reset(seed=args.seed)
    while True:
        *_, terminated, truncated, info = check.step(check.unwrapped.network_action())
        if terminated or truncated:
            break
    print(
        f"{args.env}: {iterations} iterations in {elapsed:.1f} s ("
        + (
            f"mean return of the episodes that ended in the latest batch with any: {returns[-1]:.4g}"
            if returns
            else "no episode ended"
        )
        + "); "
        f"deterministic episode: {info['outcome']}, e_r = {info['position_error_m']:.4g} m, "
        f"e_v = {info['velocity_error_m_s']:.4g} m/s, m_f/m0 = {info['final_mass_fraction']:.4f}; "
        f"saved {args.out / 'gcnet.npz'}"
    )


if __name__ == "__main__":
    main()
