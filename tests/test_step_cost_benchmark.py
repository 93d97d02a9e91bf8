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


def test_tolerance_study_rows(capsys):
    path = ROOT / "benchmarks" / "step_speed.py"
    spec = importlib.util.spec_from_file_location("step_speed", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(["--tolerances", "1e-12", "--episodes", "1", "--envs", "SpaceGC/GTOC11-v0"])
    rows = [
        [c.strip() for c in line.strip("|").split("|")]
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("| SpaceGC/GTOC11-v0")
    ]
    assert [row[1] for row in rows] == ["2.2e-16", "1.0e-12"]
    # Heyoka's order follows the tolerance; machine epsilon is the reference (no difference).
    assert rows[0][2] == "20" and rows[1][2] == "15"
    assert rows[0][4] == "0.0e+00" and rows[0][5] == "0 / 1"
    assert float(rows[1][3]) > 0 and float(rows[1][4]) < 1e-6
