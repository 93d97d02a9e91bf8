"""Length units accepted for meshes: a name -> metres table, and one strict lookup."""

from __future__ import annotations

# Metres per unit. Shape models come in metres (67P, geodesyNets) or km (Psyche); cm/mm cover
# lab-scale or CAD meshes, au is here only because some catalogues use it.
LENGTH_UNITS_M: dict[str, float] = {
    "mm": 1e-3,
    "cm": 1e-2,
    "m": 1.0,
    "km": 1e3,
    "au": 1.495978707e11,  # IAU 2012 exact value
}


def unit_to_m(unit: str) -> float:
    """Return the number of metres in one ``unit`` (case-sensitive names from LENGTH_UNITS_M).

    Raises ValueError naming the unit and the accepted ones: a silently wrong unit would scale
    the body by 1000 and move every landing event.
    """
    try:
        return LENGTH_UNITS_M[unit]
    except (KeyError, TypeError):
        accepted = ", ".join(repr(name) for name in LENGTH_UNITS_M)
        raise ValueError(f"unknown length unit {unit!r}; accepted units: {accepted}") from None
