"""The repository keeps its promises: CI runs exactly the README's test command."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def quick_start_commands() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Quick start", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "the Quick start has no bash block"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_quick_start_is_the_first_section_and_has_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert readme.index("## Quick start") < readme.index(
        "\n## ", readme.index("## Quick start") + 1
    )
    assert readme.lstrip().startswith("# spacegc-envs\n\n## Quick start")
    commands = quick_start_commands()
    assert len(commands) == 2
    assert "spacegc-envs demo" in commands[0] and "pytest" in commands[1]


def test_ci_runs_exactly_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert quick_start_commands()[1] in ci


def test_public_meshes_are_not_in_the_repository():
    shipped = {p.name for p in (ROOT / "meshes").iterdir()}
    assert not any(name.endswith((".obj", ".ply", ".stl")) for name in shipped), shipped


EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def test_there_are_examples():
    assert len(EXAMPLES) >= 4


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(example, tmp_path):
    """Every example runs to completion (in a scratch directory, for the files it writes)."""
    result = subprocess.run(
        [sys.executable, str(example)], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip()
