"""Command line: ``spacegc-envs <command>``.

Each command lives in the module that owns its capability; this file only dispatches, and imports a
command's module only when that command runs, so ``spacegc-envs --help`` stays instant.

Every command takes environments as ids or scenario names alike (``SpaceGC/Psyche-v0``,
``psyche``; case-insensitive: ``spacegc_envs.scenarios.resolve_env_id``), and reports a user's
mistake (a bad name, a missing file, a bad option value) the way argparse does, as
``spacegc-envs <command>: error: ...`` and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from spacegc_envs import __version__

# command name -> module exposing ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("spacegc_envs.demo", "roll out a simple guidance law on every environment"),
    "fit-surface": ("spacegc_envs.bodies.fit_cli", "fit a smooth surface model to a mesh"),
    "evaluate": (
        "spacegc_envs.evaluation.cli",
        "Monte Carlo evaluation of a policy (paper's tables)",
    ),
    "benchmark": (
        "spacegc_envs.evaluation.benchmark_cli",
        "run the benchmark protocol on a policy and write a result record",
    ),
    "leaderboard": (
        "spacegc_envs.evaluation.leaderboard",
        "validate result records and render the ranked leaderboard",
    ),
    "generate": ("spacegc_envs.expert.generate_cli", "generate optimal examples (BGOE) for BC"),
    "search-families": (
        "spacegc_envs.expert.search",
        "follow 67P's extremal families in tf and check their landings",
    ),
    "compile": (
        "spacegc_envs.envs.compile_cli",
        "build integrators ahead of time, into heyoka's disk cache",
    ),
}

EXIT_USAGE = 2  # argparse's status for a usage error
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="spacegc-envs",
        description=__doc__.splitlines()[0],
        epilog="Environments are named by id or scenario name: SpaceGC/Psyche-v0 or psyche, "
        "SpaceGC/EarthMars-v0 or earth_mars, SpaceGC/GTOC11-v0 or gtoc11, SpaceGC/67P-v0 or 67p "
        "(case-insensitive). 'spacegc-envs COMMAND --help' describes a command.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        command_parser.set_defaults(_module=module_name)
        # Arguments are declared by the command's module, imported only for the command in use.
        if argv[:1] == [name]:
            importlib.import_module(module_name).add_arguments(command_parser)
    return parser


def user_error_message(error: BaseException) -> str | None:
    """The message to print for an error caused by what the user gave, or None for a bug.

    User errors: bad values (``ValueError``, which the library raises with the valid choices),
    files that cannot be read or written (``OSError``), keywords an environment does not take
    (``TypeError`` in Python's "unexpected keyword argument" wording) and Gymnasium's own errors
    (an unknown id, say). Anything else is a bug, and keeps its traceback.
    """
    gymnasium_error = getattr(sys.modules.get("gymnasium.error"), "Error", None)
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        return f"{error.filename}: {error.strerror}"
    if isinstance(error, (ValueError, OSError)) or (
        gymnasium_error is not None and isinstance(error, gymnasium_error)
    ):
        return str(error) or type(error).__name__
    if isinstance(error, TypeError) and "unexpected keyword argument" in str(error):
        return str(error)
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    prog = f"spacegc-envs {args.command}"
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as error:
        message = user_error_message(error)
        if message is None:
            raise
        print(f"{prog}: error: {message}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
