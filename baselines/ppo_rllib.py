"""PPO (Ray RLlib) on a SpaceGC environment, the G&CNET actor sampled on env runners at scale.

    python baselines/ppo_rllib.py --quick   # 2 iterations, 2 env runners: ~1 s (+ ~20 s Ray start)
    python baselines/ppo_rllib.py --env SpaceGC/Psyche-v0 --iterations 200 \\
        --num-env-runners 8 --num-envs-per-env-runner 16 --out runs/psyche
    RAY_ADDRESS=HEAD:6379 python baselines/ppo_rllib.py --num-env-runners 40 --num-learners 4

RLlib's current API stack (RLModule / Learner / EnvRunner, ConnectorV2): the RLModule is
:class:`spacegc_envs.integrations.rllib_module.GCNetPPOTorchRLModule`, whose action mean is the
paper's RL G&CNET (3 x 32 softplus, tanh output; :meth:`GCNet.torch_module`, float64, so its
``parameters()`` are the flat layout the environments take), with a separate state-independent
log-std (initial std 0.1) and a separate 64 x 64 tanh critic. Each env runner
(:class:`~spacegc_envs.integrations.rllib_module.GCNetEnvRunner`, one Ray actor, on any node of
the cluster) steps ``--num-envs-per-env-runner`` lanes of one heyoka batch integrator (the ids'
batched vector env) and, in integrated mode (the default), loads its module's weights into them
whenever the learner's weights reach it (its ``set_state``, before every sampling round), without
recompiling: the environments fly exactly the network whose mean the module computes (float64, bit
for bit), with only the exploration perturbation held over each step. docs/scaling.md has the
costs and a throughput model against env runners and nodes, and the cluster set-up. ``--control-mode zoh`` samples the usual
zero-order hold instead. Sampled actions are clipped to the action box on the way to the
environments (the stored action and its log-probability stay unclipped, as in SB3).

Hyperparameters as ``baselines/ppo_sb3.py`` (the paper's): lr 3e-4, clip 0.2, 10 epochs,
minibatches of 256, GAE gamma 0.99 / lambda 0.95, gradient norm 0.5, no KL penalty, no entropy
bonus, about 25 episodes per iteration. Differences: RLlib has no running reward normaliser
(SB3's VecNormalize), so ``--reward-scale`` multiplies the rewards (default: 1, and 1e-3 for
mass-optimal scenarios, whose rewards are in m/s); observations are not normalised in either (the
network inside the dynamics sees the raw non-dimensional state, so the actor must too).
``--reward n+d`` applies the paper's N + D redistribution (rule: closest approach) to whole
episodes (``batch_mode="complete_episodes"``) on the env runners; ``--initial-conditions IC``
trains from the paper's IC preset (uniform initial-state errors, ``wrap_uncertainty(env, "IC")``).

Writes ``gcnet.npz`` (the trained network in the suite's format: ``spacegc-envs benchmark
--policy gcnet:PATH`` and ``evaluate`` fly it) and ``stats.json`` (per-iteration sample, learner
and weight-sync timings, see docs/scaling.md) to ``--out``, default under ``./runs`` (git-ignored).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.gcnet import save_gcnet


# -- training ----------------------------------------------------------------------------------
def build_config(args: argparse.Namespace, steps_per_episode: int, mass_optimal: bool):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from spacegc_envs.integrations.rllib_module import (
        ENV_NAME,
        GCNetEnvRunner,
        GCNetPPOTorchRLModule,
        n_plus_d_on_sample_end,
        scale_rewards_on_sample_end,
    )

    reward_scale = args.reward_scale
    if reward_scale is None:
        reward_scale = 1e-3 if mass_optimal else 1.0
    env_config = {
        "env_id": args.env,
        "control_mode": args.control_mode,
        "reward": args.reward,
        "initial_conditions": args.initial_conditions,
        "reward_scale": reward_scale,
    }
    runners = max(1, args.num_env_runners)
    lanes = runners * args.num_envs_per_env_runner
    batch = max(lanes * 8, args.episodes_per_iteration * steps_per_episode)
    batch -= batch % lanes
    config = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .framework("torch")
        .environment(ENV_NAME, env_config=env_config, clip_actions=True, normalize_actions=False)
        .env_runners(
            env_runner_cls=GCNetEnvRunner,
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
            num_cpus_per_env_runner=1,
            gym_env_vectorize_mode="vector_entry_point",
            rollout_fragment_length="auto",
            batch_mode="complete_episodes" if args.reward == "n+d" else "truncate_episodes",
        )
        .learners(num_learners=args.num_learners)
        .rl_module(
            rl_module_spec=RLModuleSpec(
                module_class=GCNetPPOTorchRLModule,
                model_config={"initial_std": 0.1, "seed": args.seed},
            )
        )
        .training(
            lr=3e-4,
            gamma=0.99,
            lambda_=0.95,
            clip_param=0.2,
            vf_clip_param=math.inf,
            vf_loss_coeff=0.5,
            entropy_coeff=0.0,
            use_kl_loss=False,
            kl_coeff=0.0,
            grad_clip=0.5,
            grad_clip_by="global_norm",
            num_epochs=10,
            minibatch_size=min(256, batch),
            train_batch_size_per_learner=batch,
        )
        .debugging(seed=args.seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    # Both scale the rewards by env_config["reward_scale"] on the env runner.
    on_sample_end = n_plus_d_on_sample_end if args.reward == "n+d" else scale_rewards_on_sample_end
    config = config.callbacks(on_sample_end=on_sample_end)
    return config, batch


def _timer(result: dict, *path: str) -> float:
    node: Any = result
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return float("nan")
        node = node[key]
    return float(node) if isinstance(node, int | float) else float("nan")


def train(args: argparse.Namespace):
    """Train; ``(algorithm, network, per-iteration stats)``."""
    import ray
    import torch

    from spacegc_envs.integrations.rllib_module import register_spacegc_env

    probe = gym.make(args.env)
    scenario = probe.unwrapped.scenario
    steps_per_episode = max(
        1, round(scenario.reference_time_of_flight_s / scenario.action_interval_s)
    )
    probe.close()
    torch.set_num_threads(1)

    address = args.address or os.environ.get("RAY_ADDRESS")
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    register_spacegc_env()
    config, batch = build_config(args, steps_per_episode, scenario.objective == "mass")
    algorithm = config.build_algo()
    stats = []
    sampled_before = 0.0
    for iteration in range(args.iterations):
        start = time.perf_counter()
        result = algorithm.train()
        wall = time.perf_counter() - start
        env_runners = result.get("env_runners", {})
        sampled = _timer(result, "num_env_steps_sampled_lifetime")
        # RLlib's timers are smoothed over iterations (an exponential moving average).
        stats.append(
            {
                "iteration": iteration + 1,
                "wall_s": wall,
                "env_steps_sampled": sampled - sampled_before,
                "sample_s_smoothed": _timer(result, "timers", "env_runner_sampling_timer"),
                "learner_update_s_smoothed": _timer(result, "timers", "learner_update_timer"),
                "weight_sync_s_smoothed": _timer(result, "timers", "synch_weights"),
                "episode_return_mean": float(env_runners.get("episode_return_mean", math.nan)),
            }
        )
        sampled_before = sampled
        if args.verbose:
            print(json.dumps(stats[-1]))
    module = algorithm.get_module()
    return algorithm, module, stats, batch


def _sample_count(runner) -> int:
    return sum(len(episode) for episode in runner.sample())


def measure_costs(algorithm, rounds: int) -> dict[str, float]:
    """Time the pieces of an iteration apart (docs/scaling.md): ``rounds`` parallel sampling
    rounds of all env runners (one rollout fragment each), weight broadcasts from the learner
    (with the runners' loads into their environments), and learner updates on the last batch."""
    group = algorithm.env_runner_group
    remote = group.num_remote_env_runners() > 0

    def foreach(function):
        return group.foreach_env_runner(function, local_env_runner=not remote)

    samples, sample_s = 0, 0.0
    for _ in range(rounds):
        start = time.perf_counter()
        samples += sum(foreach(_sample_count))
        sample_s += time.perf_counter() - start
    loads_before = foreach(lambda runner: runner.network_load_stats())
    start = time.perf_counter()
    for _ in range(rounds):
        group.sync_weights(
            from_worker_or_learner_group=algorithm.learner_group, inference_only=True
        )
    sync_s = (time.perf_counter() - start) / rounds
    loads_after = foreach(lambda runner: runner.network_load_stats())
    load_s = [
        (a[1] - b[1]) / max(1, a[0] - b[0]) for a, b in zip(loads_after, loads_before, strict=True)
    ]
    return {
        "env_steps_per_s_sampling": samples / sample_s,
        "sampling_round_s": sample_s / rounds,
        "env_steps_per_round": samples / rounds,
        "weight_broadcast_s": sync_s,
        "network_load_into_envs_s": float(np.mean(load_s)),
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Outputs go to --out (default runs/ppo_rllib; runs/ is git-ignored): gcnet.npz "
        "(spacegc-envs benchmark --policy gcnet:PATH) and stats.json.",
    )
    parser.add_argument("--env", default="SpaceGC/Psyche-v0")
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument(
        "--control-mode",
        choices=("integrated", "zoh"),
        default="integrated",
        help="the G&CNET inside the equations of motion (weights loaded into each env runner's "
        "environments before it samples), or zero-order hold of the sampled action",
    )
    parser.add_argument(
        "--num-env-runners",
        type=int,
        default=2,
        help="Ray actors that sample (0: sample in the driver)",
    )
    parser.add_argument(
        "--num-envs-per-env-runner",
        type=int,
        default=16,
        help="lanes of each env runner's batch integrator (more lanes amortise RLlib's per-step "
        "overhead: docs/scaling.md)",
    )
    parser.add_argument(
        "--num-learners",
        type=int,
        default=0,
        help="remote data-parallel learners (0: learn in the driver process; see docs/scaling.md)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster (default: $RAY_ADDRESS, else a local one)",
    )
    parser.add_argument(
        "--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)"
    )
    parser.add_argument(
        "--reward",
        choices=("step", "n+d"),
        default="step",
        help="the environment's step rewards, or the paper's N + D redistribution (rule: "
        "closest approach) applied to whole episodes on the env runners",
    )
    parser.add_argument(
        "--initial-conditions",
        choices=("nominal", "IC"),
        default="nominal",
        help="the nominal initial state, or the paper's IC preset (uniform initial-state errors)",
    )
    parser.add_argument(
        "--reward-scale",
        type=float,
        default=None,
        help="multiplies the rewards (default 1; 1e-3 for mass-optimal scenarios, in m/s)",
    )
    parser.add_argument(
        "--episodes-per-iteration", type=int, default=25, help="batch size, in episodes"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/ppo_rllib"),
        help="output directory (default runs/ppo_rllib; runs/ is git-ignored)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="2 iterations of 2 episodes with 2 env runners of 2 lanes, to check the pipeline",
    )
    parser.add_argument("--verbose", action="store_true", help="print each iteration's stats")
    parser.add_argument(
        "--measure",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="after training, time ROUNDS sampling rounds and weight broadcasts apart "
        "(written to stats.json; see docs/scaling.md)",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.iterations, args.num_env_runners = 2, 2
        args.num_envs_per_env_runner, args.episodes_per_iteration = 2, 2
    return args


def write_outputs(args, algorithm, module, stats, batch, measured=None) -> Path:
    """Write ``gcnet.npz`` and ``stats.json`` to ``args.out``; the path of the network."""
    weights = module.gcnet_parameters()
    loads = algorithm.env_runner_group.foreach_env_runner(
        lambda runner: runner.network_load_stats(),
        local_env_runner=algorithm.env_runner_group.num_remote_env_runners() == 0,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    save_gcnet(
        args.out / "gcnet.npz",
        module.network,
        weights,
        {
            "trained_with": "Ray RLlib PPO",
            "env": args.env,
            "iterations": args.iterations,
            "reward": args.reward,
            "initial_conditions": args.initial_conditions,
            "control_mode": args.control_mode,
        },
    )
    (args.out / "stats.json").write_text(
        json.dumps(
            {
                "env": args.env,
                "control_mode": args.control_mode,
                "num_env_runners": args.num_env_runners,
                "num_envs_per_env_runner": args.num_envs_per_env_runner,
                "train_batch": batch,
                "network_loads_per_runner": [list(x) for x in loads],
                "measured": measured,
                "iterations": stats,
            },
            indent=1,
        )
    )
    return args.out / "gcnet.npz"


def main(argv: list[str] | None = None) -> None:
    import ray

    args = parse_args(argv)
    algorithm, module, stats, batch = train(args)
    measured = measure_costs(algorithm, args.measure) if args.measure > 0 else None
    write_outputs(args, algorithm, module, stats, batch, measured)
    algorithm.stop()
    weights = module.gcnet_parameters()

    # One deterministic episode of the trained network, integrated in the dynamics.
    check = gym.make(args.env, control_mode="integrated", network_parameters=weights)
    check.reset(seed=args.seed)
    while True:
        *_, terminated, truncated, info = check.step(check.unwrapped.network_action())
        if terminated or truncated:
            break
    sampled = sum(s["env_steps_sampled"] for s in stats)
    wall = sum(s["wall_s"] for s in stats)
    last = stats[-1]["episode_return_mean"]
    print(
        f"{args.env} ({args.control_mode}): {args.iterations} iterations x {batch} steps, "
        f"{args.num_env_runners} env runners x {args.num_envs_per_env_runner} lanes, in "
        f"{wall:.1f} s ({sampled / wall:.0f} env-steps/s overall); mean return of the last "
        f"100 episodes: {last:.4g}; deterministic episode: {info['outcome']}, "
        f"e_r = {info['position_error_m']:.4g} m, e_v = {info['velocity_error_m_s']:.4g} m/s, "
        f"m_f/m0 = {info['final_mass_fraction']:.4f}; saved {args.out / 'gcnet.npz'}"
    )
    if measured:
        print("measured: " + json.dumps(measured))
    ray.shutdown()


if __name__ == "__main__":
    main()
