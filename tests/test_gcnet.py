"""The G&CNET definition: torch, heyoka and numpy evaluations of the same weights agree."""

from __future__ import annotations

import gymnasium as gym
import heyoka as hy
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.gcnet import GCNet, flat_parameters

torch = pytest.importorskip("torch")

NETWORKS = [
    GCNet.for_rl(6, 3),
    GCNet.for_rl(7, 4),
    GCNet.for_bc(7, 4),
    GCNet(7, 4, (16, 8), "tanh", "linear"),
]


def test_parameter_counts_are_the_papers():
    assert GCNet.for_rl(6, 3).n_parameters == 2435
    assert GCNet.for_rl(7, 4).n_parameters == 2500


@pytest.mark.parametrize("net", NETWORKS, ids=lambda n: f"{n.hidden_activation}-{n.n_inputs}")
def test_torch_heyoka_and_numpy_agree_to_1e12(net):
    rng = np.random.default_rng(3)
    flat = net.initial_parameters(seed=5) * 1.5  # larger than init: a less trivial network
    inputs = rng.normal(size=(64, net.n_inputs))

    ours = net.numpy_forward(inputs, flat)
    module = net.torch_module(flat)
    with torch.no_grad():
        theirs = module(torch.as_tensor(inputs)).numpy()
    variables = hy.make_vars(*[f"x{i}" for i in range(net.n_inputs)])
    compiled = hy.cfunc(net.heyoka_outputs(variables), list(variables), compact_mode=True)
    heyoka_out = np.array([compiled(row, pars=flat) for row in inputs])

    scale = np.abs(ours).max()
    assert scale > 0.05  # the outputs are not trivially zero
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(heyoka_out, ours, rtol=0, atol=1e-12 * scale)


def test_flat_layout_is_torch_parameters_order():
    net = GCNet.for_rl(7, 4)
    module = net.torch_module()
    for p in module.parameters():
        torch.nn.init.normal_(p)
    flat = flat_parameters(module)
    assert flat.shape == (net.n_parameters,)
    first_weight = next(iter(module.parameters())).detach().numpy()
    np.testing.assert_array_equal(net.unflatten(flat)[0][0], first_weight)
    # Round trip through a fresh module.
    other = net.torch_module(flat)
    np.testing.assert_array_equal(flat_parameters(other), flat)


@pytest.mark.parametrize(
    "bad, message",
    [(np.zeros(10), "2500 parameters"), (np.full(2500, np.nan), "not finite")],
)
def test_bad_parameters_get_a_clear_error(bad, message):
    with pytest.raises(ValueError, match=message):
        GCNet.for_rl(7, 4).validate_parameters(bad)


def test_relu_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="smooth"):
        GCNet(6, 3, (32,), "relu")


def test_saved_network_round_trips_and_bad_files_get_clear_errors(tmp_path):
    from spacegc_envs.gcnet import load_gcnet, save_gcnet

    net = GCNet.for_bc(7, 4)
    flat = net.initial_parameters(seed=9)
    path = tmp_path / "bc.npz"
    save_gcnet(path, net, flat, {"trained_on": "test"})
    loaded, loaded_flat, metadata = load_gcnet(path)
    assert loaded == net and metadata == {"trained_on": "test"}
    np.testing.assert_array_equal(loaded_flat, flat)

    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"truncated\.npz"):
        load_gcnet(truncated)
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("something else"))
    with pytest.raises(ValueError, match="not a 'spacegc-envs gcnet' file"):
        load_gcnet(other)


def test_hidden_sizes_given_as_a_list_keep_the_definition_hashable():
    net = GCNet(7, 4, [16, 16])
    assert net.hidden_sizes == (16, 16) and hash(net) == hash(GCNet(7, 4, (16, 16)))
    env = gym.make("SpaceGC/EarthMars-v0", control_mode="integrated", network=net)
    env.reset(seed=0)
    env.step(env.unwrapped.network_action())


def test_softplus_torch_module_trains_in_float32_without_overflow():
    """Pre-activations above 88 overflow exp in float32: the torch softplus must stay finite
    there, gradients included (a BC training went NaN at epoch 20 with log1p(exp(z))), and equal
    the numpy network to 1e-12 in float64."""
    import torch

    net = GCNet.for_rl(7, 4)
    flat = net.initial_parameters(3)
    inputs = np.random.default_rng(0).normal(size=(64, 7)) * 400.0  # pre-activations ~ 1e2
    module64 = net.torch_module(flat)
    np.testing.assert_allclose(
        module64(torch.as_tensor(inputs)).detach().numpy(),
        net.numpy_forward(inputs, flat),
        rtol=0,
        atol=1e-12,
    )
    module = net.torch_module(flat).float()
    out = module(torch.as_tensor(inputs, dtype=torch.float32))
    out.sum().backward()
    assert torch.isfinite(out).all()
    assert all(torch.isfinite(p.grad).all() for p in module.parameters())
