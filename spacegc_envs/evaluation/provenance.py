"""The provenance record of an evaluation: what is needed to compare results on a leaderboard."""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys
from typing import Any


def _version(module: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:  # not installed, or no metadata: say so rather than fail
        return None


def _git_commit() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def provenance(result, command: Any = None) -> dict[str, Any]:
    """Package and library versions, the environment spec, the policy (with its file's hash), the
    seeds (the rule and every sample's value) and the presets of an evaluation."""
    import gymnasium as gym

    from spacegc_envs import __version__
    from spacegc_envs.evaluation.runner import DEFAULT_SEED

    try:
        gymnasium_spec = json.loads(gym.spec(result.env_id).to_json())
    except Exception:  # a spec that does not serialise (callable entry point): record its id only
        gymnasium_spec = {"id": result.env_id}
    seeds: dict[str, list[int]] = {}
    for r in result.results:
        seeds.setdefault(r.kind, []).append(r.seed)
    return {
        "package": "spacegc-envs",
        "package_version": __version__,
        "git_commit": _git_commit(),
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "libraries": {m: _version(m) for m in ("numpy", "gymnasium", "heyoka", "scipy")},
        "environment": {
            "id": result.env_id,
            "gymnasium_spec": gymnasium_spec,
            "kwargs": result.env_kwargs,
            "control_mode": result.env_kwargs.get("control_mode", "zoh"),
            "scenario": dataclasses.asdict(result.scenario),
        },
        "policy": result.policy.describe(),
        "seeds": {
            "base_seed": result.base_seed,
            "default_base_seed": DEFAULT_SEED,
            "rule": "SeedSequence([base_seed, KIND_CODES[kind], sample]).generate_state(1)[0]",
            "kind_codes": {"nominal": 0, "IC": 1, "ZOH": 2, "OD": 3, "EX": 4},
            "per_kind": seeds,
        },
        "samples_per_kind": result.samples,
        "kinds": list(result.kinds),
        "presets": result.presets.as_dict(),
        "reference": {
            "time_of_flight_s": result.reference_time_of_flight_s,
            "final_mass_fraction": result.reference_final_mass_fraction,
        },
        "processes": result.processes,
        "wall_time_s": result.wall_time_s,
        "command": command,
    }
