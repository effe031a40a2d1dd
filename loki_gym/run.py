"""`loki run`: the whole method end to end, resumable, with a report.

Stages, each written atomically and reused when its inputs and settings are unchanged
(a stamp per stage in `<out>/stages/`):

1. demonstrations (generated, or any existing Minari kitchen dataset);
2. skill library: discovery (stages 1-2) and stage 3 on the training split;
3. evaluation on the held-out split: segmentation against the ground truth with the
   baselines, termination, the library's one-step action error, skill names;
4. closed loop: canonical playback, every hand-over and random unseen orders;
5. report: `report/`, with `report.md`, `results.json`, PNG figures and a rerun recording,
   written whole or not at all.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from importlib.metadata import version
from pathlib import Path

from tqdm.auto import tqdm

from loki_gym.backends import Backend
from loki_gym.checks import check_counts
from loki_gym.data.generate import GenerateConfig, describe, generate
from loki_gym.data.load import (
    DatasetError,
    check_dataset_id,
    dataset_path,
    load_trajectories,
    load_truth,
    open_dataset,
)
from loki_gym.defaults import DEFAULT_DATASET_ID, DEFAULT_TASKS, QUICK_DATASET_ID
from loki_gym.kitchen import EPISODE_STEPS, SUBTASKS
from loki_gym.protocol import PROTOCOL
from loki_gym.stages import Stages, digest
from loki_gym.writing import check_writable, exclusive
from skills.saving import SavedFileError, sha256, target_path

#: The paper's figures (Table I and section IV) for the report.
PAPER = {
    "termination_accuracy": 0.937,
    "table_average": {"LOKI-O": 6.94, "LOKI-E": 7.76, "DADS": 12.9, "OPAL": 10.6, "flat BC": 2.09},
}


@dataclass(frozen=True)
class RunConfig:
    dataset_id: str = DEFAULT_DATASET_ID
    out: str = "out/run"
    seed: int = 0
    quick: bool = False
    episodes: int = 10
    """Closed-loop episodes per task (canonical playback)."""
    composition_episodes: int = PROTOCOL.run_composition_episodes
    """Episodes per hand-over cell and per random unseen order."""
    orders: int = 20
    """Random unseen orders drawn (`PROTOCOL.order_draw_seed`)."""
    handover_cells: int | None = None
    """Hand-over cells measured, drawn at random (None: all of them)."""
    perturb_start: int = PROTOCOL.perturb_start
    backend: Backend = field(default_factory=Backend)
    """Where the demonstrations and the closed-loop episodes run (the results are the same)."""

    def __post_init__(self) -> None:
        check_dataset_id(self.dataset_id)
        check_counts(
            episodes=(self.episodes, 1),
            composition_episodes=(self.composition_episodes, 1),
            orders=(self.orders, 1),
            perturb_start=(self.perturb_start, 0, EPISODE_STEPS - 1),
            seed=(self.seed, 0),
        )
        if self.dataset_id in (DEFAULT_DATASET_ID, QUICK_DATASET_ID):
            self.generation()  # checks the seed of the demonstrations it would make

    def discovery(self):
        """The `loki discover` settings of the run's library."""
        from loki_gym.kitchen_discovery import DiscoverConfig

        return DiscoverConfig(dataset_id=self.dataset_id, seed=self.seed)

    def generation(self) -> GenerateConfig:
        """The demonstrations the run makes when its dataset is one of ours and missing."""
        return GenerateConfig(
            tasks=DEFAULT_TASKS,
            episodes=6 if self.quick else GenerateConfig.episodes,
            seed=self.seed,
            dataset_id=self.dataset_id,
        )

    def effective(self) -> RunConfig:
        if not self.quick:
            return self
        dataset = QUICK_DATASET_ID if self.dataset_id == DEFAULT_DATASET_ID else self.dataset_id
        return dataclasses.replace(
            self,
            dataset_id=dataset,
            episodes=min(self.episodes, 1),
            composition_episodes=1,
            orders=min(self.orders, 3),
            handover_cells=8,
        )


#: What a `loki run` output folder holds (besides the hidden files of writes under way).
RUN_FILES = {"stages", "discovery", "report"}


def run(config: RunConfig, progress: bool = True) -> dict:
    """Run (or resume) every stage; returns the results written to `results.json`. The output
    folder must be new, empty or an earlier run's; one run at a time writes it."""
    out = target_path(config.effective().out)
    check_writable(out, "stages", "loki run folder", SavedFileError, RUN_FILES)  # before any lock
    with exclusive(out, SavedFileError):
        check_writable(out, "stages", "loki run folder", SavedFileError, RUN_FILES)
        return _run(config, progress)


def _run(config: RunConfig, progress: bool = True) -> dict:
    started = time.perf_counter()
    config = config.effective()
    out = Path(config.out)
    stages = Stages(out)
    data, trajectories = _demonstrations(stages, config, progress)
    lib_info, output = _skill_library(stages, config, data, out / "discovery", progress)
    library, references = output.library(), output.references()
    print(f"[library] {library.n_skills} skills: {', '.join(library.skill_names)}")
    # what the later stages read: the split, the recipe and every file's SHA-256 (not timings)
    manifest_digest = digest({k: v for k, v in output.manifest.items() if k != "seconds"})
    models = (library, references)
    results = _evaluation(stages, config, output, models, trajectories, manifest_digest, progress)
    loop = _closed_loop(stages, config, library, manifest_digest, progress)

    from loki_gym.report import write_report

    everything = {
        "config": asdict(config),
        "command": _command(),
        "versions": _versions(),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "data": data,
        "library": lib_info | {"path": str(output.library_path.resolve())},
        "evaluation": results,
        "closed_loop": loop,
        "paper": PAPER,
        "stage_seconds": stages.seconds,
    }
    everything["wall_seconds"] = time.perf_counter() - started
    write_report(everything, out, out / "discovery", config.dataset_id, trajectories)
    return everything


def _demonstrations(stages: Stages, config: RunConfig, progress: bool) -> tuple[dict, list]:
    """Stage 1: the dataset (ours made when missing or different), and its trajectories."""
    ours = config.dataset_id in (DEFAULT_DATASET_ID, QUICK_DATASET_ID)  # made here when missing
    gen = config.generation()

    def demonstrations() -> dict:
        generated = ours and not _dataset_matches(config.dataset_id, gen)
        if generated:
            generate(gen, progress=progress, backend=config.backend)
        try:
            n = open_dataset(config.dataset_id).total_episodes
        except DatasetError as error:
            raise DatasetError(
                f"{error}; for D4RL data run `minari download {config.dataset_id}` first"
            ) from None
        return {"generated": generated, "episodes": int(n), "fingerprint": _fingerprint(config.dataset_id)}

    data = stages.run(
        "demonstrations",
        {"dataset": config.dataset_id, "gen": asdict(gen) if ours else None},
        demonstrations,
        lambda result: result.get("fingerprint") == _fingerprint(config.dataset_id),
    )
    trajectories = load_trajectories(config.dataset_id)
    data |= {
        "dataset_id": config.dataset_id,
        "tasks": {t: sum(x.task == t for x in trajectories) for t in sorted({x.task for x in trajectories})},
        "steps": int(sum(len(x) for x in trajectories)),
    }
    print(f"[demonstrations] {config.dataset_id}: {len(trajectories)} episodes, {data['steps']} steps")
    return data, trajectories


def _skill_library(stages: Stages, config: RunConfig, data: dict, discovery_dir: Path, progress: bool):
    """Stage 2: `loki discover` on the dataset (the library and its references)."""
    from loki_gym.kitchen_discovery import DiscoveryOutput, discover
    from loki_gym.recipe import KITCHEN, QUICK

    discover_config = config.discovery()
    recipe = QUICK if config.quick else KITCHEN  # `discover` sets it for the data's style

    def build_library() -> dict:
        t = time.perf_counter()
        # The report is the library's own: the policies it is compared with (flat BC, LOKI-E,
        # Table I's baselines) are `benchmarks/stage3_scores.py`'s, the paper's execution
        # `benchmarks/random_orders.py --references`'s, each on a `loki discover` output.
        _, _, library = discover(discover_config, discovery_dir, progress, recipe, references=())
        return {
            "seconds": time.perf_counter() - t,
            "skills": library.skill_names,
            "discovery": sha256(discovery_dir / "discovery.json"),
        }

    def library_still_there(result: dict) -> bool:
        try:
            output = DiscoveryOutput.open(discovery_dir, config.dataset_id)
            output.verified()
            return result.get("discovery") == sha256(output.root / "discovery.json")
        except SavedFileError:
            return False

    stamp = {"data": data, "discover": asdict(discover_config), "recipe": recipe.to_dict()}
    lib_info = stages.run("library", stamp, build_library, library_still_there)
    return lib_info, DiscoveryOutput.open(discovery_dir, config.dataset_id)


def _evaluation(
    stages: Stages, config: RunConfig, output, models: tuple, trajectories: list, digest: str, progress: bool
):
    """Stage 3: the held-out trajectories scored (segmentation, termination, policies, names)
    with `models`, the output's library and references."""
    from loki_gym import evaluate
    from loki_gym.kitchen_discovery import split_episodes

    library, references = models

    def evaluation() -> dict:
        truth = load_truth(config.dataset_id)
        train, test = split_episodes(trajectories, config.discovery().test_fraction, config.seed)
        stored = evaluate.load_segmentations(output)
        segs = [stored[t.episode_id] for t in test]
        parts = {
            "segmentation": lambda: evaluate.segmentation_scores(
                library, stored, train, test, truth, config.seed, vq_epochs=5 if config.quick else None
            ),
            "termination": lambda: evaluate.termination_scores(library, test, segs, truth),
            # The OPAL- and DADS-style baselines are `benchmarks/stage3_scores.py`'s: trained at
            # the policy's length, they would double the evaluation's time.
            "policies": lambda: evaluate.policy_table(
                library, references, train, test, segs, config.seed, baselines=False
            ),
            "names": lambda: evaluate.naming_agreement(library, stored, train, truth),
        }
        out = {}
        for name, work in tqdm(parts.items(), desc="evaluation", disable=not progress):
            out[name] = work()
        return out | {"held_out": len(test), "trained_on": len(train)}

    results = stages.run("evaluation", {"library": digest}, evaluation)
    loki = results["segmentation"]["rows"]["LOKI (stages 1-2)"]
    print(
        f"[evaluation] boundary F1@10 {loki['f1_10']:.3f}, accuracy {loki['accuracy']:.3f}, "
        f"termination {results['termination']['discovered_ends']:.1%}, "
        f"LOKI-O action MSE {results['policies']['table']['LOKI-O']['average'][0]:.2f}e-3, "
        f"names {results['names']['agree']}/{results['names']['of']}"
    )
    return results


def _closed_loop(stages: Stages, config: RunConfig, library, digest: str, progress: bool) -> dict:
    """Stage 4: canonical playback per task, the hand-over matrix and random unseen orders,
    the skills alone (the experts' ceiling on the same starts is the composition benchmarks')."""
    from loki_gym import composition
    from loki_gym.players import worker_pool
    from loki_gym.scorecard import Scorecard, score

    n_cells = len(composition.handover_cells([n for n in SUBTASKS if n in library.skill_names]))
    n_cells = min(n_cells, config.handover_cells or n_cells)
    n_runs = config.episodes * len(library.tasks) + config.composition_episodes * (n_cells + config.orders)
    bar = tqdm(total=n_runs, desc="closed loop", unit="ep", disable=not progress)
    protocol = dataclasses.replace(PROTOCOL, perturb_start=config.perturb_start)

    def closed_loop() -> dict:
        with worker_pool(backend=config.backend) as pool:  # its processes start once for the stage
            return score(
                library,
                config.episodes,
                config.composition_episodes,
                config.orders,
                protocol,
                pool,
                bar.update,
                config.handover_cells,
            )

    inputs = {
        "library": digest,
        "episodes": config.episodes,
        "composition": [config.composition_episodes, config.orders, config.handover_cells],
        "perturb_start": config.perturb_start,
    }
    loop = stages.run("closed_loop", inputs, closed_loop)
    bar.close()
    for name, row in loop["rows"].items():
        if "all" in row:
            print(f"[closed loop] {name}: all {row['all']:.0%}, p1 {row['p1']:.0%}")
    print(f"[closed loop] {Scorecard.from_results(loop).line()}")
    return loop


def _fingerprint(dataset_id: str) -> str | None:
    """A cheap digest of a dataset as stored (its metadata and the size of its data file)."""
    data = dataset_path(dataset_id) / "data"
    try:
        return digest([(data / "metadata.json").read_text(), (data / "main_data.hdf5").stat().st_size])
    except OSError:
        return None


def _dataset_matches(dataset_id: str, gen: GenerateConfig) -> bool:
    """An existing dataset of ours is reused if this config would write it: its description
    names the tasks, episodes, seed, noise and experts' revision (`describe`), and it holds
    that many episodes."""
    try:
        dataset = open_dataset(dataset_id)
    except DatasetError:
        return False
    described = dataset.storage.metadata.get("description") == describe(gen)
    return described and dataset.total_episodes == gen.episodes * len(gen.tasks)


def _command() -> str:
    if sys.argv and Path(sys.argv[0]).name == "loki":
        return " ".join(["loki", *sys.argv[1:]])
    return "loki run"


def _versions() -> dict:
    names = [
        "loki-gym",
        "gymnasium",
        "gymnasium-robotics",
        "mujoco",
        "torch",
        "minari",
        "scikit-learn",
        "rerun-sdk",
    ]
    return {"python": platform.python_version()} | {n: version(n) for n in names}
