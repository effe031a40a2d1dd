"""Turn on the bottom burner: the lower left oven knob (`knob 2`)."""

from __future__ import annotations

from loki_gym.experts.knob import turn_knob
from loki_gym.motion.scene import Plan, Scene, Style

NAME = "bottom burner"


def plan(scene: Scene, style: Style) -> Plan:
    yield from turn_knob(scene, style, site="knob2_site", joint="knob_Joint_2")
