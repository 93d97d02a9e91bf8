"""Microseconds per environment step: the batched vector env against Gymnasium's SyncVectorEnv.

    python benchmarks/vector_speed.py [--mode zoh] [--num-envs 8] [--steps 2000] [--envs ID ...]
    python benchmarks/vector_speed.py --step-cost [--envs ID ...] [--repeats 3] [--steps 2000]
                                      [--vector-steps 100] [--scipy-steps 200]

The same environments (``control_mode`` as given), uniformly random actions drawn before timing,
autoreset included; ``gymnasium.make_vec`` with ``vectorization_mode="vector_entry_point"``
(the batched env) and ``"sync"``. For the integrated mode see integrated_speed.py, which uses
PPO-like actions around the network's mean.

``--step-cost`` reports issue 14's three rows (default on Psyche), each against its careful scipy
reference measured in the same run, interleaved repeat by repeat:

* ``gymnasium.make`` in zero-order hold: ``--steps`` steps of uniformly random actions from
  ``reset(seed=0)``, resets included;
* ``gymnasium.make_vec(id, num_envs=32)`` in zero-order hold: ``--vector-steps`` steps of random
  actions, autoreset included; microseconds per env-step (lane-step);
* ``gymnasium.make_vec(id, num_envs=8, control_mode="integrated")``: ``--vector-steps / 2``
  steps of PPO-like actions (the network's mean plus N(0, 0.1)), computed outside the timed
  calls; with ``--non-compact``, built with ``integrator_compact_mode=False``.

The zero-order-hold reference is step_speed.py's careful scipy step (scalar-math right-hand side
and events, DOP853 at rtol 1e-10, atol scaled to the state) over a sample of the first row's own
steps (every k-th, about ``--scipy-steps`` of them), so that it holds their share of the
expensive near-surface steps (printed: the run's share and the sample's; the vector row's lanes
fly other random actions, from the same distribution). The integrated reference is
integrated_speed.py's careful closed loop (numpy 3 x 32 network, rtol 1e-12) over a sample of
the integrated row's lane-steps, without the terminal events (which flatters scipy). Each
reference prints how far its final states land from the environment's. Times are CPU seconds of
the process (steadier on a shared machine) and wall seconds; the load average comes before and
after.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import spacegc_envs


def microseconds_per_env_step(vector, n_steps: int) -> float:
    vector.reset(seed=0)
    actions = np.random.default_rng(0).uniform(
        -1.0, 1.0, (n_steps, vector.num_envs, *vector.single_action_space.shape)
    )
    start = time.perf_counter()
    for a in actions:
        vector.step(a)
    return (time.perf_counter() - start) / (n_steps * vector.num_envs) * 1e6


# ------------------------------------------------------------------------------------------------
# --step-cost: issue 14's three rows against the careful scipy references, in one run.
def _sibling(name: str):
    """Another script of benchmarks/ as a module (by path: the tests load scripts that way)."""
    path = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_{name}_for_vector_speed", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Clock:
    """CPU seconds of this process and wall seconds, accumulated over timed sections. On a
    machine shared with other work the CPU time is the steadier figure (the wall time counts
    the waits for a core); both are reported."""

    def __init__(self) -> None:
        self.cpu = self.wall = 0.0

    def __enter__(self) -> Clock:
        self._cpu, self._wall = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.cpu += time.process_time() - self._cpu
        self.wall += time.perf_counter() - self._wall


def zoh_actions(space_shape, count: int, lanes: int | None = None, seed: int = 0) -> np.ndarray:
    shape = (count, *space_shape) if lanes is None else (count, lanes, *space_shape)
    return np.random.default_rng(seed).uniform(-1.0, 1.0, shape)


def record_zoh_steps(env_id: str, actions: np.ndarray, every: int) -> tuple[list, float, float]:
    """Every ``every``-th step of ``gymnasium.make(env_id)`` flown with ``actions`` from
    ``reset(seed=0)`` (the timed run's very steps): ``(state, t0, t1, throttle, direction, final
    state)`` each; and the shares of all steps and of the recorded ones that start in a
    landing's near-surface stage (the expensive stage: the sample must hold its share)."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    steps, near_all, near_recorded = [], 0, 0
    for k, action in enumerate(actions):
        integrator = env._integrator
        state, t0, stage = np.array(integrator.state), integrator.time, env._stage
        t1 = min(t0 + env._step_interval, env._time_limit)
        _, _, terminated, truncated, _ = env.step(action)
        near_all += stage == 1
        if k % every == 0:
            pars = np.array(env._integrator.pars)
            steps.append((state, t0, t1, float(pars[0]), pars[1:4].copy(), np.array(env._state)))
            near_recorded += stage == 1
        if terminated or truncated:
            env.reset()
    return steps, near_all / len(actions), near_recorded / max(len(steps), 1)


def time_scipy_zoh(env_id: str, steps: list) -> tuple[Clock, float]:
    """The careful scipy ZOH step (step_speed.py) over the recorded steps: its clock and the
    largest relative difference of its final states to the environment's."""
    reference = _sibling("step_speed").ScipyStep(gym.make(env_id).unwrapped, careful=True)
    clock, worst = Clock(), 0.0
    for state, t0, t1, throttle, direction, final in steps:
        with clock:
            y, _ = reference.step(state, t0, t1, throttle, direction)
        worst = max(worst, float(np.max(np.abs(y - final)) / np.abs(final).max()))
    return clock, worst


def integrated_actions(vector, steps: int, seed: int = 0):
    """PPO-like actions: the network's mean plus N(0, 0.1) noise, computed per step outside the
    timed call (a generator over the steps, fed the observations)."""
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        means = np.array(vector.call("network_action"))
        yield np.clip(means + rng.normal(0.0, 0.1, means.shape), -1.0, 1.0)


def record_integrated_steps(
    env_id: str, num_envs: int, steps: int, warm_up: int, every: int, compact: bool = True
) -> list:
    """Every ``every``-th lane-step of ``make_vec(env_id, num_envs, control_mode="integrated")``
    flown as the timed run: ``(state, t0, t1, held perturbation, final state)`` of lane-steps
    that neither end nor reset an episode."""
    vector = gym.make_vec(
        env_id, num_envs=num_envs, control_mode="integrated", integrator_compact_mode=compact
    )
    vector.reset(seed=0)
    lanes = [env.unwrapped for env in vector.envs]
    n_a = lanes[0]._action_dim
    recorded, index, resetting = [], 0, np.zeros(num_envs, dtype=bool)
    for k, actions in enumerate(integrated_actions(vector, warm_up + steps)):
        before = [(np.array(e._state), e._integrator.time) for e in lanes]
        _, _, terminated, truncated, _ = vector.step(actions)
        for i, env in enumerate(lanes):
            ends = k < warm_up or terminated[i] or truncated[i] or resetting[i]
            if not ends and index % every == 0:
                state, t0 = before[i]
                t1 = min(t0 + env._step_interval, env._time_limit)
                delta = np.array(env._integrator.pars[:n_a]).tolist()
                recorded.append((state, t0, t1, delta, np.array(env._state)))
            index += 1
        resetting = terminated | truncated
    return recorded


def time_scipy_integrated(env_id: str, steps: list) -> tuple[Clock, float]:
    """integrated_speed.py's careful closed loop (a numpy 3 x 32 network, everything else scalar
    math; DOP853 at rtol 1e-12, atol scaled to the state; without the terminal events, which
    flatters scipy) over the recorded lane-steps."""
    from scipy.integrate import solve_ivp

    integrated_speed = _sibling("integrated_speed")
    env = gym.make(env_id, control_mode="integrated").unwrapped
    rhs = integrated_speed.numpy_closed_loop(env, 1)
    clock, worst = Clock(), 0.0
    for state, t0, t1, delta, final in steps:
        with clock:
            solution = solve_ivp(
                rhs,
                (t0, t1),
                state,
                method="DOP853",
                rtol=integrated_speed.SCIPY_RTOL,
                atol=integrated_speed.state_scaled_atol(state[None]),
                args=(delta,),
            )
        y = solution.y[:, -1]
        worst = max(worst, float(np.max(np.abs(y - final)) / np.abs(final).max()))
    return clock, worst


def one_env_blocks(env_id: str, actions: np.ndarray, repeats: int) -> list[Clock]:
    """``repeats`` clocks of ``len(actions)`` steps each of ``gymnasium.make(env_id)`` (the
    same steps each time: the run restarts from ``reset(seed=0)``), resets included."""
    env = gym.make(env_id)
    clocks = []
    for _ in range(repeats + 1):  # the first is a warm-up
        env.reset(seed=0)
        clock = Clock()
        with clock:
            for action in actions:
                _, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    env.reset()
        clocks.append(clock)
    return clocks[1:]


def vector_zoh_blocks(env_id: str, actions: np.ndarray, warm_up: int, repeats: int) -> list:
    """Clocks of ``make_vec(env_id, num_envs)`` ZOH over ``actions[warm_up:]`` (steps, lanes,
    dim), after ``warm_up`` untimed steps from ``reset(seed=0)`` (the lanes start alike; the warm-up
    spreads their episodes out)."""
    vector = gym.make_vec(env_id, num_envs=actions.shape[1])
    clocks = []
    for _ in range(repeats + 1):  # the first is a warm-up
        vector.reset(seed=0)
        for a in actions[:warm_up]:
            vector.step(a)
        clock = Clock()
        with clock:
            for a in actions[warm_up:]:
                vector.step(a)
        clocks.append(clock)
    return clocks[1:]


def record_vector_zoh_steps(env_id: str, actions: np.ndarray, warm_up: int, every: int):
    """As :func:`record_zoh_steps`, for the timed lane-steps of :func:`vector_zoh_blocks`
    (autoreset steps left out)."""
    vector = gym.make_vec(env_id, num_envs=actions.shape[1])
    lanes = [env.unwrapped for env in vector.envs]
    vector.reset(seed=0)
    steps, near_all, near_recorded, index, count = [], 0, 0, 0, 0
    resetting = np.zeros(vector.num_envs, dtype=bool)
    for k, a in enumerate(actions):
        before = [(np.array(e._state), e._integrator.time, e._stage) for e in lanes]
        _, _, terminated, truncated, _ = vector.step(a)
        if k >= warm_up:
            for i, env in enumerate(lanes):
                if resetting[i]:
                    continue
                state, t0, stage = before[i]
                near_all += stage == 1
                count += 1
                if index % every == 0:
                    t1 = min(t0 + env._step_interval, env._time_limit)
                    pars = np.array(env._integrator.pars)
                    final = np.array(env._state)
                    steps.append((state, t0, t1, float(pars[0]), pars[1:4].copy(), final))
                    near_recorded += stage == 1
                index += 1
        resetting = terminated | truncated
    return steps, near_all / max(count, 1), near_recorded / max(len(steps), 1)


def vector_integrated_blocks(
    env_id: str, num_envs: int, steps: int, warm_up: int, repeats: int, compact: bool = True
):
    vector = gym.make_vec(
        env_id, num_envs=num_envs, control_mode="integrated", integrator_compact_mode=compact
    )
    clocks = []
    for _ in range(repeats + 1):
        vector.reset(seed=0)
        clock = Clock()
        for k, actions in enumerate(integrated_actions(vector, warm_up + steps)):
            if k < warm_up:
                vector.step(actions)
                continue
            with clock:
                vector.step(actions)
        clocks.append(clock)
    return clocks[1:]


def _spread(values: list[float]) -> str:
    return f"{np.median(values):.1f} [{min(values):.1f}, {max(values):.1f}]"


def machine_line() -> str:
    model, flags = platform.processor() or platform.machine(), ""
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text()
        model = next(x for x in cpuinfo.splitlines() if x.startswith("model name")).split(":")[1]
        flags = " AVX-512" if "avx512f" in cpuinfo else ""
    except (OSError, StopIteration):
        pass
    return f"{model.strip()},{flags} {os.cpu_count()} cores; Python {platform.python_version()}"


def step_cost(args) -> None:
    """The three rows, each against its careful scipy reference, ratios per repeat."""
    print(
        "us per env-step, CPU time of this process (wall in brackets), median [min, max] over "
        f"{args.repeats} repeats; ratio: careful scipy's us per step over the row's, per repeat\n"
    )
    print(
        "| environment | row | us/env-step CPU | us/env-step wall | scipy us/step CPU | "
        "ratio CPU | ratio wall | scipy final-state diff | near-stage share (run / sample) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for env_id in args.envs or ["SpaceGC/Psyche-v0"]:
        probe = gym.make(env_id)
        shape = probe.action_space.shape
        actions = zoh_actions(shape, args.steps)
        steps, near_run, near_sample = record_zoh_steps(
            env_id, actions, max(1, args.steps // args.scipy_steps)
        )
        warm_up = args.vector_steps
        vector_actions = zoh_actions(shape, warm_up + args.vector_steps, 32, seed=1)
        vector_steps, near_vector, near_vector_sample = record_vector_zoh_steps(
            env_id, vector_actions, warm_up, max(1, args.vector_steps * 32 // args.scipy_steps)
        )
        integrated_steps = max(2, args.vector_steps // 2)
        compact = not args.non_compact
        integrated = record_integrated_steps(
            env_id, 8, integrated_steps, warm_up // 2, max(1, integrated_steps * 8 // 100), compact
        )
        clocks: dict[str, list] = {name: [] for name in ROWS}
        for _ in range(args.repeats):
            # Interleaved, so that a change of load hits a row and its reference alike.
            clocks["make"] += one_env_blocks(env_id, actions, 1)
            clocks["scipy"].append(time_scipy_zoh(env_id, steps))
            clocks["vector"] += vector_zoh_blocks(env_id, vector_actions, warm_up, 1)
            clocks["scipy vector"].append(time_scipy_zoh(env_id, vector_steps))
            clocks["integrated"] += vector_integrated_blocks(
                env_id, 8, integrated_steps, warm_up // 2, 1, compact
            )
            clocks["scipy integrated"].append(time_scipy_integrated(env_id, integrated))
        for name, label, count, reference, sample, share in (
            ("make", "make, zoh", len(actions), "scipy", steps, (near_run, near_sample)),
            (
                "vector",
                "make_vec(32), zoh",
                args.vector_steps * 32,
                "scipy vector",
                vector_steps,
                (near_vector, near_vector_sample),
            ),
            (
                "integrated",
                "make_vec(8), integrated" + ("" if compact else ", non-compact"),
                integrated_steps * 8,
                "scipy integrated",
                integrated,
                None,
            ),
        ):
            ours_cpu = [c.cpu / count * 1e6 for c in clocks[name]]
            ours_wall = [c.wall / count * 1e6 for c in clocks[name]]
            theirs_cpu = [c.cpu / len(sample) * 1e6 for c, _ in clocks[reference]]
            theirs_wall = [c.wall / len(sample) * 1e6 for c, _ in clocks[reference]]
            ratio_cpu = [t / o for t, o in zip(theirs_cpu, ours_cpu, strict=True)]
            ratio_wall = [t / o for t, o in zip(theirs_wall, ours_wall, strict=True)]
            difference = max(d for _, d in clocks[reference])
            shares = "-" if share is None else f"{share[0]:.2f} / {share[1]:.2f}"
            print(
                f"| {env_id} | {label} | {_spread(ours_cpu)} | {_spread(ours_wall)} | "
                f"{_spread(theirs_cpu)} | {_spread(ratio_cpu)}x | {_spread(ratio_wall)}x | "
                f"{difference:.1e} | {shares} |",
                flush=True,
            )


ROWS = ("make", "scipy", "vector", "scipy vector", "integrated", "scipy integrated")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="zoh", choices=("zoh", "integrated", "impulsive"))
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--envs", nargs="*", default=None, help="default: all four")
    parser.add_argument("--step-cost", action="store_true", help="issue 14's three rows")
    parser.add_argument("--repeats", type=int, default=3, help="--step-cost repeats")
    parser.add_argument("--vector-steps", type=int, default=100, help="--step-cost vector steps")
    parser.add_argument("--scipy-steps", type=int, default=200, help="--step-cost sample size")
    parser.add_argument(
        "--non-compact",
        action="store_true",
        help="--step-cost: the integrated row with integrator_compact_mode=False (a one-time "
        "compile of minutes, then heyoka's disk cache)",
    )
    args = parser.parse_args(argv)
    arguments = sys.argv[1:] if argv is None else argv
    if args.step_cost:
        if min(args.repeats, args.vector_steps, args.scipy_steps, args.steps) < 1:
            parser.error("--repeats, --steps, --vector-steps and --scipy-steps must be positive")
        print(
            f"machine: {machine_line()}\n"
            f"command: python benchmarks/vector_speed.py {' '.join(arguments)}\n"
            f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n"
        )
        step_cost(args)
        print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores; Python {platform.python_version()}\n"
        f"command: python benchmarks/vector_speed.py {' '.join(arguments)}\n"
    )
    print("| environment | batched us/env-step | sync us/env-step | sync / batched |")
    print("|---|---|---|---|")
    for env_id in args.envs or spacegc_envs.env_ids():
        figures = [
            microseconds_per_env_step(
                gym.make_vec(
                    env_id,
                    num_envs=args.num_envs,
                    vectorization_mode=mode,
                    control_mode=args.mode,
                ),
                args.steps,
            )
            for mode in ("vector_entry_point", "sync")
        ]
        print(f"| {env_id} | {figures[0]:.1f} | {figures[1]:.1f} | {figures[1] / figures[0]:.2f} |")


if __name__ == "__main__":
    main()
