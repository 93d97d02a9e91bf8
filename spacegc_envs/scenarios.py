"""The four transfer scenarios of Holt, Origer and Izzo, as data records.

Every environment is one :class:`Scenario` record run by the one environment class; a scenario says
*what* is simulated, never *how*. All values are the paper's (Tables 1-4 and 7), corrected where
measurement showed the paper wrong; each correction is commented at the value it changes and listed,
with what was measured, in ``docs/deviations.md``.

Units: every field name carries its unit (``_m``, ``_m_s``, ``_s``, ``_kg``, ``_newton``,
``_rad_s``). Vectors are in the scenario's own frame (``frame``): inertial heliocentric ecliptic for
Earth-Mars; rotating about +z at ``rotation_rate_rad_s`` for the others, aligned with the inertial
frame at t = 0. The integration runs in non-dimensional units derived here (:class:`Units`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

ASTRONOMICAL_UNIT_M = 149597870691.0
MU_SUN_M3_S2 = 1.32712440018e20
DAY_S = 86400.0
YEAR_S = 365.25 * DAY_S
# Canonical heliocentric units: the paper's Table 2 is in these (not AU/yr, as it is headed).
CANONICAL_TIME_S = math.sqrt(ASTRONOMICAL_UNIT_M**3 / MU_SUN_M3_S2)
CANONICAL_VELOCITY_M_S = ASTRONOMICAL_UNIT_M / CANONICAL_TIME_S

Objective = Literal["time", "mass"]
Frame = Literal["inertial", "rotating"]
TargetMotion = Literal["fixed", "kepler"]


@dataclass(frozen=True)
class SphereEvent:
    """The episode ends when the spacecraft enters a sphere about the target (its SOI)."""

    radius_m: float


@dataclass(frozen=True)
class SurfaceEvent:
    """The episode ends when the spacecraft descends to an altitude above a small body's surface.

    ``altitude_m=None`` means: the level set of the surface model through the target, measured on
    the model when the environment is built (67P, see ``meshes/README.md``).
    """

    body: str
    altitude_m: float | None


@dataclass(frozen=True)
class Units:
    """Non-dimensional units of one scenario: the gravitational parameter is 1 in them."""

    length_m: float
    time_s: float
    mass_kg: float

    @property
    def velocity_m_s(self) -> float:
        return self.length_m / self.time_s

    @property
    def acceleration_m_s2(self) -> float:
        return self.length_m / self.time_s**2


@dataclass(frozen=True)
class Scenario:
    """One transfer problem; fields are overridable by keyword when an environment is made."""

    name: str
    title: str
    objective: Objective
    frame: Frame
    mu_m3_s2: float
    rotation_rate_rad_s: float
    thrust_newton: float
    isp_s: float  # math.inf: no mass equation, constant acceleration thrust_newton / mass_kg
    g0_m_s2: float
    mass_kg: float
    initial_position_m: tuple[float, float, float]
    initial_velocity_m_s: tuple[float, float, float]
    target_position_m: tuple[float, float, float]
    target_velocity_m_s: tuple[float, float, float]
    target_motion: TargetMotion
    event: SphereEvent | SurfaceEvent
    convergence_position_m: float
    convergence_velocity_m_s: float
    action_interval_s: float
    time_of_flight_limit_s: float
    # Normaliser of the time-optimal objective r_o = -t / time_scale_s.
    objective_time_scale_s: float
    crash_radius_m: float | None
    escape_radius_m: float
    length_unit_m: float
    # The reference optimum (indirect solution; its source: docs/deviations.md, expert/README.md).
    reference_time_of_flight_s: float
    reference_final_mass_fraction: float
    # None: as many steps as reach time_of_flight_limit_s. (Not named max_episode_steps, which
    # gymnasium.make takes for its own TimeLimit wrapper.)
    episode_step_limit: int | None = None
    # Lambert-arc terminal reward: dt_L = alpha * c_v * m / T_max for each alpha in the grid.
    lambert_alpha_grid: tuple[float, ...] = field(default=(0.05, 0.1, 0.2))
    # Time-objective terminal reward: velocity errors are penalised above this fraction of
    # convergence_velocity_m_s (1: the paper's reward). Below 1 the reward asks for a margin
    # inside the convergence box, which the protocol still scores at the full radius.
    reward_velocity_fraction: float = 1.0

    def __post_init__(self) -> None:
        # Vectors given as lists or arrays become tuples of floats: the record stays immutable
        # and hashable (environments key their compiled integrators on it).
        for name in _SEQUENCE_FIELDS:
            value = getattr(self, name)
            if (
                not isinstance(value, tuple)
                and isinstance(value, Iterable)
                and not isinstance(value, str)
            ):
                try:
                    object.__setattr__(self, name, tuple(float(c) for c in value))
                except (TypeError, ValueError):
                    pass  # left as given, for _validate to name
        _validate(self)

    @property
    def units(self) -> Units:
        return Units(
            length_m=self.length_unit_m,
            time_s=math.sqrt(self.length_unit_m**3 / self.mu_m3_s2),
            mass_kg=self.mass_kg,
        )

    @property
    def has_mass(self) -> bool:
        """Whether the mass is a state (finite Isp) and part of the observation."""
        return math.isfinite(self.isp_s)

    @property
    def exhaust_velocity_m_s(self) -> float:
        return self.isp_s * self.g0_m_s2

    @property
    def step_limit(self) -> int:
        if self.episode_step_limit is not None:
            return self.episode_step_limit
        return math.ceil(self.time_of_flight_limit_s / self.action_interval_s - 1e-9)

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed; unknown names get a ``TypeError`` that lists the valid ones.

        The message starts in Python's own words (``... got an unexpected keyword argument
        'frameskip'``), which callers that probe optional keywords look for (TorchRL's ``GymEnv``
        passes ``frameskip`` and drops it on that error).
        """
        names = {f.name for f in dataclasses.fields(self)}
        unknown = [name for name in changes if name not in names]
        if unknown:
            others = f" (and {', '.join(map(repr, unknown[1:]))})" if len(unknown) > 1 else ""
            raise TypeError(
                f"scenario {self.name!r} got an unexpected keyword argument {unknown[0]!r}"
                f"{others}; valid options are {sorted(names - {'name', 'title'})}"
            )
        return dataclasses.replace(self, **changes)


_SEQUENCE_FIELDS = (
    "initial_position_m",
    "initial_velocity_m_s",
    "target_position_m",
    "target_velocity_m_s",
    "lambert_alpha_grid",
)


def _validate(s: Scenario) -> None:
    def positive(name: str, allow_inf: bool = False) -> None:
        value = getattr(s, name)
        ok = isinstance(value, (int, float)) and value > 0 and (allow_inf or math.isfinite(value))
        if not ok:
            raise ValueError(
                f"scenario {s.name!r}: {name} must be a positive number, got {value!r}"
            )

    for name in (
        "mu_m3_s2",
        "thrust_newton",
        "g0_m_s2",
        "mass_kg",
        "convergence_position_m",
        "convergence_velocity_m_s",
        "action_interval_s",
        "time_of_flight_limit_s",
        "objective_time_scale_s",
        "escape_radius_m",
        "length_unit_m",
        "reference_time_of_flight_s",
        "reference_final_mass_fraction",
    ):
        positive(name)
    positive("isp_s", allow_inf=True)
    if not math.isfinite(s.rotation_rate_rad_s) or s.rotation_rate_rad_s < 0:
        raise ValueError(
            f"scenario {s.name!r}: rotation_rate_rad_s must be finite and >= 0, "
            f"got {s.rotation_rate_rad_s!r}"
        )
    if s.objective not in ("time", "mass"):
        raise ValueError(
            f"scenario {s.name!r}: objective must be 'time' or 'mass', got {s.objective!r}"
        )
    if s.frame not in ("inertial", "rotating"):
        raise ValueError(
            f"scenario {s.name!r}: frame must be 'inertial' or 'rotating', got {s.frame!r}"
        )
    if (s.frame == "inertial") != (s.rotation_rate_rad_s == 0):
        raise ValueError(
            f"scenario {s.name!r}: frame {s.frame!r} is inconsistent with "
            f"rotation_rate_rad_s={s.rotation_rate_rad_s!r}"
        )
    if s.target_motion not in ("fixed", "kepler"):
        raise ValueError(f"scenario {s.name!r}: target_motion must be 'fixed' or 'kepler'")
    if s.objective == "mass" and not s.has_mass:
        raise ValueError(f"scenario {s.name!r}: a mass-optimal scenario needs a finite isp_s")
    for name in (
        "initial_position_m",
        "initial_velocity_m_s",
        "target_position_m",
        "target_velocity_m_s",
    ):
        vector = getattr(s, name)
        if len(vector) != 3 or not all(
            isinstance(c, (int, float)) and math.isfinite(c) for c in vector
        ):
            raise ValueError(
                f"scenario {s.name!r}: {name} must be 3 finite numbers, got {vector!r}"
            )
    if s.crash_radius_m is not None and not (0 < s.crash_radius_m < s.escape_radius_m):
        raise ValueError(
            f"scenario {s.name!r}: crash_radius_m must be in (0, escape_radius_m), got {s.crash_radius_m!r}"
        )
    if s.episode_step_limit is not None and (
        not isinstance(s.episode_step_limit, int) or s.episode_step_limit < 1
    ):
        raise ValueError(
            f"scenario {s.name!r}: episode_step_limit must be a positive int, "
            f"got {s.episode_step_limit!r}"
        )
    if not s.lambert_alpha_grid or not all(0 < a <= 1 for a in s.lambert_alpha_grid):
        raise ValueError(
            f"scenario {s.name!r}: lambert_alpha_grid must be non-empty values in (0, 1], "
            f"got {s.lambert_alpha_grid!r}"
        )
    fraction = s.reward_velocity_fraction
    if not (isinstance(fraction, (int, float)) and 0 < fraction <= 1):
        raise ValueError(
            f"scenario {s.name!r}: reward_velocity_fraction must be in (0, 1], got {fraction!r}"
        )
    if s.objective != "time" and fraction != 1:
        raise ValueError(
            f"scenario {s.name!r}: reward_velocity_fraction applies to the time objective only "
            f"(this scenario's is {s.objective!r}); got {fraction!r}"
        )
    if isinstance(s.event, SphereEvent):
        if not (s.event.radius_m > 0 and math.isfinite(s.event.radius_m)):
            raise ValueError(
                f"scenario {s.name!r}: event radius_m must be positive, got {s.event.radius_m!r}"
            )
    elif isinstance(s.event, SurfaceEvent):
        if s.event.altitude_m is not None and not math.isfinite(s.event.altitude_m):
            raise ValueError(f"scenario {s.name!r}: event altitude_m must be finite or None")
    else:
        raise ValueError(f"scenario {s.name!r}: event must be a SphereEvent or SurfaceEvent")


def _canonical(vector: tuple[float, float, float], unit: float) -> tuple[float, float, float]:
    return tuple(unit * c for c in vector)


def _inertial_to_rotating_velocity(r, v, omega):
    # v_rot = v - W x r with W = omega z, at t = 0 when the frames coincide.
    return (v[0] + omega * r[1], v[1] - omega * r[0], v[2])


_GTOC11_TARGET_RADIUS_M = 1.3 * ASTRONOMICAL_UNIT_M
# Deviation: Omega is exactly the circular rate of the 1.3 AU target; the paper's 1.34e-7 is it
# rounded, and taken literally it moves the time-optimal optimum from 4.6194 yr to 4.634-4.654 yr.
_GTOC11_OMEGA_RAD_S = math.sqrt(MU_SUN_M3_S2 / _GTOC11_TARGET_RADIUS_M**3)
_GTOC11_R0_M = _canonical((-1.18743886, -3.05783963, 0.3569407), ASTRONOMICAL_UNIT_M)

GTOC11 = Scenario(
    name="gtoc11",
    title="GTOC11 time-optimal rendezvous with a circular 1.3 AU orbit (case A)",
    objective="time",
    frame="rotating",
    mu_m3_s2=MU_SUN_M3_S2,
    rotation_rate_rad_s=_GTOC11_OMEGA_RAD_S,
    thrust_newton=0.1,
    isp_s=math.inf,
    g0_m_s2=9.80665,
    mass_kg=1000.0,
    initial_position_m=_GTOC11_R0_M,
    # The paper lists the spacecraft state in the inertial frame: convert it to the rotating one.
    initial_velocity_m_s=_inertial_to_rotating_velocity(
        _GTOC11_R0_M,
        _canonical((0.44567591, -0.18673354, 0.02152004), CANONICAL_VELOCITY_M_S),
        _GTOC11_OMEGA_RAD_S,
    ),
    target_position_m=(_GTOC11_TARGET_RADIUS_M, 0.0, 0.0),
    target_velocity_m_s=(0.0, 0.0, 0.0),
    target_motion="fixed",
    event=SphereEvent(radius_m=924_000e3),
    convergence_position_m=924_000e3,
    convergence_velocity_m_s=500.0,
    action_interval_s=30 * DAY_S,
    time_of_flight_limit_s=8 * YEAR_S,
    objective_time_scale_s=8 * YEAR_S,
    crash_radius_m=0.1 * ASTRONOMICAL_UNIT_M,
    escape_radius_m=10 * ASTRONOMICAL_UNIT_M,
    length_unit_m=ASTRONOMICAL_UNIT_M,
    reference_time_of_flight_s=4.6194 * YEAR_S,  # paper, reproduced (ours: 4.619394 yr)
    reference_final_mass_fraction=1.0,
)

EARTH_MARS = Scenario(
    name="earth_mars",
    title="Earth-Mars fuel-optimal rendezvous, fixed time of flight (case B)",
    objective="mass",
    frame="inertial",
    mu_m3_s2=MU_SUN_M3_S2,
    rotation_rate_rad_s=0.0,
    thrust_newton=0.5,
    isp_s=2000.0,
    g0_m_s2=9.80665,
    mass_kg=1000.0,
    initial_position_m=_canonical(
        (-0.9405193559915066, -0.3450211407528088, 6.550895380217187e-06), ASTRONOMICAL_UNIT_M
    ),
    initial_velocity_m_s=_canonical(
        (0.3281752940382571, -0.9427090989497672, 1.4563521504202196e-05), CANONICAL_VELOCITY_M_S
    ),
    # Mars at departure; it moves on its Kepler orbit (target_motion="kepler").
    target_position_m=_canonical(
        (0.6049580035267025, -1.2735875745977223, -0.041541980167412354), ASTRONOMICAL_UNIT_M
    ),
    target_velocity_m_s=_canonical(
        (0.7655476388773976, 0.4187780440110384, -0.010029635695970087), CANONICAL_VELOCITY_M_S
    ),
    target_motion="kepler",
    event=SphereEvent(radius_m=577_000e3),
    convergence_position_m=577_000e3,
    convergence_velocity_m_s=1000.0,
    action_interval_s=8.71975 * DAY_S,
    # Deviation: with the moving target, 348.79 d gives m_f/m0 = 0.6279 (the paper's 0.6039 was
    # not reproduced); 358.79 d (Zavoli and Federici's time) gives 0.6443. Overridable by keyword.
    time_of_flight_limit_s=348.79 * DAY_S,
    objective_time_scale_s=348.79 * DAY_S,
    crash_radius_m=0.1 * ASTRONOMICAL_UNIT_M,
    escape_radius_m=5 * ASTRONOMICAL_UNIT_M,
    length_unit_m=ASTRONOMICAL_UNIT_M,
    reference_time_of_flight_s=348.79 * DAY_S,
    reference_final_mass_fraction=0.6279,  # indirect solve with the moving target
)

_PSYCHE_OMEGA_RAD_S = 4.159558822e-4
PSYCHE = Scenario(
    name="psyche",
    title="Psyche fuel-optimal pinpoint landing, body-fixed frame (case C)",
    objective="mass",
    frame="rotating",
    mu_m3_s2=1.530348200e9,
    rotation_rate_rad_s=_PSYCHE_OMEGA_RAD_S,
    # Deviation: 80 N, not the printed 80 mN (80 mN gives 0.67 m/s of delta-v in 0.82 h; the
    # paper's m_f/m0 = 0.944 needs 113 m/s). With 80 N the paper's optimum reproduces (0.944064).
    thrust_newton=80.0,
    isp_s=200.0,
    g0_m_s2=9.8,
    mass_kg=353.405305,
    initial_position_m=(180000.0, 10000.0, 0.0),
    initial_velocity_m_s=(25.0, -25.0, 20.0),
    target_position_m=(122241.295, -4889.878, -1638.576),
    target_velocity_m_s=(0.0, 0.0, 0.0),
    target_motion="fixed",
    event=SurfaceEvent(body="psyche", altitude_m=1000.0),
    convergence_position_m=2000.0,
    convergence_velocity_m_s=25.0,
    # Paper: "0.025 rev" with 75 steps per episode on average; an episode lasts 0.6-0.82 h, so
    # 0.025 rev (378 s) would give 6-8 steps. 0.0025 rev (37.8 s) gives 57-78: we read a typo.
    action_interval_s=0.0025 * 2 * math.pi / _PSYCHE_OMEGA_RAD_S,
    time_of_flight_limit_s=2.0 * 3600.0,
    objective_time_scale_s=2.0 * 3600.0,
    crash_radius_m=None,  # the surface event ends the episode first
    escape_radius_m=1_000e3,
    length_unit_m=100e3,
    reference_time_of_flight_s=0.822918 * 3600.0,
    reference_final_mass_fraction=0.944064,  # indirect solve at 80 N (paper 0.944029)
)

_67P_OMEGA_RAD_S = 1.367705706e-4
COMET_67P = Scenario(
    name="67p",
    title="67P/Churyumov-Gerasimenko fuel-optimal pinpoint landing, body-fixed frame (case D)",
    objective="mass",
    frame="rotating",
    mu_m3_s2=6.674e2,
    rotation_rate_rad_s=_67P_OMEGA_RAD_S,
    thrust_newton=10.5e-3,
    isp_s=100.0,
    g0_m_s2=9.8,
    mass_kg=100.0,
    initial_position_m=(-7963.0, -437.0, 3452.0),
    initial_velocity_m_s=(-0.4285, 1.312, -0.6158),
    target_position_m=(2317.93, -178.89, 71.547),
    target_velocity_m_s=(0.0, 0.0, 0.0),
    target_motion="fixed",
    # Deviation: the paper's target is ~50 m above the public mesh; the event is the model's level
    # set through the target, which is what the paper's 5 m position residual at the event implies.
    event=SurfaceEvent(body="67p", altitude_m=None),
    convergence_position_m=5.0,
    convergence_velocity_m_s=0.05,
    action_interval_s=0.025 * 2 * math.pi / _67P_OMEGA_RAD_S,
    time_of_flight_limit_s=24.0 * 3600.0,
    objective_time_scale_s=24.0 * 3600.0,
    crash_radius_m=None,
    escape_radius_m=50e3,
    length_unit_m=1e3,
    # The best converged landing found (the event fires within c_r / c_v of the target, above
    # ground all the way): a state-constrained direct solution, solutions/direct/67p.json,
    # from the tf sweep families/direct_67p.json (python -m spacegc_envs.expert.direct --store).
    # The best converged extremal, 0.998605 at 11.40 h, is solutions/67p.json (the BGOE nominal);
    # the paper's local optimum, 0.997805 at 15.857123 h (paper 0.997804), 67p_paper_local.json.
    reference_time_of_flight_s=13.00 * 3600.0,
    reference_final_mass_fraction=0.9986895,
)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (GTOC11, EARTH_MARS, PSYCHE, COMET_67P)}


# The Gymnasium id of each scenario (the ids that ``spacegc_envs._registration`` registers).
ENV_IDS: dict[str, str] = {
    "gtoc11": "SpaceGC/GTOC11-v0",
    "earth_mars": "SpaceGC/EarthMars-v0",
    "psyche": "SpaceGC/Psyche-v0",
    "67p": "SpaceGC/67P-v0",
}


def _name_key(name: str) -> str:
    """``"SpaceGC/EarthMars-v0"``, ``"earth_mars"``, ``"Earth-Mars"`` -> ``"earthmars"``."""
    key = str(name).strip().lower().removeprefix("spacegc/").removesuffix("-v0")
    return key.replace("_", "").replace("-", "")


def _scenario_name_of(name: str) -> str | None:
    key = _name_key(name)
    return next((scenario for scenario in SCENARIOS if _name_key(scenario) == key), None)


def _unknown_name(name: str, what: str) -> ValueError:
    return ValueError(
        f"unknown {what} {name!r}; valid names are the ids {', '.join(ENV_IDS.values())} or the "
        f"scenario names {', '.join(ENV_IDS)} (case-insensitive)"
    )


def get_scenario(name: str | Scenario) -> Scenario:
    """The scenario record of a name (``"gtoc11"``, ``"earth_mars"``, ``"psyche"``, ``"67p"``).

    Any spelling that :func:`resolve_scenario_name` takes: case-insensitive, ``-`` and ``_``
    alike, and the environment ids (``"SpaceGC/Psyche-v0"``) too.
    """
    if isinstance(name, Scenario):
        return name
    return SCENARIOS[resolve_scenario_name(name)]


def resolve_scenario_name(name: str) -> str:
    """The scenario name (``"psyche"``) of a scenario name or SpaceGC id, case-insensitive."""
    scenario = _scenario_name_of(name)
    if scenario is None:
        raise _unknown_name(name, "scenario")
    return scenario


def resolve_env_id(name: str, *, other_registered: bool = True) -> str:
    """The Gymnasium id of an environment name: the one resolver of every command line option.

    Takes the ids (``SpaceGC/Psyche-v0``) and the scenario names (``psyche``, ``earth_mars``,
    ``67p``, ``gtoc11``), case-insensitive, ``-`` and ``_`` alike; with ``other_registered``, also
    any other id registered with Gymnasium, exactly as registered (a user's variant). Anything
    else raises a ``ValueError`` that lists the valid names.
    """
    scenario = _scenario_name_of(name)
    if scenario is not None:
        return ENV_IDS[scenario]
    if other_registered:
        from gymnasium.envs.registration import registry

        if name in registry:
            return name
    raise _unknown_name(name, "environment")


def env_id_argument(text: str) -> str:
    """``argparse`` ``type=`` of every command line option that names an environment."""
    import argparse

    try:
        return resolve_env_id(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
