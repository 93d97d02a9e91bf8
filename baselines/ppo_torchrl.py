"""PPO (TorchRL) on a SpaceGC environment in integrated-policy mode, on the batched vector env.

    python baselines/ppo_torchrl.py --env SpaceGC/Psyche-v0 --initial-conditions IC --seed 0 \\
        --iterations 4000 --checkpoint-every 100 --out runs/ppo_torchrl/psyche_ic_s0
    python baselines/ppo_torchrl.py --quick        # a few iterations, to check the pipeline

The same algorithm as ``baselines/ppo_sb3.py``, written with TorchRL's components, and aligned
with it choice by choice so that the two compare on the same seeds:

======================== ===================================================================
actor                    the paper's RL G&CNET (3 x 32 softplus, tanh output; its layers are
                         :meth:`GCNet.torch_module`, so ``parameters()`` is the flat layout the
                         environments take) or ``--init``'s network; a state-independent
                         Gaussian exploration (initial std 0.1)
critic                   a separate 64 x 64 softplus network
initialisation           SB3's: orthogonal, gain sqrt(2) for hidden layers, 0.01 for the
                         action mean's layer, 1 for the value's; biases 0
rewards                  scaled as SB3's ``VecNormalize`` scales them: divided by the running
                         std of the discounted return, clipped to +-10 (:class:`ReturnScaledReward`)
advantages               GAE (gamma 0.99, lambda 0.95) once per batch, normalised per minibatch
loss                     ``ClipPPOLoss``, clip 0.2, squared-error value loss x 0.5, no entropy
optimiser                Adam (eps 1e-5) at 3e-4, 10 epochs of minibatches of 256, gradient
                         norm clipped at 0.5
batch                    about 25 episodes (the reference time of flight over the action
                         interval), ``--n-envs`` lanes
======================== ===================================================================

The lanes are one heyoka batch integrator (``gymnasium.make_vec``, wrapped by TorchRL's
``GymWrapper``); before every batch the actor's weights are loaded into them
(``call("set_network_parameters", w)``, no recompilation), so they integrate exactly the network
being trained and only the exploration perturbation is held over each step. Sampled actions are
clipped to the action box on the way to the environment (the stored action and its
log-probability stay unclipped, as in SB3). ``--initial-conditions IC`` draws every episode's
start from the case's IC preset, as the paper's RL does. ``--init`` (a BC network's SIREN layers,
say) makes the lanes integrate that architecture, and ``--clock`` a clock network, as in
``ppo_sb3.py``. ``--control-mode zoh`` (and ``--action-interval-s``) hold the sampled actions over
each step instead, as in ``ppo_sb3.py``.

Writes ``gcnet.npz`` with its model card ``card.json`` (method "ppo"), ``curve.json`` (the format
of ``baselines/ppo_sb3.py``'s, for ``baselines/learning_curves.py``) and, with
``--checkpoint-every``, ``checkpoints/update_NNNNN.{npz,json}``, to ``--out`` (default under
``./runs``, which git ignores). Checkpoint N is written after the update on batch N (SB3's is
written before the update on rollout N: it is the actor that flew that rollout).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import sys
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
from torchrl.envs import Compose, GymWrapper, Transform, TransformedEnv
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ppo_sb3 import (
    PolicyCard,
    add_recipe_arguments,
    curve_line,
    curve_point,
    load_actor,
    training_env_options,
    uncertainty_wrappers,
)

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.gcnet import GCNet, flat_parameters


class ClipActionToBox(Transform):
    """Clip the action sent to the environment to [-1, 1]; the rollout keeps the sampled one."""

    def __init__(self) -> None:
        super().__init__(in_keys_inv=["action"], out_keys_inv=["action"])

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        return action.clamp(-1.0, 1.0)


class _LaneWrapper(gym.vector.VectorWrapper):
    """A vector wrapper that passes on the autoreset mode (TorchRL's GymWrapper reads it)."""

    @property
    def autoreset_mode(self):
        return self.env.autoreset_mode


class EpisodeOutcomes(_LaneWrapper):
    """Keeps, for the learning curve, the raw return of every finished episode (the last 100)
    and how many finished and converged since :meth:`take_counts`."""

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self._running = np.zeros(self.num_envs)
        self.last_returns: collections.deque = collections.deque(maxlen=100)
        self.finished = self.converged = 0

    def step(self, actions):
        obs, reward, terminated, truncated, infos = self.env.step(actions)
        self._running += reward
        done = np.logical_or(terminated, truncated)
        converged = infos.get("converged", np.zeros(self.num_envs, dtype=bool))
        for lane in np.flatnonzero(done):
            self.last_returns.append(float(self._running[lane]))
            self.finished += 1
            self.converged += bool(converged[lane])
        self._running[done] = 0.0
        return obs, reward, terminated, truncated, infos

    def take_counts(self) -> tuple[int, int]:
        counts = (self.finished, self.converged)
        self.finished = self.converged = 0
        return counts


class ReturnScaledReward(_LaneWrapper):
    """Rewards divided by the running std of the discounted return and clipped, as SB3's
    ``VecNormalize(norm_obs=False)`` does (running moments over the lanes' discounted returns,
    initial count 1e-4, epsilon 1e-8, clip 10; a lane's return restarts when its episode ends),
    so that both baselines learn from the same rewards."""

    def __init__(self, env, gamma: float = 0.99, clip: float = 10.0, epsilon: float = 1e-8):
        super().__init__(env)
        self.gamma, self.clip, self.epsilon = gamma, clip, epsilon
        self._returns = np.zeros(self.num_envs)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def _update(self, batch: np.ndarray) -> None:
        batch_mean, batch_var, batch_count = float(batch.mean()), float(batch.var()), batch.size
        delta = batch_mean - self.mean
        total = self.count + batch_count
        m_2 = self.var * self.count + batch_var * batch_count
        m_2 += delta**2 * self.count * batch_count / total
        self.mean += delta * batch_count / total
        self.var, self.count = m_2 / total, total

    def step(self, actions):
        obs, reward, terminated, truncated, infos = self.env.step(actions)
        self._returns = self._returns * self.gamma + reward
        self._update(self._returns)
        scaled = np.clip(reward / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)
        self._returns[np.logical_or(terminated, truncated)] = 0.0
        return obs, scaled.astype(np.float32), terminated, truncated, infos


class GaussianHead(nn.Module):
    """``(loc, scale)``: the G&CNET's tanh output as the mean, a learned state-independent std."""

    def __init__(self, mean_network: nn.Module, n_actions: int, initial_std: float) -> None:
        super().__init__()
        self.mean_network = mean_network
        self.log_std = nn.Parameter(torch.full((n_actions,), math.log(initial_std)))

    def forward(self, observation: torch.Tensor):
        loc = self.mean_network(observation)
        return loc, self.log_std.exp().expand_as(loc)


def orthogonal_init(module: nn.Module, last_gain: float) -> None:
    """SB3's initialisation: orthogonal weights, gain sqrt(2) for the hidden Linear layers and
    ``last_gain`` for the last one; zero biases."""
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    for k, linear in enumerate(linears):
        nn.init.orthogonal_(linear.weight, gain=last_gain if k == len(linears) - 1 else 2**0.5)
        nn.init.zeros_(linear.bias)


def make_env(
    env_id: str,
    n_envs: int,
    seed: int,
    lane_wrappers: list,
    gamma: float,
    scenario_options: dict | None = None,
    control_mode: str = "integrated",
    network: GCNet | None = None,
):
    """The TorchRL environment on ``n_envs`` batched lanes, ``lane_wrappers`` on each lane
    (``ppo_sb3.uncertainty_wrappers``: the recipe's IC and other uncertainty presets). In
    integrated mode the lanes integrate ``network``'s architecture (default: the paper's RL
    G&CNET), whose weights the training loads into them before every batch."""
    warnings.filterwarnings("ignore", message="Support of VecNormV2 for containers")
    integrated = control_mode == "integrated"
    vector = gym.make_vec(
        env_id,
        num_envs=n_envs,
        control_mode=control_mode,
        autoreset_mode=AutoresetMode.DISABLED,  # TorchRL resets finished lanes itself
        lane_wrappers=lane_wrappers,
        **({"network": network} if integrated and network is not None else {}),
        **(scenario_options or {}),
    )
    outcomes = EpisodeOutcomes(vector)
    # Observations are not normalised: the network inside the dynamics sees the raw
    # non-dimensional state, so the actor must too.
    env = TransformedEnv(
        GymWrapper(ReturnScaledReward(outcomes, gamma=gamma)), Compose(ClipActionToBox())
    )
    env.set_seed(seed)
    return env, vector, outcomes


def make_agent(network: GCNet, flat, n_actions: int, action_spec, initial_std: float):
    mean_network = network.torch_module(flat).float()
    if flat is None:
        orthogonal_init(mean_network, last_gain=0.01)
    head = GaussianHead(mean_network, n_actions, initial_std=initial_std)
    actor = ProbabilisticActor(
        TensorDictModule(head, in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=action_spec,
        in_keys=["loc", "scale"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    value = nn.Sequential(
        nn.Linear(network.n_inputs, 64),
        nn.Softplus(),
        nn.Linear(64, 64),
        nn.Softplus(),
        nn.Linear(64, 1),
    )
    orthogonal_init(value, last_gain=1.0)
    critic = ValueOperator(value, in_keys=["observation"])
    return mean_network, actor, critic


def train(args, network: GCNet, flat, card: PolicyCard | None = None, log=print):
    """Train ``network`` (from ``flat``, or from scratch when None); ``(mean_network, vector env,
    weights synced per batch, seconds, curve)``."""
    torch.manual_seed(args.seed)
    env, vector, outcomes = make_env(
        args.env,
        args.n_envs,
        args.seed,
        uncertainty_wrappers(args),
        args.gamma,
        training_env_options(args),
        args.control_mode,
        network,
    )
    scenario = vector.envs[0].unwrapped.scenario
    n_actions = env.action_spec.shape[-1]
    mean_network, actor, critic = make_agent(
        network, flat, n_actions, env.action_spec, math.exp(args.log_std_init)
    )
    with torch.no_grad():
        actor(env.reset())  # materialises the modules on a real tensordict

    steps_per_episode = max(
        1, round(scenario.reference_time_of_flight_s / scenario.action_interval_s)
    )
    episodes_per_batch = 2 if args.quick else 25
    frames_per_batch = max(args.n_envs * 8, episodes_per_batch * steps_per_episode)
    frames_per_batch -= frames_per_batch % args.n_envs
    iterations = 3 if args.quick else args.iterations
    synced: list[np.ndarray] = []

    def sync_weights_into_envs() -> None:
        synced.append(flat_parameters(mean_network))
        if args.control_mode == "integrated":  # in zero-order hold the actions are the controls
            vector.call("set_network_parameters", synced[-1])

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
    advantage = GAE(
        gamma=args.gamma, lmbda=args.gae_lambda, value_network=critic, average_gae=False
    )
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=0.2,
        entropy_coeff=0.0,
        critic_coeff=0.5,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    optimizer = torch.optim.Adam(loss.parameters(), lr=args.lr, eps=1e-5)
    minibatch = min(256, frames_per_batch)

    start = time.perf_counter()
    curve: list[dict] = []
    samples = 0
    for batch in collector:
        batch = batch.reshape(-1) if batch.batch_dims > 1 else batch
        samples += batch.numel()
        with torch.no_grad():
            advantage(batch)  # once per batch, from the critic that collected it (as SB3)
        for _ in range(10):
            for index in torch.randperm(batch.numel()).split(minibatch):
                losses = loss(batch[index])
                total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optimizer.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optimizer.step()
        collector.update_policy_weights_()
        finished, converged = outcomes.take_counts()
        wall = time.perf_counter() - start
        curve.append(
            curve_point(len(curve) + 1, samples, outcomes.last_returns, finished, converged, wall)
        )
        if not args.quick:
            log(curve_line(curve[-1]))
        if card is not None and args.checkpoint_every > 0:
            if len(curve) % args.checkpoint_every == 0:
                card.write_checkpoint(args.out, flat_parameters(mean_network), samples, curve, wall)
        if args.max_wall_s is not None and wall > args.max_wall_s:
            break
    seconds = time.perf_counter() - start
    collector.shutdown()
    sync_weights_into_envs()  # leave the environments flying the trained network
    return mean_network, vector, synced, seconds, curve


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SpaceGC/Psyche-v0")
    parser.add_argument("--iterations", type=int, default=200, help="batches (PPO updates)")
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/ppo_torchrl"),
        help="output directory (default runs/ppo_torchrl; runs/ is git-ignored)",
    )
    add_recipe_arguments(parser)
    parser.add_argument("--quick", action="store_true", help="3 small iterations")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    probe = gym.make(args.env, observation_clock=args.clock)
    sizes = (probe.observation_space.shape[0], probe.action_space.shape[0])
    actor = load_actor(args.init, args.env, *sizes, clock=args.clock)
    network = GCNet.for_rl(*sizes) if actor is None else actor[0]
    if actor is None and args.clock:
        network = dataclasses.replace(network, time_input=True)
    flat = None if actor is None else actor[1]
    card = PolicyCard(
        args,
        sys.argv[1:] if argv is None else argv,
        network,
        flat,
        script="baselines/ppo_torchrl.py",
        algorithm="TorchRL PPO",
    )
    mean_network, _, _, elapsed, curve = train(args, network, flat, card)
    weights = flat_parameters(mean_network)
    final = card.write(
        args.out / "gcnet.npz",
        weights,
        curve[-1]["samples"] if curve else 0,
        curve,
        elapsed,
        args.out / "card.json",
    )
    (args.out / "curve.json").write_text(json.dumps(curve, indent=1) + "\n")
    info = final["nominal"]  # the deterministic nominal episode, network inside the dynamics
    last = curve[-1]["mean_return_last_100"] if curve else None
    print(
        f"{args.env}: {len(curve)} iterations in {elapsed:.1f} s ("
        + (
            "no episode ended"
            if last is None
            else f"mean return of the last 100 training episodes: {last:.4g}"
        )
        + "); "
        f"nominal episode: {info['outcome']}, e_r = {info['position_error_m']:.4g} m, "
        f"e_v = {info['velocity_error_m_s']:.4g} m/s, m_f/m0 = {info['final_mass_fraction']:.4f}; "
        f"saved {args.out / 'gcnet.npz'}"
    )


if __name__ == "__main__":
    main()
