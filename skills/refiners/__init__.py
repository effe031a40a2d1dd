"""Refiners: candidate splits and stage-1 signals in, the skill structure out (`Refiner`)."""

from skills.refiners.base import Refiner, TrajectorySignals
from skills.refiners.effect import EffectRefiner
from skills.refiners.kmeans import KMeansRefiner

__all__ = ["EffectRefiner", "KMeansRefiner", "Refiner", "TrajectorySignals"]
