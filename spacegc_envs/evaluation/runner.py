"""The Monte Carlo runner: a policy flown on the nominal case and the paper's four error kinds.

Seeds (the same for every policy, so policies meet the same error realisations): sample ``i`` of
kind ``k`` resets its environment with

    seed = SeedSequence([base_seed, KIND_CODES[k], i]).generate_state(1)[0]     (a uint32)

with ``base_seed`` = :data:`DEFAULT_SEED` unless given. Each uncertainty wrapper derives its own
generator from that seed (see :mod:`spacegc_envs.wrappers`), so a realisation depends only on
(base seed, kind, sample index): not on the policy, the number of processes or the order in which
samples run. Results are sorted by sample index.

Every kind runs in zero-order-hold mode at the preset's evaluation action interval dt_ZOH
(1 day, 1 day, 15 s, 1 min), unless ``action_interval_s`` says otherwise, except the kinds in
``integrated_kinds`` (the benchmark protocol's nominal and IC, :mod:`spacegc_envs.evaluation.protocol`),
or all kinds when ``env_kwargs`` say ``control_mode="integrated"``: there a G&CNET policy flies
inside the equations of motion, its file's weights loaded into the integrator, as the pure network
(each step's action is the network's own output, so no perturbation is held). The nominal case is
one episode (it has no randomness). Actions are clipped to the action space (as stable-baselines3
does). Parallel runs use a ``ProcessPoolExecutor`` with the "spawn" start method: heyoka's JIT
state is not safe to fork, and each worker builds its environments once and reuses them.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.evaluation.policies import PolicySpec, resolve_policy
from spacegc_envs.wrappers._common import clear_actuator_faults
from spacegc_envs.wrappers.presets import (
    EVALUATION_KINDS,
    UncertaintyPresets,
    get_presets,
    scenario_name_of_env_id,
    wrap_uncertainty,
)

BACKENDS = ("process", "ray")
DEFAULT_SEED = 20250101
DEFAULT_SAMPLES = 200
KIND_CODES = {kind: code for code, kind in enumerate(EVALUATION_KINDS)}
# Kinds whose trajectories are kept for the bundle plots.
TRAJECTORY_KINDS = ("nominal", "IC")

_ENV_IDS = {
    "gtoc11": "SpaceGC/GTOC11-v0",
    "earth_mars": "SpaceGC/EarthMars-v0",
    "earthmars": "SpaceGC/EarthMars-v0",
    "psyche": "SpaceGC/Psyche-v0",
    "67p": "SpaceGC/67P-v0",
}


def env_id_of(name: str) -> str:
    """A registered id from an id or a scenario name (``"earth_mars"`` -> SpaceGC/EarthMars-v0)."""
    key = str(name).lower().replace("-", "_")
    if key in _ENV_IDS:
        return _ENV_IDS[key]
    if name in gym.registry:
        return name
    raise ValueError(
        f"unknown environment {name!r}; use an id ({sorted(set(_ENV_IDS.values()))}) or a scenario name"
    )


def sample_seed(base_seed: int, kind: str, sample: int) -> int:
    """The reset seed of one sample (see the module docstring)."""
    state = np.random.SeedSequence([int(base_seed), KIND_CODES[kind], int(sample)]).generate_state(
        1
    )
    return int(state[0])


def normalise_kinds(kinds: Sequence[str]) -> tuple[str, ...]:
    by_key = {k.lower(): k for k in EVALUATION_KINDS}
    out = []
    for kind in kinds:
        key = str(kind).strip().lower()
        if key not in by_key:
            raise ValueError(
                f"unknown evaluation kind {kind!r}; known kinds are {EVALUATION_KINDS}"
            )
        out.append(by_key[key])
    # The paper's order, whatever the order given.
    return tuple(k for k in EVALUATION_KINDS if k in out)


@dataclass
class SampleResult:
    """One Monte Carlo episode: the final ``info`` values and, for nominal/IC, the trajectory."""

    kind: str
    sample: int
    seed: int
    outcome: str
    steps: int
    time_of_flight_s: float
    final_mass_fraction: float
    mass_used_kg: float
    position_error_m: float
    velocity_error_m_s: float
    converged_position: bool
    converged: bool
    episode_return: float
    trajectory: np.ndarray | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data.pop("trajectory")
        return data


@dataclass(frozen=True)
class RunConfig:
    """Everything a worker needs to rebuild the evaluation environment and policy (picklable)."""

    env_id: str
    env_kwargs: dict[str, Any]
    presets: UncertaintyPresets
    policy: PolicySpec
    # Kinds whose episodes keep their true-state trajectories (SampleResult.trajectory).
    trajectory_kinds: tuple[str, ...] = TRAJECTORY_KINDS
    # Kinds flown with the policy's network inside the equations of motion.
    integrated_kinds: tuple[str, ...] = ()

    def flight_mode(self, kind: str) -> str:
        """``"integrated"`` (the G&CNET in the dynamics) or the env kwargs' control mode."""
        if kind in self.integrated_kinds:
            return "integrated"
        return self.env_kwargs.get("control_mode", "zoh")

    def env_kwargs_of(self, mode: str) -> dict[str, Any]:
        if mode != "integrated":
            return self.env_kwargs
        network, parameters = self.policy.integrated_network(
            scenario_name_of_env_id(self.env_id, **self.env_kwargs)
        )
        return {
            **self.env_kwargs,
            "control_mode": "integrated",
            "network": network,
            "network_parameters": parameters,
        }


class _TrueStateRecorder(gym.Wrapper):
    """Innermost wrapper: keeps the true observations (below any observation error)."""

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        self.states = [np.array(observation, dtype=float)]
        return observation, info

    def step(self, action):
        out = self.env.step(action)
        self.states.append(np.array(out[0], dtype=float))
        return out


# Per worker process: environments and policies built once, reused for every sample.
_CACHE: dict[Any, Any] = {}
# The configuration the cache was built for (set in each worker by the pool's initializer).
_WORKER_CONFIG: RunConfig | None = None


def _setup(config: RunConfig, kind: str):
    """(wrapped env, true-state recorder, policy) for one sample; the policy is ``None`` for an
    integrated flight (the network inside the environment flies itself).

    The base environment of each flight mode (a JIT compilation: up to tens of seconds for a
    landing's surface model) and the policy are built once per process; the uncertainty wrappers,
    cheap, are built fresh for every sample on top of it, after the previous stack's actuator
    faults are forgotten.
    """
    mode = config.flight_mode(kind)
    if mode not in _CACHE:
        base = gym.make(config.env_id, **config.env_kwargs_of(mode))
        _CACHE[mode] = (base, _TrueStateRecorder(base))
    if mode != "integrated" and "policy" not in _CACHE:
        _CACHE["policy"] = config.policy.build(_CACHE[mode][0].unwrapped.scenario)
    base, recorder = _CACHE[mode]
    clear_actuator_faults(base)
    preset = None if kind == "nominal" else config.presets.of_kind(kind)
    policy = None if mode == "integrated" else _CACHE["policy"]
    return wrap_uncertainty(recorder, kind, preset), recorder, policy


def run_sample(config: RunConfig, kind: str, sample: int, seed: int) -> SampleResult:
    """Fly one episode of ``kind`` reset with ``seed``."""
    if _WORKER_CONFIG is not config:
        _init_worker(config)
    env, recorder, policy = _setup(config, kind)
    low, high = env.action_space.low, env.action_space.high
    observation, info = env.reset(seed=seed)
    network_action = env.unwrapped.network_action if policy is None else None
    total = 0.0
    while True:
        if network_action is not None:
            # The pure network, as a user flies it by hand: env.step(env.unwrapped.network_action())
            action = network_action()
        else:
            # The policy sees the observation and the clock only: the info of an OD-wrapped env
            # also holds the true state, which a policy must not read.
            clock = {"time_of_flight_s": info["time_of_flight_s"]}
            action = np.clip(np.asarray(policy(observation, clock), dtype=np.float32), low, high)
        observation, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if terminated or truncated:
            break
    keep = kind in config.trajectory_kinds
    return SampleResult(
        kind=kind,
        sample=sample,
        seed=seed,
        outcome=str(info["outcome"]),
        steps=int(info["steps"]),
        time_of_flight_s=float(info["time_of_flight_s"]),
        final_mass_fraction=float(info["final_mass_fraction"]),
        mass_used_kg=float(info["mass_used_kg"]),
        position_error_m=float(info["position_error_m"]),
        velocity_error_m_s=float(info["velocity_error_m_s"]),
        converged_position=bool(info["converged_position"]),
        converged=bool(info["converged"]),
        episode_return=total,
        trajectory=np.array(recorder.states, dtype=np.float32) if keep else None,
    )


def _init_worker(config: RunConfig) -> None:
    global _WORKER_CONFIG
    # A new evaluation: what the cache holds was built for another configuration.
    for value in _CACHE.values():
        if isinstance(value, tuple):
            value[0].close()
    _CACHE.clear()
    _WORKER_CONFIG = config


def _run_chunk(tasks: list[tuple[str, int, int]]) -> list[SampleResult]:
    assert _WORKER_CONFIG is not None
    return [run_sample(_WORKER_CONFIG, kind, i, seed) for kind, i, seed in tasks]


@dataclass
class EvaluationResult:
    """All samples of one evaluation, in (kind, sample index) order, and how they were made."""

    env_id: str
    scenario: Any
    policy: PolicySpec
    kinds: tuple[str, ...]
    samples: int
    base_seed: int
    presets: UncertaintyPresets
    env_kwargs: dict[str, Any]
    results: list[SampleResult]
    wall_time_s: float
    processes: int
    # The control mode each kind was flown in ("integrated": the G&CNET in the dynamics).
    flight_modes: dict[str, str] = field(default_factory=dict)
    backend: str = "process"
    reference_time_of_flight_s: float | None = None
    reference_final_mass_fraction: float | None = None

    def of_kind(self, kind: str) -> list[SampleResult]:
        return [r for r in self.results if r.kind == kind]

    def convergence_percent(self, kind: str) -> tuple[float, float]:
        """(% converged in position only, % converged in full state) of one kind."""
        runs = self.of_kind(kind)
        if not runs:
            return math.nan, math.nan
        return (
            100.0 * sum(r.converged_position for r in runs) / len(runs),
            100.0 * sum(r.converged for r in runs) / len(runs),
        )


def evaluate(
    policy: Any,
    env_id: str,
    *,
    kinds: Sequence[str] = EVALUATION_KINDS,
    samples: int = DEFAULT_SAMPLES,
    seed: int = DEFAULT_SEED,
    processes: int | None = None,
    action_interval_s: float | None = None,
    presets: UncertaintyPresets | None = None,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
    record_trajectories: bool | Sequence[str] = True,
    reference_time_of_flight_s: float | None = None,
    reference_final_mass_fraction: float | None = None,
    start_method: str = "spawn",
    integrated_kinds: Sequence[str] = (),
    sample_seeds: Callable[[str, int], int] | None = None,
    backend: str = "process",
) -> EvaluationResult:
    """Monte Carlo evaluation of ``policy`` on ``env_id`` (an id or a scenario name).

    ``policy``: anything :func:`~spacegc_envs.evaluation.policies.resolve_policy` accepts
    (``"zemzev"``, a callable on observations, an SB3 model or ``.zip``, a PolicySpec). ``samples``
    per uncertainty kind (the nominal case is one episode); ``processes`` (default: the CPU count,
    at most the number of chunks; 1 runs in this process); ``presets`` default to the paper's;
    ``env_kwargs`` go to ``gymnasium.make``. ``record_trajectories``: keep the true-state
    trajectories of the kinds in :data:`TRAJECTORY_KINDS` (True), of none (False), or of the kinds
    given (e.g. every kind, for expert relabelling). The reference optimum defaults to the scenario's
    ``reference_*`` fields. ``start_method`` of the worker processes: "spawn" (default) or
    "forkserver"; "fork" is refused (forking a process that has JIT-compiled heyoka code is unsafe).
    ``integrated_kinds``: kinds a G&CNET policy flies inside the equations of motion (see the module
    docstring); other policies fly them in zero-order hold. ``sample_seeds(kind, i)``: the reset
    seed of each sample (default: :func:`sample_seed` with ``seed``). ``backend``: ``"process"``
    (a process pool on this machine) or ``"ray"`` (Ray tasks on the cluster ``RAY_ADDRESS`` names,
    or a local one; ``pip install "spacegc-envs[ray]"``): the same episodes, bit for bit.
    """
    if start_method not in ("spawn", "forkserver"):
        raise ValueError(f"start_method must be 'spawn' or 'forkserver', got {start_method!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not (isinstance(samples, int) and samples >= 1):
        raise ValueError(f"samples must be a positive int, got {samples!r}")
    if processes is not None and not (isinstance(processes, int) and processes >= 1):
        raise ValueError(f"processes must be a positive int, got {processes!r}")
    env_id = env_id_of(env_id)
    kinds = normalise_kinds(kinds)
    if not kinds:
        raise ValueError("no evaluation kinds given")
    env_kwargs = dict(env_kwargs or {})
    spec = resolve_policy(policy)
    scenario_name = scenario_name_of_env_id(env_id, **env_kwargs)
    has_network = spec.integrated_network(scenario_name) is not None
    if env_kwargs.get("control_mode", "zoh") == "integrated":
        if "OD" in kinds:
            raise ValueError(
                "kind 'OD' cannot act in control_mode='integrated' (the network inside the "
                "dynamics reads the true state); leave OD out of kinds"
            )
        if not has_network:
            raise ValueError(
                f"control_mode='integrated' flies a G&CNET inside the dynamics; policy "
                f"{spec.name!r} has no network (use gcnet:PATH)"
            )
        integrated_kinds = kinds
    unknown = set(integrated_kinds) - set(EVALUATION_KINDS) or set(integrated_kinds) & {"OD"}
    if unknown:
        raise ValueError(f"integrated_kinds {sorted(unknown)} cannot be flown integrated")
    # Only a policy with a network can fly inside the dynamics; the others fly those kinds in
    # zero-order hold (and the result says so in flight_modes).
    integrated_kinds = tuple(k for k in kinds if k in integrated_kinds) if has_network else ()
    presets = presets or get_presets(scenario_name)
    if action_interval_s is not None:
        env_kwargs["action_interval_s"] = float(action_interval_s)
    env_kwargs.setdefault("action_interval_s", presets.evaluation_action_interval_s)
    if isinstance(record_trajectories, bool):
        trajectory_kinds = TRAJECTORY_KINDS if record_trajectories else ()
    else:
        trajectory_kinds = normalise_kinds(record_trajectories)
    config = RunConfig(env_id, env_kwargs, presets, spec, trajectory_kinds, integrated_kinds)
    if sample_seeds is None:

        def sample_seeds(kind: str, i: int) -> int:
            return sample_seed(seed, kind, i)

    tasks = [
        (kind, i, int(sample_seeds(kind, i)))
        for kind in kinds
        for i in range(1 if kind == "nominal" else samples)
    ]
    chunk = max(1, min(8, math.ceil(len(tasks) / (4 * (processes or os.cpu_count() or 1)))))
    chunks = [tasks[i : i + chunk] for i in range(0, len(tasks), chunk)]
    processes = min(processes or os.cpu_count() or 1, len(chunks))

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc=f"evaluate {spec.name} on {env_id}", unit="episode")
    start = time.perf_counter()
    try:
        results = _run_chunks(config, chunks, processes, start_method, backend, bar)
    finally:
        # Closed on errors too, so that an error message does not land on the bar's line.
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    results.sort(key=lambda r: (KIND_CODES[r.kind], r.sample))

    probe = gym.make(env_id, **env_kwargs)
    scenario = probe.unwrapped.scenario
    probe.close()
    return EvaluationResult(
        env_id=env_id,
        scenario=scenario,
        policy=spec,
        kinds=kinds,
        samples=samples,
        base_seed=int(seed),
        presets=presets,
        env_kwargs=env_kwargs,
        results=results,
        wall_time_s=wall,
        processes=processes,
        flight_modes={kind: config.flight_mode(kind) for kind in kinds},
        backend=backend,
        reference_time_of_flight_s=(
            scenario.reference_time_of_flight_s
            if reference_time_of_flight_s is None
            else float(reference_time_of_flight_s)
        ),
        reference_final_mass_fraction=(
            scenario.reference_final_mass_fraction
            if reference_final_mass_fraction is None
            else float(reference_final_mass_fraction)
        ),
    )


def _run_chunks(
    config: RunConfig, chunks: list, processes: int, start_method: str, backend: str, bar
) -> list[SampleResult]:
    """Every chunk's samples, on the backend (in this process when ``processes`` is 1)."""
    if backend == "ray":
        return _run_on_ray(config, chunks, bar)
    results: list[SampleResult] = []
    if processes == 1:
        _init_worker(config)
        for tasks_chunk in chunks:
            results.extend(_run_chunk(tasks_chunk))
            if bar is not None:
                bar.update(len(tasks_chunk))
        return results
    context = multiprocessing.get_context(start_method)
    with ProcessPoolExecutor(
        processes, mp_context=context, initializer=_init_worker, initargs=(config,)
    ) as pool:
        futures = [pool.submit(_run_chunk, c) for c in chunks]
        for future in as_completed(futures):
            results.extend(future.result())
            if bar is not None:
                bar.update(len(future.result()))
    return results


def _run_on_ray(config: RunConfig, chunks: list, bar) -> list[SampleResult]:
    """The chunks as Ray tasks (each worker process builds its environments once, as a pool's do);
    on the cluster ``RAY_ADDRESS`` names, or a local one started here."""
    try:
        import ray
    except ImportError as error:
        raise ValueError('backend="ray" needs Ray: pip install "spacegc-envs[ray]"') from error
    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS"), log_to_driver=False)
    run_chunk = ray.remote(_run_chunk_with_config)
    shared = ray.put(config)
    pending = [run_chunk.remote(shared, chunk) for chunk in chunks]
    results: list[SampleResult] = []
    while pending:
        done, pending = ray.wait(pending)
        for chunk_results in ray.get(done):
            results.extend(chunk_results)
            if bar is not None:
                bar.update(len(chunk_results))
    return results


def _run_chunk_with_config(config: RunConfig, tasks: list[tuple[str, int, int]]):
    if _WORKER_CONFIG != config:
        _init_worker(config)
    return _run_chunk(tasks)
