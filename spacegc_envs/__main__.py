"""``python -m spacegc_envs``: the command line (see :mod:`spacegc_envs.cli`)."""

from spacegc_envs.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
