"""Helpers shared by the tests: small data and fast settings."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from skills.bc_training import BCConfig
from skills.hierarchy_training import HierarchyConfig
from skills.termination import TerminationConfig

#: Stage-3 settings small enough to train in a second.
FAST = HierarchyConfig(
    termination=TerminationConfig(epochs=5, min_steps=3, positives="after", min_effect=0.5),
    policy=BCConfig(epochs=3, hidden=32, chunk=10, cosine=True, context_swap=0.7),
)


def tiny_recipe():
    """The kitchen recipe with every stage small enough for a discovery in seconds."""
    import dataclasses

    from loki_gym.recipe import KITCHEN, Stage1, Stage2

    return dataclasses.replace(
        KITCHEN,
        stage1=Stage1(epochs=2, hidden=32),
        stage2=Stage2(epochs=1, hidden=16, window=10),
        termination=dataclasses.replace(KITCHEN.termination, epochs=3, min_steps=5),
        policy=dataclasses.replace(KITCHEN.policy, epochs=2, hidden=32, layers=2),
    )


def synthetic(n: int = 4, length: int = 60, seed: int = 0):
    """Trajectories that switch between two motions halfway, for two tasks."""
    rng = np.random.default_rng(seed)
    obs, act, tasks = [], [], []
    for i in range(n):
        a = np.vstack([np.tile([1.0, 0.0], (length // 2, 1)), np.tile([0.0, 1.0 + i % 2], (length // 2, 1))])
        a += rng.normal(0, 0.05, a.shape)
        o = np.vstack([np.zeros((1, 2)), np.cumsum(a, axis=0)]) + rng.normal(0, 0.01, (length + 1, 2))
        obs.append(o)
        act.append(a)
        tasks.append("AB"[i % 2])
    return obs, act, tasks


def strip_annotations(source_id: str, target_id: str) -> None:
    """Copy a dataset as D4RL would have it: no options, no infos, none of our metadata; its
    `actions` are what discovery trains on in the source (the expert's labels), so that the
    two differ in their annotations only."""
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from loki_gym.kitchen import make_kitchen

    source = minari.load_dataset(source_id)
    buffers = [
        EpisodeBuffer(
            id=i,
            observations=ep.observations,
            actions=ep.infos["expert_action"][1:] if "expert_action" in ep.infos else ep.actions,
            rewards=list(ep.rewards),
            terminations=list(ep.terminations),
            truncations=list(ep.truncations),
            infos={},
        )
        for i, ep in enumerate(source)
    ]
    env = make_kitchen()
    minari.create_dataset_from_buffers(
        target_id,
        buffers,
        env=env,
        algorithm_name="stripped copy",
        description="annotations removed",
        eval_env=env.spec,
    )
    env.close()


@contextmanager
def lock_held_elsewhere(path):
    """`path`'s write lock (`loki_gym.writing.exclusive`) held by another process until the block ends."""
    import subprocess
    import sys
    from pathlib import Path

    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time; from loki_gym.writing import exclusive\n"
            f"with exclusive({str(path)!r}):\n    print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parent.parent,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        yield
    finally:
        holder.kill()
        holder.wait()
