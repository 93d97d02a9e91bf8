"""The layers of the package import only the layers below them (no cycles, no reaching up)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "spacegc_envs"

# Lower number = lower layer. A module may import its own unit or any unit of a lower layer.
LAYERS = {
    "_registration": 0,
    "cli_arguments": 0,
    "scenarios": 0,
    "astro": 0,
    "dynamics": 1,
    "targets": 1,
    "bodies": 1,
    "gcnet": 1,
    "control": 1,
    "policies": 2,
    "rewards": 2,
    "rendering": 2,
    "guidance": 2,
    "envs": 3,
    "wrappers": 4,
    "expert": 4,
    "evaluation": 5,
    "integrations": 5,
    "demo": 5,
    "cli": 6,
    "__main__": 7,
}


def unit_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "spacegc_envs" else None


def imports_of(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "spacegc_envs":  # "from spacegc_envs import astro, control"
                found.update(f"spacegc_envs.{alias.name}" for alias in node.names)
            else:
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {m for m in found if m.startswith("spacegc_envs.")}


def test_every_unit_has_a_layer():
    units = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()}
    units = {
        u
        for u in units
        if not u.startswith("__pycache__") and u not in {"__init__", "autoregister", "_meshes"}
    }
    assert units <= set(LAYERS), sorted(units - set(LAYERS))


def test_no_module_imports_a_higher_layer():
    violations = []
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE)
        unit = relative.parts[0].removesuffix(".py")
        if unit == "__init__.py" or unit == "__init__":
            continue
        for module in imports_of(path):
            other = unit_of(module)
            if other is None or other == unit:
                continue
            if (
                other not in LAYERS
                and not (PACKAGE / other).exists()
                and not (PACKAGE / f"{other}.py").exists()
            ):
                continue  # a name from the package's light __init__ (e.g. __version__)
            if LAYERS[other] >= LAYERS[unit]:
                violations.append(f"{relative} imports {module}")
    assert not violations, violations
