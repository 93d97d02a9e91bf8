"""benchmarks/vector_speed.py --step-cost (issue 14's three rows) runs at its smallest settings:
positive figures, ratios that are the references over the rows, and scipy references that
integrate the environment's system."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_vector_speed():
    path = ROOT / "benchmarks" / "vector_speed.py"
    spec = importlib.util.spec_from_file_location("vector_speed", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def median_of(cell: str) -> float:
    return float(cell.removesuffix("x").split()[0])


def test_step_cost_rows(capsys):
    load_vector_speed().main(
        [
            "--step-cost",
            "--envs",
            "SpaceGC/Psyche-v0",
            "--steps",
            "60",
            "--vector-steps",
            "4",
            "--scipy-steps",
            "6",
            "--repeats",
            "1",
        ]
    )
    out = capsys.readouterr().out
    assert "load average before" in out and "load average after" in out
    rows = [line for line in out.splitlines() if line.startswith("| SpaceGC/Psyche-v0")]
    assert [row.split("|")[2].strip() for row in rows] == [
        "make, zoh",
        "make_vec(32), zoh",
        "make_vec(8), integrated",
    ]
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        ours_cpu, scipy_cpu, ratio_cpu = (median_of(cells[k]) for k in (2, 4, 5))
        assert all(math.isfinite(x) and x > 0 for x in (ours_cpu, scipy_cpu, ratio_cpu))
        # One repeat: the ratio is the reference over the row (both rounded to 0.1).
        assert ratio_cpu == pytest.approx(scipy_cpu / ours_cpu, rel=0.05)
        assert float(cells[7]) < 1e-8  # scipy's final states agree with the environment's
