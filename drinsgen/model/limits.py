"""One rule, and one message, for a setting that must be positive (or not negative).

Every domain class's ``validate()`` and the configuration use it, so that a bad value is
refused before any work starts in the project's one error style, ``field: value; allowed:
…`` (the field's full dotted name, as on the command line).  NaN is refused by both.
"""

from __future__ import annotations


def require_positive(name: str, value, *, or_zero: bool = False) -> None:
    """Refuse ``value`` unless it is > 0 (≥ 0 with ``or_zero``).

    Parameters
    ----------
    name : str
        The setting's dotted name (``trajectory.roll_period_s``).
    value : float or int
        Its value.
    or_zero : bool
        Whether 0 is allowed.

    Raises
    ------
    ValueError
        ``name: value; allowed: > 0`` (or ``>= 0``).
    """
    ok = value >= 0 if or_zero else value > 0
    if not ok:
        raise ValueError(f"{name}: {value!r}; allowed: {'>= 0' if or_zero else '> 0'}")


__all__ = ["require_positive"]
