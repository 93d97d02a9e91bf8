"""Fly each environment once with the ZEM/ZEV guidance law and print where it ended.

python examples/quickstart.py
"""

import gymnasium as gym

import spacegc_envs
from spacegc_envs.guidance import ZemZevGuidance

for env_id in spacegc_envs.env_ids():
    env = gym.make(env_id)
    guidance = ZemZevGuidance(env.unwrapped.scenario)
    obs, info = env.reset(seed=0)
    episode_return = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(guidance(obs, info["time_of_flight_s"]))
        episode_return += reward
        if terminated or truncated:
            break
    print(
        f"{env_id:22} {info['outcome']:13} t = {info['time_of_flight_s'] / 86400:9.3f} d  "
        f"e_r = {info['position_error_m']:.4g} m  e_v = {info['velocity_error_m_s']:.4g} m/s  "
        f"m_f/m0 = {info['final_mass_fraction']:.4f}  return = {episode_return:.4g}"
    )
