"""The defaults of the `loki` command, in a module that imports nothing, so that `loki --help`
answers at once; the modules that do the work take their defaults from here."""

from __future__ import annotations

#: The paper's three tasks (the kitchen's subtasks in order) by their codes.
TASK_CODES: dict[str, tuple[str, ...]] = {
    "MKSH": ("microwave", "kettle", "light switch", "hinge cabinet"),
    "MBTH": ("microwave", "bottom burner", "top burner", "hinge cabinet"),
    "MSSH": ("microwave", "light switch", "slide cabinet", "hinge cabinet"),
}
DEFAULT_TASKS = tuple(TASK_CODES)
#: The main job's demonstrations, and the quick run's.
DEFAULT_DATASET_ID = "loki/kitchen-scripted-v2"
QUICK_DATASET_ID = "loki/kitchen-quick-v1"
EPISODES_PER_TASK = 50
#: DART-style demonstrations: random actions first, noise on the executed arm actions.
PERTURB_START = 8
PERTURB_ACTIONS = 0.1
#: Noise on the experts' own actions (recorded as they are).
EXPERT_ACTION_NOISE = 0.02
#: Low-level steps of an episode (the kitchen's own limit is 280; four subtasks need more).
EPISODE_STEPS = 800
#: Share of each task's episodes `loki discover` and `loki run` hold out for evaluation.
TEST_FRACTION = 0.1
