"""``argparse`` types shared by the commands (import-light: the standard library only)."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def int_at_least(minimum: int, what: str) -> Callable[[str], int]:
    """An ``argparse`` ``type=`` that takes an integer of at least ``minimum``; the error names
    ``what`` it counts (``int_at_least(1, "lane count")``: "expected a lane count of at least 1,
    got 'x'")."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(
                f"expected a {what} of at least {minimum}, got {text!r}"
            )
        return value

    parse.__name__ = what.replace(" ", "_")
    return parse
