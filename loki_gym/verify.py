"""Which demonstrated starts each skill works from, tried in the simulator without labels.

A skill's demonstrated starts fall into groups, one for each skill it followed in the
demonstrations (its predecessors in the canonical sequences, or the episode's start). A
composition brings the arm to the skill's most typical start, whichever group it is in;
from some groups the skill, reached by an approach, does not do its work. This step
approaches each group from perturbed starts and runs the skill; a run counts as working
when the skill ends by the run-time rule (its own objects moved by their usual share, then
beta): the skill's own discovered effect, no ground truth. Groups that work in clearly fewer
runs than the skill's best group (`MARGIN`) are marked unusable as approach goals
(`InitiationSets.usable`).

It runs the learned skills in the simulator, so it is an interactive step: figures of a
library verified this way are reported apart from those of the offline pipeline.

    loki verify LIBRARY OUT [--episodes 6]
"""

from __future__ import annotations

import dataclasses

import numpy as np
from sklearn.cluster import KMeans

from loki_gym.envs.skill_env import SkillEnv
from loki_gym.kitchen import SUBTASKS
from loki_gym.protocol import PROTOCOL
from skills.execution import Approach
from skills.initiation import InitiationSets
from skills.library import SkillLibrary

#: A group of starts is kept when the skill works from it in at most this share of runs
#: fewer than from its best group.
MARGIN = 0.2


def start_groups(library: SkillLibrary, skill: int) -> np.ndarray:
    """(n_k,) a group id for each demonstrated start of `skill`: K-means over the start
    positions with one group per skill it follows in the canonical sequences."""
    before = {
        seq[i - 1] if i else -1
        for seq in library.canonical_sequences.values()
        for i, s in enumerate(seq)
        if s == skill
    }
    rows = library.initiation.positions[library.initiation.skills == skill]
    k = min(max(len(before), 1), len(rows))
    if k == 1:
        return np.zeros(len(rows), dtype=int)
    return KMeans(n_clusters=k, n_init=10, random_state=0).fit_predict(rows)


def works_from(library: SkillLibrary, skill: int, goals: np.ndarray, seeds, perturb_start: int) -> float:
    """Share of runs from perturbed starts in which `skill`, approaching the nearest of
    `goals` first, ends by the run-time rule."""
    sets = library.initiation
    trial = dataclasses.replace(
        library,
        initiation=InitiationSets(
            np.vstack([goals, sets.positions[sets.skills != skill]]),
            np.r_[np.full(len(goals), skill), sets.skills[sets.skills != skill]],
            library.n_skills,
        ),
    )
    # Every subtask to do: the episode does not end when the skill completes one.
    env = SkillEnv(trial, tasks_to_complete=list(SUBTASKS), perturb_start=perturb_start, approach=Approach())
    ended = []
    for seed in seeds:
        env.reset(seed=int(seed))
        ended.append(env.step(skill)[4]["ended_by"] == "beta")
    env.close()
    return float(np.mean(ended))


def verify_initiation(
    library: SkillLibrary, episodes: int = 6, perturb_start: int = PROTOCOL.perturb_start, log=print
) -> SkillLibrary:
    """A copy of `library` whose initiation sets mark the starts each skill does not work from."""
    sets = library.initiation
    if sets is None:
        raise ValueError("the library has no initiation sets to verify")
    usable = sets.usable.copy()
    seeds = [PROTOCOL.verify_seeds_from + i for i in range(episodes)]
    for skill in range(library.n_skills):
        index = np.flatnonzero(sets.skills == skill)
        groups = start_groups(library, skill)
        if groups.max() == 0:
            continue
        rates = [
            works_from(library, skill, sets.positions[index[groups == g]], seeds, perturb_start)
            for g in range(groups.max() + 1)
        ]
        keep = [r >= max(rates) - MARGIN for r in rates]
        for g, ok in enumerate(keep):
            usable[index[groups == g]] = ok
        log(
            f"  {library.skill_names[skill]:15s} start groups work in "
            + ", ".join(f"{100 * r:.0f}%" for r in rates)
            + f" of {episodes} runs; kept {sum(keep)} of {len(keep)}"
        )
    verified = InitiationSets(sets.positions, sets.skills, sets.n_skills, usable, sets.predecessors)
    metadata = library.metadata | {
        "verified_initiation": {
            "episodes": episodes,
            "perturb_start": perturb_start,
            "seeds_from": PROTOCOL.verify_seeds_from,
        }
    }
    return dataclasses.replace(library, initiation=verified, metadata=metadata, path=None)
