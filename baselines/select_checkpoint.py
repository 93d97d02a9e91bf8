"""Score a run's checkpoints on the protocol's dev split and name the best, so that the network
shipped from a run is chosen on data that the test split's figures do not see.

    python baselines/select_checkpoint.py runs/ppo/psyche_ic_s0 --env psyche --every 5
    python baselines/select_checkpoint.py runs/ppo/psyche_ic_s0/checkpoints/update_01200.npz

A run directory means its ``checkpoints/update_*.npz`` (``baselines/ppo_sb3.py
--checkpoint-every``) and its final ``gcnet.npz``; ``--every k`` scores every k-th checkpoint
(the last one always). The score of a network is, on the dev split (``--samples`` episodes per
kind), the mean over the uncertainty kinds of the share converged in full state, then in
position (ties); a network whose nominal episode does not converge ranks below every one whose
does. ``--converged-nominal-only`` skips the checkpoints whose card (written in training, from
the nominal episode flown inside the dynamics) says that episode did not converge: they would rank
below any that did, and a landing's dev split costs minutes per network. ``--top-by-training K``
scores, of each run, only the K checkpoints whose training rollouts converged most often (the
share in the curve, averaged over the five updates around the checkpoint: episodes under the
training's starts and exploration noise, free to read) and the last one. Writes
``dev_scores.json`` beside the first run (or ``--output``); a network already scored there (same file contents, same samples per kind) is not flown again, so a run can be
scored while it trains and again when it ends.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dagger import dev_score

from spacegc_envs.evaluation.protocol import CURRENT_PROTOCOL
from spacegc_envs.policies import sha256
from spacegc_envs.scenarios import ENV_IDS, resolve_scenario_name


def nominal_converged(network: Path) -> bool | None:
    """What the network's card (``update_N.json`` or ``card.json`` beside it) says of its nominal
    episode; ``None`` when it has no card."""
    card = network.with_suffix(".json")
    if not card.is_file():
        card = network.parent / "card.json"
    if not card.is_file():
        return None
    return bool(json.loads(card.read_text())["nominal"]["converged"])


def training_convergence(curve: list[dict], checkpoint: Path) -> float:
    """The share of training episodes that converged over the five rollouts around a checkpoint
    (``curve``: the run's curve.json; -1 where none ended or the curve does not reach it)."""
    update = int(checkpoint.stem.removeprefix("update_"))
    shares = [
        p["converged_percent"]
        for p in curve[max(0, update - 3) : update + 2]
        if p["converged_percent"] is not None
    ]
    return sum(shares) / len(shares) if shares else -1.0


def networks_of(paths: list[Path], every: int, top_by_training: int | None = None) -> list[Path]:
    found = []
    for path in paths:
        if path.suffix == ".npz":
            found.append(path)
            continue
        checkpoints = sorted((path / "checkpoints").glob("update_*.npz"))
        picked = checkpoints[every - 1 :: every]
        if top_by_training is not None:
            curve = json.loads((path / "curve.json").read_text())
            ranked = sorted(picked, key=lambda c: -training_convergence(curve, c))
            picked = sorted(ranked[:top_by_training])
        if checkpoints and checkpoints[-1] not in picked:
            picked.append(checkpoints[-1])
        if (path / "gcnet.npz").is_file():
            picked.append(path / "gcnet.npz")
        if not picked:
            raise SystemExit(f"{path}: no checkpoints/update_*.npz and no gcnet.npz")
        found.extend(picked)
    return found


def rank_key(score: dict) -> tuple:
    kinds = [k for k in CURRENT_PROTOCOL.kinds if k != "nominal"]
    mean_x = sum(score[k]["x"] for k in kinds) / len(kinds)
    mean_r = sum(score[k]["r"] for k in kinds) / len(kinds)
    return (score["nominal"]["x"] > 0, mean_x, mean_r)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=Path, help="run directories or .npz networks")
    parser.add_argument("--env", required=True, help="scenario name or environment id")
    parser.add_argument("--samples", type=int, default=30, help="dev episodes per kind")
    parser.add_argument("--every", type=int, default=1, help="score every k-th checkpoint")
    parser.add_argument(
        "--converged-nominal-only",
        action="store_true",
        help="skip networks whose card says their nominal episode did not converge",
    )
    parser.add_argument(
        "--top-by-training",
        type=int,
        default=None,
        metavar="K",
        help="of each run, score only the K checkpoints whose training rollouts converged most",
    )
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    env_id = ENV_IDS[resolve_scenario_name(args.env)]
    output = args.output
    if output is None:
        first = args.paths[0]
        output = (first if first.is_dir() else first.parent) / "dev_scores.json"
    known = {}
    if output.is_file():
        previous = json.loads(output.read_text())
        if previous.get("samples_per_kind") == args.samples and previous.get("env_id") == env_id:
            entries = previous["scores"] + previous.get("other_scores", [])
            known = {s.get("sha256"): s for s in entries}
    networks = networks_of(args.paths, args.every, args.top_by_training)
    if args.converged_nominal_only:
        networks = [n for n in networks if nominal_converged(n) is not False]
        if not networks:
            raise SystemExit("no network's nominal episode converged (their cards say)")
    scores = []
    for path in networks:
        start = time.perf_counter()
        digest = sha256(path)
        score = known[digest]["score"] if digest in known else dev_score(path, env_id, args.samples)
        mean_x = rank_key(score)[1]
        cells = "  ".join(f"{kind} {score[kind]['r']:.0f}/{score[kind]['x']:.0f}" for kind in score)
        print(f"{path}: {cells}  (mean x {mean_x:.1f}; {time.perf_counter() - start:.0f} s)")
        scores.append({"network": str(path), "sha256": digest, "score": score, "mean_x": mean_x})
        # Written after every network, so that a long scoring that is stopped keeps its work.
        best = write_scores(output, scores, known, args.samples, env_id)
    print(f"best on the dev split: {best['network']} (mean x {best['mean_x']:.1f})")
    print(f"wrote {output}")


def write_scores(output: Path, scores: list[dict], known: dict, samples: int, env_id: str):
    """Write the scores (and, kept for reuse, the networks scored before but not asked for
    now, under ``other_scores``); return the best of ``scores``."""
    best = max(scores, key=lambda s: rank_key(s["score"]))
    asked = {s["sha256"] for s in scores}
    output.write_text(
        json.dumps(
            {
                "protocol": CURRENT_PROTOCOL.name,
                "split": "dev",
                "samples_per_kind": samples,
                "env_id": env_id,
                "best": best["network"],
                "scores": scores,
                "other_scores": [s for d, s in known.items() if d not in asked],
            },
            indent=1,
        )
        + "\n"
    )
    return best


if __name__ == "__main__":
    main()
