"""``spacegc-envs benchmark``: the benchmark protocol run on a policy, written as one result record.

    spacegc-envs benchmark --policy gcnet:net.npz --env all --split test --output results/mine.json

runs protocol ``paper-v1`` (:mod:`spacegc_envs.evaluation.protocol`) on each environment and
writes one record (:mod:`spacegc_envs.evaluation.records`, validated against its JSON Schema
before it is written, and written atomically). ``spacegc-envs leaderboard DIR`` ranks records.

Policies: ``zemzev``; ``gcnet:PATH`` (a G&CNET file, flown inside the dynamics for nominal and
IC); ``sb3:PATH``; ``module:package.module:callable``; ``optimal`` and ``optimal-at-event`` (the
reference optimum at the target and where it crosses the event: nominal only, nothing flown).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
import time
from typing import Any

from spacegc_envs.cli_arguments import int_at_least
from spacegc_envs.scenarios import ENV_IDS, env_id_argument


def _env_argument(text: str) -> str:
    return "all" if text.strip().lower() == "all" else env_id_argument(text)


_positive_int = int_at_least(1, "positive integer")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from spacegc_envs.evaluation.protocol import CURRENT_PROTOCOL, PROTOCOLS, SPLITS
    from spacegc_envs.evaluation.runner import BACKENDS

    parser.add_argument(
        "--policy",
        required=True,
        help="zemzev, gcnet:PATH (a G&CNET file), sb3:PATH (a stable-baselines3 .zip), "
        "module:package.module:callable (a callable on observations), or optimal / "
        "optimal-at-event (the reference optimum, nominal only)",
    )
    parser.add_argument(
        "--env",
        action="append",
        required=True,
        type=_env_argument,
        metavar="ENV",
        help="environment id or scenario name; repeat it, or 'all' for the four",
    )
    parser.add_argument(
        "--split",
        choices=SPLITS,
        default="test",
        help="seed split: dev (for tuning) or test (what the leaderboard reports; default)",
    )
    parser.add_argument(
        "--samples",
        type=_positive_int,
        default=CURRENT_PROTOCOL.samples,
        help=f"samples per stochastic kind (default {CURRENT_PROTOCOL.samples}, the protocol's)",
    )
    parser.add_argument("--output", required=True, help="the record to write (.json)")
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default=CURRENT_PROTOCOL.name)
    parser.add_argument(
        "--processes", type=_positive_int, default=None, help="worker processes (default: CPUs)"
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="process",
        help="process (this machine) or ray (the cluster RAY_ADDRESS names, or a local one)",
    )
    parser.add_argument("--sb3-algorithm", default="PPO", help="SB3 algorithm of a .zip model")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count() or 1,
        "python": platform.python_version(),
    }


def _suite() -> dict[str, Any]:
    from spacegc_envs import __version__
    from spacegc_envs.evaluation.provenance import _git_commit

    return {"version": __version__, "git_commit": _git_commit()}


def _policy_block(spec) -> dict[str, Any]:
    described = spec.describe()
    return {
        "name": spec.name,
        "type": type(spec).__name__,
        "file": described.get("file"),
        "sha256": described.get("sha256"),
        "description": ", ".join(
            f"{k}={v}" for k, v in described.items() if k not in ("name", "type", "file", "sha256")
        ),
    }


def _check_network_fits(spec, env_id: str) -> None:
    from spacegc_envs.wrappers.presets import scenario_name_of_env_id

    network = spec.integrated_network(scenario_name_of_env_id(env_id))
    if network is None:
        return
    import gymnasium as gym

    env = gym.make(env_id).unwrapped
    expected = (env.observation_space.shape[0], env.action_space.shape[0])
    net = network[0]
    if (net.n_state_inputs, net.n_outputs) != expected:
        clock = " (and the clock)" if net.time_input else ""
        raise ValueError(
            f"the policy's network maps {net.n_state_inputs} observation inputs{clock} to "
            f"{net.n_outputs} outputs; {env_id} needs {expected[0]} -> {expected[1]}"
        )


def reference_record_block(env_id: str, policy: str) -> dict[str, Any]:
    """The environment block of a reference-optimum entry (nominal only, nothing flown)."""
    import gymnasium as gym

    from spacegc_envs.evaluation.records import environment_block
    from spacegc_envs.evaluation.reference import reference_episode

    scenario = gym.make(env_id).unwrapped.scenario
    return environment_block(
        env_id,
        scenario.objective,
        0,
        {
            "time_of_flight_s": scenario.reference_time_of_flight_s,
            "final_mass_fraction": scenario.reference_final_mass_fraction,
        },
        {"nominal": {"control_mode": "reference", "action_interval_s": None}},
        [reference_episode(env_id, at_event=policy == "optimal-at-event")],
    )


def benchmark_record(
    policy: str,
    env_ids: list[str],
    *,
    split: str,
    samples: int,
    protocol_name: str,
    processes: int | None = None,
    backend: str = "process",
    sb3_algorithm: str = "PPO",
    progress: bool = True,
    command: str = "",
) -> dict[str, Any]:
    """The record of ``policy`` under the protocol on ``env_ids`` (see the module docstring)."""
    from spacegc_envs.evaluation.policies import resolve_policy
    from spacegc_envs.evaluation.protocol import SPLIT_BASE_SEEDS, get_protocol
    from spacegc_envs.evaluation.records import SCHEMA_VERSION, environment_block
    from spacegc_envs.evaluation.reference import REFERENCE_POLICIES
    from spacegc_envs.evaluation.runner import evaluate

    protocol = get_protocol(protocol_name)
    start = time.perf_counter()
    blocks = []
    if policy in REFERENCE_POLICIES:
        policy_block = {
            "name": REFERENCE_POLICIES[policy],
            "type": "ReferenceOptimum",
            "file": None,
            "sha256": None,
            "description": "the expert's stored nominal extremal (indirect method)",
        }
        blocks = [reference_record_block(env_id, policy) for env_id in env_ids]
        processes = 1
    else:
        spec = resolve_policy(policy, sb3_algorithm=sb3_algorithm)
        policy_block = _policy_block(spec)
        for env_id in env_ids:
            _check_network_fits(spec, env_id)
        for env_id in env_ids:
            result = evaluate(
                spec,
                env_id,
                kinds=protocol.kinds,
                samples=samples,
                processes=processes,
                progress=progress,
                record_trajectories=False,
                integrated_kinds=protocol.integrated_kinds,
                sample_seeds=lambda kind, i: protocol.seed(split, kind, i),
                backend=backend,
            )
            processes = result.processes
            dt = result.env_kwargs["action_interval_s"]
            blocks.append(
                environment_block(
                    env_id,
                    result.scenario.objective,
                    SPLIT_BASE_SEEDS[split],
                    {
                        "time_of_flight_s": result.reference_time_of_flight_s,
                        "final_mass_fraction": result.reference_final_mass_fraction,
                    },
                    {
                        kind: {"control_mode": result.flight_modes[kind], "action_interval_s": dt}
                        for kind in result.kinds
                    },
                    result.results,
                )
            )
    return {
        "schema_version": SCHEMA_VERSION,
        "protocol": protocol.name,
        "suite": _suite(),
        "policy": policy_block,
        "split": split,
        "samples": samples,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": _machine(),
        "backend": backend,
        "processes": processes or 1,
        "wall_time_s": time.perf_counter() - start,
        "command": command,
        "environments": blocks,
    }


def run(args: argparse.Namespace) -> int:
    from spacegc_envs.evaluation.records import write_record

    env_ids = list(
        dict.fromkeys(
            env for name in args.env for env in (ENV_IDS.values() if name == "all" else [name])
        )
    )
    command = "spacegc-envs benchmark " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    record = benchmark_record(
        args.policy,
        env_ids,
        split=args.split,
        samples=args.samples,
        protocol_name=args.protocol,
        processes=args.processes,
        backend=args.backend,
        sb3_algorithm=args.sb3_algorithm,
        progress=not args.quiet,
        command=command if sys.argv[1:2] == ["benchmark"] else "",
    )
    write_record(record, args.output)
    for block in record["environments"]:
        summary = ", ".join(
            f"{kind} {s['converged_position_percent']:.1f}/{s['converged_percent']:.1f}"
            for kind, s in block["summary"].items()
        )
        print(f"{block['env_id']}: r/x % {summary}")
    print(f"wrote {args.output} ({record['wall_time_s']:.1f} s)")
    return 0
