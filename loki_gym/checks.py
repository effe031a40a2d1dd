"""Checks of user-given settings, shared by the env, the generator and `loki run`."""

from __future__ import annotations

import numpy as np


def check_counts(unit: str = "", **settings: tuple[object, int]) -> None:
    """Each `name=(value, least)` must be an integer (not a bool) >= least; else a ValueError
    naming the setting, the bound and the value (`unit`, e.g. "low-level steps", is named)."""
    for name, (value, least) in settings.items():
        if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < least:
            what = f"an integer number of {unit}" if unit else "an integer"
            raise ValueError(f"{name} must be {what} >= {least}, got {value!r}")
