"""The kitchen recipe: every value tuned for kitchen data, in one frozen dataclass tree.

The toolkit's defaults (`skills/`) are the method's own form, as the paper describes it;
everything the kitchen needs beyond that is set here and nowhere else. A recipe is written
whole into every library's manifest and into `loki run`'s stage stamps, so a changed value
never silently reuses a stale stage.

    from loki_gym.recipe import KITCHEN
    model = KITCHEN.discovery(seed=0)        # a SkillDiscovery with the kitchen's settings
    KITCHEN.hierarchy()                      # stage 3's HierarchyConfig
    loki recipe                              # the recipe's departures from the toolkit's defaults
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from dataclasses import asdict, dataclass, field
from typing import ClassVar

from loki_gym.kitchen import KITCHEN_ACTIONS, OBJECT_POSITIONS, ROBOT_FEATURES, ROBOT_POSITIONS
from loki_gym.recording_styles import RecordingStyle
from skills.bc_training import BCConfig
from skills.discovery import SkillDiscovery
from skills.features import ActionPositions
from skills.hierarchy_training import HierarchyConfig, SegmentedDemonstrations
from skills.macro import EVQVAESegmenter
from skills.micro import SequenceVAESegmenter
from skills.refiners import EffectRefiner, KMeansRefiner, Refiner
from skills.termination import TerminationConfig


@dataclass(frozen=True)
class Stage1:
    """The EVQ-VAE (`skills.macro.EVQVAESegmenter`)."""

    encoder_features: tuple[int, ...] = ROBOT_FEATURES
    """The encoder reads the robot's own readings only: fed the object states, it reads the
    task off them and the entropy is about 0 everywhere."""
    epochs: int = 20
    hidden: int = 128


@dataclass(frozen=True)
class Stage2:
    """The sequential VAE (`skills.micro.SequenceVAESegmenter`)."""

    epochs: int = 5
    """Its error spikes are candidates the effect refinement checks; more epochs do not move
    them (docs/decisions.md)."""
    hidden: int = 64
    window: int = 15


@dataclass(frozen=True)
class Refinement:
    """The step description and the effect refinement (`skills.refiners.EffectRefiner`)."""

    position_features: tuple[int, ...] = ROBOT_POSITIONS
    """Each step is described by the code plus where the joints are and which way they go."""
    effect_features: tuple[int, ...] = OBJECT_POSITIONS
    """A skill is what it moves: the object joints."""
    split_features: tuple[int, ...] = ROBOT_POSITIONS
    """Where the hand is decides where one skill hands over to the next."""
    handover: str = "rest"
    """Where one skill hands over to the next: set by the data's recording style
    (`Recipe.for_style`)."""
    n_skills: int = 7
    """The paper's set-up: 3 shared + 4 task-specific."""
    phases_per_skill: int = 2
    """An approach, then the work on the object (the fallback alignment)."""


@dataclass(frozen=True)
class Recipe:
    """Every setting of discovery and stage 3 on kitchen data."""

    stage1: Stage1 = field(default_factory=Stage1)
    stage2: Stage2 = field(default_factory=Stage2)
    refinement: Refinement = field(default_factory=Refinement)
    termination: TerminationConfig = field(
        default_factory=lambda: TerminationConfig(positives="after", min_steps=10, min_effect=0.25)
    )
    """Beta learns "is this skill's work done?" (every state from a segment's end on is
    positive), and may end a skill after 10 steps once its objects moved a quarter of their
    usual move (a kettle set down short of its usual place has still made its move)."""
    policy: BCConfig = field(
        default_factory=lambda: BCConfig(
            chunk=10, ensemble_decay=0.3, cosine=True, mask_context=True, members=4, event_weight=10.0
        )
    )
    """Chunks of 10 actions ensembled over time, older predictions fading fast enough that a
    release gets through; a cosine learning-rate decay; each skill's policy blind to the
    objects other skills move (so an object left as no demonstration of the skill showed it
    cannot sway it); four networks whose chunks are averaged (which unseen orders one
    network composes moves with its training run); and the steps where the demonstrated
    action jumps (a release, a grasp) weighing 11 times as much. The measured reasons:
    docs/decisions.md."""

    def discovery(
        self, seed: int = 0, progress: bool = False, refiner: Refiner | None = None
    ) -> SkillDiscovery:
        """Stages 1 and 2 with this recipe (`refiner` replaces the effect refinement, for ablations)."""
        macro = EVQVAESegmenter(random_state=seed, **asdict(self.stage1))
        micro = SequenceVAESegmenter(random_state=seed, **asdict(self.stage2))
        r = self.refinement
        refiner = refiner or EffectRefiner(
            effect_features=r.effect_features,
            split_features=r.split_features,
            handover=r.handover,
            n_skills=r.n_skills,
            phases_per_skill=r.phases_per_skill,
            random_state=seed,
        )
        return SkillDiscovery(
            macro=macro,
            micro=micro,
            refiner=refiner,
            position_features=r.position_features,
            random_state=seed,
            progress=progress,
        )

    def paper_refiner(self, seed: int = 0) -> KMeansRefiner:
        """The ablation: the paper's K-means merging in place of the effect refinement, with
        this recipe's naming and phases."""
        r = self.refinement
        return KMeansRefiner(n_skills=r.n_skills, phases_per_skill=r.phases_per_skill, random_state=seed)

    def for_style(self, style: RecordingStyle) -> Recipe:
        """This recipe with the rules for data recorded in `style` (`RecordingStyle.rules`)."""
        refinement = dataclasses.replace(self.refinement, handover=style.rules.split_at)
        policy = dataclasses.replace(self.policy, position_noise=style.rules.position_noise)
        return dataclasses.replace(self, refinement=refinement, policy=policy)

    #: What the kitchen's actions increment (its arm and finger joints), and the raw
    #: observation dimensions of its objects: stage 3's reading of the observations.
    ACTION_POSITIONS: ClassVar[ActionPositions] = KITCHEN_ACTIONS
    WORLD_FEATURES: ClassVar[tuple[int, ...]] = OBJECT_POSITIONS

    def stage3_data(self, demonstrations: SegmentedDemonstrations) -> SegmentedDemonstrations:
        """Stages 1 and 2's demonstrations as stage 3 reads them: which actions are
        positions (relative chunks, the skills' starts) and which dimensions are objects
        (what each skill moves)."""
        return dataclasses.replace(
            demonstrations, action_positions=self.ACTION_POSITIONS, world_features=self.WORLD_FEATURES
        )

    def hierarchy(self) -> HierarchyConfig:
        return HierarchyConfig(termination=self.termination, policy=self.policy)

    def to_dict(self) -> dict:
        return json.loads(json.dumps(asdict(self)))


#: The kitchen recipe (`loki run`, `loki discover`); each library's manifest keeps the recipe
#: that made it.
KITCHEN = Recipe()


#: A small run in minutes (`loki run --quick`): the same recipe, fewer epochs.
QUICK = dataclasses.replace(
    KITCHEN,
    stage1=dataclasses.replace(KITCHEN.stage1, epochs=5),
    stage2=dataclasses.replace(KITCHEN.stage2, epochs=4),
    termination=dataclasses.replace(KITCHEN.termination, epochs=10),
    policy=dataclasses.replace(KITCHEN.policy, epochs=8),
)


def deviations(recipe: Recipe = KITCHEN) -> list[tuple[str, str, str]]:
    """(setting, toolkit default, recipe value) for every value the recipe changes."""
    toolkit = {
        "stage1": _defaults(EVQVAESegmenter),
        "stage2": _defaults(SequenceVAESegmenter),
        "refinement": {
            "position_features": None,
            **_defaults(EffectRefiner),
        },
        "termination": asdict(TerminationConfig()),
        "policy": asdict(BCConfig()),
    }
    rows = []
    for section, values in asdict(recipe).items():
        for key, value in values.items():
            default = toolkit[section].get(key, "(required)")
            if _plain(default) != _plain(value):
                rows.append((f"{section}.{key}", _show(default), _show(value)))
    return rows


def deviations_table(recipe: Recipe = KITCHEN) -> str:
    """The markdown table docs/method.md shows."""
    lines = ["| setting | toolkit default (the method's form) | kitchen recipe |", "| --- | --- | --- |"]
    lines += [f"| `{a}` | {b} | {c} |" for a, b, c in deviations(recipe)]
    return "\n".join(lines)


def _defaults(cls) -> dict:
    return {
        name: p.default
        for name, p in inspect.signature(cls).parameters.items()
        if p.default is not inspect.Parameter.empty
    }


def _plain(value):
    return list(value) if isinstance(value, tuple | range) else value


def _show(value) -> str:
    value = _plain(value)
    if value == "(required)":
        return value
    if isinstance(value, list) and len(value) > 3 and value == list(range(value[0], value[-1] + 1)):
        return f"dims {value[0]}-{value[-1]}"
    return f"`{value!r}`"
