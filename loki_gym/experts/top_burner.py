"""Turn on the top burner: the upper left oven knob (`knob 4`)."""

from __future__ import annotations

from loki_gym.experts.knob import turn_knob
from loki_gym.motion.scene import Plan, Scene, Style

NAME = "top burner"


def plan(scene: Scene, style: Style) -> Plan:
    yield from turn_knob(scene, style, site="knob4_site", joint="knob_Joint_4")
