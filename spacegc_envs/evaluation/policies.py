"""Policies the evaluation runner can fly, and how they travel to worker processes.

The runner needs a policy it can rebuild in each worker process (spawned, so objects are pickled):
a :class:`PolicySpec` is a small picklable description whose :meth:`~PolicySpec.build` returns, for a
scenario, a callable ``(observation, info) -> action``; the runner passes as ``info`` only
``{"time_of_flight_s": t}`` (the clock: a guidance law may need it; the true state that an
orbit-determination wrapper keeps in the step info is withheld).

Built in: :class:`ZemZevPolicy` (the reference law, no training), :class:`CallablePolicy` (any
picklable callable on observations), :class:`SB3Policy` (a saved stable-baselines3 model; an SB3
model object is saved to a temporary file first). Extension point for saved G&CNETs (issue 4) and
other formats: :func:`register_policy_loader` maps a prefix to a loader ``path -> PolicySpec``;
``"gcnet"`` (a saved G&CNET, :class:`GCNetPolicy`) is registered: ``resolve_policy("gcnet:net.npz")``.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def file_sha256(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class PolicySpec:
    """A picklable description of a policy; :meth:`build` makes it for a scenario."""

    name: str = "policy"

    def build(self, scenario) -> Callable[[np.ndarray, dict[str, Any]], np.ndarray]:
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """What the provenance record says about the policy (name, type, file and its hash)."""
        return {"name": self.name, "type": type(self).__name__}

    def integrated_network(self, scenario: str):
        """``(GCNet, flat parameters)`` when the policy is a G&CNET that can fly inside the
        equations of motion (integrated mode) of ``scenario`` (a name), else ``None``."""
        return None


@dataclass
class ZemZevPolicy(PolicySpec):
    """The ZEM/ZEV reference law (:class:`spacegc_envs.guidance.ZemZevGuidance`), no training."""

    time_of_flight_s: float | None = None
    name: str = "ZEM/ZEV"

    def build(self, scenario):
        from spacegc_envs.guidance import ZemZevGuidance

        guidance = ZemZevGuidance(scenario, time_of_flight_s=self.time_of_flight_s)
        return lambda observation, info: guidance(observation, info["time_of_flight_s"])

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "time_of_flight_s": self.time_of_flight_s}


@dataclass
class CallablePolicy(PolicySpec):
    """A callable ``f(observation) -> action``, or ``f(observation, info)`` with ``takes_info``.

    ``takes_info=None`` decides from the signature (two positional parameters or more: info is
    passed). With several processes the callable must be picklable (a module-level function or
    class instance, not a lambda).
    """

    function: Callable
    takes_info: bool | None = None
    name: str = "callable"

    def build(self, scenario):
        takes_info = self.takes_info
        if takes_info is None:
            takes_info = _positional_count(self.function) >= 2
        if takes_info:
            return self.function
        function = self.function
        return lambda observation, info: function(observation)

    def describe(self) -> dict[str, Any]:
        f = self.function
        label = getattr(f, "__qualname__", type(f).__qualname__)
        return {**super().describe(), "callable": f"{getattr(f, '__module__', '?')}.{label}"}


def _positional_count(function: Callable) -> int:
    try:
        parameters = inspect.signature(function).parameters.values()
    except (TypeError, ValueError):
        return 1
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    if any(p.kind == inspect.Parameter.VAR_POSITIONAL for p in parameters):
        return 2
    return sum(p.kind in kinds for p in parameters)


@dataclass
class ConstantPolicy(PolicySpec):
    """The same action at every step (a coast is ``[0, 0, 0]``, or ``[-1, 0, 0, 0]`` with mass)."""

    action: tuple[float, ...]
    name: str = "constant"

    def build(self, scenario):
        action = np.asarray(self.action, dtype=np.float32)
        return lambda observation, info: action

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "action": list(self.action)}


@dataclass
class SB3Policy(PolicySpec):
    """A saved stable-baselines3 model (``.zip``), flown deterministically (``predict``)."""

    path: str
    algorithm: str = "PPO"
    name: str = field(default="")

    def __post_init__(self) -> None:
        if not os.path.isfile(self.path):
            raise ValueError(f"SB3 model file {self.path!r} does not exist")
        self.name = self.name or f"SB3 {self.algorithm} ({os.path.basename(self.path)})"
        self.sha256 = file_sha256(self.path)

    def build(self, scenario):
        import stable_baselines3

        algorithm = getattr(stable_baselines3, self.algorithm, None)
        if algorithm is None:
            raise ValueError(f"stable-baselines3 has no algorithm {self.algorithm!r}")
        model = algorithm.load(self.path, device="cpu")
        return lambda observation, info: model.predict(observation, deterministic=True)[0]

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "algorithm": self.algorithm,
            "file": os.path.abspath(self.path),
            "sha256": self.sha256,
        }


def sb3_model_policy(model, name: str | None = None) -> SB3Policy:
    """An SB3 model object as a :class:`SB3Policy` (saved to a temporary ``.zip`` to travel)."""
    directory = tempfile.mkdtemp(prefix="spacegc_eval_")
    path = os.path.join(directory, "model.zip")
    model.save(path)
    return SB3Policy(
        path, algorithm=type(model).__name__, name=name or f"SB3 {type(model).__name__}"
    )


# prefix -> loader(path) -> PolicySpec. Issue 4's saved G&CNET format registers "gcnet" here.
POLICY_LOADERS: dict[str, Callable[[str], PolicySpec]] = {}


def register_policy_loader(prefix: str, loader: Callable[[str], PolicySpec]) -> None:
    """Make ``resolve_policy(f"{prefix}:{path}")`` (and ``--policy prefix:path``) use ``loader``."""
    POLICY_LOADERS[prefix] = loader


@dataclass
class GCNetPolicy(PolicySpec):
    """A saved G&CNET (:func:`spacegc_envs.gcnet.save_gcnet`), flown deterministically: the
    action is the network's output at the observation, held for the step (the paper's ZOH
    evaluation)."""

    path: str
    name: str = field(default="")

    def __post_init__(self) -> None:
        from spacegc_envs.gcnet import load_gcnet

        if not os.path.isfile(self.path):
            raise ValueError(f"G&CNET file {self.path!r} does not exist")
        load_gcnet(self.path)  # refuse a malformed file here, not in a worker
        self.name = self.name or f"G&CNET ({os.path.basename(self.path)})"
        self.sha256 = file_sha256(self.path)

    def integrated_network(self, scenario: str):
        from spacegc_envs.gcnet import load_gcnet

        network, flat, _ = load_gcnet(self.path)
        return network, flat

    def build(self, scenario):
        from spacegc_envs.gcnet import load_gcnet

        network, flat, _ = load_gcnet(self.path)
        return network_policy(network, flat, scenario)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "file": os.path.abspath(self.path), "sha256": self.sha256}


POLICY_LOADERS["gcnet"] = GCNetPolicy


def network_policy(network, flat, scenario) -> Callable[[np.ndarray, dict[str, Any]], np.ndarray]:
    """``(observation, info) -> action`` of a G&CNET in zero-order hold; a clock network
    (``time_input``) reads the clock from ``info["time_of_flight_s"]``."""
    layers = network.unflatten(flat)
    time_s = scenario.units.time_s

    def act(observation, info):
        time = info["time_of_flight_s"] / time_s if network.time_input else None
        inputs = network.inputs(observation, time)
        return network.numpy_forward_layers(inputs, layers).astype(np.float32)

    return act


# The trained networks shipped in the package (spacegc_envs.policies), by method name.
SHIPPED_METHODS = ("bc", "ppo")


@dataclass
class ShippedPolicy(PolicySpec):
    """A G&CNET shipped with the package (``"bc"``, ``"ppo"``): each environment flies its own
    (``spacegc_envs.policies.load(method, scenario)``), as a :class:`GCNetPolicy` does."""

    method: str
    name: str = field(default="")

    def __post_init__(self) -> None:
        self.name = self.name or f"shipped {self.method.upper()} G&CNET"

    def _shipped(self, scenario: str):
        from spacegc_envs.policies import load

        return load(self.method, scenario)

    def integrated_network(self, scenario: str):
        shipped = self._shipped(scenario)
        return shipped.network, shipped.parameters

    def build(self, scenario):
        shipped = self._shipped(scenario.name)
        return network_policy(shipped.network, shipped.parameters, scenario)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "method": self.method}


@dataclass
class ImportedPolicy(PolicySpec):
    """Any importable callable on observations, named ``"package.module:attribute"`` (imported
    in each worker, so it travels as its name): ``f(observation)`` or ``f(observation, info)``.
    An attribute that is a class or factory is not called for you: name the callable itself."""

    target: str
    name: str = field(default="")

    def __post_init__(self) -> None:
        self.function()  # refuse a bad name here, not in a worker
        self.name = self.name or self.target

    def function(self) -> Callable:
        import importlib

        module_name, sep, attribute = self.target.partition(":")
        if not (sep and module_name and attribute):
            raise ValueError(f"module policy {self.target!r} must be 'package.module:callable'")
        try:
            value = importlib.import_module(module_name)
        except ImportError as error:
            raise ValueError(
                f"module policy {self.target!r}: cannot import {module_name!r}: {error}"
            ) from None
        for part in attribute.split("."):
            if not hasattr(value, part):
                raise ValueError(
                    f"module policy {self.target!r}: {module_name} has no {attribute!r}"
                )
            value = getattr(value, part)
        if not callable(value):
            raise ValueError(f"module policy {self.target!r} is not callable")
        return value

    def build(self, scenario):
        return CallablePolicy(self.function()).build(scenario)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "callable": self.target}


POLICY_LOADERS["module"] = ImportedPolicy


def resolve_policy(policy: Any, *, sb3_algorithm: str = "PPO") -> PolicySpec:
    """A :class:`PolicySpec` from what a user gives.

    ``"zemzev"``; ``"sb3:model.zip"`` or a path ending in ``.zip`` (SB3, ``sb3_algorithm``);
    ``"<prefix>:<path>"`` for a registered loader (``"gcnet:net.npz"``: a saved G&CNET;
    ``"module:package.module:callable"``: an importable callable); a PolicySpec; an SB3
    model object (anything with ``predict`` and ``save``); or a callable on observations.
    """
    if isinstance(policy, PolicySpec):
        return policy
    if isinstance(policy, (str, os.PathLike)):
        text = os.fspath(policy)
        if text.lower() in ("zemzev", "zem/zev", "zem-zev"):
            return ZemZevPolicy()
        if text.lower() in SHIPPED_METHODS:
            return ShippedPolicy(text.lower())
        prefix, _, rest = text.partition(":")
        if rest and prefix == "sb3":
            return SB3Policy(rest, algorithm=sb3_algorithm)
        if rest and prefix in POLICY_LOADERS:
            return POLICY_LOADERS[prefix](rest)
        if text.endswith(".zip"):
            return SB3Policy(text, algorithm=sb3_algorithm)
        raise ValueError(
            f"unknown policy {text!r}: use 'zemzev', a shipped network {SHIPPED_METHODS}, "
            f"'sb3:<model.zip>', a .zip path, "
            f"'gcnet:<file.npz>', 'module:<package.module>:<callable>', or another registered "
            f"prefix {sorted(POLICY_LOADERS)}"
        )
    if hasattr(policy, "predict") and hasattr(policy, "save"):
        return sb3_model_policy(policy)
    if callable(policy):
        return CallablePolicy(policy)
    raise ValueError(f"cannot evaluate {policy!r}: not a policy, a callable or an SB3 model")
