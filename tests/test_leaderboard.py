"""``spacegc-envs leaderboard``: ranking, intervals, the aggregate, determinism, refusals."""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from spacegc_envs.evaluation import leaderboard as lb
from spacegc_envs.evaluation.records import wilson_interval_percent, write_record

pytest.importorskip("rliable")

# The synthetic records of test_records.py (tests are imported by path: --import-mode=importlib).
_spec = importlib.util.spec_from_file_location(
    "_records_helpers", Path(__file__).with_name("test_records.py")
)
_helpers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_helpers)
make_record, REF_TOF = _helpers.make_record, _helpers.REF_TOF

ENVS = ("SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0")
REPS = 200


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="spacegc-envs leaderboard")
    lb.add_arguments(parser)
    return parser.parse_args(["--bootstrap-reps", str(REPS), *argv])


@pytest.fixture
def records_dir(tmp_path):
    """Two policies: "strong" converges more often; "weak" has the better nominal residual."""
    directory = tmp_path / "records"
    directory.mkdir()
    strong = make_record({"IC": 9, "ZOH": 8, "OD": 7, "EX": 10}, name="strong", env_ids=ENVS)
    weak = make_record(
        {"IC": 5, "ZOH": 8, "OD": 3, "EX": 6},
        name="weak",
        env_ids=ENVS,
        nominal_tof=REF_TOF * 0.995,
    )
    write_record(weak, directory / "b_weak.json")
    write_record(strong, directory / "a_strong.json")
    return directory


def table_rows(markdown: str, heading: str) -> list[list[str]]:
    """The body rows of the table under ``## heading``, as stripped cells."""
    section = markdown.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    lines = [line for line in section.splitlines() if line.startswith("| ")]
    return [[cell.strip() for cell in line.strip("|").split(" | ")] for line in lines[1:]]


def test_two_policies_rank_with_intervals(records_dir, tmp_path, capsys):
    out = tmp_path / "board.md"
    assert lb.run(parse(str(records_dir), "--output", str(out))) == 0
    assert capsys.readouterr().err == ""
    md = out.read_text(encoding="utf-8")
    assert md.startswith("# spacegc-envs leaderboard: protocol paper-v1, test split\n")
    for env_id in ENVS:
        rows = table_rows(md, f"{env_id} (time objective)")
        assert [(r[0], r[1], r[2]) for r in rows] == [
            ("1", "strong", "a_strong.json"),
            ("2", "weak", "b_weak.json"),
        ]
        lo, hi = wilson_interval_percent(9, 10)
        assert rows[0][5] == f"90.0 [{lo:.1f}, {hi:.1f}]"  # IC of "strong"
        assert rows[1][5] == "50.0 [23.7, 76.3]"  # IC of "weak": 5 of 10
        assert rows[0][4] == "100.0 [20.7, 100.0]"  # nominal: 1 of 1
        # Mean over the five kinds: (100 + 90 + 80 + 70 + 100) / 5 and (100 + 50 + 80 + 30 + 60) / 5
        assert (rows[0][9], rows[1][9]) == ("88.0", "64.0")
        assert (rows[0][10], rows[1][10]) == ("1.000", "-0.500")
    aggregate = table_rows(md, "Aggregate over environments")
    assert [(r[0], r[1], r[3]) for r in aggregate] == [
        ("1", "strong", "10/10"),
        ("2", "weak", "10/10"),
    ]
    # Task scores of "strong": (1, .9, .8, .7, 1) on each environment; the IQM of the ten drops
    # the two lowest and two highest (scipy's trim_mean cuts int(0.25 * 10) each side):
    # mean(.8, .8, .9, .9, 1, 1) = 90 %; the plain mean is 88 %.
    point, interval = aggregate[0][4].split(" [")
    assert (point, aggregate[0][5]) == ("90.0", "88.0")
    lo, hi = (float(v) for v in interval.rstrip("]").split(", "))
    assert lo <= float(point) <= hi


def test_a_tie_in_convergence_goes_to_the_smaller_residual(tmp_path):
    directory = tmp_path / "tie"
    directory.mkdir()
    write_record(make_record(name="late", nominal_tof=REF_TOF * 1.02), directory / "1.json")
    write_record(make_record(name="early", nominal_tof=REF_TOF * 0.98), directory / "2.json")
    write_record(make_record(name="exact", nominal_tof=REF_TOF), directory / "3.json")
    md = lb.render(lb.load_records(directory), reps=REPS)
    rows = table_rows(md, "SpaceGC/EarthMars-v0 (time objective)")
    assert [(r[0], r[1], r[10]) for r in rows] == [
        ("1", "early", "-2.000"),
        ("2", "exact", "0.000"),
        ("3", "late", "2.000"),
    ]
    # Equal scores share a rank (all converge everywhere, so the aggregate is a three-way tie).
    assert [r[0] for r in table_rows(md, "Aggregate over environments")] == ["1", "1", "1"]


def test_a_missing_kind_shows_a_dash_and_counts_as_zero(tmp_path):
    directory = tmp_path / "partial"
    directory.mkdir()
    full = make_record({"IC": 8, "ZOH": 8, "OD": 8, "EX": 8}, name="full")
    partial = make_record({"IC": 10}, name="partial", kinds=("nominal", "IC"))
    write_record(full, directory / "full.json")
    write_record(partial, directory / "partial.json")
    md = lb.render(lb.load_records(directory), reps=REPS)
    assert "a kind a record lacks counting as 0" in md
    rows = table_rows(md, "SpaceGC/EarthMars-v0 (time objective)")
    # 100 % on two of five kinds is a mean of 40 %, below the full record's 84 %.
    assert [(r[1], r[9]) for r in rows] == [("full", "84.0"), ("partial", "40.0")]
    assert rows[1][6:9] == [lb.MISSING] * 3
    aggregate = table_rows(md, "Aggregate over environments")
    # partial over the union's 5 tasks: (1, 1, 0, 0, 0), IQM mean(0, 0, 1) and mean 40 %.
    assert [(r[1], r[3], r[4].split(" [")[0], r[5]) for r in aggregate] == [
        ("full", "5/5", "80.0", "84.0"),
        ("partial", "2/5", "33.3", "40.0"),
    ]


def test_full_coverage_at_zero_does_not_outrank_a_strong_partial_record(tmp_path):
    # The leaderboard's own history: ZEM/ZEV flown everywhere, converging almost nowhere, was
    # ranked above a PPO record missing one environment, whose IQM was 96.5 %.
    directory = tmp_path / "coverage"
    directory.mkdir()
    nowhere = {"nominal": 0, "IC": 0, "ZOH": 0, "OD": 0, "EX": 0}
    write_record(
        make_record(nowhere, name="everywhere-at-zero", env_ids=ENVS), directory / "z.json"
    )
    write_record(make_record(name="one-env-at-100", env_ids=ENVS[:1]), directory / "p.json")
    md = lb.render(lb.load_records(directory), reps=REPS)
    aggregate = table_rows(md, "Aggregate over environments")
    assert [(r[0], r[1], r[3], r[5]) for r in aggregate] == [
        ("1", "one-env-at-100", "5/10", "50.0"),
        ("2", "everywhere-at-zero", "10/10", "0.0"),
    ]


def test_the_output_is_deterministic_and_leaves_numpy_alone(records_dir, tmp_path):
    # rliable draws from numpy's legacy global generator, hence the legacy calls here.
    first, second = tmp_path / "1.md", tmp_path / "2.md"
    np.random.seed(5)  # noqa: NPY002
    expected_next = np.random.random()  # noqa: NPY002
    np.random.seed(5)  # noqa: NPY002
    assert lb.run(parse(str(records_dir), "-o", str(first))) == 0
    # The global generator's state is put back:
    assert np.random.random() == expected_next  # noqa: NPY002
    # Another global state: the bootstrap must not depend on it.
    np.random.seed(123)  # noqa: NPY002
    assert lb.run(parse(str(records_dir), "-o", str(second))) == 0
    assert first.read_bytes() == second.read_bytes()


def test_stdout_when_no_output_is_given(records_dir, capsys):
    assert lb.run(parse(str(records_dir))) == 0
    assert "## Aggregate over environments" in capsys.readouterr().out


def _refused(args, capsys, out: Path) -> str:
    assert lb.run(args) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("spacegc-envs leaderboard: error: ")
    assert "Traceback" not in captured.err
    return lines[0]


def test_a_corrupt_record_is_refused_and_nothing_written(records_dir, tmp_path, capsys):
    bad = json.loads((records_dir / "a_strong.json").read_text())
    bad["environments"][0]["summary"]["IC"]["converged_percent"] = -3
    (records_dir / "c_bad.json").write_text(json.dumps(bad))
    out = tmp_path / "board.md"
    line = _refused(parse(str(records_dir), "-o", str(out)), capsys, out)
    assert line == (
        f"spacegc-envs leaderboard: error: {records_dir / 'c_bad.json'}: "
        "environments[0].summary.IC.converged_percent: -3 is less than the minimum of 0"
    )
    assert not out.exists()
    # An existing output stays as it was.
    out.write_text("old board\n")
    _refused(parse(str(records_dir), "-o", str(out)), capsys, out)
    assert out.read_text() == "old board\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["board.md", "records"]


def test_malformed_json_is_refused(records_dir, tmp_path, capsys):
    (records_dir / "z.json").write_text("{not json")
    out = tmp_path / "board.md"
    line = _refused(parse(str(records_dir), "-o", str(out)), capsys, out)
    assert f"error: {records_dir / 'z.json'}: not valid JSON" in line
    assert not out.exists()


def test_a_record_of_another_protocol_is_refused(records_dir, tmp_path, capsys):
    write_record(make_record(name="future", protocol="paper-v2"), records_dir / "future.json")
    out = tmp_path / "board.md"
    line = _refused(parse(str(records_dir), "-o", str(out)), capsys, out)
    assert line.startswith(
        f"spacegc-envs leaderboard: error: {records_dir / 'future.json'}: protocol: 'paper-v2' "
        "is not the protocol ranked here, 'paper-v1'"
    )
    assert not out.exists()
    # Ranking paper-v2 refuses the paper-v1 records instead.
    line = _refused(parse(str(records_dir), "--protocol", "paper-v2"), capsys, out)
    assert "a_strong.json: protocol: 'paper-v1' is not the protocol ranked here" in line


def test_split_selection(records_dir, tmp_path, capsys):
    write_record(make_record(name="tuning", split="dev"), records_dir / "dev.json")
    md = lb.render(lb.load_records(records_dir), split="test", reps=REPS)
    assert "(1 record(s) of the other split left out)" in md and "tuning" not in md
    md = lb.render(lb.load_records(records_dir), split="dev", reps=REPS)
    assert "tuning" in md and "strong" not in md
    for name in ("a_strong.json", "b_weak.json"):
        (records_dir / name).unlink()
    line = _refused(parse(str(records_dir)), capsys, tmp_path / "x.md")
    assert "no records of split 'test'" in line


def test_an_empty_or_missing_directory_is_refused(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no records (*.json)" in _refused(parse(str(empty)), capsys, tmp_path / "x.md")
    missing = tmp_path / "missing"
    assert "not a directory" in _refused(parse(str(missing)), capsys, tmp_path / "x.md")


def test_objectives_must_agree_across_records(records_dir, tmp_path, capsys):
    write_record(
        make_record(name="mass", objective="mass", env_ids=ENVS[:1]), records_dir / "m.json"
    )
    line = _refused(parse(str(records_dir)), capsys, tmp_path / "x.md")
    assert "environments[0].objective: 'mass', while a_strong.json has 'time'" in line


def reference_record():
    record = make_record(name="Reference optimum", kinds=("nominal",), nominal_tof=REF_TOF)
    record["policy"].update(type="ReferenceOptimum", file=None, sha256=None)
    for env in record["environments"]:
        env["kinds"]["nominal"] = {"control_mode": "reference", "action_interval_s": None}
    return record


def test_a_reference_entry_is_shown_first_and_not_ranked(records_dir):
    write_record(reference_record(), records_dir / "0_reference.json")
    md = lb.render(lb.load_records(records_dir), reps=REPS)
    rows = table_rows(md, "SpaceGC/EarthMars-v0 (time objective)")
    # 100 % on its one kind would otherwise rank it first among the policies.
    assert [(r[0], r[1]) for r in rows] == [
        ("ref", "Reference optimum"),
        ("1", "strong"),
        ("2", "weak"),
    ]
    assert rows[0][5:9] == [lb.MISSING] * 4 and rows[0][10] == "0.000"
    assert "Reference optimum" not in md.split("## Aggregate", 1)[1].split("\n## ", 1)[0]
    # The aggregate counts the flown tasks only.
    assert [r[3] for r in table_rows(md, "Aggregate over environments")] == ["10/10", "10/10"]


def test_reference_entries_alone_have_no_aggregate(tmp_path):
    directory = tmp_path / "ref"
    directory.mkdir()
    write_record(reference_record(), directory / "reference.json")
    md = lb.render(lb.load_records(directory), reps=REPS)
    assert "No record has flown episodes to aggregate." in md
    assert table_rows(md, "SpaceGC/EarthMars-v0 (time objective)")[0][0] == "ref"
