"""High-level programs for SkillEnv: canonical playback and compositions of named skills.

program = canonical_program(env.unwrapped, "MKSH")          # the library's own sequence
program = compose_program(env.unwrapped, ["kettle", "microwave"])   # an order never seen
result = play(env, program, seed=0)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import gymnasium as gym

from loki_gym.envs.skill_env import SkillEnv
from loki_gym.experts.task import parse_task


def canonical_program(env: SkillEnv, task: str) -> list[int]:
    """The canonical skill sequence of `task` (a code of the tasks the library was made from)."""
    sequences = env.canonical_sequences
    if task not in sequences:
        raise ValueError(f"the library has no canonical sequence for {task!r}; it has {sorted(sequences)}")
    return list(sequences[task])


def compose_program(env: SkillEnv, subtasks: Sequence[str] | str) -> list[int]:
    """Skill ids for subtasks given by name, through the library's skill names.

    An unknown subtask name, or a subtask no skill is named after, raises an error listing
    what the library has.
    """
    names = parse_task(subtasks)
    missing = [n for n in names if n not in env.skill_names]
    if missing:
        named = [n for n in env.skill_names if not n.startswith("skill ")]
        raise ValueError(f"no skill in the library is named {missing}; its named skills are {named}")
    return [env.skill_id(n) for n in names]


@dataclass
class Playback:
    """What one played program did."""

    completed: list[str]
    success: bool
    skills: list[dict] = field(default_factory=list)
    """Per executed skill: id, name, low-level steps, why it ended, subtasks it completed."""
    low_level_steps: int = 0
    reward: float = 0.0


def play(env: gym.Env, program: Sequence[int], seed: int | None = None) -> Playback:
    """Reset `env` and run the skills of `program` in order until the episode ends."""
    _, info = env.reset(seed=seed)
    record, reward = [], 0.0
    for skill in program:
        _, r, terminated, truncated, info = env.step(int(skill))
        reward += float(r)
        record.append(
            {
                "skill": info["skill"],
                "name": info["skill_name"],
                "steps": info["low_level_steps"],
                "ended_by": info["ended_by"],
                "completed": info["completed_during_skill"],
            }
        )
        if terminated or truncated:
            break
    goal = env.unwrapped.tasks_to_complete
    completed = list(info["completed"])
    return Playback(
        completed=completed,
        success=all(n in completed for n in goal),
        skills=record,
        low_level_steps=int(info.get("episode_low_level_steps", 0)),
        reward=reward,
    )
