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


def test_licence_is_the_gpl_3_that_pyproject_declares():
    licence = (ROOT / "LICENSE").read_text()
    assert licence.lstrip().startswith("GNU GENERAL PUBLIC LICENSE\n")
    assert "Version 3, 29 June 2007" in licence.splitlines()[1]
    assert "END OF TERMS AND CONDITIONS" in licence
    assert "How to Apply These Terms to Your New Programs" in licence
    assert len(licence) > 30000, "not the full text"
    assert re.search(r'^license = "GPL-3\.0-or-later"$', pyproject_text(), re.M)


def pyproject_text() -> str:
    return (ROOT / "pyproject.toml").read_text()


def cff_top_level(text: str) -> dict[str, str]:
    """The top-level ``key: value`` lines of a CITATION.cff (no YAML parser needed)."""
    keys = {}
    for line in text.splitlines():
        match = re.match(r"^([A-Za-z][\w-]*):\s*(.*?)\s*$", line)
        if match:
            assert match.group(1) not in keys, f"duplicate key {match.group(1)}"
            keys[match.group(1)] = match.group(2).strip("\"'")
    return keys


def test_citation_cff_cites_the_suite_and_the_paper():
    text = (ROOT / "CITATION.cff").read_text()
    assert "\t" not in text
    keys = cff_top_level(text)
    assert {"cff-version", "message", "title", "authors", "version", "license"} <= set(keys)
    assert keys["cff-version"] == "1.2.0"
    version = re.search(r'^version = "(.+)"$', pyproject_text(), re.M).group(1)
    assert keys["version"] == version
    assert keys["license"] == "GPL-3.0-or-later"
    assert "spacegc-envs developers" in text.split("\nversion:")[0]
    paper = text.split("\nreferences:\n", 1)[1] if "references" in keys else ""
    if not paper:
        paper = text.split("\npreferred-citation:\n", 1)[1]
    title = "Comparing Behavioural Cloning and Reinforcement Learning for Spacecraft Guidance"
    assert title + " and Control Networks" in paper
    for family, given in (("Holt", "Harry"), ("Origer", "Sebastien"), ("Izzo", "Dario")):
        assert re.search(rf"family-names: {family}\n\s+given-names: {given}\n", paper)


def tracked_files(*paths: str) -> list[Path]:
    """Files git tracks under ``paths``; without git (an unpacked sdist), every file there."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z", "--", *paths],
            cwd=ROOT,
            capture_output=True,
            check=True,
            text=True,
        ).stdout.split("\0")
        files = [ROOT / name for name in listed if name]
    except (OSError, subprocess.CalledProcessError):
        files = []
        for path in map(ROOT.joinpath, paths):
            files += [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
    return [f for f in files if f.is_file() and "__pycache__" not in f.parts]


def test_documentation_does_not_point_outside_the_repository():
    """The docs stand alone: no link to a notes folder beside the checkout, or its spec file."""
    files = tracked_files("README.md", "docs", "spacegc_envs", "meshes")
    assert any(f.name == "deviations.md" for f in files)
    this_test = Path(__file__).resolve()
    offenders = [
        f"{f.relative_to(ROOT)}: {needle}"
        for f in files
        if f.resolve() != this_test
        for needle in ("../shared", "SPEC.md")
        if needle.encode() in f.read_bytes()
    ]
    assert not offenders, offenders


def test_readme_links_the_docs_and_every_relative_link_resolves():
    readme = (ROOT / "README.md").read_text()
    for page in ("docs/deviations.md", "docs/benchmarks.md"):
        assert f"]({page})" in readme, page
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)[^)]*\)", doc.read_text()):
            if "://" not in target:
                assert (doc.parent / target).exists(), f"{doc.name}: {target}"
