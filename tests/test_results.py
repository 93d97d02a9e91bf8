"""The committed results: every record valid, the reference entries reproducible, and
LEADERBOARD.md what `spacegc-envs leaderboard results --output LEADERBOARD.md` renders today."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from spacegc_envs.evaluation.benchmark_cli import reference_record_block
from spacegc_envs.evaluation.leaderboard import load_records, render
from spacegc_envs.evaluation.records import load_record

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
REFERENCE_FILES = {"optimal.json": "optimal", "optimal_at_event.json": "optimal-at-event"}


def test_every_committed_record_is_valid_and_of_the_test_split():
    files = sorted(RESULTS.glob("*.json"))
    assert {f.name for f in files} >= {*REFERENCE_FILES, "zemzev.json"}
    for path in files:
        record = load_record(path)
        assert record["split"] == "test" and record["protocol"] == "paper-v1"


@pytest.mark.parametrize(("name", "policy"), sorted(REFERENCE_FILES.items()))
def test_the_reference_entries_are_what_the_stored_extremals_give_today(name, policy):
    # Recomputed from the stored solutions and the shipped surface models: a refit or a new
    # reference solution cannot leave the committed entries stale.
    record = json.loads((RESULTS / name).read_text())
    for block in record["environments"]:
        fresh = reference_record_block(block["env_id"], policy)
        assert fresh["reference"] == pytest.approx(block["reference"], rel=1e-12)
        (row,), (fresh_row,) = block["episodes"], fresh["episodes"]
        assert row["outcome"] == fresh_row["outcome"]
        assert row["converged"] == fresh_row["converged"]
        for key in ("time_of_flight_s", "final_mass_fraction", "episode_return"):
            assert row[key] == pytest.approx(fresh_row[key], rel=1e-9), key
        for key in ("position_error_m", "velocity_error_m_s"):
            assert row[key] == pytest.approx(fresh_row[key], rel=1e-6, abs=1e-3), key


def test_the_leaderboard_file_is_up_to_date():
    text = render(load_records(RESULTS), protocol="paper-v1", split="test")
    assert (ROOT / "LEADERBOARD.md").read_text() == text, (
        "LEADERBOARD.md is stale: run `spacegc-envs leaderboard results --output LEADERBOARD.md`"
    )
