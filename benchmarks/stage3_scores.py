"""Stage 3 on held-out trajectories: termination accuracy, the paper's Table I, skill names.

    python benchmarks/stage3_scores.py [--dataset-id loki/kitchen-scripted-v2] [--seed 0]

Runs `loki discover` (stages 1-3) on the training split (two thirds of each task) into a
temporary library, times stage 3, and scores on the held-out third with `loki_gym.evaluate`:

- termination: beta, started at each held-out segment's start with its skill, first fires
  within +-4 steps of the segment's end (discovered segments; and true subtask switches);
- one-step action MSE per task (mean and std over steps) for LOKI-O, LOKI-E, flat BC and the
  OPAL-style and DADS-style baselines, each with the condition its own model infers;
- skill names against the majority true subtask of each skill's training segments.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from loki_gym import evaluate
from loki_gym.data.load import load_trajectories, load_truth
from loki_gym.kitchen_discovery import DiscoverConfig, DiscoveryOutput, discover, split_episodes
from skills.segments import Segments
from skills.termination import TerminationFunction


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset-id", default="loki/kitchen-scripted-v2")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    config = DiscoverConfig(dataset_id=args.dataset_id, seed=args.seed)
    trajectories = load_trajectories(args.dataset_id)
    truth = load_truth(args.dataset_id)
    train, test = split_episodes(trajectories, config.test_fraction, config.seed)
    with tempfile.TemporaryDirectory() as tmp:
        discover(config, Path(tmp) / "discovery", progress=False)
        output = DiscoveryOutput.open(Path(tmp) / "discovery", args.dataset_id)  # what a user gets back
        library, references = output.library(), output.references()
        stored = evaluate.load_segmentations(output)
        seconds = output.manifest["seconds"]
    print(f"{args.dataset_id}: {len(train)} training, {len(test)} held-out, seed {args.seed}")
    print(
        f"stages 1-2 {seconds['stages_1_2']:.0f} s; stage 3 (beta, LOKI-O, LOKI-E, flat BC) "
        f"{seconds['stage_3']:.0f} s"
    )
    segs = [stored[t.episode_id] for t in test]
    term = evaluate.termination_scores(library, test, segs, truth)
    print(f"\ntermination within +-{evaluate.TOLERANCE} steps on held-out trajectories (the paper: 93.7%):")
    print(f"  of the discovered segment ends: {term['discovered_ends']:.1%} of {term['discovered_n']}")
    if term["true_ends"] is None:
        print("  of the true subtask ends: not measurable (no canonical sequence of the true length)")
    else:
        print(f"  of the true subtask ends:       {term['true_ends']:.1%} of {term['true_n']}")
    # The other labelling of beta's positives, trained on the same segments, scored the same way.
    other = "end" if library.termination.config.positives == "after" else "after"
    config_other = dataclasses.replace(library.termination.config, positives=other)
    train_segs = [stored[t.episode_id] for t in train]
    beta_other = TerminationFunction(config_other, random_state=args.seed).fit(
        [library.scaler.states(t.observations) for t in train],
        Segments([s.boundaries for s in train_segs], [s.skills for s in train_segs], library.n_skills),
    )
    alt = evaluate.termination_scores(dataclasses.replace(library, termination=beta_other), test, segs, truth)
    true_alt = "-" if alt["true_ends"] is None else f"{alt['true_ends']:.1%}"
    print(
        f"  with positives={other!r} instead of {library.termination.config.positives!r}: "
        f"{alt['discovered_ends']:.1%} of the discovered ends, {true_alt} of the true ends"
    )

    table = evaluate.policy_table(library, references, train, test, segs, args.seed)
    print(
        f"\nTable I: one-step action MSE on held-out trajectories, {table['unit']} (mean +- std over steps)"
    )
    cols = list(next(iter(table["table"].values())))
    print(f"{'method':12s}" + "".join(f"{c:>18s}" for c in cols))
    for method, cells in table["table"].items():
        print(f"{method:12s}" + "".join(f"{cells[c][0]:8.2f} +- {cells[c][1]:6.2f}" for c in cols))
    print(f"LOKI-O / flat BC = {table['loki_o_over_flat_bc']:.2f} (the paper: 3.3)")

    names = evaluate.naming_agreement(library, stored, train, truth)
    print("\nskill names (majority true subtask of the skill's training steps):")
    for s in names["skills"]:
        print(
            f"  {s['id']}: {s['name']:18s} true majority {s['true_majority']!s:18s} "
            + ("ok" if s["agrees"] else "DIFFERENT")
        )
    print(f"names agree: {names['agree']} of {names['of']}")
    for task, seq in library.canonical_sequences.items():
        print(f"  {task}: {' -> '.join(library.skill_names[k] for k in seq)}")


if __name__ == "__main__":
    main()
