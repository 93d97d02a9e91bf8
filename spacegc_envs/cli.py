"""Command line: ``spacegc-envs <command>``.

Each command lives in the module that owns its capability; this file only dispatches, and imports a
command's module only when that command runs, so ``spacegc-envs --help`` stays instant.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command name -> module exposing ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("spacegc_envs.demo", "roll out a simple guidance law on every environment"),
    "fit-surface": ("spacegc_envs.bodies.fit_cli", "fit a smooth surface model to a mesh"),
    "evaluate": (
        "spacegc_envs.evaluation.cli",
        "Monte Carlo evaluation of a policy (paper's tables)",
    ),
    "generate": ("spacegc_envs.expert.generate_cli", "generate optimal examples (BGOE) for BC"),
    "compile": (
        "spacegc_envs.envs.compile_cli",
        "build integrators ahead of time, into heyoka's disk cache",
    ),
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="spacegc-envs", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        command_parser.set_defaults(_module=module_name)
        # Arguments are declared by the command's module, imported only for the command in use.
        if argv[:1] == [name]:
            importlib.import_module(module_name).add_arguments(command_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
