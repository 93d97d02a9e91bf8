"""Shipped G&CNETs: trained networks with their model cards.

Each shipped network is two files here: ``<method>_<scenario>.npz`` (the network and its flat
weights, :func:`spacegc_envs.gcnet.save_gcnet`'s format) and ``<method>_<scenario>.json``, its
model card: how it was trained (the command, the git commit, the recipe, seeds, data sizes, samples
seen, wall time, machine) and what it measured (the nominal case flown with the network inside the
dynamics, integrated mode), with the npz file's sha256.

    >>> from spacegc_envs.policies import available, load
    >>> ("bc", "psyche") in available() and ("ppo", "67p") in available()
    True
    >>> policy = load("bc", "SpaceGC/Psyche-v0")
    >>> policy.parameters.shape, policy.card["nominal"]["outcome"]
    ((2500,), 'target_event')

``gymnasium.make(id, control_mode="integrated", network="bc")`` flies the shipped network.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spacegc_envs.gcnet import GCNet, load_gcnet
from spacegc_envs.scenarios import resolve_scenario_name

POLICY_DIR = Path(__file__).resolve().parent
CARD_FORMAT = "spacegc-envs policy card"


@dataclass(frozen=True)
class ShippedPolicy:
    """A shipped network: its definition, flat parameters (a fresh copy) and model card."""

    method: str
    scenario: str
    network: GCNet
    parameters: np.ndarray = field(repr=False)
    card: dict = field(repr=False)
    path: Path


def _stem(method: str, scenario: str) -> str:
    return f"{method}_{scenario}"


@functools.cache
def _cards() -> dict[tuple[str, str], Path]:
    """(method, scenario) -> card path, for every card here with its network file beside it."""
    found = {}
    for card_path in sorted(POLICY_DIR.glob("*.json")):
        card = json.loads(card_path.read_text())
        if card.get("format") != CARD_FORMAT:
            continue
        key = (card["method"], card["scenario"])
        if card_path.stem == _stem(*key) and (POLICY_DIR / card["network_file"]).is_file():
            found[key] = card_path
    return found


def available() -> list[tuple[str, str]]:
    """The shipped (method, scenario) pairs, sorted."""
    return sorted(_cards())


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.cache
def _read(card_path: Path) -> tuple[GCNet, np.ndarray, str, Path]:
    card_text = card_path.read_text()
    card = json.loads(card_text)
    npz = POLICY_DIR / card["network_file"]
    digest = sha256(npz)
    if digest != card["sha256"]:
        raise ValueError(
            f"{npz.name}: sha256 {digest} does not match its card {card_path.name} "
            f"({card['sha256']}): the network file was changed without its card"
        )
    network, parameters, _ = load_gcnet(npz)
    parameters.setflags(write=False)
    return network, parameters, card_text, npz


def load(method: str, scenario: str) -> ShippedPolicy:
    """The network shipped for ``method`` (e.g. ``"bc"``) and ``scenario`` (a scenario name or an
    environment id, any case). Raises ``ValueError`` naming what is shipped when there is none."""
    name = resolve_scenario_name(scenario)
    shipped = _cards()
    if (method, name) not in shipped:
        listing = ", ".join(f"{m!r} for {s!r}" for m, s in sorted(shipped)) or "none"
        methods = sorted({m for m, _ in shipped})
        what = (
            f"no {method!r} network is shipped for {name!r}"
            if method in methods
            else f"unknown method {method!r} (shipped methods: {', '.join(methods) or 'none'})"
        )
        raise ValueError(f"{what}; shipped networks: {listing}")
    network, parameters, card_text, npz = _read(shipped[(method, name)])
    return ShippedPolicy(
        method=method,
        scenario=name,
        network=network,
        parameters=parameters.copy(),
        card=json.loads(card_text),
        path=npz,
    )


__all__ = ["POLICY_DIR", "ShippedPolicy", "available", "load", "sha256"]
