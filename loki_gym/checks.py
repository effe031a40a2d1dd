"""Checks of user-given settings, shared by the env, the generator and `loki run`."""

from __future__ import annotations

import math
import re
from collections.abc import Iterable

import numpy as np

#: The largest seed every generator the pipeline seeds takes (scikit-learn's, NumPy's legacy one).
MAX_SEED = 2**32 - 1


def check_counts(unit: str = "", **settings: tuple) -> None:
    """Each `name=(value, least)` or `name=(value, least, most)` must be an integer (not a
    bool) in [least, most]; else a ValueError naming the setting, the bounds and the value
    (`unit`, e.g. "low-level steps", is named)."""
    for name, (value, least, *most) in settings.items():
        what = f"an integer number of {unit}" if unit else "an integer"
        bounds = f">= {least}" if not most else f"in [{least}, {most[0]}]"
        whole = isinstance(value, int | np.integer) and not isinstance(value, bool)
        if not whole or value < least or (most and value > most[0]):
            raise ValueError(f"{name} must be {what} {bounds}, got {value!r}")


def check_amounts(above: bool = False, **settings: tuple) -> None:
    """Each `name=(value, least)` or `name=(value, least, most)` must be a finite real number
    (not a bool) >= least (> least with `above`) and <= most; else a ValueError naming the
    setting, the bounds and the value."""
    for name, (value, least, *most) in settings.items():
        low = f"({least}" if above else f"[{least}"
        bounds = (f"> {least}" if above else f">= {least}") if not most else f"in {low}, {most[0]}]"
        real = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
        inside = real and math.isfinite(value) and (value > least if above else value >= least)
        if not inside or (most and value > most[0]):
            raise ValueError(f"{name} must be a finite number {bounds}, got {value!r}")


def as_option(message: str, options: Iterable[str]) -> str:
    """A settings error ("seed must be ...", "TrainConfig.seed must be ...") named by the
    command-line option that gave the setting ("argument --seed: must be ..."), when the
    setting is one of `options` (the parser's dests); other messages are kept as they are."""
    found = re.match(r"(?:\w+\.)?(\w+) (must .*)", message, flags=re.DOTALL)
    if found is None or found[1] not in set(options):
        return message
    return f"argument --{found[1].replace('_', '-')}: {found[2]}"
