"""Benchmark result records: one JSON file per (policy, protocol version, split), schema version 1.

A record holds everything the leaderboard ranks and everything needed to check it: the protocol
version it was made under, the suite's version and commit, the policy (with its file's sha256),
the machine and command, and per environment every episode row and the summary per kind. The
summary is redundant with the rows on purpose (it is what a reader quotes), and
:func:`validate_record` recomputes it from them.

* :data:`SCHEMA_VERSION`, :func:`load_schema`: the JSON Schema (draft 2020-12), shipped as
  ``record_schema.json`` next to this module.
* :func:`validate_record`: the schema, then what it cannot express (below); raises
  :class:`RecordError` naming the JSON path of the first bad field, e.g.
  ``environments[0].summary.IC.converged_percent: -3 is less than the minimum of 0``.
* :func:`wilson_interval`, :func:`wilson_interval_percent`: the 95 % Wilson score interval.
* :func:`episode_row`, :func:`summarise_kind`, :func:`environment_block`: build the parts.
* :func:`write_record` (validate, then an atomic write) and :func:`load_record` (read, validate).

Checks beyond the schema: every number finite (JSON has no NaN or infinity), ``created_utc`` a
real UTC date and time, no two blocks for one environment, the same kinds in ``kinds``, in
``summary`` and among the episodes, no two rows for one (kind, sample), sample indices
0..n-1 with n = 1 for ``nominal`` (it has no randomness) and n = ``samples`` for the other kinds,
``converged`` only where ``converged_position`` (full state implies position), and every summary
equal (to 1e-9 relative) to :func:`summarise_kind` of its rows, so intervals contain their point
estimates.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from spacegc_envs.wrappers.presets import EVALUATION_KINDS

SCHEMA_VERSION = 1
SCHEMA_FILE = "record_schema.json"
# z of a two-sided 95 % interval: the 0.975 quantile of the standard normal.
Z_95 = 1.959963984540054
EPISODE_FIELDS = (
    "kind",
    "sample",
    "seed",
    "outcome",
    "position_error_m",
    "velocity_error_m_s",
    "time_of_flight_s",
    "final_mass_fraction",
    "converged_position",
    "converged",
    "episode_return",
)
# Summaries are compared with what the rows give to this relative (and absolute) tolerance.
SUMMARY_TOLERANCE = 1e-9


class RecordError(ValueError):
    """A record that does not conform: the message names the file (if any) and the field."""


# --------------------------------------------------------------------------------------------
# Schema


@lru_cache(maxsize=1)
def _schema_text() -> str:
    return resources.files("spacegc_envs.evaluation").joinpath(SCHEMA_FILE).read_text("utf-8")


def load_schema() -> dict[str, Any]:
    """The record's JSON Schema (a fresh dict each call)."""
    return json.loads(_schema_text())


@lru_cache(maxsize=1)
def _validator():
    import jsonschema

    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def format_path(path: Iterable[str | int]) -> str:
    """``["environments", 0, "summary"]`` -> ``environments[0].summary`` (empty: ``(record)``)."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(record)"


def _shorten(text: str, limit: int = 240) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _schema_error_message(error) -> str:
    path = list(error.absolute_path)
    if error.validator == "required" and isinstance(error.instance, Mapping):
        missing = [name for name in error.validator_value if name not in error.instance]
        if missing:
            return f"{format_path([*path, missing[0]])}: missing (a required field)"
    if error.validator == "additionalProperties" and isinstance(error.instance, Mapping):
        known = set(error.schema.get("properties", {}))
        extra = sorted(str(name) for name in error.instance if name not in known)
        if extra:
            return f"{format_path([*path, extra[0]])}: unexpected field (not in schema version {SCHEMA_VERSION})"
    return f"{format_path(path)}: {_shorten(error.message)}"


# --------------------------------------------------------------------------------------------
# Plain JSON values


def _plain(value: Any, path: list[str | int]) -> Any:
    """A copy with numpy scalars and arrays, tuples and Paths as JSON types; refuses NaN and inf."""
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise RecordError(f"{format_path(path)}: key {key!r} is not a string")
            out[key] = _plain(item, [*path, key])
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(item, [*path, i]) for i, item in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), path)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        if not math.isfinite(number):
            raise RecordError(
                f"{format_path(path)}: {number} is not a finite number (JSON has no NaN or infinity)"
            )
        return number
    if isinstance(value, Path):
        return str(value)
    return value


# --------------------------------------------------------------------------------------------
# Statistics


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion, as fractions in [0, 1].

    With p = successes / n: (p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n). Unlike the
    normal (Wald) interval it stays inside [0, 1] and is not empty at p = 0 or 1; z = 1.96 gives
    the 95 % interval (0 of 10: [0, 0.2775]).
    """
    if isinstance(successes, bool) or isinstance(n, bool):
        raise TypeError("successes and n must be integers, not bools")
    successes, n = int(successes), int(n)
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n] = [0, {n}], got {successes}")
    if not (math.isfinite(z) and z > 0):
        raise ValueError(f"z must be a positive number, got {z}")
    p = successes / n
    z2 = z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n))
    # At p = 0 or 1 one end is exactly 0 or 1 in exact arithmetic; keep it so in floating point.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def wilson_interval_percent(successes: int, n: int, z: float = Z_95) -> list[float]:
    """:func:`wilson_interval` in percent, as the ``[lo, hi]`` list a record holds."""
    lo, hi = wilson_interval(successes, n, z)
    return [100.0 * lo, 100.0 * hi]


def optimality_residual_percent(
    row: Mapping[str, Any], objective: str, reference: Mapping[str, Any]
) -> float | None:
    """One episode's optimality residual against the reference optimum, in %, as
    :mod:`~spacegc_envs.evaluation.tables` defines it: time objective 100 (t_f - t_ref) / t_ref,
    mass objective 100 (m_ref - m_f) / m_ref (positive: worse than the optimum). None where the
    reference of the objective is missing."""
    if objective == "time":
        ref = reference.get("time_of_flight_s")
        return None if ref is None else 100.0 * (float(row["time_of_flight_s"]) - ref) / ref
    if objective == "mass":
        ref = reference.get("final_mass_fraction")
        return None if ref is None else 100.0 * (ref - float(row["final_mass_fraction"])) / ref
    raise ValueError(f"objective must be 'time' or 'mass', got {objective!r}")


def summarise_kind(
    rows: Iterable[Mapping[str, Any]], objective: str, reference: Mapping[str, Any]
) -> dict[str, Any]:
    """The summary block of one kind from its episode rows (all of that one kind).

    Counts, the % converged in position (r) and in full state (x), each with its 95 % Wilson
    interval (in %), and the optimality residual (see :func:`optimality_residual_percent`): its
    mean and median over the episodes **converged in full state (x)** only (an episode that misses
    the target has no meaningful time or mass to compare), None when no episode converged or the
    reference of the objective is missing.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("summarise_kind needs at least one episode row")
    kinds = {row["kind"] for row in rows}
    if len(kinds) != 1:
        raise ValueError(f"summarise_kind takes the rows of one kind, got kinds {sorted(kinds)}")
    n = len(rows)
    r = sum(bool(row["converged_position"]) for row in rows)
    x = sum(bool(row["converged"]) for row in rows)
    residuals = [
        optimality_residual_percent(row, objective, reference) for row in rows if row["converged"]
    ]
    residuals = [v for v in residuals if v is not None]
    return {
        "episodes": n,
        "converged_position_percent": 100.0 * r / n,
        "converged_position_interval_percent": wilson_interval_percent(r, n),
        "converged_percent": 100.0 * x / n,
        "converged_interval_percent": wilson_interval_percent(x, n),
        "optimality_residual_percent_mean": float(np.mean(residuals)) if residuals else None,
        "optimality_residual_percent_median": float(np.median(residuals)) if residuals else None,
    }


# --------------------------------------------------------------------------------------------
# Building


def episode_row(result: Any) -> dict[str, Any]:
    """An episode row from a :class:`~spacegc_envs.evaluation.runner.SampleResult` (or a mapping
    with at least its fields): the record's fields only, as plain Python values."""
    data = result if isinstance(result, Mapping) else result.as_dict()
    missing = [name for name in EPISODE_FIELDS if name not in data]
    if missing:
        raise ValueError(f"episode row lacks {missing}")
    row = {name: data[name] for name in EPISODE_FIELDS}
    for name in ("sample", "seed"):
        row[name] = int(row[name])
    for name in ("converged_position", "converged"):
        row[name] = bool(row[name])
    row["kind"], row["outcome"] = str(row["kind"]), str(row["outcome"])
    for name in (*EPISODE_FIELDS[4:8], "episode_return"):
        row[name] = float(row[name])
    return row


def environment_block(
    env_id: str,
    objective: str,
    base_seed: int,
    reference: Mapping[str, Any],
    kinds: Mapping[str, Mapping[str, Any]],
    episodes: Iterable[Any],
) -> dict[str, Any]:
    """One ``environments`` entry: rows sorted by (kind in :data:`EVALUATION_KINDS` order,
    sample), and the summary of each kind computed from them."""
    rows = [episode_row(e) for e in episodes]
    order = {kind: i for i, kind in enumerate(EVALUATION_KINDS)}

    def rank(kind: str) -> tuple[int, str]:
        return order.get(kind, len(order)), kind

    rows.sort(key=lambda row: (*rank(row["kind"]), row["sample"]))
    reference = {
        "time_of_flight_s": reference.get("time_of_flight_s"),
        "final_mass_fraction": reference.get("final_mass_fraction"),
    }
    present = sorted({row["kind"] for row in rows}, key=rank)
    return {
        "env_id": env_id,
        "objective": objective,
        "base_seed": int(base_seed),
        "reference": reference,
        "kinds": {kind: dict(kinds[kind]) for kind in sorted(kinds, key=rank)},
        "episodes": rows,
        "summary": {
            kind: summarise_kind([r for r in rows if r["kind"] == kind], objective, reference)
            for kind in present
        },
    }


# --------------------------------------------------------------------------------------------
# Validation


def _close(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=SUMMARY_TOLERANCE, abs_tol=SUMMARY_TOLERANCE)


def _check_created(record: Mapping[str, Any]) -> None:
    text = record["created_utc"]
    try:
        when = datetime.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as error:
        raise RecordError(f"created_utc: {text!r} is not a valid date and time ({error})") from None
    if when.utcoffset() != datetime.timedelta(0):
        raise RecordError(f"created_utc: {text!r} is not in UTC")


def _check_environment(record: Mapping[str, Any], i: int, env: Mapping[str, Any]) -> None:
    where = f"environments[{i}]"
    order = {kind: k for k, kind in enumerate(EVALUATION_KINDS)}

    def listed(kinds: Iterable[str]) -> list[str]:
        return sorted(kinds, key=order.get)

    declared, summarised = set(env["kinds"]), set(env["summary"])
    flown = {row["kind"] for row in env["episodes"]}
    if summarised != flown:
        raise RecordError(
            f"{where}.summary: kinds {listed(summarised)} differ from the episodes' kinds {listed(flown)}"
        )
    if declared != flown:
        raise RecordError(
            f"{where}.kinds: kinds {listed(declared)} differ from the episodes' kinds {listed(flown)}"
        )
    first_at: dict[tuple[str, int], int] = {}
    by_kind: dict[str, list[Mapping[str, Any]]] = {}
    for k, row in enumerate(env["episodes"]):
        key = (row["kind"], row["sample"])
        if key in first_at:
            raise RecordError(
                f"{where}.episodes[{k}]: a second row for kind {key[0]!r}, sample {key[1]} "
                f"(the first is episodes[{first_at[key]}])"
            )
        first_at[key] = k
        if row["converged"] and not row["converged_position"]:
            raise RecordError(
                f"{where}.episodes[{k}].converged: true while converged_position is false "
                "(full state implies position)"
            )
        by_kind.setdefault(row["kind"], []).append(row)
    for kind in listed(by_kind):
        rows = by_kind[kind]
        expected = 1 if kind == "nominal" else record["samples"]
        if len(rows) != expected:
            why = "the nominal case is one episode" if kind == "nominal" else "the record's samples"
            raise RecordError(
                f"{where}.episodes: {len(rows)} rows of kind {kind!r}, expected {expected} ({why})"
            )
        samples = sorted(row["sample"] for row in rows)
        if samples != list(range(expected)):
            raise RecordError(
                f"{where}.episodes: kind {kind!r} has sample indices other than 0..{expected - 1}"
            )
        given = env["summary"][kind]
        computed = summarise_kind(rows, env["objective"], env["reference"])
        for name, value in computed.items():
            path = f"{where}.summary.{kind}.{name}"
            if isinstance(value, list):
                if not all(_close(a, b) for a, b in zip(given[name], value, strict=True)):
                    raise RecordError(
                        f"{path}: {given[name]} differs from {value}, what the episode rows give"
                    )
            elif not _close(given[name], value):
                raise RecordError(
                    f"{path}: {given[name]} differs from {value}, what the episode rows give"
                )
        for point, interval in (
            ("converged_position_percent", "converged_position_interval_percent"),
            ("converged_percent", "converged_interval_percent"),
        ):
            lo, hi = given[interval]
            if not lo <= given[point] <= hi:
                raise RecordError(
                    f"{where}.summary.{kind}.{interval}: [{lo}, {hi}] does not contain "
                    f"{point} = {given[point]}"
                )


def _normalised(record: Any) -> dict[str, Any]:
    """The record as plain JSON values, checked against the schema and the semantic rules."""
    if not isinstance(record, Mapping):
        raise RecordError(f"(record): expected a JSON object, got {type(record).__name__}")
    plain = _plain(record, [])
    import jsonschema

    error = jsonschema.exceptions.best_match(_validator().iter_errors(plain))
    if error is not None:
        raise RecordError(_schema_error_message(error))
    _check_created(plain)
    seen: dict[str, int] = {}
    for i, env in enumerate(plain["environments"]):
        if env["env_id"] in seen:
            raise RecordError(
                f"environments[{i}].env_id: {env['env_id']!r} again (first at environments[{seen[env['env_id']]}])"
            )
        seen[env["env_id"]] = i
        _check_environment(plain, i, env)
    return plain


def validate_record(record: Any) -> None:
    """Check a record (a dict as :func:`json.load` gives, numpy scalars allowed): the schema, then
    the rules in the module docstring. Raises :class:`RecordError` naming the first bad field."""
    _normalised(record)


# --------------------------------------------------------------------------------------------
# Files


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` so that it is either all there or not changed at all: a
    temporary file in the same directory, flushed and fsynced, then ``os.replace``. Any error (or
    Ctrl-C) before the replace removes the temporary file and leaves ``path`` as it was."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise
    # Make the rename itself durable where the platform allows (not on Windows).
    with contextlib.suppress(OSError, AttributeError):
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def dumps_record(record: Any) -> str:
    """The record's JSON text (validated; 2-space indent, key order kept, final newline)."""
    plain = _normalised(record)
    return json.dumps(plain, indent=2, allow_nan=False, ensure_ascii=False) + "\n"


def write_record(record: Any, path: str | os.PathLike) -> None:
    """Validate ``record``, then write it to ``path`` atomically (:func:`atomic_write_text`): an
    invalid record raises :class:`RecordError` and writes nothing."""
    text = dumps_record(record)
    atomic_write_text(path, text)


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not valid JSON (records hold finite numbers only)")


def load_record(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a record. Malformed JSON or a bad field raise :class:`RecordError` whose
    message starts with the file's name; a missing file raises ``OSError`` as ``open`` does."""
    path = Path(path)
    with open(path, "rb") as handle:
        data = handle.read()
    try:
        record = json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except ValueError as error:  # json.JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise RecordError(f"{path}: not valid JSON: {error}") from None
    try:
        return _normalised(record)
    except RecordError as error:
        raise RecordError(f"{path}: {error}") from None
