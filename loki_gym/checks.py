"""Checks of user-given settings, shared by the env, the generator and `loki run`."""

from __future__ import annotations

import math

import numpy as np


def check_counts(unit: str = "", **settings: tuple) -> None:
    """Each `name=(value, least)` or `name=(value, least, most)` must be an integer (not a
    bool) in [least, most]; else a ValueError naming the setting, the bounds and the value
    (`unit`, e.g. "low-level steps", is named)."""
    for name, (value, least, *most) in settings.items():
        what = f"an integer number of {unit}" if unit else "an integer"
        bounds = f">= {least}" if not most else f"in [{least}, {most[0]}]"
        if not isinstance(value, int | np.integer) or isinstance(value, bool):
            raise ValueError(f"{name} must be {what} {bounds}, got {value!r}")
        if value < least or (most and value > most[0]):
            raise ValueError(f"{name} must be {what} {bounds}, got {value!r}")


def check_amounts(**settings: tuple) -> None:
    """Each `name=(value, least)` must be a finite real number (not a bool) >= least; else a
    ValueError naming the setting, the bound and the value."""
    for name, (value, least) in settings.items():
        real = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
        if not real or not math.isfinite(value) or value < least:
            raise ValueError(f"{name} must be a finite number >= {least}, got {value!r}")
