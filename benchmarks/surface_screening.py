"""What near-surface screening changes in the benchmark protocol's landing episodes, and what it
saves (issue 14; spacegc_envs/envs/surface_screen.py).

    python benchmarks/surface_screening.py --envs psyche 67p --samples 200 --split test

For each landing environment, the protocol's episodes of one split in the kinds flown in
zero-order hold (ZOH, OD, EX: screening applies to zero-order hold, not to a network in the
dynamics) are flown twice with ``--policy`` (default the package's shipped BC network where
there is one, else its PPO network, else ``zemzev``): screened (the default) and with
``integrator_surface_screening=False``. Per kind: how many outcomes and convergence verdicts
differ, how many episodes are the same bit for bit, the largest differences of the return and of
the final errors; and the CPU seconds of each flight of the split (one process,
``time.process_time``, after an untimed sample that compiles), the two flights alternated
``--repeats`` times (median and range).

``--lanes N`` (default 32) adds the batched vector env: ``gymnasium.make_vec(id, num_envs=N)`` in
zero-order hold flown by the same network (its mean action at the lanes' observations, one batched
numpy call, included in the time), ``--vector-steps`` timed steps after as many untimed ones
(which spread the lanes' episodes out), screened and unscreened alternated ``--repeats`` times;
CPU us per lane-step, and the largest difference of the lanes' observations between the two.
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import statistics
import sys
import time
from pathlib import Path

from spacegc_envs.evaluation.protocol import CURRENT_PROTOCOL, SPLITS
from spacegc_envs.policies import available
from spacegc_envs.scenarios import env_id_argument
from spacegc_envs.wrappers.presets import scenario_name_of_env_id


def _tolerance_protocol():
    """benchmarks/tolerance_protocol.py as a module (by path, as the tests load scripts)."""
    path = Path(__file__).resolve().parent / "tolerance_protocol.py"
    spec = importlib.util.spec_from_file_location("_tolerance_protocol_for_screening", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _shipped_policy(env_id: str) -> str:
    scenario = scenario_name_of_env_id(env_id)
    shipped = [m for m in ("bc", "ppo") if (m, scenario) in available()]
    return shipped[0] if shipped else "zemzev"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", type=env_id_argument, default=["psyche", "67p"])
    parser.add_argument("--samples", type=int, default=CURRENT_PROTOCOL.samples)
    parser.add_argument("--split", choices=SPLITS, default="test")
    parser.add_argument("--policy", default=None, help="default: bc, else ppo, else zemzev")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--lanes", type=int, default=32, help="vector env lanes (0: none)")
    parser.add_argument("--vector-steps", type=int, default=150)
    args = parser.parse_args(argv)
    if args.samples < 1 or args.repeats < 1:
        parser.error("--samples and --repeats must be positive")
    protocol = _tolerance_protocol()
    kinds = tuple(k for k in CURRENT_PROTOCOL.kinds if k not in CURRENT_PROTOCOL.integrated_kinds)
    print(f"# {' '.join(sys.argv)}")
    print(f"# {platform.node()} {platform.machine()} python {platform.python_version()}")
    for env_id in args.envs:
        policy = args.policy or _shipped_policy(env_id)
        seconds = {True: [], False: []}
        flights = {}
        for _ in range(args.repeats):
            for screening in (True, False):
                flights[screening], cpu = protocol.fly_split(
                    env_id,
                    policy,
                    kinds,
                    args.samples,
                    args.split,
                    None,
                    {"integrator_surface_screening": screening},
                )
                seconds[screening].append(cpu)
        steps = sum(r.steps for r in flights[True].values())
        print(f"\n## {env_id}, policy {policy}, kinds {', '.join(kinds)}, {args.split} split")
        for screening, label in ((True, "screened"), (False, "unscreened")):
            s = seconds[screening]
            print(
                f"{label}: {statistics.median(s):.2f} CPU s [{min(s):.2f}, {max(s):.2f}] over "
                f"{args.repeats}, {1e6 * statistics.median(s) / steps:.1f} us per step"
            )
        header = ["kind", "episodes", "outcomes differ", "verdicts differ", "bit for bit"]
        header += ["max |d return|", "max |d e_r| m", "max |d e_v| m/s"]
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for row in protocol.compare(flights[False], flights[True], kinds):
            cells = [row["kind"], str(row["episodes"]), str(row["outcomes differ"])]
            cells += [str(row["verdicts differ"]), str(row["bit for bit"])]
            cells += [f"{row[f]:.1e}" for f in protocol.FIGURES]
            print("| " + " | ".join(cells) + " |")
        if args.lanes > 0 and policy in ("bc", "ppo"):
            vector_row(env_id, policy, args.lanes, args.vector_steps, args.repeats)


def fly_vector(env_id: str, policy: str, lanes: int, steps: int, screening: bool):
    """(CPU us per lane-step, observations of the timed steps) of ``make_vec`` flown by the
    shipped ``policy`` network in zero-order hold."""
    import gymnasium as gym
    import numpy as np

    from spacegc_envs.policies import load

    shipped = load(policy, scenario_name_of_env_id(env_id))
    layers = shipped.network.unflatten(shipped.parameters)
    envs = gym.make_vec(
        env_id,
        num_envs=lanes,
        integrator_surface_screening=screening,
        observation_dtype=np.float64,
    )
    observations, _ = envs.reset(seed=list(range(lanes)))
    record = []
    for k in range(2 * steps):
        if k == steps:
            start = time.process_time()
        actions = np.clip(shipped.network.numpy_forward_layers(observations, layers), -1, 1)
        observations = envs.step(actions)[0]
        if k >= steps:
            record.append(observations.copy())
    cpu = time.process_time() - start
    envs.close()
    return 1e6 * cpu / (lanes * steps), np.array(record)


def vector_row(env_id: str, policy: str, lanes: int, steps: int, repeats: int) -> None:
    import numpy as np

    costs = {True: [], False: []}
    observations = {}
    for _ in range(repeats):
        for screening in (True, False):
            cost, observations[screening] = fly_vector(env_id, policy, lanes, steps, screening)
            costs[screening].append(cost)
    difference = float(np.max(np.abs(observations[True] - observations[False])))
    cells = [
        f"{statistics.median(costs[s]):.1f} [{min(costs[s]):.1f}, {max(costs[s]):.1f}]"
        for s in (True, False)
    ]
    print(
        f"make_vec({lanes}), zero-order hold, {policy} network: screened {cells[0]}, unscreened "
        f"{cells[1]} CPU us per lane-step over {repeats}; largest observation difference "
        f"{difference:.1e}"
    )


if __name__ == "__main__":
    main()
