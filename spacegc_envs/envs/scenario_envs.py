"""The four registered environments: :class:`SpacecraftGuidanceEnv` with a scenario record each.

Each class only names its scenario and documents it; the documentation's shared sections (action,
observation and reward tables) are written once, per objective, and composed here.
"""

from __future__ import annotations

from spacegc_envs.envs.spacecraft_env import SpacecraftGuidanceEnv

_ACTION_TIME = """\
## Action Space

``Box(-1, 1, (3,), float32)``: the thrust direction, held constant for one step (zero-order
hold). The engine always runs at full thrust (constant acceleration T_max / m0).

| Num | Action      | Mapping                      |
|-----|-------------|------------------------------|
| 0-2 | direction a | u = a / abs(a) (unit vector) |

A direction of norm below 1e-9 means: no thrust during this step (a coast).
"""

_ACTION_MASS = """\
## Action Space

``Box(-1, 1, (4,), float32)``: throttle and thrust direction, held constant for one step
(zero-order hold).

| Num | Action      | Mapping                           |
|-----|-------------|-----------------------------------|
| 0   | throttle a0 | alpha = (a0 + 1) / 2, in [0, 1]   |
| 1-3 | direction a | u = a / abs(a) (unit vector)      |

A direction of norm below 1e-9 means: no thrust during this step, whatever the throttle.
"""

_OBSERVATION = """\
## Observation Space

``Box(float32)`` of shape ({size},): the paper's network inputs, non-dimensional (mu = 1;
length unit {length}, time unit sqrt(L^3 / mu), mass unit m0), in the {frame} frame.

| Num | Observation      | Unit |
|-----|------------------|------|
| 0-2 | position x, y, z | L    |
| 3-5 | velocity         | L/T  |
{mass_row}

With ``observation_clock=True`` one component more, last: the time of flight in T (0 at reset),
the input a clock network (``GCNet(time_input=True)``) reads last.
"""

_REWARD_TIME = """\
## Rewards

The paper's time-optimal reward, emitted as it accrues: each step gives -dt / t_scale
(t_scale = {t_scale}); the last step adds
r_x = -log max(e_r/c_r, 1) - log max(e_v/c_v * c_r/e_r, 1). The episode sum is r_o + r_x.
"""

_REWARD_MASS = """\
## Rewards

The paper's fuel-optimal reward in m/s, emitted as it accrues: each step gives
Isp g0 log(m_(i+1)/m_i) (minus the delta-v it used), so the steps sum to r_o = Isp g0 log(m_f/m0);
the last step adds the Lambert-arc term r_x (two impulses from the final state to the target,
each scaled by 1 + log max(dv_k / dv_k_max, 1), best over dt_L = alpha c_v m / T_max with alpha in
(0.05, 0.1, 0.2)). See :mod:`spacegc_envs.rewards`.
"""

_EPISODE_END = """\
## Episode End

Terminated when {event} (located exactly by heyoka's event detection, within the step), or
{crash}the spacecraft escapes beyond {escape}. Truncated when the time of flight reaches {limit}
(the last step is shortened to end there) or after the step limit. The final ``info`` has
``outcome``, ``time_of_flight_s``, ``position_error_m``, ``velocity_error_m_s``, ``mass_kg``,
``mass_used_kg``, ``final_mass_fraction``, ``converged_position`` and ``converged``
(e_r < {c_r} and e_v < {c_v}), and ``terminal_reward``.
"""

_ARGUMENTS = """\
## Arguments

```python
gymnasium.make("{env_id}", render_mode=None, control_mode="zoh", observation_dtype=np.float32,
               integrator_tolerance=None, **scenario_options)
```

Any field of :class:`spacegc_envs.scenarios.Scenario` is a keyword, for example
``action_interval_s`` (default {dt}), ``time_of_flight_limit_s``, ``thrust_newton``; an unknown
or invalid one raises an error. ``render_mode="rgb_array"`` returns a trajectory plot.
``control_mode`` is ``"zoh"``, ``"integrated"`` (the G&CNET inside the equations of motion;
``network``, ``network_parameters``; tolerance 1e-12 by default) or ``"impulsive"``. The other
integrator options (``integrator_compact_mode``, ``integrator_step_limit``, and for the landings
``integrator_surface_screening``) and ``observation_clock`` are those of
:class:`~spacegc_envs.envs.spacecraft_env.SpacecraftGuidanceEnv`.

``gymnasium.make_vec("{env_id}", num_envs=8, **kwargs)`` gives a batched vector env: all lanes
integrated in one heyoka batch integrator (see :mod:`spacegc_envs.envs.batched_vector_env`).

## Version History

* v0: first release.
"""


def _compose(description: str, frame: str, length: str, objective: str, **fields: str) -> str:
    fuel = objective == "mass"
    mass_row = "| 6   | mass m           | m0   |" if fuel else ""
    parts = [
        description,
        _ACTION_MASS if fuel else _ACTION_TIME,
        _OBSERVATION.format(size=7 if fuel else 6, length=length, frame=frame, mass_row=mass_row),
        _REWARD_MASS if fuel else _REWARD_TIME.format(t_scale=fields.pop("t_scale")),
        "## Starting State\n\n" + fields.pop("start"),
        _EPISODE_END.format(
            **{k: fields[k] for k in ("event", "crash", "escape", "limit", "c_r", "c_v")}
        ),
        _ARGUMENTS.format(env_id=fields["env_id"], dt=fields["dt"]),
        fields["example"],
    ]
    return "\n".join(parts)


class GTOC11Env(SpacecraftGuidanceEnv):
    default_scenario = "gtoc11"
    __doc__ = _compose(
        """GTOC11: time-optimal rendezvous with a circular orbit of radius 1.3 AU (case A).

## Description

A spacecraft with a constant acceleration of 0.1 mN / 1000 kg starts from an orbit near 3.3 AU and
must rendezvous with a point on a circular 1.3 AU orbit as quickly as possible (Izzo and Origer
2023). The dynamics are written in the frame rotating with the target (Omega = sqrt(mu / (1.3 AU)^3)
exactly, so the target is fixed at (1.3 AU, 0, 0)); the episode ends at the target's sphere of
influence, c_r = 924,000 km. The indirect time-optimal solution takes 4.6194 years.
""",
        frame="target-rotating",
        length="L = 1 AU",
        objective="time",
        t_scale="8 years",
        start="The paper's initial state (Table 2), converted from inertial to rotating velocity.\n",
        event="the spacecraft enters the 924,000 km sphere about the target",
        crash="comes within 0.1 AU of the Sun, or ",
        escape="10 AU",
        limit="8 years",
        c_r="924,000 km",
        c_v="500 m/s",
        env_id="SpaceGC/GTOC11-v0",
        dt="30 days",
        example="""## Example

>>> import gymnasium as gym
>>> import numpy as np
>>> env = gym.make("SpaceGC/GTOC11-v0")
>>> obs, info = env.reset(seed=0)
>>> obs.shape, obs.dtype
((6,), dtype('float32'))
>>> obs, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0, 0.0]))
>>> round(info["time_of_flight_s"] / 86400, 6)
30.0
""",
    )


class EarthMarsEnv(SpacecraftGuidanceEnv):
    default_scenario = "earth_mars"
    __doc__ = _compose(
        """Earth-Mars: fuel-optimal rendezvous with Mars in a fixed time of flight (case B).

## Description

The problem of Zavoli and Federici (2021): a 1000 kg spacecraft with a 0.5 N, 2000 s engine leaves
Earth and must reach Mars, which moves on its Kepler orbit from the listed departure state, using
the least propellant, within 348.79 days (heliocentric inertial frame). The episode ends at
Mars' sphere of influence, c_r = 577,000 km about the moving planet. Our indirect solver's optimum
for 348.79 days is m_f/m0 = 0.6279 (the paper's 0.6039 was not reproduced: see docs/deviations.md).
""",
        frame="heliocentric inertial",
        length="L = 1 AU",
        objective="mass",
        start="The paper's initial state (Table 2), in canonical units converted to SI.\n",
        event="the spacecraft enters the 577,000 km sphere about the moving Mars",
        crash="comes within 0.1 AU of the Sun, or ",
        escape="5 AU",
        limit="348.79 days",
        c_r="577,000 km",
        c_v="1000 m/s",
        env_id="SpaceGC/EarthMars-v0",
        dt="8.71975 days",
        example="""## Example

>>> import gymnasium as gym
>>> import numpy as np
>>> env = gym.make("SpaceGC/EarthMars-v0")
>>> obs, info = env.reset(seed=0)
>>> obs.shape
(7,)
>>> obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0, 1.0, 0.0]))
>>> round(-reward, 2)  # 8.72 days at full thrust: c log(m0 / m1), the delta-v used [m/s]
380.36
""",
    )


class PsycheEnv(SpacecraftGuidanceEnv):
    default_scenario = "psyche"
    __doc__ = _compose(
        """Psyche: fuel-optimal pinpoint landing on asteroid (16) Psyche (case C).

## Description

A 353.4 kg lander with an 80 N, 200 s engine (the paper prints 80 mN, a typo: see
``docs/deviations.md``) descends from 180 km to a target 1 km above Psyche's surface, in the
body-fixed frame rotating at 4.159558822e-4 rad/s. The episode ends when the altitude, given by a
smooth surface model fitted to Shepard et al.'s (2021) shape (``meshes/README.md``), falls to
1 km. Converged within 2 km and 25 m/s of the target. The indirect optimum: m_f/m0 = 0.944064 at
0.822918 h.
""",
        frame="body-fixed rotating",
        length="L = 100 km",
        objective="mass",
        start="The paper's initial state (Table 4), already in the body-fixed frame.\n",
        event="the altitude above the surface model falls to 1 km",
        crash="",
        escape="1000 km from the centre",
        limit="2 hours",
        c_r="2 km",
        c_v="25 m/s",
        env_id="SpaceGC/Psyche-v0",
        dt="0.0025 rev = 37.76 s (the paper's 0.025 rev read as a typo: see docs/deviations.md)",
        example="""## Example

>>> import gymnasium as gym
>>> import numpy as np
>>> env = gym.make("SpaceGC/Psyche-v0")
>>> obs, info = env.reset(seed=0)
>>> obs.shape
(7,)
>>> obs, reward, terminated, truncated, info = env.step(np.array([-1.0, 1.0, 0.0, 0.0]))
>>> reward  # zero throttle: no propellant used
0.0
""",
    )


class Comet67PEnv(SpacecraftGuidanceEnv):
    default_scenario = "67p"
    __doc__ = _compose(
        """67P: fuel-optimal pinpoint landing on comet 67P/Churyumov-Gerasimenko (case D).

## Description

A 100 kg lander with a 10.5 mN, 100 s engine descends from about 6 km above the comet to a target
on its surface, in the body-fixed frame rotating at 1.367705706e-4 rad/s (Izzo et al. 2025). The
episode ends on the surface: the level set, through the target, of a smooth model fitted to the
Rosetta-based shape (``meshes/README.md``). Converged within 5 m and 0.05 m/s of the target. The
reference optimum: m_f/m0 = 0.998605 at 11.40 h (the best extremal found that lands within the
radii); the paper's local optimum: 0.997804 at 15.857123 h (ours: 0.997805).
""",
        frame="body-fixed rotating",
        length="L = 1 km",
        objective="mass",
        start="The paper's initial state (Table 4), already in the body-fixed frame.\n",
        event="the spacecraft reaches the surface level set through the target",
        crash="",
        escape="50 km from the centre",
        limit="24 hours",
        c_r="5 m",
        c_v="0.05 m/s",
        env_id="SpaceGC/67P-v0",
        dt="0.025 rev = 1148.5 s",
        example="""## Example

>>> import gymnasium as gym
>>> env = gym.make("SpaceGC/67P-v0")
>>> obs, info = env.reset(seed=0)
>>> obs.shape
(7,)
""",
    )


ENVIRONMENT_CLASSES = {
    "gtoc11": GTOC11Env,
    "earth_mars": EarthMarsEnv,
    "psyche": PsycheEnv,
    "67p": Comet67PEnv,
}
