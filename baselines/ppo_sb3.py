"""PPO (stable-baselines3) on a SpaceGC environment in integrated-policy mode.

    python baselines/ppo_sb3.py --env SpaceGC/Psyche-v0 --updates 200 --out runs/psyche
    python baselines/ppo_sb3.py --quick            # a few updates, to check the pipeline

Rollouts run on the batched vector env by default (``--vec-env batched``: all ``--n-envs`` lanes
in one heyoka batch integrator, :mod:`spacegc_envs.integrations.sb3_vec_env`); ``--vec-env dummy``
or ``subproc`` use SB3's own vector envs of single environments (needed for Gymnasium wrappers).

The actor is the paper's RL G&CNET (3 x 32 softplus, tanh output) and its mean is integrated
inside the equations of motion: before every rollout the actor's weights are copied into each
environment's integrator (``env_method("set_network_parameters", w)``, no recompilation), so the
environments fly exactly the network being trained, with only the exploration perturbation held
over each step. Hyperparameters are the paper's (lr 3e-4, clip 0.2, initial std 0.1, 10 epochs,
about 25 episodes per update). Observations are not normalised: the network inside the dynamics
sees the raw (non-dimensional) state, so the actor must too; rewards are normalised (VecNormalize)
because the mass objective's are in m/s.

``--init bc`` (or ``gcnet:PATH``) starts the actor from a trained G&CNET, its architecture and
weights (the paper's future-work suggestion: fine-tune BC with RL); ``--critic-warmup N`` then
trains the critic alone for N updates, so that the first advantages, from an untrained critic, do
not pull the actor off (measured on Psyche: 3 such updates moved the BC network's nominal landing
from 1471 m / 20.4 m/s to 3564 m / 34.2 m/s). ``--initial-conditions IC`` trains under the case's
IC preset, as the paper's RL does. ``--clock`` appends the time of flight to the observation
(``observation_clock=True``) and makes the actor a clock network (``GCNet(time_input=True)``, which
reads ``hy.time`` inside the dynamics): for the fixed-time case (Earth-Mars), and to fine-tune a
clock BC network.

``--control-mode zoh`` trains with the actor's actions held over each step instead (the same
action meaning: in integrated mode the action is the network's output plus the held
perturbation), at ``--action-interval-s`` if given: for a network that is costly to integrate
(Earth-Mars' SIREN network: about 13 ms per integrated step). The card's nominal episode and the
protocol still fly the network inside the dynamics for the nominal and IC kinds, and in
zero-order hold at dt_ZOH for the others.

``--lambert-alpha-grid`` sets the training environments' Lambert arc durations (the reward's
``Scenario.lambert_alpha_grid``: dt_L = alpha c_v m / T_max, the best arc over the grid). With the
paper's grid (0.05, 0.1, 0.2: arcs of 5-22 s on Psyche) the terminal penalty is dominated by the
1-1.6 km between the 1 km event and the target, which the optimum itself leaves: measured on
Psyche's nominal episode, a landing 1132 m and 53.3 m/s from the target (not converged) returns
-352.8, above the shipped BC network's converged, near-optimal 1471 m and 20.4 m/s (-496.5), and
PPO trained on it settles at 28-53 m/s. Adding 0.5 and 1 (an arc as long as the engine needs to
accrue c_v: 110 s) makes the velocity error count: the same two episodes return -233.5 and -111.6,
but position becomes cheap (three seeds drifted to 1.4-4.6 km). A single alpha of 0.5 (55 s)
penalises both: all three seeds passed through converged phases (docs/benchmarks.md, session 7).
The evaluation does not use the reward, so the protocol's figures are comparable either way.

``--reward-velocity-fraction F`` (time objective: GTOC11) penalises velocity errors at the event
above F c_v instead of c_v (``Scenario.reward_velocity_fraction``). The paper's reward is zero
anywhere inside the convergence box, so nothing keeps a policy away from its edge, and a
fine-tune from BC drifts there (GTOC11's e_v at the event creeps towards c_v = 500 m/s, where the
exploration noise makes episodes fail); F < 1 asks for a margin. ``--integrator-tolerance``
sets the training environments' Taylor tolerance (the protocol evaluates at the default).

Writes ``gcnet.npz`` (the trained network, for ``spacegc-envs evaluate --policy gcnet:PATH``),
the SB3 model and the reward scaler's statistics to ``--out`` (default under ``./runs``, which git
ignores). ``--resume DIR --updates N`` goes on with a run that ended (its updates, its wall-time
limit): the model (weights, log std, Adam's state), the reward scaler, the curve and the recipe
come from ``DIR`` (the recipe from its ``card.json``: options given beside ``--resume`` other than
``--updates``, ``--max-wall-s``, ``--checkpoint-every`` and ``--timings`` are refused; the run's
``--checkpoint-every`` holds unless another is given), update numbers and checkpoints go on from
where it stopped, and the card records each leg. A resumed run is not the run that would have
gone on uninterrupted (the environments and SB3 are re-seeded with ``seed + updates so far``, and
the rollout under way when a wall-time limit struck is lost), but the same resume command gives
the same result. Every checkpoint also saves the run's
resumable state, so a run stopped from outside or by an error goes on from its last checkpoint.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import shlex
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor, VecNormalize
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bc  # the model card's helpers (commit, machine, nominal flight, shipping)

import spacegc_envs  # noqa: F401  (registration)
from spacegc_envs.gcnet import GCNet, load_gcnet, save_gcnet
from spacegc_envs.integrations.sb3_n_plus_d import sb3_n_plus_d
from spacegc_envs.integrations.sb3_vec_env import batched_sb3_vec_env
from spacegc_envs.scenarios import get_scenario
from spacegc_envs.wrappers import RedistributionRecorder
from spacegc_envs.wrappers.presets import (
    UNCERTAINTY_KINDS,
    get_presets,
    scenario_name_of_env_id,
)


class GCNetActorCriticPolicy(ActorCriticPolicy):
    """SB3's actor-critic with the paper's actor: softplus hidden layers and a tanh mean.

    ``actor`` = ``(GCNet, flat parameters)`` replaces the actor by that network, weights
    included (a warm start, e.g. from a BC G&CNET, SIREN layers and all); the critic keeps its
    own softplus layers either way.
    """

    def __init__(self, *args, actor: tuple[GCNet, np.ndarray] | None = None, **kwargs):
        self._actor_init = actor
        kwargs.setdefault("net_arch", {"pi": [32, 32, 32], "vf": [64, 64]})
        kwargs.setdefault("activation_fn", nn.Softplus)
        kwargs.setdefault("log_std_init", math.log(0.1))
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        if self._actor_init is None:
            self.action_net = nn.Sequential(self.action_net, nn.Tanh())
        else:
            network, flat = self._actor_init
            if network.output_activation != "tanh":
                raise ValueError("the actor's output activation must be tanh (the action box)")
            layers = list(network.torch_module(flat).float())
            # Hidden layers as the actor's latent, the last Linear and its tanh as the head.
            self.mlp_extractor.policy_net = nn.Sequential(*layers[:-2])
            self.mlp_extractor.latent_dim_pi = network.hidden_sizes[-1]
            self.action_net = nn.Sequential(*layers[-2:])
        # The optimiser was made for the old module list: make it again with the new head.
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def actor_parameters(self) -> np.ndarray:
        """The actor in the G&CNET flat layout (torch ``parameters()`` order of its layers)."""
        layers = [*self.mlp_extractor.policy_net.parameters(), *self.action_net.parameters()]
        return np.concatenate([p.detach().cpu().double().numpy().ravel() for p in layers])


class Checkpoints(BaseCallback):
    """Every ``every`` updates, write the actor (``checkpoints/update_NNNNN.npz``) and the curve so
    far, so that a long run is usable (and its curve readable) before it ends; stop the run once
    ``max_wall_s`` seconds have passed.

    Checkpoint N is written when rollout N ends, before SB3 trains on it: it is the actor that
    flew rollout N (the curve's point N), trained by the N - 1 updates before it, and its card's
    ``samples_seen`` counts the N rollouts. A run of ``--updates N - 1`` ends on the same actor.
    The run's resumable state (model, reward scaler, ``card.json``, ``gcnet.npz``) is saved with
    it, so a resume from a stopped run goes on after rollout N, which is not trained on (as the
    rollout under way is not when the wall-time limit strikes).
    """

    def __init__(self, out: Path, card, sync, every: int, max_wall_s: float | None):
        """``max_wall_s`` limits this leg; the cards count the run's whole wall time
        (``sync.wall_s()``, earlier legs included)."""
        super().__init__()
        self.out, self.card, self.sync = out, card, sync
        self.every, self.max_wall_s = every, max_wall_s
        self._start = time.perf_counter()
        self.stopped_by_wall_time = False

    def _on_rollout_end(self) -> None:
        update = len(self.sync.curve)
        if self.every > 0 and update % self.every == 0:
            card = self.card.write_checkpoint(
                self.out,
                self.model.policy.actor_parameters(),
                self.model.num_timesteps,
                self.sync.curve,
                self.sync.wall_s(),
            )
            # The run's own state too, so that a run stopped from outside, or by an error, goes
            # on (--resume) from its last checkpoint instead of the start of its leg: the model,
            # then the card that counts its updates.
            save_resumable_state(self.model, self.out)
            self.card.adopt_checkpoint(self.out, card)

    def _on_step(self) -> bool:
        # False ends SB3's learn() (the rollout under way is dropped, not trained on).
        if self.max_wall_s is not None and time.perf_counter() - self._start > self.max_wall_s:
            self.stopped_by_wall_time = True
        return not self.stopped_by_wall_time


class PhaseTimes(BaseCallback):
    """Wall time spent in each phase of training: ``env`` (the vector env's steps, integration
    and everything under it), ``policy`` (the actor-critic's forward passes while collecting),
    ``update`` (from the end of one rollout to the start of the next: SB3's ``train``, the PPO
    epochs); what is left of the total is SB3's own loop and the other callbacks (put this one
    last, so that their rollout-end work is not counted as the update's). ``finish()`` after
    ``learn`` counts the last update.

    Nothing that is saved is wrapped: SB3 pickles the model's instance attributes into its zip,
    and the reward scaler with every checkpoint."""

    def __init__(self, model) -> None:
        super().__init__()
        self.seconds = {"env": 0.0, "policy": 0.0, "update": 0.0}
        envs = model.env.venv if isinstance(model.env, VecNormalize) else model.env
        self._wrap(envs, "step_async", "env")
        self._wrap(envs, "step_wait", "env")
        self._wrap(model.policy, "forward", "policy")  # the policy is saved as a state dict
        self._rollout_end: float | None = None

    def _wrap(self, owner, name: str, phase: str) -> None:
        inner = getattr(owner, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - start

        setattr(owner, name, timed)

    def _on_rollout_start(self) -> None:
        self.finish()

    def _on_rollout_end(self) -> None:
        self._rollout_end = time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def finish(self) -> None:
        if self._rollout_end is not None:
            self.seconds["update"] += time.perf_counter() - self._rollout_end
            self._rollout_end = None

    def line(self, total_s: float, samples: int) -> str:
        parts = [
            f"{phase} {seconds / samples * 1e6:.1f} us ({100 * seconds / total_s:.0f} %)"
            for phase, seconds in self.seconds.items()
        ]
        rest = total_s - sum(self.seconds.values())
        return (
            f"timings per sample: {', '.join(parts)}, rest {rest / samples * 1e6:.1f} us "
            f"({100 * rest / total_s:.0f} %); {samples / total_s:.0f} samples/s"
        )


class CriticWarmup(BaseCallback):
    """Hold the actor (and its log std) fixed for the first ``updates`` updates, so that a
    warm-started actor is not moved by advantages from a critic that has learnt nothing yet."""

    def __init__(self, updates: int, done: int = 0) -> None:
        """``done``: updates a resumed run has already made."""
        super().__init__()
        self.updates = updates
        self.rollouts = done

    def _on_rollout_start(self) -> None:
        policy = self.model.policy
        frozen = self.rollouts < self.updates
        actor = [
            *policy.mlp_extractor.policy_net.parameters(),
            *policy.action_net.parameters(),
            policy.log_std,
        ]
        for parameter in actor:
            parameter.requires_grad_(not frozen)
        self.rollouts += 1

    def _on_step(self) -> bool:
        return True


class SyncNetworkIntoEnvs(BaseCallback):
    """Before each rollout, load the actor's weights into every environment's integrator; keep
    the learning curve: per rollout, the samples seen so far, the mean return of the last 100
    episodes (as SB3 logs it) and the share of the rollout's finished episodes that converged
    (within both radii), printed as it goes when ``log`` is given."""

    def __init__(self, log=None, curve: list[dict] | None = None, into_envs: bool = True) -> None:
        """``curve``: a resumed run's curve so far (its updates and wall time go on from it);
        ``into_envs=False`` (zero-order-hold training: the actor's actions are the controls)
        keeps the curve only."""
        super().__init__()
        self.into_envs = into_envs
        self.curve: list[dict] = list(curve or [])
        self.log = log
        self._finished = self._converged = 0
        self._start = time.perf_counter() - (self.curve[-1]["wall_s"] if self.curve else 0.0)

    def wall_s(self) -> float:
        """Seconds of training so far, a resumed run's earlier legs included."""
        return time.perf_counter() - self._start

    def _on_rollout_start(self) -> None:
        if self.into_envs:
            params = self.model.policy.actor_parameters()
            self.training_env.env_method("set_network_parameters", params)

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self._finished += 1
                self._converged += bool(info.get("converged", False))
        return True

    def _on_rollout_end(self) -> None:
        returns = [e["r"] for e in self.model.ep_info_buffer]
        point = curve_point(
            len(self.curve) + 1,
            self.model.num_timesteps,
            returns,
            self._finished,
            self._converged,
            self.wall_s(),
        )
        self.curve.append(point)
        self._finished = self._converged = 0
        if self.log is not None:
            self.log(curve_line(point))


def save_resumable_state(model, out: Path) -> None:
    """What ``--resume`` needs beside the card and the curve: the SB3 model (weights, log std,
    Adam's state) and the reward scaler's statistics."""
    model.save(out / "ppo_model.zip")
    model.get_vec_normalize_env().save(str(out / VEC_NORMALIZE_FILE))


def curve_point(update, samples, last_returns, finished, converged, wall_s) -> dict:
    """One point of the learning curve (``curve.json``; ``baselines/learning_curves.py``)."""
    return {
        "update": int(update),
        "samples": int(samples),
        "mean_return_last_100": float(np.mean(last_returns)) if len(last_returns) else None,
        "episodes": int(finished),
        "converged_percent": 100.0 * converged / finished if finished else None,
        "wall_s": float(wall_s),
    }


def curve_line(point: dict) -> str:
    ret, conv = point["mean_return_last_100"], point["converged_percent"]
    return (
        f"update {point['update']:4d}  samples {point['samples']:8d}  "
        f"return {'-' if ret is None else f'{ret:.4g}'}  episodes {point['episodes']:3d}  "
        f"converged {'-' if conv is None else f'{conv:.0f}'} %  ({point['wall_s']:.0f} s)"
    )


class PolicyCard:
    """Writes a network with its model card (``spacegc_envs.policies``' format, method "ppo"):
    the command, commit, recipe, seed, samples seen, wall time, machine and the nominal episode
    flown with the network inside the dynamics."""

    def __init__(
        self,
        args,
        argv,
        network: GCNet,
        start_parameters: np.ndarray | None,
        script: str = "baselines/ppo_sb3.py",
        algorithm: str = "stable-baselines3 PPO",
    ) -> None:
        """``start_parameters``: the warm start's weights (``args.init``'s), None from scratch."""
        self.args, self.network, self.algorithm = args, network, algorithm
        self.started_from = (
            None
            if start_parameters is None
            else {"init": args.init, "parameters_sha256": parameters_digest(start_parameters)}
        )
        self.command = shlex.join(["python", script, *argv])
        self.git = bc.git_commit((script, "baselines/ppo_sb3.py", "spacegc_envs/integrations"))
        # A resumed run's earlier legs (command, commit, updates, samples), oldest first, and
        # where this leg's reward scaler (VecNormalize's running statistics) came from.
        self.earlier_legs: list[dict] = []
        self.reward_scaler = "new"

    def write(
        self,
        npz: Path,
        flat: np.ndarray,
        samples_seen: int,
        curve: list[dict],
        wall_s: float,
        card_path: Path | None = None,
    ) -> dict:
        """Save the actor ``flat`` to ``npz`` and its card to ``card_path`` (default: beside,
        .json)."""
        args, scenario = self.args, scenario_name_of_env_id(self.args.env)
        npz.parent.mkdir(parents=True, exist_ok=True)
        save_gcnet(
            npz,
            self.network,
            flat,
            {"trained_with": self.algorithm, "env": args.env, "updates": len(curve)},
        )
        recipe = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
        card = {
            "format": "spacegc-envs policy card",
            "format_version": 1,
            "method": "ppo",
            "scenario": scenario,
            "env_id": args.env,
            "network_file": npz.name,
            "sha256": bc.sha256(npz),
            "architecture": asdict(self.network),
            "n_parameters": self.network.n_parameters,
            "command": self.command,
            "git": self.git,
            "recipe": recipe,
            "seeds": {"training": args.seed},
            "started_from": self.started_from,
            "earlier_legs": self.earlier_legs,
            "reward_scaler": self.reward_scaler,
            "training": {
                "algorithm": self.algorithm,
                "updates": len(curve),
                "samples_seen": int(samples_seen),
                "training_wall_s": wall_s,
                "last_update": curve[-1] if curve else None,
            },
            "wall_time_s": {"total": wall_s},
            "machine": bc.machine(),
            "nominal": bc.fly_nominal(scenario, self.network, flat),
        }
        card_path = npz.with_suffix(".json") if card_path is None else card_path
        card_path.write_text(json.dumps(card, indent=1) + "\n")
        return card

    def write_checkpoint(
        self, out: Path, flat: np.ndarray, samples_seen: int, curve: list[dict], wall_s: float
    ) -> dict:
        """``out/checkpoints/update_NNNNN.{npz,json}`` (N = the curve's length) and the curve so
        far (``out/curve.json``); the checkpoint's card."""
        name = f"update_{len(curve):05d}.npz"
        card = self.write(out / "checkpoints" / name, flat, samples_seen, curve, wall_s)
        (out / "curve.json").write_text(json.dumps(curve, indent=1) + "\n")
        return card

    @staticmethod
    def adopt_checkpoint(out: Path, card: dict) -> None:
        """Make checkpoint ``card`` the run's own actor and card (``out/gcnet.npz``,
        ``out/card.json``), as ``--resume`` reads them: a copy, so the nominal is flown once."""
        shutil.copyfile(out / "checkpoints" / card["network_file"], out / "gcnet.npz")
        card = {**card, "network_file": "gcnet.npz"}
        (out / "card.json").write_text(json.dumps(card, indent=1) + "\n")


def load_actor(init: str | None, env_id: str, n_inputs: int, n_outputs: int, clock: bool = False):
    """``(GCNet, flat parameters)`` of ``--init``, or None (train from scratch). ``n_inputs``:
    the observation's size (with ``clock``, the time of flight included: a clock network's)."""
    if init is None:
        return None
    if init == "bc":
        from spacegc_envs import policies

        shipped = policies.load("bc", scenario_name_of_env_id(env_id))
        network, flat = shipped.network, shipped.parameters
    elif init.startswith("gcnet:"):
        network, flat, _ = load_gcnet(init.removeprefix("gcnet:"))
    else:
        raise SystemExit(f"--init must be 'bc' or 'gcnet:PATH', got {init!r}")
    if network.time_input != clock:
        # The SB3 policy evaluates the actor on the observations: the clock must be among them
        # exactly when the network reads one.
        hint = (
            "a clock network: fine-tune it with --clock"
            if network.time_input
            else "it has no clock input: leave out --clock"
        )
        raise SystemExit(f"--init {init}: {hint}")
    if (network.n_inputs, network.n_outputs) != (n_inputs, n_outputs):
        raise SystemExit(
            f"--init {init}: a network with {network.n_inputs} inputs and {network.n_outputs} "
            f"outputs does not fit {env_id} ({n_inputs}, {n_outputs})"
        )
    return network, np.asarray(flat, dtype=np.float64)


def parameters_digest(flat: np.ndarray) -> str:
    """sha256 of a flat parameter vector as float64 (a warm start's, in the card)."""
    return hashlib.sha256(np.ascontiguousarray(flat, dtype=np.float64).tobytes()).hexdigest()


def compose(wrappers):
    """One wrapper class-like callable applying ``wrappers`` in order (SB3's wrapper_class)."""

    def wrap(env):
        for wrapper in wrappers:
            env = wrapper(env)
        return env

    return wrap


VEC_NORMALIZE_FILE = "vec_normalize.pkl"
# What a resumed run's command line may set; everything else is the run's own recipe.
CONTINUATION_OPTIONS = ("updates", "max_wall_s", "checkpoint_every", "timings", "resume")


def resume_recipe(args, parser: argparse.ArgumentParser) -> dict:
    """Set ``args`` to the recipe of the run in ``args.resume`` (its card.json) and return what
    goes on from it: ``curve`` (its learning curve) and ``legs`` (its legs so far, for the card)."""
    run = args.resume
    missing = [n for n in ("card.json", "curve.json", "ppo_model.zip") if not (run / n).is_file()]
    if missing:
        raise SystemExit(f"--resume {run}: no {', '.join(missing)} (a run that ended writes them)")
    defaults = vars(parser.parse_args([]))
    given = sorted(
        "--" + name.replace("_", "-")
        for name, value in vars(args).items()
        if name not in CONTINUATION_OPTIONS and value != defaults[name]
    )
    if given:
        raise SystemExit(
            f"--resume {run} takes the recipe from its card.json; do not give {', '.join(given)}"
        )
    card = json.loads((run / "card.json").read_text())
    for name, value in card["recipe"].items():
        # A resumed leg checkpoints as the run did unless told otherwise: not writing any would
        # lose the leg's checkpoints to choose from.
        inherited = name == "checkpoint_every" and getattr(args, name) == defaults[name]
        if name not in CONTINUATION_OPTIONS or inherited:
            setattr(args, name, value)
    args.out = run
    leg = {
        "command": card["command"],
        "git": card["git"],
        "updates": card["training"]["updates"],
        "samples_seen": card["training"]["samples_seen"],
        "training_wall_s": card["training"]["training_wall_s"],
        "reward_scaler": card.get("reward_scaler", "new"),
    }
    # A run stopped between a checkpoint's writes, or written before checkpoints saved the model
    # and the card, leaves a curve longer than the model's: it is cut back to the card's.
    curve = json.loads((run / "curve.json").read_text())[: leg["updates"]]
    if len(curve) != leg["updates"]:
        raise SystemExit(
            f"--resume {run}: curve.json has {len(curve)} updates, card.json {leg['updates']}"
        )
    return {"curve": curve, "legs": [*card.get("earlier_legs", []), leg]}


def add_recipe_arguments(parser: argparse.ArgumentParser) -> None:
    """The recipe's options that both PPO baselines (SB3 and TorchRL) take."""
    parser.add_argument(
        "--init",
        default=None,
        help="warm start: the actor from a G&CNET file (gcnet:PATH) or this suite's shipped "
        "network of the case (bc); default: the paper's RL actor from scratch",
    )
    parser.add_argument(
        "--clock",
        action="store_true",
        help="the time of flight as the observation's last component and the actor's last input "
        "(observation_clock=True, a clock network: GCNet(time_input=True)); needed to fine-tune "
        "a clock network",
    )
    parser.add_argument(
        "--initial-conditions",
        choices=("nominal", "IC"),
        default="nominal",
        help="train from the nominal start or under the case's IC preset (the paper's RL)",
    )
    parser.add_argument(
        "--training-errors",
        nargs="+",
        choices=("ZOH", "OD", "EX"),
        default=(),
        metavar="KIND",
        help="also train under these kinds' presets (ZOH: missed thrust, whose probability is "
        "per step at dt_ZOH, so it needs --action-interval-s dt_ZOH; OD: observation errors, "
        "which need --control-mode zoh; EX: thrust-execution errors)",
    )
    parser.add_argument(
        "--od-error-scale",
        type=float,
        default=1.0,
        metavar="F",
        help="with --training-errors OD: train on the OD preset's position and velocity errors "
        "times F (a curriculum: 67P's shipped network lands a median 2.4 / 6.0 / 26 / 52 m off "
        "at F = 0 / 0.1 / 0.5 / 1, c_r 5 m; the protocol always flies the preset's own)",
    )
    parser.add_argument(
        "--ic-error-scale",
        type=float,
        default=1.0,
        metavar="F",
        help="with --initial-conditions IC: train from the IC preset's box times F (position, "
        "velocity and mass errors; a curriculum: 67P's network shipped until session 17 landed "
        "a median 2.6 / 3.5 / 5.7 / 12.1 m off at F = 0.1 / 0.25 / 0.5 / 1, c_r 5 m, and the one "
        "trained through F = 0.5, 0.75, 1 ships; the protocol always flies the preset's own)",
    )
    parser.add_argument(
        "--log-std-init", type=float, default=math.log(0.1), help="initial log std (paper: ln 0.1)"
    )
    parser.add_argument("--lr", type=float, default=3e-4, help="learning rate (paper: 3e-4)")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount (SB3's default)")
    parser.add_argument("--gae-lambda", type=float, default=0.95, help="GAE lambda (SB3's)")
    parser.add_argument(
        "--lambert-alpha-grid",
        type=float,
        nargs="+",
        default=None,
        metavar="ALPHA",
        help="the training environments' Lambert arc durations, as fractions of the time the "
        "engine needs to accrue c_v (default: the scenario's, the paper's 0.05 0.1 0.2); on "
        "Psyche 0.5 alone made every seed converge for a while (see the module doc)",
    )
    parser.add_argument(
        "--reward-velocity-fraction",
        type=float,
        default=None,
        metavar="F",
        help="time objective: penalise velocity errors above F c_v at the event (default 1, the "
        "paper's reward; below 1 the reward asks for a margin inside the protocol's box)",
    )
    parser.add_argument(
        "--control-mode",
        choices=("integrated", "zoh"),
        default="integrated",
        help="how the training environments fly the actor: inside the dynamics (the paper's RL) "
        "or its action held over each step (cheap for a network that is costly to integrate)",
    )
    parser.add_argument(
        "--action-interval-s",
        type=float,
        default=None,
        help="the training environments' action interval in seconds (default: the scenario's)",
    )
    parser.add_argument(
        "--integrator-tolerance",
        type=float,
        default=None,
        help="the training environments' Taylor tolerance (default: the integrated mode's "
        "1e-12); evaluation keeps the environment's default",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        help="write the actor with its card and the curve every N updates (0: only at the end)",
    )
    parser.add_argument(
        "--max-wall-s", type=float, default=None, help="stop after this many seconds of training"
    )


def uncertainty_wrappers(args) -> list:
    """The training lanes' uncertainty wrappers: the IC preset (``--initial-conditions IC``) and
    the presets of ``--training-errors``, in the protocol's kind order; refuses a kind whose
    preset would not mean in training what it means in the protocol."""
    scenario = scenario_name_of_env_id(args.env)
    presets = get_presets(scenario)
    kinds = (["IC"] if args.initial_conditions == "IC" else []) + list(args.training_errors)
    if "OD" in kinds and args.control_mode != "zoh":
        raise SystemExit(
            "--training-errors OD needs --control-mode zoh: in integrated mode the network "
            "inside the dynamics reads the true state"
        )
    interval_s = args.action_interval_s or get_scenario(scenario).action_interval_s
    if "ZOH" in kinds and not math.isclose(interval_s, presets.evaluation_action_interval_s):
        raise SystemExit(
            f"--training-errors ZOH: the preset's outage probability is per step of "
            f"{presets.evaluation_action_interval_s:g} s (dt_ZOH), not of {interval_s:g} s; give "
            f"--action-interval-s {presets.evaluation_action_interval_s:g}"
        )
    chosen = {kind: presets.of_kind(kind) for kind in UNCERTAINTY_KINDS if kind in kinds}
    for kind, option, fields in (
        (
            "IC",
            "--ic-error-scale",
            ("position_error_m", "velocity_error_m_s", "mass_error_fraction"),
        ),
        ("OD", "--od-error-scale", ("position_error_m", "velocity_error_m_s")),
    ):
        scale = getattr(args, option.removeprefix("--").replace("-", "_"))
        if not (math.isfinite(scale) and scale > 0):
            raise SystemExit(f"{option} must be a positive number, got {scale}")
        if scale == 1.0:
            continue
        if kind not in chosen:
            given = "--initial-conditions IC" if kind == "IC" else "--training-errors OD"
            raise SystemExit(f"{option} scales the {kind} preset: give {given} too")
        preset = chosen[kind]
        chosen[kind] = dataclasses.replace(
            preset, **{name: getattr(preset, name) * scale for name in fields}
        )
    return [preset.wrap for preset in chosen.values()]


def training_env_options(args) -> dict:
    """The training environments' options beyond the defaults: the reward's arc grid and
    velocity fraction (none: the paper's reward), the action interval and the integrator
    tolerance."""
    options = {}
    if args.action_interval_s is not None:
        options["action_interval_s"] = args.action_interval_s
    if args.lambert_alpha_grid is not None:
        options["lambert_alpha_grid"] = tuple(args.lambert_alpha_grid)
    if args.reward_velocity_fraction is not None:
        options["reward_velocity_fraction"] = args.reward_velocity_fraction
    if args.integrator_tolerance is not None:
        options["integrator_tolerance"] = args.integrator_tolerance
    if getattr(args, "clock", False):
        options["observation_clock"] = True
    return options


def selection_summary(dev_scores: Path) -> dict:
    """How a shipped network was chosen: the dev-split scores of ``select_checkpoint.py``."""
    record = json.loads(Path(dev_scores).read_text())
    best = next(s for s in record["scores"] if s["network"] == record["best"])
    return {
        "criterion": "the best on the protocol's dev split: mean over the uncertainty kinds of "
        "the share converged in full state (baselines/select_checkpoint.py)",
        "protocol": record["protocol"],
        "split": record["split"],
        "samples_per_kind": record["samples_per_kind"],
        "candidates": [s["network"] for s in record["scores"]],
        "chosen": best["network"],
        "chosen_dev_score": best["score"],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SpaceGC/Psyche-v0")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--vec-env", choices=("batched", "dummy", "subproc"), default="batched")
    parser.add_argument(
        "--reward",
        choices=("step", "n+d"),
        default="step",
        help="the environment's step rewards, or the paper's N + D redistribution (rule: "
        "closest approach) applied in the rollout buffer",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--n-steps", type=int, default=None, help="rollout steps per lane (default: 25 episodes)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/ppo_sb3"),
        help="output directory (default runs/ppo_sb3; runs/ is git-ignored)",
    )
    parser.add_argument(
        "--critic-warmup",
        type=int,
        default=0,
        help="updates that train the critic only, the actor held (for a warm start)",
    )
    add_recipe_arguments(parser)
    parser.add_argument(
        "--batch-size", type=int, default=256, help="PPO minibatch size (SB3's 64; ours 256)"
    )
    parser.add_argument(
        "--timings",
        action="store_true",
        help="print where the training time goes (environment, policy, update)",
    )
    parser.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="go on with a run that ended: --updates N more, its recipe, model and reward "
        "scaler (see the module doc)",
    )
    parser.add_argument("--quick", action="store_true", help="3 small updates")
    parser.add_argument(
        "--ship",
        type=Path,
        default=None,
        metavar="RUN_DIR_OR_CARD",
        help="copy a trained run (its card.json) or a checkpoint (checkpoints/update_N.json) "
        "into spacegc_envs/policies/ as ppo_<scenario> and exit",
    )
    parser.add_argument(
        "--selection",
        type=Path,
        default=None,
        metavar="DEV_SCORES",
        help="with --ship: the dev_scores.json of baselines/select_checkpoint.py that chose the "
        "network, summarised into the card",
    )
    args = parser.parse_args(argv)
    if args.ship is not None:
        extra = {} if args.selection is None else {"selection": selection_summary(args.selection)}
        print(f"shipped {bc.ship(args.ship, method='ppo', extra=extra)}")
        return

    resumed = None if args.resume is None else resume_recipe(args, parser)
    if resumed is not None and args.reward == "n+d":
        raise SystemExit("--resume is not supported with --reward n+d")
    probe = gym.make(args.env, observation_clock=args.clock)
    scenario = probe.unwrapped.scenario
    n_inputs = probe.observation_space.shape[0]
    n_outputs = probe.action_space.shape[0]
    interval_s = args.action_interval_s or scenario.action_interval_s
    steps_per_episode = max(1, round(scenario.reference_time_of_flight_s / interval_s))
    episodes_per_update = 2 if args.quick else 25
    n_steps = max(8, episodes_per_update * steps_per_episode // args.n_envs)
    if args.n_steps is not None:
        n_steps = args.n_steps
    if args.reward == "n+d":
        # N + D trains only on the kept steps of episodes that end within the rollout: twice the
        # longest episode holds a whole one in every lane.
        n_steps = max(n_steps, 2 * scenario.step_limit + 1)
    updates = 3 if args.quick and resumed is None else args.updates

    n_plus_d = args.reward == "n+d"
    actor = load_actor(args.init, args.env, n_inputs, n_outputs, clock=args.clock)
    network = actor[0] if actor is not None else GCNet.for_rl(n_inputs, n_outputs)
    if actor is None and args.clock:
        network = dataclasses.replace(network, time_input=True)
    wrappers = uncertainty_wrappers(args)
    if n_plus_d:
        wrappers.append(RedistributionRecorder)
    integrated = args.control_mode == "integrated"
    env_kwargs = {
        "control_mode": args.control_mode,
        **({"network": network} if integrated else {}),
        **training_env_options(args),
    }
    # A resumed leg draws other starts than the run's first leg did.
    env_seed = args.seed + (0 if resumed is None else len(resumed["curve"]))
    if args.vec_env == "batched":
        env = batched_sb3_vec_env(
            args.env, n_envs=args.n_envs, seed=env_seed, lane_wrappers=wrappers, **env_kwargs
        )
        env = VecMonitor(env)  # episode returns for the log (make_vec_env adds Monitor itself)
    else:
        env = make_vec_env(
            args.env,
            n_envs=args.n_envs,
            seed=env_seed,
            env_kwargs=env_kwargs,
            wrapper_class=compose(wrappers) if wrappers else None,
            vec_env_cls=SubprocVecEnv if args.vec_env == "subproc" else None,
        )
    # N + D overwrites the buffer's rewards with redistributed raw ones, so the rewards are not
    # normalised then (advantages still are, per minibatch).
    saved_scaler = None if resumed is None else args.resume / VEC_NORMALIZE_FILE
    if saved_scaler is not None and saved_scaler.is_file():
        env = VecNormalize.load(str(saved_scaler), env)
    else:
        env = VecNormalize(env, norm_obs=False, norm_reward=not n_plus_d, gamma=args.gamma)
    buffer_kwargs, n_plus_d_callback = sb3_n_plus_d("closest_approach") if n_plus_d else ({}, None)
    if resumed is not None:
        model = PPO.load(args.resume / "ppo_model.zip", env=env, device="cpu")
        model.set_random_seed(args.seed + len(resumed["curve"]))
    else:
        model = PPO(
            GCNetActorCriticPolicy,
            env,
            learning_rate=args.lr,
            clip_range=0.2,
            n_epochs=10,
            gamma=args.gamma,
            gae_lambda=args.gae_lambda,
            n_steps=n_steps,
            batch_size=min(args.batch_size, n_steps * args.n_envs),
            seed=args.seed,
            device="cpu",
            verbose=0,
            policy_kwargs={"actor": actor, "log_std_init": args.log_std_init},
            **buffer_kwargs,
        )
    assert model.policy.actor_parameters().shape == (network.n_parameters,)
    if actor is not None and resumed is None:
        np.testing.assert_allclose(model.policy.actor_parameters(), actor[1], rtol=1e-6, atol=1e-7)
    torch.set_num_threads(1)

    phases = PhaseTimes(model) if args.timings else None
    start = time.perf_counter()
    earlier = [] if resumed is None else resumed["curve"]
    sync = SyncNetworkIntoEnvs(
        log=None if args.quick else lambda line: print(line, flush=True),
        curve=earlier,
        into_envs=integrated,
    )
    callbacks = [sync] if n_plus_d_callback is None else [sync, n_plus_d_callback]
    if args.critic_warmup > 0:
        callbacks.append(CriticWarmup(args.critic_warmup, done=len(earlier)))
    args.out.mkdir(parents=True, exist_ok=True)
    card = PolicyCard(
        args, sys.argv[1:] if argv is None else argv, network, None if actor is None else actor[1]
    )
    wall_before = earlier[-1]["wall_s"] if earlier else 0.0
    if resumed is not None:
        card.earlier_legs = resumed["legs"]
        card.reward_scaler = (
            f"restored from {saved_scaler}"
            if saved_scaler.is_file()
            else "new (the run saved no reward scaler)"
        )
    checkpoints = Checkpoints(args.out, card, sync, args.checkpoint_every, args.max_wall_s)
    callbacks.append(checkpoints)
    if phases is not None:
        callbacks.append(phases)
    model.learn(
        total_timesteps=updates * model.n_steps * args.n_envs,
        callback=CallbackList(callbacks),
        reset_num_timesteps=resumed is None,
    )
    elapsed = time.perf_counter() - start
    updates = len(sync.curve) - len(earlier)
    if phases is not None:
        phases.finish()
        samples_before = earlier[-1]["samples"] if earlier else 0
        print(phases.line(elapsed, int(model.num_timesteps) - samples_before), flush=True)

    final = card.write(
        args.out / "gcnet.npz",
        model.policy.actor_parameters(),
        model.num_timesteps,
        sync.curve,
        wall_before + elapsed,
        args.out / "card.json",
    )
    save_resumable_state(model, args.out)
    (args.out / "curve.json").write_text(json.dumps(sync.curve, indent=1) + "\n")
    info = final["nominal"]  # the deterministic nominal episode, network inside the dynamics
    curve = [
        p["mean_return_last_100"]
        for p in sync.curve[len(earlier) :]  # this leg's
        if p["mean_return_last_100"] is not None
    ]
    print(
        f"{args.env}: {updates} updates x {n_steps * args.n_envs} steps in {elapsed:.1f} s; "
        "mean return of the last 100 episodes: "
        + (
            f"{curve[0]:.4g} after the first rollout, {curve[-1]:.4g} at the end; "
            if curve
            else "no episode ended; "
        )
        + f"nominal episode: {info['outcome']}, e_r = {info['position_error_m']:.4g} m, "
        f"e_v = {info['velocity_error_m_s']:.4g} m/s, m_f/m0 = {info['final_mass_fraction']:.4f}; "
        f"saved {args.out / 'gcnet.npz'}"
    )


if __name__ == "__main__":
    main()
