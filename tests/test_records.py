"""Benchmark records: the schema, the semantic checks, the Wilson interval, the atomic write."""

from __future__ import annotations

import copy
import json
import math
import os

import pytest

from spacegc_envs.evaluation import records as rec
from spacegc_envs.evaluation.records import (
    RecordError,
    environment_block,
    load_record,
    load_schema,
    summarise_kind,
    validate_record,
    wilson_interval,
    wilson_interval_percent,
    write_record,
)
from spacegc_envs.wrappers.presets import EVALUATION_KINDS

REF_TOF = 100.0 * 86400.0
REF_MF = 0.8


def episode(kind, sample, converged=True, position=True, tof=REF_TOF, mf=REF_MF):
    return {
        "kind": kind,
        "sample": sample,
        "seed": 2**31 + 17 * sample + len(kind),
        "outcome": "target" if position else "timeout",
        "position_error_m": 10.0 if position else 1e7,
        "velocity_error_m_s": 0.1 if converged else 50.0,
        "time_of_flight_s": tof,
        "final_mass_fraction": mf,
        "converged_position": position or converged,
        "converged": converged,
        "episode_return": -1.5,
    }


def make_record(
    converged=None,
    *,
    name="policy-a",
    samples=10,
    env_ids=("SpaceGC/EarthMars-v0",),
    objective="time",
    nominal_tof=REF_TOF * 1.01,
    protocol="paper-v1",
    split="test",
    kinds=EVALUATION_KINDS,
):
    """A valid record from synthetic rows: ``converged[kind]`` episodes of each kind converge in
    full state (the first ones), one more converges in position only."""
    converged = converged or {}
    environments = []
    for env_id in env_ids:
        rows = []
        for kind in kinds:
            n = 1 if kind == "nominal" else samples
            c = converged.get(kind, n)
            for i in range(n):
                tof = nominal_tof if kind == "nominal" else REF_TOF * (1 + 0.001 * i)
                rows.append(episode(kind, i, converged=i < c, position=i <= c, tof=tof))
        environments.append(
            environment_block(
                env_id,
                objective,
                base_seed=31415926,
                reference={"time_of_flight_s": REF_TOF, "final_mass_fraction": REF_MF},
                kinds={
                    k: {
                        "control_mode": "integrated" if k in ("nominal", "IC") else "zoh",
                        "action_interval_s": None if k in ("nominal", "IC") else 86400.0,
                    }
                    for k in kinds
                },
                episodes=rows,
            )
        )
    return {
        "schema_version": 1,
        "protocol": protocol,
        "suite": {"version": "0.1.0", "git_commit": "0123456789abcdef0123456789abcdef01234567"},
        "policy": {
            "name": name,
            "type": "gcnet",
            "file": f"{name}.npz",
            "sha256": "ab" * 32,
            "description": "a synthetic policy",
        },
        "split": split,
        "samples": samples,
        "created_utc": "2026-01-02T03:04:05+00:00",
        "machine": {"platform": "Linux", "processor": "x86_64", "cpu_count": 2, "python": "3.11"},
        "backend": "process",
        "processes": 2,
        "wall_time_s": 12.5,
        "command": "spacegc-envs benchmark --policy x",
        "environments": environments,
    }


# --------------------------------------------------------------------------------------------
# Schema


def test_schema_is_valid_draft_2020_12_and_lists_the_evaluation_kinds():
    import jsonschema

    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert tuple(schema["$defs"]["kind"]["enum"]) == EVALUATION_KINDS
    assert schema["properties"]["schema_version"] == {"const": rec.SCHEMA_VERSION}


def test_a_good_record_validates_and_survives_a_round_trip(tmp_path):
    record = make_record({"IC": 7, "ZOH": 3, "OD": 0, "EX": 10})
    validate_record(record)
    path = tmp_path / "a.json"
    write_record(record, path)
    assert load_record(path) == json.loads(json.dumps(record))


def test_a_record_with_null_reference_and_commit_validates():
    record = make_record()
    record["suite"]["git_commit"] = None
    record["policy"].update(file=None, sha256=None)
    env = record["environments"][0]
    env["reference"] = {"time_of_flight_s": None, "final_mass_fraction": None}
    for s in env["summary"].values():
        s["optimality_residual_percent_mean"] = s["optimality_residual_percent_median"] = None
    validate_record(record)


def _set(path):
    def mutate(record, value):
        target = record
        for part in path[:-1]:
            target = target[part]
        target[path[-1]] = value

    return mutate


def _delete(path):
    def mutate(record, _):
        target = record
        for part in path[:-1]:
            target = target[part]
        del target[path[-1]]

    return mutate


CORRUPTIONS = [
    # (what to do, value, the message's start)
    (_set(["schema_version"]), 2, "schema_version: 1 was expected"),
    (_delete(["protocol"]), None, "protocol: missing"),
    (_set(["suite", "git_commit"]), "abc", "suite.git_commit: 'abc' does not match"),
    (_set(["policy", "sha256"]), "AB" * 32, "policy.sha256: "),
    (_set(["split"]), "train", "split: 'train' is not one of ['dev', 'test']"),
    (_set(["samples"]), 0, "samples: 0 is less than the minimum of 1"),
    (_set(["samples"]), True, "samples: True is not of type 'integer'"),
    (_set(["created_utc"]), "yesterday", "created_utc: 'yesterday' does not match"),
    (_set(["machine", "gpu"]), "none", "machine.gpu: unexpected field"),
    (_set(["backend"]), "mpi", "backend: 'mpi' is not one of ['process', 'ray']"),
    (_set(["processes"]), 1.5, "processes: 1.5 is not of type 'integer'"),
    (_set(["wall_time_s"]), -1.0, "wall_time_s: -1.0 is less than the minimum of 0"),
    (_set(["environments"]), [], "environments: [] should be non-empty"),
    (
        _set(["environments", 0, "env_id"]),
        "Psyche",
        "environments[0].env_id: 'Psyche' does not match",
    ),
    (
        _set(["environments", 0, "objective"]),
        "fuel",
        "environments[0].objective: 'fuel' is not one of",
    ),
    (
        _set(["environments", 0, "kinds", "IC", "control_mode"]),
        "pid",
        "environments[0].kinds.IC.control_mode: 'pid' is not one of",
    ),
    (
        _set(["environments", 0, "episodes", 3, "position_error_m"]),
        -2.0,
        "environments[0].episodes[3].position_error_m: -2.0 is less than the minimum of 0",
    ),
    (
        _set(["environments", 0, "episodes", 4, "converged"]),
        "yes",
        "environments[0].episodes[4].converged: 'yes' is not of type 'boolean'",
    ),
    (
        _set(["environments", 0, "episodes", 5, "kind"]),
        "MC",
        "environments[0].episodes[5].kind: 'MC' is not one of",
    ),
    (
        _set(["environments", 0, "summary", "IC", "converged_percent"]),
        -3,
        "environments[0].summary.IC.converged_percent: -3 is less than the minimum of 0",
    ),
    (
        _set(["environments", 0, "summary", "OD", "converged_interval_percent"]),
        [0.0],
        "environments[0].summary.OD.converged_interval_percent: [0.0] is too short",
    ),
    (
        _delete(["environments", 0, "summary", "EX", "episodes"]),
        None,
        "environments[0].summary.EX.episodes: missing",
    ),
    (
        _set(["environments", 0, "episodes", 2, "time_of_flight_s"]),
        math.nan,
        "environments[0].episodes[2].time_of_flight_s: nan is not a finite number",
    ),
    (_set(["wall_time_s"]), math.inf, "wall_time_s: inf is not a finite number"),
]


@pytest.mark.parametrize(("mutate", "value", "message"), CORRUPTIONS)
def test_each_corruption_is_refused_with_its_field_path(mutate, value, message):
    record = make_record({"IC": 7})
    mutate(record, value)
    with pytest.raises(RecordError) as caught:
        validate_record(record)
    assert str(caught.value).startswith(message), str(caught.value)
    assert "\n" not in str(caught.value)


def test_created_utc_must_be_a_real_utc_time():
    record = make_record()
    record["created_utc"] = "2026-13-02T03:04:05Z"
    with pytest.raises(RecordError, match=r"^created_utc: '2026-13-02T03:04:05Z' is not a valid"):
        validate_record(record)
    record["created_utc"] = "2026-01-02T03:04:05Z"
    validate_record(record)


# --------------------------------------------------------------------------------------------
# Semantic checks


def test_a_tampered_summary_is_caught():
    record = make_record({"ZOH": 6})
    summary = record["environments"][0]["summary"]["ZOH"]
    assert summary["converged_percent"] == 60.0
    summary["converged_percent"] = 70.0  # in range, but not what the rows give
    with pytest.raises(
        RecordError,
        match=r"^environments\[0\]\.summary\.ZOH\.converged_percent: 70\.0 differs from 60\.0",
    ):
        validate_record(record)


def test_a_tampered_interval_and_residual_are_caught():
    record = make_record({"ZOH": 6})
    record["environments"][0]["summary"]["ZOH"]["converged_interval_percent"] = [10.0, 50.0]
    with pytest.raises(RecordError, match=r"summary\.ZOH\.converged_interval_percent: "):
        validate_record(record)
    record = make_record()
    record["environments"][0]["summary"]["nominal"]["optimality_residual_percent_mean"] = 0.5
    with pytest.raises(RecordError, match=r"summary\.nominal\.optimality_residual_percent_mean"):
        validate_record(record)


def test_a_tampered_row_is_caught_through_the_summary():
    record = make_record({"IC": 7})
    record["environments"][0]["episodes"][1]["converged"] = False  # IC sample 0 of 7 converged
    with pytest.raises(RecordError, match=r"summary\.IC\.converged_percent: 70\.0 differs"):
        validate_record(record)


def test_kinds_must_agree_between_kinds_summary_and_episodes():
    record = make_record()
    del record["environments"][0]["summary"]["EX"]
    with pytest.raises(RecordError, match=r"^environments\[0\]\.summary: kinds .* differ"):
        validate_record(record)
    record = make_record()
    del record["environments"][0]["kinds"]["OD"]
    with pytest.raises(RecordError, match=r"^environments\[0\]\.kinds: kinds .* differ"):
        validate_record(record)


def test_duplicate_rows_and_missing_samples_are_caught():
    record = make_record()
    episodes = record["environments"][0]["episodes"]
    episodes[2] = copy.deepcopy(episodes[1])  # IC sample 0 twice, sample 1 gone
    with pytest.raises(
        RecordError,
        match=r"^environments\[0\]\.episodes\[2\]: a second row for kind 'IC', sample 0",
    ):
        validate_record(record)
    record = make_record()
    record["environments"][0]["episodes"].pop()  # EX: 9 rows of 10
    with pytest.raises(RecordError, match=r"9 rows of kind 'EX', expected 10"):
        validate_record(record)


def test_full_state_convergence_implies_position_convergence():
    record = make_record()
    record["environments"][0]["episodes"][0]["converged_position"] = False
    with pytest.raises(RecordError, match=r"episodes\[0\]\.converged: true while"):
        validate_record(record)


def test_an_environment_appears_once():
    record = make_record(env_ids=("SpaceGC/Psyche-v0", "SpaceGC/Psyche-v0"))
    with pytest.raises(RecordError, match=r"^environments\[1\]\.env_id: 'SpaceGC/Psyche-v0' again"):
        validate_record(record)


def test_numpy_values_are_accepted_and_written_as_plain_json(tmp_path):
    np = pytest.importorskip("numpy")
    record = make_record()
    record["samples"] = np.int64(10)
    record["wall_time_s"] = np.float64(3.0)
    record["environments"][0]["episodes"][0]["converged"] = np.bool_(True)
    record["environments"][0]["summary"]["IC"]["converged_interval_percent"] = tuple(
        record["environments"][0]["summary"]["IC"]["converged_interval_percent"]
    )
    write_record(record, tmp_path / "n.json")
    data = json.loads((tmp_path / "n.json").read_text())
    assert data["samples"] == 10 and data["environments"][0]["episodes"][0]["converged"] is True


# --------------------------------------------------------------------------------------------
# Summaries


def test_summarise_kind_by_hand():
    rows = [
        episode("IC", 0, converged=True, tof=REF_TOF * 1.02),
        episode("IC", 1, converged=True, tof=REF_TOF * 1.04),
        episode("IC", 2, converged=True, tof=REF_TOF * 0.99),
        episode("IC", 3, converged=False, position=True, tof=REF_TOF * 5),  # not averaged
        episode("IC", 4, converged=False, position=False, tof=REF_TOF * 9),
    ]
    reference = {"time_of_flight_s": REF_TOF, "final_mass_fraction": REF_MF}
    s = summarise_kind(rows, "time", reference)
    assert s["episodes"] == 5
    assert s["converged_position_percent"] == 80.0
    assert s["converged_percent"] == 60.0
    assert s["converged_interval_percent"] == wilson_interval_percent(3, 5)
    assert s["optimality_residual_percent_mean"] == pytest.approx((2 + 4 - 1) / 3)
    assert s["optimality_residual_percent_median"] == pytest.approx(2.0)

    mass_rows = [episode("OD", i, mf=m) for i, m in enumerate((0.76, 0.78, 0.8))]
    s = summarise_kind(mass_rows, "mass", reference)
    # 100 (m_ref - m_f) / m_ref: 5 %, 2.5 %, 0 %
    assert s["optimality_residual_percent_mean"] == pytest.approx(2.5)
    assert s["optimality_residual_percent_median"] == pytest.approx(2.5)

    none = summarise_kind([episode("EX", 0, converged=False)], "time", reference)
    assert none["optimality_residual_percent_mean"] is None
    assert none["optimality_residual_percent_median"] is None
    no_ref = summarise_kind(
        rows, "mass", {"time_of_flight_s": REF_TOF, "final_mass_fraction": None}
    )
    assert no_ref["optimality_residual_percent_mean"] is None
    with pytest.raises(ValueError, match="one kind"):
        summarise_kind([episode("IC", 0), episode("OD", 0)], "time", reference)


# --------------------------------------------------------------------------------------------
# Wilson


def _wilson_by_hand(k, n, z=1.959963984540054):
    p = k / n
    centre = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(n) / (n + z * z) * math.sqrt(p * (1 - p) + z * z / (4 * n))
    return centre - half, centre + half


@pytest.mark.parametrize(("k", "n"), [(0, 10), (10, 10), (7, 10), (180, 200), (1, 1), (0, 1)])
def test_wilson_matches_the_formula(k, n):
    lo, hi = wilson_interval(k, n)
    expected = _wilson_by_hand(k, n)
    assert lo == pytest.approx(max(0.0, expected[0]), abs=1e-12)
    assert hi == pytest.approx(min(1.0, expected[1]), abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_published_values():
    # Newcombe (1998), Statistics in Medicine 17:857-872, Table I, method 3 (score, no continuity
    # correction), 95 %: 81/263, 15/148, 0/20, 1/29.
    published = {
        (81, 263): (0.2553, 0.3662),
        (15, 148): (0.0624, 0.1605),
        (0, 20): (0.0000, 0.1611),
        (1, 29): (0.0061, 0.1718),
    }
    for (k, n), (lo, hi) in published.items():
        got = wilson_interval(k, n)
        assert got == pytest.approx((lo, hi), abs=5e-5), (k, n, got)
    # Closed forms at the ends: 0 of n -> [0, z²/(n+z²)], n of n -> [n/(n+z²), 1].
    z2 = 1.959963984540054**2
    assert wilson_interval(0, 10) == (0.0, pytest.approx(z2 / (10 + z2)))
    assert wilson_interval(10, 10) == (pytest.approx(10 / (10 + z2)), 1.0)
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=5e-5)
    assert wilson_interval(7, 10) == pytest.approx((0.3968, 0.8922), abs=5e-5)
    assert wilson_interval_percent(180, 200) == pytest.approx([85.06, 93.43], abs=5e-3)


def test_wilson_refuses_bad_counts():
    for k, n in [(1, 0), (-1, 5), (6, 5)]:
        with pytest.raises(ValueError):
            wilson_interval(k, n)
    with pytest.raises(TypeError):
        wilson_interval(True, 5)


# --------------------------------------------------------------------------------------------
# Files


def test_an_invalid_record_writes_nothing_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "r.json"
    bad = make_record()
    bad["samples"] = 0
    with pytest.raises(RecordError):
        write_record(bad, path)
    assert not path.exists()
    good = make_record()
    write_record(good, path)
    before = path.read_bytes()
    with pytest.raises(RecordError):
        write_record(bad, path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["r.json"]


def test_a_failure_during_the_write_leaves_no_temporary_and_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "r.json"
    write_record(make_record(), path)
    before = path.read_bytes()

    def broken_dumps(*args, **kwargs):
        raise KeyboardInterrupt  # as Ctrl-C would, mid-write

    monkeypatch.setattr(rec.json, "dumps", broken_dumps)
    with pytest.raises(KeyboardInterrupt):
        write_record(make_record(name="other"), path)
    monkeypatch.undo()

    real_write = os.fdopen

    class Failing:
        def __init__(self, handle):
            self.handle = handle

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

        def write(self, text):
            self.handle.write(text[:50])
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(rec.os, "fdopen", lambda *a, **k: Failing(real_write(*a, **k)))
    with pytest.raises(OSError, match="No space left"):
        write_record(make_record(name="other"), path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["r.json"]


def test_load_record_names_the_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"schema_version": 1,')
    with pytest.raises(RecordError, match=r"broken\.json: not valid JSON"):
        load_record(path)
    path.write_text(json.dumps(make_record()).replace("12.5", "NaN"))
    with pytest.raises(RecordError, match=r"broken\.json: not valid JSON: NaN"):
        load_record(path)
    record = make_record()
    record["split"] = "train"
    path.write_text(json.dumps(record))
    with pytest.raises(RecordError, match=r"broken\.json: split: 'train' is not one of"):
        load_record(path)
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(RecordError, match=r"broken\.json: not valid JSON"):
        load_record(path)
