"""How loki-gym judges a skill library in closed loop: one protocol for the run, the
benchmarks, the players and the high-level training.

Every episode starts as the demonstrations start: `perturb_start` random low-level actions
drawn from the reset seed. Reset seeds come from ranges no demonstration uses (`loki
generate` draws its seeds below `seeds_from` and refuses settings that would reach it), one
range per use, so that choosing something (a fixed order, a verified start) never sees the
seeds it is then judged on. Random unseen orders are drawn with `order_draw_seed`.

This module imports nothing heavy: `loki --help` reads its defaults from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from loki_gym.defaults import PERTURB_START


@dataclass(frozen=True)
class EvaluationProtocol:
    """Where closed-loop episodes start, which seeds they use and how many `loki run` plays."""

    perturb_start: int = PERTURB_START
    """Random low-level actions before the first skill, as every demonstration starts."""
    seeds_from: int = 1_000_000
    """Evaluation episodes (canonical playback, hand-overs, random orders): seeds from here."""
    high_level_seeds_from: int = 1_700_000
    """The high-level policy's evaluations on held-out tasks."""
    selection_seeds_from: int = 1_900_000
    """Choosing a reference's best fixed order per task, before it is judged."""
    verify_seeds_from: int = 3_000_000
    """`loki verify`'s runs from each group of demonstrated starts."""
    order_draw_seed: int = 2026
    """The generator that draws random unseen orders and sampled hand-over cells."""
    cell_pass: float = 0.9
    """A hand-over cell passes when B succeeds in at least this share of its episodes."""
    order_pass: float = 0.8
    """A random order passes when all of it is done in at least this share of its episodes."""
    run_composition_episodes: int = 2
    """Episodes per hand-over cell and per random order in `loki run`'s report (the
    benchmarks measure more)."""

    def seeds(self, episodes: int, start: int | None = None) -> list[int]:
        """`episodes` consecutive reset seeds from `start` (default `seeds_from`)."""
        first = self.seeds_from if start is None else start
        return [first + i for i in range(episodes)]


#: The protocol every figure of loki-gym is measured with.
PROTOCOL = EvaluationProtocol()
