"""High-level programs for SkillEnv: canonical playback and compositions of named skills.

program = canonical_program(env.unwrapped, "MKSH")          # the library's own sequence
program = compose_program(env.unwrapped, ["kettle", "microwave"])   # an order never seen
result = play(env, program, seed=0)

Many seeds at once, on one pool of worker processes: `loki_gym.players.fan_out`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from loki_gym.envs.skill_env import SkillEnv
from loki_gym.kitchen import parse_task
from loki_gym.success import strictly_done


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
    """What one played program did, judged strictly (`loki_gym.success`) and by the kitchen."""

    completed: list[str]
    """The subtasks done strictly: each within the threshold when its own skill ended (in the
    named order, for a program), and still within it at the end."""
    success: bool
    """Every subtask of the task in `completed`."""
    kitchen_completed: list[str] = field(default_factory=list)
    """The kitchen's own count: every subtask that passed the threshold at some moment."""
    kitchen_success: bool = False
    """Every subtask of the task in `kitchen_completed`."""
    skills: list[dict] = field(default_factory=list)
    """Per executed skill: id, name, low-level steps (approach included), approach steps, why
    it ended, subtasks it completed (the kitchen's count), subtasks within the threshold when
    it ended."""
    low_level_steps: int = 0
    reward: float = 0.0


def play(env: gym.Env, program: Sequence[int], seed: int | None = None) -> Playback:
    """Reset `env` and run the skills of `program` in order until the episode ends; the
    task's subtasks must be done in its order."""
    return _play(env, lambda _, i: int(program[i]) if i < len(program) else None, seed, ordered=True)


def play_policy(
    env: gym.Env, policy: Callable[[np.ndarray], int], seed: int | None = None, max_skills: int = 8
) -> Playback:
    """Reset `env` and run the skills `policy(observation)` picks, at most `max_skills` of
    them, until the episode ends; the policy picks the order of the task's subtasks."""
    return _play(env, lambda obs, i: int(policy(obs)) if i < max_skills else None, seed, ordered=False)


def _skill_record(info: dict) -> dict:
    return {
        "skill": int(info["skill"]),
        "name": str(info["skill_name"]),
        "steps": int(info["low_level_steps"]),
        "approach_steps": int(info["approach_steps"]),
        "ended_by": str(info["ended_by"]),
        "completed": list(info["completed_during_skill"]),
        "within": list(info["within_threshold"]),
    }


def _playback(record: list[dict], info: dict, reward: float, ordered: bool) -> Playback:
    """The judged result of an episode whose last step returned `info`."""
    goal = list(info["tasks_to_complete"])
    ends = [(s["name"], s["within"]) for s in record]
    done = strictly_done(goal, ends, list(info["within_threshold"]), ordered)
    kitchen = [n for n in goal if n in info["completed"]]
    return Playback(
        completed=done,
        success=len(done) == len(goal),
        kitchen_completed=kitchen,
        kitchen_success=len(kitchen) == len(goal),
        skills=record,
        low_level_steps=int(info.get("episode_low_level_steps", 0)),
        reward=reward,
    )


def _play(
    env: gym.Env, next_skill: Callable[[np.ndarray, int], int | None], seed: int | None, ordered: bool
) -> Playback:
    """Run the skills `next_skill(observation, i)` names (None: stop) from a reset."""
    obs, info = env.reset(seed=seed)
    record, reward = [], 0.0
    while (skill := next_skill(obs, len(record))) is not None:
        obs, r, terminated, truncated, info = env.step(skill)
        reward += float(r)
        record.append(_skill_record(info))
        if terminated or truncated:
            break
    return _playback(record, info, reward, ordered)
