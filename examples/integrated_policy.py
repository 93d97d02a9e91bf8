"""Integrated-policy mode: a torch G&CNET flown inside heyoka's equations of motion.

    python examples/integrated_policy.py

The network's weights go into the compiled integrator as runtime parameters: changing them (as a
training loop does after each update) costs microseconds and no recompilation.
"""

import gymnasium as gym
import numpy as np
import torch

import spacegc_envs  # noqa: F401
from spacegc_envs.gcnet import GCNet

net = GCNet.for_rl(n_inputs=7, n_outputs=4)  # the paper's 3 x 32 softplus / tanh network
policy = net.torch_module()  # float64 torch.nn.Sequential, parameters in the flat layout
env = gym.make("SpaceGC/EarthMars-v0", control_mode="integrated", network_parameters=policy)

for update in range(3):
    with torch.no_grad():  # stand-in for a training update
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    env.unwrapped.set_network_parameters(policy)
    obs, info = env.reset(seed=0)
    while True:
        mean = env.unwrapped.network_action()  # deterministic: fly the pure network
        obs, reward, terminated, truncated, info = env.step(mean.astype(np.float32))
        if terminated or truncated:
            break
    print(f"update {update}: {info['outcome']}, m_f/m0 = {info['final_mass_fraction']:.4f}")
