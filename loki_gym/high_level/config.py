"""Every setting of one high-level training run, in a module that imports nothing heavy:
`loki train`'s options are its fields, so `loki --help` reads them at once."""

from __future__ import annotations

from dataclasses import dataclass, fields

from loki_gym.checks import MAX_SEED, check_amounts, check_counts
from loki_gym.defaults import EPISODE_STEPS
from loki_gym.protocol import PROTOCOL

#: Bounds that keep a run within a machine: every env a process of about 230 MB; the
#: replay buffer about 600 bytes a transition; seeds those of every generator seeded.
MAX_ENVS = 32
MAX_BUFFER = 2_000_000
MAX_SKILL_STEPS = 10_000_000


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of one training run."""

    library: str | None = None
    """Skill-library folder (default: the shipped one)."""
    skill_steps: int = 1_500
    """Training budget in skill steps (decisions), all envs together."""
    n_envs: int = 2
    seed: int = 0
    held_out: int = 10
    """Tasks held out from training (drawn with `split_seed`)."""
    split_seed: int = 0
    perturb_start: int = PROTOCOL.perturb_start
    gamma: float = 0.995
    """Discount of one low-level step; a skill step of k steps is discounted by gamma^k."""
    learning_rate: float = 5e-4
    buffer_size: int = 50_000
    learning_starts: int = 200
    gradient_steps: int = 2
    """Gradient steps after every step of the envs (the kitchen, not the learner, is the cost)."""
    batch_size: int = 64
    target_update_interval: int = 250
    exploration_fraction: float = 0.3
    exploration_final_eps: float = 0.05
    net_arch: tuple[int, ...] = (256, 256)
    eval_every: int = 250
    eval_episodes: int = 2
    """Episodes per held-out task at each evaluation (20 at the end)."""
    final_eval_episodes: int = 20

    def __post_init__(self) -> None:
        zero_or_more, bounded = ("seed", "split_seed"), ("held_out", "perturb_start")
        check_counts(
            **{
                f"TrainConfig.{f.name}": (getattr(self, f.name), 0 if f.name in zero_or_more else 1)
                for f in fields(self)
                if f.type == "int" and f.name not in bounded
            }
        )
        from loki_gym.high_level.policy import MAX_LAYERS, MAX_UNITS, valid_net_arch
        from loki_gym.high_level.tasks import task_sets

        check_counts(
            **{f"TrainConfig.{name}": (getattr(self, name), 0, MAX_SEED) for name in ("seed", "split_seed")},
            **{
                "TrainConfig.n_envs": (self.n_envs, 1, MAX_ENVS),
                "TrainConfig.buffer_size": (self.buffer_size, 1, MAX_BUFFER),
            },
            **{"TrainConfig.skill_steps": (self.skill_steps, 1, MAX_SKILL_STEPS)},
        )
        n_tasks = len(task_sets())
        check_counts("tasks", **{"TrainConfig.held_out": (self.held_out, 1, n_tasks - 1)})
        check_counts(
            "random actions", **{"TrainConfig.perturb_start": (self.perturb_start, 0, EPISODE_STEPS - 1)}
        )
        positive = ("gamma", "learning_rate", "exploration_fraction")
        check_amounts(above=True, **{f"TrainConfig.{n}": (getattr(self, n), 0.0, 1.0) for n in positive})
        check_amounts(**{"TrainConfig.exploration_final_eps": (self.exploration_final_eps, 0.0, 1.0)})
        if not self.net_arch or not valid_net_arch(self.net_arch):
            raise ValueError(
                f"TrainConfig.net_arch must be 1 to {MAX_LAYERS} layer sizes, integers in [1, {MAX_UNITS}], "
                f"got {self.net_arch!r}"
            )
