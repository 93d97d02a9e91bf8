"""Expert relabelling (DAgger) of a behavioural-cloning G&CNET: fly it, re-solve where it went,
retrain.

    python baselines/dagger.py --scenario psyche --out runs/dagger_psyche      # from the shipped BC
    python baselines/dagger.py --init runs/bc/gcnet.npz --scenario psyche      # from another network
    python baselines/dagger.py --quick                                         # the pipeline, small

GTOC11's shipped network was made this way (its card's ``training_chain`` has the exact commands):
``--scenario gtoc11 --rounds 3 --episodes 20 --states 10 --max-distance 100 --relabelled-share 0.5
--epochs 30 --lr 3e-4``, then twice more from the last round (``--init DIR/round_3/gcnet.npz
--relabelled DIR/relabelled.npz --start-states 400``, the second with ``--first-round 7``).

Cloning optimal examples teaches the network the optimal action along the examples' tube; flown,
its small errors take it out of the tube, where it has seen nothing (the distribution shift that
the paper names as BC's weakness and leaves to future work). DAgger (Ross, Gordon and Bagnell,
2011) adds expert labels where the network actually goes. Each round:

1. **Fly** the current network under the paper's uncertainty kinds (``--kinds``, default IC, ZOH,
   OD, EX) as the benchmark protocol flies them (IC inside the dynamics, the others in
   zero-order hold at the preset's action interval), on training seeds only (below 2**30, so
   never the protocol's dev or test episodes), ``--episodes`` per kind.
2. **Pick states**: the true states (not the orbit-determination estimates) at ``--states``
   evenly spaced steps of each episode, its start included, while the time flown is below ``--time-fraction`` of the
   nominal time of flight (an episode that strays far is cut there too: a visited state farther
   than ``--max-distance`` initial-condition boxes from every known extremal point is dropped); and
   ``--start-states`` starts drawn as the IC preset draws them (the IC episodes' own starts, one
   per episode, cover its six- or seven-dimensional box thinly); and ``--tube-states`` states
   of the nominal extremal at random times before ``--time-fraction`` of its time of flight,
   displaced as the OD preset displaces an observation (uniform per component within
   ``--tube-scale`` times its position and velocity errors). These are DART's states (Laskey et
   al., 2017: the expert's corrections from small disturbances of its own path), the ones a
   flight under orbit-determination, missed-thrust or thrust errors leaves the tube by; they need
   no flying (``--episodes 0`` relabels them alone), and solve from the nominal's neighbouring
   point in a few continuation steps.
3. **Solve** the free-final-time optimal control problem from each state (indirect shooting with
   H = 0 at the stored solution's smoothing; :class:`~spacegc_envs.expert.shooting.Shooter`).
   Warm start: the nearest point, in the network's standardised inputs, of every extremal known
   so far (the nominal's and each relabelled one's, densely along their arcs: a point of an
   extremal is the start of its own tail, with its costates and time to go), then continuation in
   the initial state from that point to the visited one, halving the step where a solve fails.
4. **Label**: each new extremal is sampled along its whole arc (``--samples`` jittered times):
   states, optimal throttle and thrust direction, as the BGOE data. Arcs that pass below the
   surface (landings) are dropped.
5. **Retrain**: the network is fine-tuned from its current weights on the original BGOE data
   (the recipe's, regenerated) plus every relabelled example so far (aggregated, as DAgger does;
   repeated so that they make up ``--relabelled-share`` of each epoch), with the standardisation
   of the network being fine-tuned kept fixed.
6. **Score** the round on the protocol's dev split (``--dev-samples`` per kind; the test split is
   left for the final record).

Scenarios whose target is fixed in their frame (GTOC11 in its rotating frame, Psyche, 67P) are
re-solved with a free final time from each state; Earth-Mars (Mars moves, the time of flight T is
fixed) with the fixed time T - t from a state at elapsed time t, to Mars' state at T (or, for a
network of a recipe with ``data.aim_point_fraction``, to that recipe's aim point co-moving with
Mars: ``--recipe``). With a recipe's ``data.thrust_fraction`` the re-solves are the weaker
engine's problem, as its bundles were.
A clock network (``time_input``, fixed-time cases only) is relabelled with its clock: each label
carries the time flown at it (t plus its time along the arc), and the BGOE examples theirs
(``bc.with_clock``).
Writes under ``--out``: ``round_K/gcnet.npz``
and ``round_K/card.json`` per round, ``history.json`` (every round's counts, wall times and dev
results) and the relabelled examples (``relabelled.npz``).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bc

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.evaluation.policies import GCNetPolicy
from spacegc_envs.evaluation.protocol import CURRENT_PROTOCOL, TRAINING_SEED_LIMIT
from spacegc_envs.evaluation.runner import evaluate
from spacegc_envs.expert.bgoe import ic_box, torch_dataset
from spacegc_envs.expert.continuation import ContinuationStalled, continue_in
from spacegc_envs.expert.shooting import Shooter
from spacegc_envs.expert.solutions import propagate_solution
from spacegc_envs.gcnet import load_gcnet, save_gcnet
from spacegc_envs.policies import load as load_policy
from spacegc_envs.scenarios import ENV_IDS, SurfaceEvent, get_scenario
from spacegc_envs.wrappers.presets import UNCERTAINTY_KINDS, get_preset, get_presets

QUICK = {"episodes": 2, "states": 2, "rounds": 1, "count": 20, "epochs": 2, "dev_samples": 2}
# Seeds of round r, kind k, episode i: ROUND_SEED_STRIDE r + KIND_SEED_STRIDE k + i (< 2**30).
ROUND_SEED_STRIDE = 10_000_000
KIND_SEED_STRIDE = 100_000
# Extremal points kept per arc for the warm-start library.
LIBRARY_POINTS_PER_ARC = 50


class ExtremalLibrary:
    """Points (state, costates, time to go) of known extremals, searched in standardised inputs."""

    def __init__(self, n: int, scale: np.ndarray) -> None:
        self.n, self.scale = n, np.asarray(scale, dtype=float)
        self.states = np.empty((0, n))
        self.costates = np.empty((0, n))
        self.time_to_go = np.empty(0)

    def add_arc(self, t: np.ndarray, z: np.ndarray, tf: float) -> None:
        """Add the points of an extremal sampled at times ``t`` (z: (len(t), 2n)), tf its end."""
        n = self.n
        self.states = np.vstack([self.states, z[:, :n]])
        self.costates = np.vstack([self.costates, z[:, n:]])
        self.time_to_go = np.concatenate([self.time_to_go, tf - t])

    def nearest(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(state, costates, time to go, distance in standardised units) of the nearest point."""
        d = np.linalg.norm((self.states - state) / self.scale, axis=1)
        k = int(np.argmin(d))
        return self.states[k], self.costates[k], float(self.time_to_go[k]), float(d[k])


def solve_from(
    shooter: Shooter,
    start: tuple[np.ndarray, np.ndarray, float],
    state: np.ndarray,
    epsilon: float,
    min_step: float = 1.0 / 16,
    time_to_go: float | None = None,
):
    """The extremal from ``state`` by continuation from the known extremal point ``start`` =
    (state, costates, time to go); None where the continuation stalls. Free final time, or with
    ``time_to_go`` (a fixed-time shooter) the fixed-time one lasting that long, the duration
    continued from the start's alongside the state."""
    x_a, lam, tf = start
    fixed = time_to_go is not None

    def solve(trial, guess):  # guess: (costates, duration) of the last extremal solved
        costates, duration = guess
        shooter.x0 = x_a + trial * (state - x_a)
        unknowns = costates / shooter.scale
        if not fixed:
            unknowns = np.append(unknowns, duration)
        fixed_tf = tf + trial * (time_to_go - tf) if fixed else None
        return shooter.solve(unknowns, epsilon, tf=fixed_tf, tol=1e-9, maxfev=60)

    try:
        _, result = continue_in(
            solve,
            (lam, tf),
            0.0,
            1.0,
            1.0,
            min_step,
            growth=2.0,
            what="the start state",
            accepted=lambda r: r.success and r.tf > 0,
            next_guess=lambda r: (r.costates0, r.tf),
        )
    except ContinuationStalled:
        return None
    return result


def label_arc(problem, integrator, state, result, samples: int, rng, altitude=None):
    """(times, z, throttle, direction, switching) along the extremal of ``result`` from ``state``, sampled
    at jittered times, or None if it fails or passes below the surface."""
    tf = result.tf
    # Even grid with each interior point moved within its cell: switches between grid times are
    # sampled too (as the BGOE generator does).
    grid = np.linspace(0.0, tf, samples)
    cell = tf / (samples - 1)
    grid[1:-1] += rng.uniform(-0.5, 0.5, samples - 2) * cell
    integrator.time = 0.0
    integrator.state[:] = np.concatenate([state, result.costates0])
    if len(integrator.pars):  # the smoothing eps (mass cases; the time-optimal law has none)
        integrator.pars[0] = result.epsilon
    out = integrator.propagate_grid(grid)
    z = out[-1]
    if len(z) != samples or not np.all(np.isfinite(z)):
        return None
    if altitude is not None:
        h = np.asarray(altitude(z[:-1, :3] * problem.scenario.units.length_m), dtype=float)
        if np.any(h <= -1.0):
            return None
    ev = problem.evaluate(z, result.epsilon, with_rhs=False)
    return grid, z, ev["throttle"], ev["direction"], ev["switching"]


def fly(path: Path, env_id: str, kinds, episodes: int, round_index: int):
    """Episodes of the network at ``path`` under ``kinds`` on training seeds, trajectories kept."""

    def seeds(kind: str, i: int) -> int:
        seed = ROUND_SEED_STRIDE * round_index + KIND_SEED_STRIDE * (kinds.index(kind) + 1) + i
        assert seed < TRAINING_SEED_LIMIT
        return seed

    return evaluate(
        GCNetPolicy(str(path)),
        env_id,
        kinds=kinds,
        samples=episodes,
        processes=1,
        progress=False,
        record_trajectories=kinds,
        integrated_kinds=CURRENT_PROTOCOL.integrated_kinds,
        sample_seeds=seeds,
    )


def dev_score(path: Path, env_id: str, samples: int) -> dict:
    """r / x converged in % per kind on the protocol's dev split (the nominal: one episode)."""
    result = evaluate(
        GCNetPolicy(str(path)),
        env_id,
        kinds=CURRENT_PROTOCOL.kinds,
        samples=samples,
        processes=1,
        progress=False,
        record_trajectories=False,
        integrated_kinds=CURRENT_PROTOCOL.integrated_kinds,
        sample_seeds=lambda kind, i: CURRENT_PROTOCOL.seed("dev", kind, i),
    )
    score = {}
    for kind in result.kinds:
        runs = result.of_kind(kind)
        converged_position, converged = result.convergence_percent(kind)
        score[kind] = {
            "r": converged_position,
            "x": converged,
            "median_position_error_m": float(np.median([r.position_error_m for r in runs])),
            "median_velocity_error_m_s": float(np.median([r.velocity_error_m_s for r in runs])),
        }
    return score


def visited_states(
    result, states_per_episode: int, time_limit: float, units, step_s: float | None = None
) -> list:
    """(kind, seed, state, elapsed time) picked along each episode's true-state trajectory
    (non-dimensional). ``step_s``: the episodes' action interval (every step but the last, which
    ends on the event, lasts that long); default the mean step."""
    picked = []
    for run in result.results:
        trajectory = np.asarray(run.trajectory, dtype=float)
        steps = len(trajectory)
        if step_s is None:
            dt, last = run.time_of_flight_s / max(1, steps - 1) / units.time_s, steps - 1
        else:  # the last state, after the shorter step that ends on the event, is left out
            dt, last = step_s / units.time_s, steps - 2
        usable = min(last, int(time_limit / dt))
        if usable < 1:
            continue
        # The start is included: under IC it is the perturbed start itself.
        for k in np.unique(np.linspace(0, usable, states_per_episode).astype(int)):
            picked.append((run.kind, run.seed, trajectory[k], k * dt))
    return picked


def state_half_width(position_m: float, velocity_m_s: float, units, n: int) -> np.ndarray:
    """Per-component half-widths (n,) of a box of +-position_m and +-velocity_m_s about a state,
    non-dimensional; the mass components (if any) 0."""
    half_width = np.zeros(n)
    half_width[:3] = position_m / units.length_m
    half_width[3:6] = velocity_m_s / units.velocity_m_s
    return half_width


def preset_starts(nominal: np.ndarray, scenario: str, count: int, rng) -> list:
    """(kind, seed, state, 0) of ``count`` starts drawn as the IC preset draws them: uniform errors
    per component of position, velocity (and mass for the landings) about the nominal start,
    non-dimensional. The IC episodes' starts are among the visited states too, but one per
    episode covers the preset's six- or seven-dimensional box thinly."""
    preset = get_preset(scenario, "IC")
    units = get_scenario(scenario).units
    n = len(nominal)
    half_width = state_half_width(preset.position_error_m, preset.velocity_error_m_s, units, n)
    half_width[6:] = preset.mass_error_fraction * nominal[6:]
    return [
        ("IC start", -1, nominal + rng.uniform(-1.0, 1.0, n) * half_width, 0.0)
        for _ in range(count)
    ]


def tube_states(
    times: np.ndarray,
    z: np.ndarray,
    time_limit: float,
    scenario: str,
    scale: float,
    count: int,
    rng,
) -> list:
    """(kind, seed, state, elapsed time) of ``count`` states of the extremal sampled at
    ``times`` (z: (len(times), 2n), non-dimensional), each at a random sample time below
    ``time_limit``, displaced uniformly per component within ``scale`` times the OD preset's
    position and velocity errors (mass untouched)."""
    preset = get_preset(scenario, "OD")
    units = get_scenario(scenario).units
    n = z.shape[1] // 2
    half_width = state_half_width(
        scale * preset.position_error_m, scale * preset.velocity_error_m_s, units, n
    )
    usable = np.flatnonzero(times < time_limit)
    picked = []
    for k in rng.choice(usable, size=count):
        state = z[k, :n] + rng.uniform(-1.0, 1.0, n) * half_width
        picked.append(("tube", -1, state, float(times[k])))
    return picked


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="psyche", help="gtoc11, psyche or 67p")
    parser.add_argument(
        "--init", type=Path, default=None, help="gcnet.npz to start from (default: shipped BC)"
    )
    parser.add_argument("--card", type=Path, default=None, help="its card.json (input statistics)")
    parser.add_argument(
        "--recipe",
        default=None,
        help="the BC recipe the network was trained with (default: the scenario's committed one): "
        "its bundles make the original examples, its data.aim_point_fraction the re-solves' target",
    )
    parser.add_argument("--data", type=Path, default=None, help="the original BGOE dataset")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--kinds", nargs="+", default=list(UNCERTAINTY_KINDS))
    parser.add_argument("--episodes", type=int, default=25, help="episodes per kind and round")
    parser.add_argument("--states", type=int, default=8, help="states picked per episode")
    parser.add_argument(
        "--start-states",
        type=int,
        default=0,
        help="starts drawn from the IC preset's box per round, relabelled beside the visited states",
    )
    parser.add_argument(
        "--tube-states",
        type=int,
        default=0,
        help="states of the nominal extremal displaced within --tube-scale x the OD preset's "
        "errors, relabelled beside the visited states each round (DART's disturbances)",
    )
    parser.add_argument("--tube-scale", type=float, default=1.0)
    parser.add_argument("--time-fraction", type=float, default=0.9)
    parser.add_argument("--max-distance", type=float, default=50.0)
    parser.add_argument("--samples", type=int, default=100, help="labels per relabelled arc")
    parser.add_argument("--relabelled-share", type=float, default=0.3)
    parser.add_argument("--epochs", type=int, default=20, help="fine-tuning epochs per round")
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--count", type=int, default=None, help="BGOE trajectories per bundle")
    parser.add_argument("--dev-samples", type=int, default=30)
    parser.add_argument(
        "--relabelled",
        type=Path,
        default=None,
        help="relabelled.npz of an earlier run: its examples join the aggregate from the start",
    )
    parser.add_argument(
        "--first-round",
        type=int,
        default=1,
        help="number of the first round: a run continuing another (--init, --relabelled) numbers "
        "its rounds on, so that its episodes fly new training seeds",
    )
    parser.add_argument(
        "--hold-hamiltonian",
        action="store_true",
        help="mass cases with a fixed target: re-solve with a free time at the nominal's H "
        "instead of H = 0 (the problem of BGOE bundles with hold_hamiltonian; 67P's nominal is "
        "fixed-time, and its free-time problem has no optimum short of the nucleus)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/dagger"))
    parser.add_argument("--quick", action="store_true", help="a tiny run of the whole pipeline")
    args = parser.parse_args(argv)
    if args.quick:
        args.episodes, args.states, args.rounds = QUICK["episodes"], QUICK["states"], 1
        args.count, args.epochs = QUICK["count"], QUICK["epochs"]
        args.dev_samples = QUICK["dev_samples"]
    scenario = get_scenario(args.scenario)
    name = scenario.name
    # A target fixed in the frame: the free-final-time problem from each visited state. A moving
    # target (Earth-Mars) with a fixed time of flight T: the fixed-time problem from a state at
    # elapsed time t, lasting T - t, to the target's state at T (the BGOE data's convention too:
    # its target does not move, it is Mars at the nominal arrival).
    fixed_time = scenario.target_motion != "fixed"
    if args.rounds < 1 or args.episodes < 0 or args.states < 1 or args.first_round < 1:
        parser.error("--rounds, --first-round and --states must be >= 1, --episodes >= 0")
    if args.tube_states < 0 or args.start_states < 0 or not args.tube_scale > 0:
        parser.error("--tube-states and --start-states must be >= 0 and --tube-scale > 0")
    if args.episodes + args.tube_states + args.start_states == 0:
        parser.error("nothing to relabel: give --episodes, --tube-states or --start-states")
    if not 0.0 < args.relabelled_share < 1.0:
        parser.error(f"--relabelled-share must lie in (0, 1), got {args.relabelled_share!r}")
    if args.hold_hamiltonian and (fixed_time or not scenario.has_mass):
        parser.error(f"--hold-hamiltonian needs a mass case with a fixed target, not {name!r}")
    kinds = tuple(k.upper() for k in args.kinds)
    torch.set_num_threads(max(1, args.threads))
    env_id = ENV_IDS[name]
    argv = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "baselines/dagger.py", *map(str, argv)])
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    start_wall = time.perf_counter()

    # The network to start from and the standardisation it was trained with.
    if args.init is None:
        shipped = load_policy("bc", name)
        network, parameters, card = shipped.network, shipped.parameters, shipped.card
    else:
        network, parameters, _ = load_gcnet(args.init)
        card_path = args.card or args.init.with_name("card.json")
        card = json.loads(card_path.read_text())
    if network.time_input and not fixed_time:
        # A relabelled arc's clock is the time flown; the BGOE examples' is tf - t_go, the
        # same clock only where the time of flight is fixed.
        raise SystemExit(f"{name}: DAgger relabels clock networks of fixed-time cases only")
    statistics = (
        np.array(card["training"]["input_mean"]),
        np.array(card["training"]["input_std"]),
    )
    recipe = bc.load_recipe(args.recipe or name)
    if recipe["scenario"] != name:
        parser.error(f"--recipe is a {recipe['scenario']} recipe, not {name}'s")
    recipe["training"].update({"epochs": args.epochs, "lr": args.lr, "seed": args.seed})
    recipe["training"]["lr_final"] = args.lr / 10.0

    # The original examples.
    data = args.data
    if data is None:
        if args.count is not None:
            for bundle in recipe["data"]["bundles"]:
                bundle["count"] = args.count
        data = bc.generate_recipe_data(recipe, Path(args.out) / "bgoe_data")
    original = torch_dataset(data, with_switching=bc.uses_switching(recipe))
    if network.time_input:
        original = bc.with_clock(original, name)
    data_summary = bc.data_summary(data)
    start_samples = int(card.get("training", {}).get("samples_seen", 0))
    samples_seen = start_samples
    print(f"{name}: {len(original)} original examples from {data}", flush=True)

    solution = bc.recipe_solution(recipe)  # the nominal, the recipe's aim point or thrust margin
    problem = solution.problem
    n = problem.n
    if fixed_time:
        shooter = Shooter(problem, final_target=solution.final_target())
    elif args.hold_hamiltonian:
        shooter = Shooter(problem, free_time=True, hamiltonian=solution.hamiltonian)
    else:
        shooter = Shooter(problem, free_time=True)
    integrator = problem.integrator()
    altitude = None
    if isinstance(scenario.event, SurfaceEvent):
        from spacegc_envs.expert.surface import altitude_function

        altitude = altitude_function(name)[0]
    library = ExtremalLibrary(n, statistics[1][:n])
    t, z = propagate_solution(solution, 1001)
    library.add_arc(t, z, solution.time_of_flight)
    box = np.concatenate([np.full(3, ic_box(problem)[0]), np.full(3, ic_box(problem)[1])])
    rng = np.random.default_rng(args.seed)
    # "clock": the time flown at each label (non-dimensional), the clock network's last input.
    relabelled = {"state": [], "throttle": [], "direction": [], "switching": [], "clock": []}
    if args.relabelled is not None:
        with np.load(args.relabelled) as earlier:
            for key in relabelled:
                if key in earlier and len(earlier[key]):
                    relabelled[key].append(earlier[key])
    path = out / "round_0" / "gcnet.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    save_gcnet(path, network, parameters, {"trained_with": "BC", "scenario": name})
    history = []
    score = dev_score(path, env_id, args.dev_samples)
    history.append({"round": 0, "dev": score, "wall_s": time.perf_counter() - start_wall})
    print(f"round 0 (start) dev: {json.dumps(score)}", flush=True)
    for round_index in range(args.first_round, args.first_round + args.rounds):
        tick = time.perf_counter()
        flown, picked = None, []
        time_limit = args.time_fraction * solution.time_of_flight
        if args.episodes:
            flown = fly(path, env_id, kinds, args.episodes, round_index)
            interval_s = get_presets(name).evaluation_action_interval_s
            picked = visited_states(flown, args.states, time_limit, scenario.units, interval_s)
        picked += preset_starts(solution.initial_state, name, args.start_states, rng)
        picked += tube_states(t, z, time_limit, name, args.tube_scale, args.tube_states, rng)
        fly_wall = time.perf_counter() - tick
        tick = time.perf_counter()
        tally = {"picked": len(picked), "too_far": 0, "failed": 0, "below_surface": 0, "solved": 0}
        for index, (_kind, _seed, state, elapsed) in enumerate(picked):
            if index and index % 50 == 0:
                print(f"  relabelling: {index} / {len(picked)} states, {tally}", flush=True)
            nearest = library.nearest(state)
            far = np.max(np.abs(state[:6] - nearest[0][:6]) / box)
            if not math.isfinite(far) or far > args.max_distance:
                tally["too_far"] += 1
                continue
            time_to_go = solution.time_of_flight - elapsed if fixed_time else None
            result = solve_from(
                shooter, nearest[:3], state, solution.epsilon, time_to_go=time_to_go
            )
            if result is None:
                tally["failed"] += 1
                continue
            arc = label_arc(problem, integrator, state, result, args.samples, rng, altitude)
            if arc is None:
                tally["below_surface"] += 1
                continue
            times, arc_z, throttle, direction, switching = arc
            tally["solved"] += 1
            relabelled["state"].append(arc_z[:, :n])
            relabelled["throttle"].append(throttle)
            relabelled["direction"].append(direction)
            relabelled["switching"].append(switching)
            relabelled["clock"].append(elapsed + times)
            keep = np.linspace(0, len(times) - 1, min(len(times), LIBRARY_POINTS_PER_ARC))
            keep = keep.astype(int)
            library.add_arc(times[keep], arc_z[keep], result.tf)
        solve_wall = time.perf_counter() - tick
        tick = time.perf_counter()
        arrays = {k: np.concatenate(v) if v else np.empty((0,)) for k, v in relabelled.items()}
        np.savez(out / "relabelled.npz", **arrays)
        dataset = bc.combined_dataset(original, arrays, args.relabelled_share)
        trained = bc.train(dataset, network, recipe, initial=parameters, statistics=statistics)
        parameters = trained.pop("parameters")
        train_wall = time.perf_counter() - tick
        path = out / f"round_{round_index}" / "gcnet.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        save_gcnet(path, network, parameters, {"trained_with": "BC + DAgger", "scenario": name})
        tick = time.perf_counter()
        score = dev_score(path, env_id, args.dev_samples)
        dev_wall = time.perf_counter() - tick
        flown_rate = {} if flown is None else {k: flown.convergence_percent(k)[1] for k in kinds}
        entry = {
            "round": round_index,
            "flown_training_seeds_x_percent": flown_rate,
            "states": tally,
            "relabelled_examples": len(arrays["state"]),
            "training": trained,
            "dev": score,
            "wall_s": {"fly": fly_wall, "solve": solve_wall, "train": train_wall, "dev": dev_wall},
        }
        history.append(entry)
        samples_seen += trained["samples_seen"]
        card_out = {
            "format": "spacegc-envs policy card",
            "format_version": 1,
            # Behavioural cloning, on the BGOE examples and the expert's relabelled ones: what
            # policies.load("bc", name) and network="bc" pick once shipped (bc.py --ship DIR).
            "method": "bc",
            "variant": "bc+dagger",
            "scenario": name,
            "env_id": env_id,
            "network_file": path.name,
            "sha256": bc.sha256(path),
            "architecture": card["architecture"],
            "n_parameters": network.n_parameters,
            "command": command,
            "git": bc.git_commit(),
            "started_from": {
                "command": card.get("command"),
                "sha256": card.get("sha256"),
                "samples_seen": start_samples,
            },
            "recipe": recipe,
            "seeds": {"dagger": args.seed, "data": recipe["data"]["seed"], "training": args.seed},
            "data": {**data_summary, "relabelled_examples": len(arrays["state"])},
            "rounds": history,
            "training": {
                **trained,
                "round_samples_seen": trained["samples_seen"],
                # Everything the network was trained on, from its first BC epoch on.
                "samples_seen": samples_seen,
                "input_mean": statistics[0].tolist(),
                "input_std": statistics[1].tolist(),
            },
            "machine": bc.machine(),
            "wall_time_s": {"total": time.perf_counter() - start_wall},
            "nominal": bc.fly_nominal(name, network, parameters),
        }
        (path.parent / "card.json").write_text(json.dumps(card_out, indent=1) + "\n")
        (out / "history.json").write_text(json.dumps(history, indent=1) + "\n")
        print(
            f"round {round_index}: flown x% {json.dumps(flown_rate)}; states {json.dumps(tally)}; "
            f"dev {json.dumps(score)}; wall {json.dumps(entry['wall_s'])}",
            flush=True,
        )


if __name__ == "__main__":
    main()
