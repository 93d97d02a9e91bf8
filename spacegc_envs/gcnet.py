"""The guidance and control network (G&CNET): one definition, three evaluations.

A :class:`GCNet` is a fully connected network from the observation (non-dimensional
``[r, v]`` or ``[r, v, m]``) to the action (in [-1, 1], with the environments' meaning: see
:func:`action_to_control`). A network with ``time_input=True`` (a *clock network*) takes one more
input, last: the time of flight, non-dimensional (the environment's integrator time, 0 at reset;
``info["time_of_flight_s"] / scenario.units.time_s``): the optimal feedback of a fixed-time
problem depends on the time to go, which the state alone does not tell once a flight falls
behind or ahead of the schedule. :meth:`GCNet.inputs` assembles the inputs from an observation
and the clock. From the same definition and the same flat parameter vector you get

* :meth:`GCNet.torch_module`: a ``torch.nn.Sequential`` (for training, with gradients);
* :meth:`GCNet.heyoka_outputs`: heyoka expressions with the parameters as runtime parameters
  ``par[offset + k]`` (for integrating the network inside the equations of motion, and for
  changing the weights without recompiling);
* :meth:`GCNet.numpy_forward`: a numpy evaluation (for the environment's per-step mean).

Flat parameter layout: the order of ``torch_module().parameters()``, each tensor flattened in
row-major order, i.e. ``[W_0 (out x in), b_0, W_1, b_1, ...]``. :func:`flat_parameters` and
:meth:`GCNet.load_into_torch` convert between the two.

The paper's networks (3 hidden layers of 32): RL uses softplus hidden and tanh output
(:meth:`GCNet.for_rl`); BC uses sine (SIREN) hidden layers (:meth:`GCNet.for_bc`). Their sizes are
2435 parameters (6 inputs, 3 outputs: time-optimal) and 2500 (7 inputs, 4 outputs: mass-optimal).

Softplus is log(1 + exp(z)) in all three: numpy and heyoka evaluate it as written (accurate for
pre-activations below ~700); torch uses its built-in with the switch to z moved from 20 (a 2e-9
difference) to 30 (below exp(-30) = 9e-14), because as written exp(z) overflows float32 training
above z = 88.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

HIDDEN_ACTIVATIONS = ("softplus", "tanh", "sine")
OUTPUT_ACTIVATIONS = ("tanh", "linear")


@dataclass(frozen=True)
class GCNet:
    """Architecture of a G&CNET (no weights: those are a flat vector, see the module doc)."""

    n_inputs: int
    n_outputs: int
    hidden_sizes: tuple[int, ...] = (32, 32, 32)
    hidden_activation: str = "softplus"
    output_activation: str = "tanh"
    # SIREN's frequency factor: hidden units are sin(omega_0 z) (Sitzmann et al. 2020).
    sine_frequency: float = 30.0
    # The last input is the non-dimensional time of flight (the module doc's clock network).
    time_input: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.hidden_sizes, list):
            # A tuple keeps the definition hashable (environments key compiled integrators on it).
            object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        for name in ("n_inputs", "n_outputs"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if not isinstance(self.time_input, bool):
            raise ValueError(f"time_input must be a bool, got {self.time_input!r}")
        if self.time_input and self.n_inputs < 2:
            raise ValueError("a network with time_input needs a state input besides the clock")
        if not self.hidden_sizes or not all(
            isinstance(h, int) and h > 0 for h in self.hidden_sizes
        ):
            raise ValueError(f"hidden_sizes must be positive ints, got {self.hidden_sizes!r}")
        if self.hidden_activation not in HIDDEN_ACTIVATIONS:
            raise ValueError(
                f"hidden_activation {self.hidden_activation!r} is not one of {HIDDEN_ACTIVATIONS} "
                "(ReLU is excluded on purpose: the integrator needs a smooth right-hand side)"
            )
        if self.output_activation not in OUTPUT_ACTIVATIONS:
            raise ValueError(
                f"output_activation {self.output_activation!r} is not one of {OUTPUT_ACTIVATIONS}"
            )

    @classmethod
    def for_rl(cls, n_inputs: int, n_outputs: int) -> GCNet:
        return cls(n_inputs, n_outputs, (32, 32, 32), "softplus", "tanh")

    @classmethod
    def for_bc(cls, n_inputs: int, n_outputs: int) -> GCNet:
        return cls(n_inputs, n_outputs, (32, 32, 32), "sine", "tanh")

    # ---------------------------------------------------------------------------------------
    @property
    def n_state_inputs(self) -> int:
        """The inputs taken from the observation (all of them, less the clock)."""
        return self.n_inputs - int(self.time_input)

    def inputs(self, observation, time: float | None = None) -> np.ndarray:
        """The network's input vector (float64): the observation, and for a clock network the
        non-dimensional time of flight ``time`` appended (required then, refused otherwise)."""
        x = np.asarray(observation, dtype=np.float64)
        if x.shape[-1:] != (self.n_state_inputs,):
            raise ValueError(
                f"the network takes observations of {self.n_state_inputs} components, got "
                f"shape {x.shape}"
            )
        if not self.time_input:
            if time is not None:
                raise ValueError("this network has no clock input; pass no time")
            return x
        if time is None:
            raise ValueError(
                "a clock network (time_input=True) needs the time of flight (non-dimensional)"
            )
        clock = np.broadcast_to(np.asarray(time, dtype=np.float64), x.shape[:-1])
        if not np.all(np.isfinite(clock)):
            raise ValueError(f"the time of flight must be finite, got {time!r}")
        return np.concatenate([x, clock[..., None]], axis=-1)

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.n_inputs, *self.hidden_sizes, self.n_outputs)

    @property
    def layer_shapes(self) -> list[tuple[int, int]]:
        """``(n_in, n_out)`` of each linear layer."""
        return list(itertools.pairwise(self.layer_sizes))

    @property
    def n_parameters(self) -> int:
        return sum((n_in + 1) * n_out for n_in, n_out in self.layer_shapes)

    def unflatten(self, flat: Sequence[float] | np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``[(W_k, b_k), ...]`` views of a validated flat parameter vector."""
        flat = self.validate_parameters(flat)
        layers, offset = [], 0
        for n_in, n_out in self.layer_shapes:
            weights = flat[offset : offset + n_in * n_out].reshape(n_out, n_in)
            offset += n_in * n_out
            layers.append((weights, flat[offset : offset + n_out]))
            offset += n_out
        return layers

    def validate_parameters(self, flat) -> np.ndarray:
        array = np.asarray(flat, dtype=np.float64)
        if array.shape != (self.n_parameters,):
            raise ValueError(
                f"a {self.layer_sizes} network has {self.n_parameters} parameters; "
                f"got an array of shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            bad = int(np.flatnonzero(~np.isfinite(array))[0])
            raise ValueError(f"network parameter {bad} is not finite ({array[bad]!r})")
        return array

    def initial_parameters(self, seed: int = 0) -> np.ndarray:
        """Deterministic initial weights: torch's default Linear init (uniform +-1/sqrt(fan_in)),
        or SIREN's (first layer +-1/fan_in, others +-sqrt(6/fan_in)/omega_0) for sine networks."""
        rng = np.random.default_rng(seed)
        parts = []
        for k, (n_in, n_out) in enumerate(self.layer_shapes):
            bound = 1.0 / math.sqrt(n_in)
            weight_bound = bound
            if self.hidden_activation == "sine":
                weight_bound = 1.0 / n_in if k == 0 else math.sqrt(6.0 / n_in) / self.sine_frequency
            parts.append(rng.uniform(-weight_bound, weight_bound, n_in * n_out))
            parts.append(rng.uniform(-bound, bound, n_out))
        return np.concatenate(parts)

    # ---------------------------------------------------------------------------------------
    def numpy_forward(self, inputs: np.ndarray, flat) -> np.ndarray:
        """Network outputs for inputs of shape (n_inputs,) or (N, n_inputs)."""
        return self.numpy_forward_layers(inputs, self.unflatten(flat))

    def numpy_forward_layers(self, inputs, layers, pre_activation: bool = False) -> np.ndarray:
        """:meth:`numpy_forward` on pre-split layers (the environments' per-step fast path);
        ``pre_activation=True`` leaves the output activation out."""
        h = np.asarray(inputs, dtype=np.float64)
        last = len(layers) - 1
        for k, (weights, bias) in enumerate(layers):
            h = h @ weights.T + bias
            if k < last:
                h = _numpy_hidden(self, h)
        if pre_activation or self.output_activation == "linear":
            return h
        return np.tanh(h)

    def heyoka_outputs(self, inputs, parameter_offset: int = 0, pre_activation: bool = False):
        """Output expressions; parameters are ``hy.par[parameter_offset + k]`` in flat order.

        With ``pre_activation=True`` the output activation is left out (the environment applies
        its own, see :mod:`spacegc_envs.control`).
        """
        import heyoka as hy

        h = list(inputs)
        if len(h) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} input expressions, got {len(h)}")
        index = parameter_offset
        sizes = self.layer_sizes
        last = len(sizes) - 2
        for k, (n_in, n_out) in enumerate(self.layer_shapes):
            weight_base, bias_base = index, index + n_in * n_out
            index = bias_base + n_out
            z = [
                hy.sum([hy.par[weight_base + j * n_in + i] * h[i] for i in range(n_in)])
                + hy.par[bias_base + j]
                for j in range(n_out)
            ]
            if k < last:
                h = [_heyoka_hidden(self, zj) for zj in z]
            elif pre_activation or self.output_activation == "linear":
                h = z
            else:
                h = [hy.tanh(zj) for zj in z]
        return h

    def torch_module(self, flat=None):
        """A ``torch.nn.Sequential`` in float64 (float32 with ``.float()``), with ``flat`` loaded."""
        import torch
        from torch import nn

        class Softplus(nn.Module):
            def forward(self, z):
                # Not log1p(exp(z)) as written: in float32 (training) exp overflows above
                # z = 88 and the gradient becomes NaN. Above 30 the two differ by < 1e-13.
                return torch.nn.functional.softplus(z, threshold=30.0)

        class Sine(nn.Module):
            def __init__(self, frequency: float) -> None:
                super().__init__()
                self.frequency = frequency

            def forward(self, z):
                return torch.sin(self.frequency * z)

        hidden = {"softplus": Softplus, "tanh": nn.Tanh, "sine": lambda: Sine(self.sine_frequency)}
        layers: list = []
        sizes = self.layer_sizes
        for k, (n_in, n_out) in enumerate(self.layer_shapes):
            layers.append(nn.Linear(n_in, n_out, dtype=torch.float64))
            if k < len(sizes) - 2:
                layers.append(hidden[self.hidden_activation]())
            elif self.output_activation == "tanh":
                layers.append(nn.Tanh())
        module = nn.Sequential(*layers)
        self.load_into_torch(module, self.initial_parameters() if flat is None else flat)
        return module

    def load_into_torch(self, module, flat) -> None:
        import torch

        flat = self.validate_parameters(flat)
        params = list(module.parameters())
        if sum(p.numel() for p in params) != self.n_parameters:
            raise ValueError("the torch module does not have this network's parameter count")
        offset = 0
        with torch.no_grad():
            for p in params:
                n = p.numel()
                p.copy_(torch.as_tensor(flat[offset : offset + n]).reshape(p.shape))
                offset += n


def flat_parameters(module_or_array) -> np.ndarray:
    """The flat parameter vector of a torch module (in ``parameters()`` order) or an array."""
    if hasattr(module_or_array, "parameters"):
        return np.concatenate(
            [p.detach().cpu().double().numpy().ravel() for p in module_or_array.parameters()]
        )
    return np.asarray(module_or_array, dtype=np.float64).ravel()


def _numpy_hidden(net: GCNet, z: np.ndarray) -> np.ndarray:
    if net.hidden_activation == "softplus":
        return np.log1p(np.exp(z))
    if net.hidden_activation == "tanh":
        return np.tanh(z)
    return np.sin(net.sine_frequency * z)


def _heyoka_hidden(net: GCNet, z):
    import heyoka as hy

    if net.hidden_activation == "softplus":
        return hy.log(1.0 + hy.exp(z))
    if net.hidden_activation == "tanh":
        return hy.tanh(z)
    return hy.sin(net.sine_frequency * z)


# ------------------------------------------------------------------------------------------------
# File format: a numpy .npz read with allow_pickle=False, so loading executes no code.
#   format            "spacegc-envs gcnet"
#   format_version    1
#   architecture_json {"n_inputs", "n_outputs", "hidden_sizes", "hidden_activation",
#                      "output_activation", "sine_frequency"[, "time_input"]} (a file written
#                      before the clock input has no "time_input": False)
#   parameters        float64 (n_parameters,), the flat layout above
#   metadata_json     free-form JSON (scenario, training run, ...)
GCNET_FORMAT = "spacegc-envs gcnet"
GCNET_FORMAT_VERSION = 1


def save_gcnet(path, network: GCNet, parameters, metadata: dict | None = None) -> None:
    """Write a network and its weights (flat array or torch module) to ``path`` (.npz)."""
    import dataclasses
    import json

    flat = network.validate_parameters(flat_parameters(parameters))
    np.savez(
        path,
        format=np.array(GCNET_FORMAT),
        format_version=np.array(GCNET_FORMAT_VERSION),
        architecture_json=np.array(json.dumps(dataclasses.asdict(network))),
        parameters=flat,
        metadata_json=np.array(json.dumps(metadata or {})),
    )


def load_gcnet(path) -> tuple[GCNet, np.ndarray, dict]:
    """``(network, flat parameters, metadata)`` from a file written by :func:`save_gcnet`."""
    import json
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["format"]) != GCNET_FORMAT:
                raise ValueError(f"{path}: not a {GCNET_FORMAT!r} file")
            if int(data["format_version"]) != GCNET_FORMAT_VERSION:
                raise ValueError(
                    f"{path}: unsupported format_version {int(data['format_version'])}"
                )
            architecture = json.loads(str(data["architecture_json"]))
            parameters = np.array(data["parameters"], dtype=np.float64)
            metadata = json.loads(str(data["metadata_json"]))
    except (KeyError, zipfile.BadZipFile, EOFError, json.JSONDecodeError) as error:
        raise ValueError(
            f"{path}: malformed G&CNET file ({type(error).__name__}: {error})"
        ) from error
    architecture["hidden_sizes"] = tuple(architecture["hidden_sizes"])
    network = GCNet(**architecture)
    return network, network.validate_parameters(parameters), metadata
