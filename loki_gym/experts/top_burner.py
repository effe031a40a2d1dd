"""Turn on the top burner: the upper left oven knob (`knob 4`)."""

from __future__ import annotations

from loki_gym.experts.base import Plan, Scene, Style
from loki_gym.experts.knob import turn_knob

NAME = "top burner"


def plan(scene: Scene, style: Style) -> Plan:
    yield from turn_knob(scene, style, site="knob4_site", joint="knob_Joint_4")
