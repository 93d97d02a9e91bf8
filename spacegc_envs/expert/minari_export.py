"""A BGOE dataset directory as a Minari dataset, in the environment's conventions.

Offline-RL and imitation libraries read Minari datasets (``minari.load_dataset``; TorchRL's
``MinariExperienceReplay``; d3rlpy through the episodes' arrays). :func:`export` converts any
directory in the format of :mod:`spacegc_envs.expert.bgoe` (``manifest.json`` and npz chunks,
relabelled data written in that format included) into one, with the registered environment's
spec (``SpaceGC/Psyche-v0`` etc., its default options) as both the collecting and the evaluation
environment. Nothing is re-integrated: every number comes from the stored trajectories.

One episode is one stored trajectory, its S samples taken as the environment's steps:

* **observations** ``(K + 1, n)`` float32: the stored states x_0 .. x_K, which are already in the
  environment's observation convention (the scenario's non-dimensional units, ``env.unwrapped.
  units``: position / length unit, velocity / (length unit / time unit), mass / m0; n = 7 with the
  mass, 6 for GTOC11). :func:`export` refuses a dataset whose manifest gives other units.
* **actions** ``(K, a)`` float32: the expert's control at x_k in the action meaning of
  :mod:`spacegc_envs.control`: ``(2 tau - 1, d_x, d_y, d_z)`` for the mass-optimal cases (tau the
  optimal throttle, d the unit thrust direction), ``d`` alone for the time-optimal GTOC11. By the
  coast rule a unit ``d`` thrusts at 1 - 6.2e-6 of the commanded throttle. Components are clipped
  to [-1, 1] (a float32 unit vector can exceed it by one rounding).
* **rewards** ``(K,)``: what the environment's reward gives for the transition x_k -> x_(k+1)
  (:mod:`spacegc_envs.rewards`): c log(m_(k+1) / m_k) in m/s (mass cases), -dt_k / t_scale
  (time-optimal); the last step adds the terminal part r_x of the state it ends in, computed with
  the environment's target, scenario and reward functions.
* **terminations** / **truncations** ``(K,)``: the episode ends at the first sample at which one of
  the environment's terminal events holds (inside the target sphere at that time, at or below the
  landing's event level, inside the crash radius, beyond the escape radius), terminated there,
  with r_x. The environment itself stops at the crossing, somewhere between the last two samples,
  and scores r_x there; here r_x is that of the last sample, the first one past the crossing.
  Every BGOE trajectory ends at the target (the nominal final position and velocity), on or past
  the target event, so K <= S - 1; a trajectory that never meets an event (none so far) keeps all
  its samples, truncated, without r_x.
* **infos** ``(K + 1,)`` per key: the environment's per-step ``info`` keys (``time_of_flight_s``,
  ``position_error_m``, ``velocity_error_m_s``, ``mass_kg``, ``final_mass_fraction``) at each
  sample. The hold interval of action k, in seconds, is ``diff(infos["time_of_flight_s"])[k]``:
  with even sample times one interval per episode, T / (S - 1), not the registered environment's
  ``action_interval_s``; with jittered ones it varies from step to step.
* **episode metadata** (``dataset.storage.get_episode_metadata``): ``options``, the
  ``env.reset(options=...)`` that starts the environment at the trajectory's first state (SI,
  from the float64 ``initial_state``); ``bgoe_row`` (the trajectory's row in the source
  dataset), ``bgoe_bundle`` and ``time_of_flight_s``.

Time: every episode starts at t = 0, as the environment's episodes do, and the targets and events
are evaluated at the time since the trajectory's start. For the moving targets (GTOC11 and
Earth-Mars), a bundle with T != nominal tf ends at the target's position at the nominal arrival
(see :mod:`~spacegc_envs.expert.bgoe`), which the environment's target passes |T - tf| earlier
or later: its episodes end that far off (tens of thousands of km against the 577,000 and 924,000
km event radii).

Replaying a stored episode's actions with ``gymnasium.make(env_id, action_interval_s=hold)``
from its ``options`` reproduces its states up to the zero-order hold's error: the expert's control
varies within each interval, the replay holds its value at the interval's start
(``tests/test_minari_export.py`` bounds the error from the hold interval and checks it).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from spacegc_envs.expert.bgoe import read_manifest
from spacegc_envs.rewards import fuel_optimal_terminal_reward, scenario_time_optimal_terminal_reward
from spacegc_envs.scenarios import ENV_IDS, SphereEvent
from spacegc_envs.targets import scenario_target

# The environment's per-step info keys (SpacecraftGuidanceEnv's STEP_INFO_KEYS), named here
# because this subpackage reaches the environments only through Gymnasium.
INFO_KEYS = (
    "time_of_flight_s",
    "position_error_m",
    "velocity_error_m_s",
    "mass_kg",
    "final_mass_fraction",
)
# TorchRL's MinariExperienceReplay reads main_data.hdf5: the format it loads as it is.
DEFAULT_DATA_FORMAT = "hdf5"
# A stored coordinate is float32: an event test at a sample allows this much of |x| (two
# roundings), so that a trajectory ending exactly on its event level is seen to reach it.
_FLOAT32_SLACK = 2.0 * float(np.finfo(np.float32).eps)


def require_minari() -> None:
    """Raise ``ValueError`` with the install command when Minari (with its HDF5 backend) is
    missing: before a long generation, not after it."""
    try:
        import h5py  # noqa: F401
        import minari  # noqa: F401
    except ImportError as error:
        raise ValueError(
            f"Minari datasets need minari and h5py ({error}); install them with "
            "pip install 'spacegc-envs[minari]'"
        ) from None


def expert_actions(throttle: np.ndarray, direction: np.ndarray, fuel_optimal: bool) -> np.ndarray:
    """Actions (..., 4) or (..., 3) float32 of the expert's throttle (...) and unit direction
    (..., 3), in the environments' action meaning (:mod:`spacegc_envs.control`)."""
    direction = np.asarray(direction, dtype=np.float64)
    if fuel_optimal:
        throttle = np.asarray(throttle, dtype=np.float64)[..., None]
        actions = np.concatenate([2.0 * throttle - 1.0, direction], axis=-1)
    else:
        actions = direction
    return np.clip(actions, -1.0, 1.0).astype(np.float32)


def _sample_times(manifest: dict, arrays: dict) -> np.ndarray:
    """(N, S) float64 times since each trajectory's start (non-dimensional)."""
    duration = arrays["time_of_flight"]
    samples = arrays["state"].shape[1]
    if manifest.get("sample_times", "even") == "even":
        # Exact: the generator's grid (bgoe.Generator.sample_times), not the float32 time_to_go.
        return duration[:, None] * np.arange(samples)[None, :] / (samples - 1)
    return duration[:, None] - arrays["time_to_go"].astype(np.float64)


class _EnvironmentRules:
    """The registered environment's units, events and rewards, applied to stored samples."""

    def __init__(self, env) -> None:
        base = env.unwrapped
        self.scenario = base.scenario
        self.units = base.units
        self.events = base.terminal_events
        self.target = scenario_target(self.scenario)
        self.fuel_optimal = self.scenario.objective == "mass"
        self.dimension = base.observation_space.shape[0]

    def first_event(self, states: np.ndarray, times: np.ndarray) -> np.ndarray:
        """(N,) index of each trajectory's first sample where a terminal event holds; -1: none."""
        s, u = self.scenario, self.units
        count, samples, _ = states.shape
        position = states[..., :3].astype(np.float64)
        radius = np.linalg.norm(position, axis=-1)
        slack = _FLOAT32_SLACK * radius
        flat = states.reshape(-1, states.shape[-1]).astype(np.float64).T
        e_r, _ = self.target.errors_many(flat, times.reshape(-1))
        e_r = e_r.reshape(count, samples)
        if isinstance(s.event, SphereEvent):
            hit = e_r <= s.event.radius_m / u.length_m + slack
        else:
            altitude_m = np.asarray(
                self.events.surface_model.altitude(position.reshape(-1, 3) * u.length_m)
            ).reshape(count, samples)
            hit = altitude_m <= self.events.surface_level_m + slack * u.length_m
        if s.crash_radius_m is not None:
            hit |= radius <= s.crash_radius_m / u.length_m + slack
        hit |= radius >= s.escape_radius_m / u.length_m - slack
        return np.where(hit.any(axis=1), hit.argmax(axis=1), -1)

    def infos(self, states: np.ndarray, times: np.ndarray) -> dict[str, np.ndarray]:
        """The environment's per-step info of every sample of one trajectory (S, n)."""
        u = self.units
        e_r, e_v = self.target.errors_many(states.astype(np.float64).T, times)
        mass_kg = (
            states[:, 6].astype(np.float64) * u.mass_kg
            if self.fuel_optimal
            else np.full(len(times), u.mass_kg)
        )
        values = (
            times * u.time_s,
            e_r * u.length_m,
            e_v * u.velocity_m_s,
            mass_kg,
            mass_kg / self.scenario.mass_kg,
        )
        return dict(zip(INFO_KEYS, values, strict=True))

    def step_rewards(self, states: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The environment's per-step rewards of the transitions between the samples."""
        s = self.scenario
        if self.fuel_optimal:
            mass = states[:, 6].astype(np.float64)
            return s.exhaust_velocity_m_s * np.log(mass[1:] / mass[:-1])
        return -np.diff(times) * self.units.time_s / s.objective_time_scale_s

    def terminal_reward(self, state: np.ndarray, t: float, info: dict[str, float]) -> float:
        """The environment's r_x of an episode that ends in ``state`` at time ``t``."""
        s = self.scenario
        if self.fuel_optimal:
            state = state.astype(np.float64)
            return fuel_optimal_terminal_reward(
                s, self.target, t, state[:3], state[3:6], info["mass_kg"]
            ).reward_m_s
        return scenario_time_optimal_terminal_reward(
            s, info["position_error_m"], info["velocity_error_m_s"]
        )

    def reset_options(self, initial_state: np.ndarray) -> dict[str, list[float]]:
        u = self.units
        options = {
            "initial_position_m": (initial_state[:3] * u.length_m).tolist(),
            "initial_velocity_m_s": (initial_state[3:6] * u.velocity_m_s).tolist(),
        }
        if self.fuel_optimal:
            options["initial_mass_kg"] = float(initial_state[6] * u.mass_kg)
        return options


def _check_units(manifest: dict, rules: _EnvironmentRules, directory: Path) -> None:
    u = rules.units
    expected = {"length_m": u.length_m, "time_s": u.time_s, "mass_kg": u.mass_kg}
    given = manifest.get("units", {})
    for key, value in expected.items():
        if key not in given or not math.isclose(given[key], value, rel_tol=1e-12):
            raise ValueError(
                f"{directory}: manifest units {key}={given.get(key)!r}, but the environment "
                f"{ENV_IDS[rules.scenario.name]} observes in {key}={value!r}"
            )
    if len(manifest.get("state_names", ())) != rules.dimension:
        raise ValueError(
            f"{directory}: manifest state_names {manifest.get('state_names')!r} has "
            f"{len(manifest.get('state_names', ()))} entries; the environment observes "
            f"{rules.dimension}"
        )


def episode_buffers(
    directory: str | Path, env, first_id: int = 0
) -> Iterator[tuple[list, list[dict]]]:
    """Per chunk of the BGOE dataset in ``directory``: (Minari ``EpisodeBuffer`` list, episode
    metadata list), ids from ``first_id`` on; ``env`` the registered environment (module doc)."""
    from minari.data_collector import EpisodeBuffer

    directory = Path(directory)
    manifest = read_manifest(directory)
    rules = _EnvironmentRules(env)
    _check_units(manifest, rules, directory)
    row = 0
    for chunk in manifest["chunks"]:
        with np.load(directory / chunk["file"], allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        times = _sample_times(manifest, arrays)
        ends = rules.first_event(arrays["state"], times)
        actions = expert_actions(arrays["throttle"], arrays["direction"], rules.fuel_optimal)
        buffers, metadata = [], []
        for i in range(len(arrays["state"])):
            end = int(ends[i])
            if end == 0:
                raise ValueError(
                    f"{directory / chunk['file']}: trajectory {row} starts where the "
                    "environment's episode would already be over (a terminal event holds at "
                    "its first state)"
                )
            reached = end > 0
            last = end if reached else arrays["state"].shape[1] - 1
            states = arrays["state"][i, : last + 1]
            t = times[i, : last + 1]
            info = rules.infos(states, t)
            rewards = rules.step_rewards(states, t)
            terminations = np.zeros(last, dtype=bool)
            truncations = np.zeros(last, dtype=bool)
            if reached:
                terminations[-1] = True
                final = {k: float(v[-1]) for k, v in info.items()}
                rewards[-1] += rules.terminal_reward(states[-1], float(t[-1]), final)
            else:
                truncations[-1] = True
            buffers.append(
                EpisodeBuffer(
                    id=first_id + row,
                    options=rules.reset_options(arrays["initial_state"][i]),
                    observations=np.ascontiguousarray(states, dtype=np.float32),
                    actions=np.ascontiguousarray(actions[i, :last]),
                    rewards=rewards,
                    terminations=terminations,
                    truncations=truncations,
                    infos=info,
                )
            )
            metadata.append(
                {
                    "bgoe_row": row,
                    "bgoe_bundle": int(arrays["bundle"][i]),
                    "time_of_flight_s": float(arrays["time_of_flight"][i] * rules.units.time_s),
                }
            )
            row += 1
        yield buffers, metadata


@contextlib.contextmanager
def _datasets_root(root: str | Path | None):
    """Minari's local dataset root set to ``root`` for the duration (None: as it is)."""
    if root is None:
        yield
        return
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def export(
    directory: str | Path,
    dataset_id: str,
    *,
    root: str | Path | None = None,
    data_format: str = DEFAULT_DATA_FORMAT,
    author: str = "spacegc-envs",
    author_email: str | None = None,
    code_permalink: str | None = None,
    description: str | None = None,
):
    """Write the BGOE dataset in ``directory`` as the Minari dataset ``dataset_id``; returns it
    (a ``minari.MinariDataset``).

    ``root``: the Minari datasets folder to write into (default Minari's own:
    ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``); load it with
    ``minari.load_dataset(dataset_id)`` with ``MINARI_DATASETS_PATH`` set to the same folder.
    Conventions and units: the module doc.
    """
    require_minari()
    import gymnasium as gym
    import minari
    from minari.dataset.minari_dataset import parse_dataset_id

    directory = Path(directory)
    if not (directory / "manifest.json").is_file():
        raise ValueError(f"{directory}: no manifest.json there, so no BGOE dataset to export")
    manifest = read_manifest(directory)
    scenario = manifest.get("scenario")
    if scenario not in ENV_IDS:
        raise ValueError(
            f"{directory}: manifest scenario {scenario!r} is none of {sorted(ENV_IDS)}"
        )
    try:
        parse_dataset_id(dataset_id)
    except ValueError:
        raise ValueError(
            f"dataset id {dataset_id!r} is not of Minari's form (namespace/)name-v(version), "
            "e.g. 'spacegc/psyche-bgoe-v0'"
        ) from None
    env_id = ENV_IDS[scenario]
    env = gym.make(env_id)
    if description is None:
        bundles = ", ".join(
            f"{b['accepted']} at perturbation {b['perturbation']:g}, tf x {b['tf_factor']:g}"
            for b in manifest["bundles"]
        )
        description = (
            f"Optimal trajectories of {env_id} by backward generation of optimal examples "
            f"(BGOE), seed {manifest['seed']}: {bundles}. {manifest['samples']} samples per "
            f"trajectory ({manifest.get('sample_times', 'even')} sample times), cut at the "
            "environment's terminal event; observations, actions and rewards in the "
            "environment's conventions; each episode's hold interval is the difference of its "
            "infos['time_of_flight_s']."
        )
    from spacegc_envs import __version__

    with _datasets_root(root):
        dataset = None
        for buffers, metadata in episode_buffers(directory, env):
            if dataset is None:
                dataset = minari.create_dataset_from_buffers(
                    dataset_id,
                    buffers,
                    env=env,
                    eval_env=env_id,
                    algorithm_name="BGOE (backward generation of optimal examples)",
                    author=author,
                    author_email=author_email,
                    code_permalink=code_permalink,
                    description=description,
                    data_format=data_format,
                    requirements=[f"spacegc-envs>={__version__}"],
                )
                first = 0
            else:
                first = dataset.total_episodes
                dataset.update_dataset_from_buffer(buffers)
            dataset.storage.update_episode_metadata(metadata, range(first, first + len(metadata)))
    env.close()
    if dataset is None:
        raise ValueError(f"{directory}: the dataset has no chunks")
    return dataset
