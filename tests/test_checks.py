"""Integer settings are checked where they are set, with the setting named."""

from __future__ import annotations

import numpy as np
import pytest

from loki_gym.checks import check_counts
from loki_gym.data.generate import GenerateConfig
from loki_gym.run import RunConfig


def test_counts_are_checked_where_they_are_set():
    with pytest.raises(ValueError, match="episodes must be an integer >= 1, got 0"):
        GenerateConfig(episodes=0)
    with pytest.raises(ValueError, match="orders must be an integer >= 1, got True"):
        RunConfig(orders=True)
    with pytest.raises(ValueError, match="perturb_start must be an integer >= 0, got 1.5"):
        RunConfig(perturb_start=1.5)
    with pytest.raises(ValueError, match="n must be an integer number of steps >= 2, got 1"):
        check_counts("steps", n=(1, 2))
    check_counts(n=(np.int64(3), 1))  # numpy integers are integers
