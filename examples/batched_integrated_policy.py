"""Eight environments in one heyoka batch integrator, flying a G&CNET in integrated mode.

    python examples/batched_integrated_policy.py

``gymnasium.make_vec`` gives the batched vector env: the lanes' integrations share one set of
SIMD instructions. Weights go to every lane through ``call``, without recompiling. Each lane
carries the paper's thrust-execution error (EX) for Psyche, as a lane wrapper.
"""

import time

import gymnasium as gym
import numpy as np

import spacegc_envs  # noqa: F401
from spacegc_envs.gcnet import GCNet
from spacegc_envs.wrappers import wrap_uncertainty

envs = gym.make_vec(
    "SpaceGC/Psyche-v0",
    num_envs=8,
    control_mode="integrated",
    lane_wrappers=[lambda env: wrap_uncertainty(env, "EX")],
)
weights = GCNet.for_rl(n_inputs=7, n_outputs=4).initial_parameters(seed=1)
envs.call("set_network_parameters", weights)

rng = np.random.default_rng(0)
observations, infos = envs.reset(seed=0)
episodes, steps, start = 0, 0, time.perf_counter()
while episodes < 16:
    means = np.array(envs.call("network_action"))  # the network's action at each lane's state
    actions = np.clip(means + rng.normal(0.0, 0.1, means.shape), -1.0, 1.0)  # PPO-like noise
    observations, rewards, terminated, truncated, infos = envs.step(actions)
    steps += envs.num_envs
    for lane in np.flatnonzero(terminated | truncated):
        episodes += 1
        print(
            f"lane {lane}: {infos['outcome'][lane]}, {infos['position_error_m'][lane]:.0f} m "
            f"from the target, m_f/m0 = {infos['final_mass_fraction'][lane]:.4f}, thrust error "
            f"{np.linalg.norm(infos['thrust_execution_error'][lane]):.3f}"
        )
elapsed = time.perf_counter() - start
print(f"{steps} environment steps in {elapsed:.2f} s ({elapsed / steps * 1e6:.0f} us each)")
