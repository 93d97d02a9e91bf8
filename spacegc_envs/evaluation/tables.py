"""The paper's result tables from an :class:`~spacegc_envs.evaluation.runner.EvaluationResult`.

* Nominal table (the paper's "Nominal Results"): time of flight, final mass fraction, optimality
  residual against the reference optimum (time objective: days and %, of the reference time;
  mass objective: kg of extra propellant, (m_ref - m_f) m0, and % of m_ref), position and velocity
  residuals at the event. The reference is ``Scenario.reference_*`` (the optimum at the target,
  not the paper's "Optimal @ Event") unless the evaluation was given another.
* Stochastic table (the paper's "Stochastic Evaluation"): % of runs converged in position only (r)
  and in full state (x), per kind.
* Summary per kind (ours): N, outcome counts, means and medians.

:func:`to_markdown` and :func:`to_json_dict` give them as Markdown and as a JSON-ready dict.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from spacegc_envs.scenarios import DAY_S, YEAR_S
from spacegc_envs.wrappers.presets import UNCERTAINTY_KINDS

_CASE_NAMES = {"gtoc11": "GTOC 11", "earth_mars": "Earth-Mars", "psyche": "Psyche", "67p": "67P"}


def _time_unit(scenario) -> tuple[float, str]:
    reference = scenario.reference_time_of_flight_s
    if reference >= 2 * YEAR_S:
        return YEAR_S, "years"
    if reference >= 2 * DAY_S:
        return DAY_S, "days"
    return 3600.0, "hours"


def nominal_rows(result) -> list[dict[str, Any]]:
    """Rows of the nominal table: the reference optimum, then the policy (SI and display units)."""
    s = result.scenario
    scale, unit = _time_unit(s)
    ref_t = result.reference_time_of_flight_s
    ref_m = result.reference_final_mass_fraction
    rows = [
        {
            "approach": "Reference optimum",
            "time_of_flight_s": ref_t,
            "time_of_flight": ref_t / scale,
            "time_unit": unit,
            "final_mass_fraction": ref_m,
        }
    ]
    for r in result.of_kind("nominal"):
        row: dict[str, Any] = {
            "approach": result.policy.name,
            "time_of_flight_s": r.time_of_flight_s,
            "time_of_flight": r.time_of_flight_s / scale,
            "time_unit": unit,
            "final_mass_fraction": r.final_mass_fraction,
            "position_residual_m": r.position_error_m,
            "velocity_residual_m_s": r.velocity_error_m_s,
            "outcome": r.outcome,
            "converged_position": r.converged_position,
            "converged": r.converged,
        }
        if s.objective == "time":
            row["optimality_residual_days"] = (r.time_of_flight_s - ref_t) / DAY_S
            row["optimality_residual_percent"] = 100.0 * (r.time_of_flight_s - ref_t) / ref_t
        else:
            row["optimality_residual_kg"] = (ref_m - r.final_mass_fraction) * s.mass_kg
            row["optimality_residual_percent"] = 100.0 * (ref_m - r.final_mass_fraction) / ref_m
        rows.append(row)
    return rows


def stochastic_rows(result) -> list[dict[str, Any]]:
    rows = []
    for kind in UNCERTAINTY_KINDS:
        if kind in result.kinds:
            r, x = result.convergence_percent(kind)
            rows.append(
                {
                    "kind": kind,
                    "samples": len(result.of_kind(kind)),
                    "converged_position_percent": r,
                    "converged_percent": x,
                }
            )
    return rows


def summary_rows(result) -> list[dict[str, Any]]:
    rows = []
    for kind in result.kinds:
        runs = result.of_kind(kind)
        tof = np.array([r.time_of_flight_s for r in runs])
        mf = np.array([r.final_mass_fraction for r in runs])
        er = np.array([r.position_error_m for r in runs])
        ev = np.array([r.velocity_error_m_s for r in runs])
        rows.append(
            {
                "kind": kind,
                "samples": len(runs),
                "outcomes": dict(sorted(Counter(r.outcome for r in runs).items())),
                "time_of_flight_s_mean": float(tof.mean()),
                "final_mass_fraction_mean": float(mf.mean()),
                "position_residual_m_median": float(np.median(er)),
                "velocity_residual_m_s_median": float(np.median(ev)),
            }
        )
    return rows


def _sig(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def nominal_markdown(result) -> str:
    s = result.scenario
    case = _CASE_NAMES.get(s.name, s.name)
    residual_unit = "days" if s.objective == "time" else "kg"
    header = (
        f"| Case | Objective | Approach | Time of flight [{nominal_rows(result)[0]['time_unit']}] "
        f"| m_f/m0 | Optimality residual [{residual_unit}] | Optimality residual [%] "
        "| Position residual [m] | Velocity residual [m/s] | Outcome |"
    )
    lines = [header, "|" + "---|" * 10]
    objective = "Time" if s.objective == "time" else "Mass"
    # The landings' differences sit in the 4th-6th digits (the paper prints 6).
    digits = 6 if nominal_rows(result)[0]["time_unit"] == "hours" else 4
    for i, row in enumerate(nominal_rows(result)):
        residual = row.get("optimality_residual_days", row.get("optimality_residual_kg"))
        lines.append(
            "| "
            + " | ".join(
                [
                    case if i == 0 else "",
                    objective if i == 0 else "",
                    row["approach"],
                    _sig(row["time_of_flight"], digits),
                    _sig(row["final_mass_fraction"], digits),
                    _sig(residual, digits - 2),
                    _sig(row.get("optimality_residual_percent"), 2),
                    _sig(row.get("position_residual_m"), 0)
                    if "position_residual_m" in row
                    else "-",
                    _sig(row.get("velocity_residual_m_s"), 2)
                    if "velocity_residual_m_s" in row
                    else "-",
                    row.get("outcome", "-"),
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def stochastic_markdown(result) -> str:
    s = result.scenario
    kinds = [k for k in UNCERTAINTY_KINDS if k in result.kinds]
    header = (
        "| Case | Objective | Approach | "
        + " | ".join(f"{k} r [%] | {k} x [%]" for k in kinds)
        + " |"
    )
    lines = [header, "|" + "---|" * (3 + 2 * len(kinds))]
    cells = []
    for kind in kinds:
        r, x = result.convergence_percent(kind)
        cells += [f"{r:.1f}", f"{x:.1f}"]
    objective = "Time" if s.objective == "time" else "Mass"
    lines.append(
        f"| {_CASE_NAMES.get(s.name, s.name)} | {objective} | {result.policy.name} | "
        + " | ".join(cells)
        + " |"
    )
    return "\n".join(lines)


def summary_markdown(result) -> str:
    scale, unit = _time_unit(result.scenario)
    lines = [
        f"| Kind | N | Outcomes | Mean time of flight [{unit}] | Mean m_f/m0 | Median position residual [m] | Median velocity residual [m/s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in summary_rows(result):
        outcomes = ", ".join(f"{k} {v}" for k, v in row["outcomes"].items())
        lines.append(
            f"| {row['kind']} | {row['samples']} | {outcomes} | {row['time_of_flight_s_mean'] / scale:.4f} "
            f"| {row['final_mass_fraction_mean']:.4f} | {row['position_residual_m_median']:.4g} "
            f"| {row['velocity_residual_m_s_median']:.4g} |"
        )
    return "\n".join(lines)


def flight_description(result) -> str:
    """How the kinds were flown: "Zero-order hold at dt = 15 s" or, per group of kinds,
    "nominal, IC: G&CNET in the dynamics (integrated); ZOH, OD, EX: zero-order hold at dt = 15 s"."""
    dt = f"dt = {result.scenario.action_interval_s:g} s"
    labels = {
        "integrated": "G&CNET in the dynamics (integrated)",
        "zoh": f"zero-order hold at {dt}",
    }
    modes = {kind: result.flight_modes.get(kind, "zoh") for kind in result.kinds}
    if set(modes.values()) == {"zoh"}:
        return f"Zero-order hold at {dt}"
    groups: dict[str, list[str]] = {}
    for kind, mode in modes.items():
        groups.setdefault(mode, []).append(kind)
    return "; ".join(
        f"{', '.join(kinds)}: {labels.get(mode, f'{mode} mode at {dt}')}"
        for mode, kinds in groups.items()
    )


def to_markdown(result, provenance: dict[str, Any] | None = None) -> str:
    """The three tables as one Markdown document (with a short provenance note)."""
    parts = [
        f"# Monte Carlo evaluation: {result.policy.name} on {result.env_id}",
        "",
        f"{flight_description(result)}; {result.samples} samples per kind; "
        f"base seed {result.base_seed}. Reference optimum: Scenario.reference_* "
        "(at the target, not at the event) unless overridden.",
        "",
        "## Nominal",
        "",
        nominal_markdown(result),
    ]
    if any(k in result.kinds for k in UNCERTAINTY_KINDS):
        parts += [
            "",
            "## Stochastic (% converged: r position only, x full state)",
            "",
            stochastic_markdown(result),
        ]
    parts += ["", "## Summary per kind", "", summary_markdown(result)]
    if provenance:
        parts += [
            "",
            f"spacegc-envs {provenance.get('package_version')}, policy sha256 "
            f"{provenance.get('policy', {}).get('sha256', '-')}, wall time {result.wall_time_s:.1f} s "
            f"on {result.processes} process(es).",
        ]
    return "\n".join(parts) + "\n"


def to_json_dict(result, provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    """Tables, every sample's result and the provenance, JSON-ready (inf/nan as strings)."""
    data = {
        "nominal": nominal_rows(result),
        "stochastic": stochastic_rows(result),
        "summary": summary_rows(result),
        "flight_modes": dict(result.flight_modes),
        "samples": [r.as_dict() for r in result.results],
        "provenance": provenance or {},
    }
    return json_safe(data)


def json_safe(value: Any) -> Any:
    """Replace what JSON cannot hold (inf, nan, numpy types, tuples) by what it can."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else str(v)
    return value
