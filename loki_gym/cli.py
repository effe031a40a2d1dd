"""The `loki` command: one subcommand per stage of the pipeline."""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time

# gymnasium-robotics prints a notice about its Adroit envs to stderr when first imported; it
# has nothing to do with the kitchen, so the `loki` command keeps it out of its output.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401

from loki_gym.data.generate import DEFAULT_DATASET_ID, DEFAULT_TASKS, GenerateConfig, generate
from loki_gym.data.load import DatasetError
from loki_gym.discovery import DiscoverConfig
from loki_gym.experts.task import DemoConfig
from loki_gym.kitchen import TASK_CODES
from skills.library import LibraryError


def _generate(args: argparse.Namespace) -> int:
    config = GenerateConfig(
        tasks=tuple(args.task) if args.task else DEFAULT_TASKS,
        episodes=args.episodes,
        seed=args.seed,
        dataset_id=args.dataset_id,
        keep_failures=args.keep_failures,
        demo=DemoConfig(
            perturb_start=args.perturb_start,
            perturb_actions=args.perturb_actions,
            action_noise=args.action_noise,
        ),
    )
    start = time.perf_counter()
    summary = generate(config, progress=not args.quiet)
    for line in summary.lines():
        print(line)
    elapsed = time.perf_counter() - start
    print(f"done in {elapsed:.0f} s; open it with minari.load_dataset({args.dataset_id!r})")
    return 0


def _discover(args: argparse.Namespace) -> int:
    from loki_gym.discovery import discover

    start = time.perf_counter()
    config = DiscoverConfig(dataset_id=args.dataset_id, seed=args.seed, test_fraction=args.test_fraction)
    model, segments, library = discover(config, args.out, progress=not args.quiet, force=args.force)
    n_test = sum(v["split"] == "test" for v in segments.values())
    print(
        f"discovered {library.n_skills} skills ({len(model.intrinsic_skills_)} shared across tasks) "
        f"from {len(segments) - n_test} episodes; {n_test} held out"
    )
    for k, name in enumerate(library.skill_names):
        print(f"  skill {k}: {name}")
    for task, seq in library.canonical_sequences.items():
        print(f"  {task}: {' -> '.join(library.skill_names[k] for k in seq)}")
    print(f"wrote {args.out} in {time.perf_counter() - start:.0f} s: the skill library is {library.path}")
    return 0


def _play_or_compose(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from loki_gym.envs.programs import canonical_program, compose_program, play

    kwargs = {"perturb_start": args.perturb_start}
    if args.no_approach:
        kwargs["approach"] = None
    if args.library:
        kwargs["library"] = args.library
    if args.rerun:
        kwargs["rerun"] = args.rerun
    if args.command == "play":
        env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=args.task, **kwargs)
        program = canonical_program(env.unwrapped, args.task)
    else:
        env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=args.subtasks, **kwargs)
        program = compose_program(env.unwrapped, env.unwrapped.tasks_to_complete)
    names = env.unwrapped.skill_names
    print(f"library {env.unwrapped.library_path}")
    print(f"program: {' -> '.join(names[k] for k in program)}")
    wins = 0
    for episode in range(args.episodes):
        result = play(env, program, seed=args.seed + episode)
        wins += result.success
        for s in result.skills:
            done = ", ".join(s["completed"]) or "nothing"
            approach = f" ({s['approach_steps']} approaching)" if s.get("approach_steps") else ""
            print(
                f"  {s['name']:18s} {s['steps']:4d} steps{approach}, ended by {s['ended_by']:11s} "
                f"completed {done}"
            )
        print(
            f"episode seed {args.seed + episode}: completed {len(result.completed)} of "
            f"{len(env.unwrapped.tasks_to_complete)} ({', '.join(result.completed) or 'none'}) "
            f"in {result.low_level_steps} low-level steps{' - success' if result.success else ''}"
        )
    if args.episodes > 1:
        print(f"success {wins}/{args.episodes}")
    env.close()
    if args.rerun:
        print(
            f"rerun recording: {args.rerun}"
            + (f" (open it with: rerun {args.rerun})" if args.rerun != "viewer" else "")
        )
    return 0


def _view(args: argparse.Namespace) -> int:
    from loki_gym.viz.dataset_view import record_episode

    counts = record_episode(args.dataset_id, args.episode, args.out, args.discovery)
    print(f"episode {args.episode} of {args.dataset_id}: {counts.get('poses', 0)} steps in 3D", end="")
    print(f", discovery signals from {args.discovery}" if args.discovery else "")
    print(f"wrote {args.out}; open it with: rerun {args.out}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from loki_gym.run import RunConfig, run

    config = RunConfig(
        dataset_id=args.dataset_id,
        out=args.out,
        seed=args.seed,
        quick=args.quick,
        episodes=args.episodes,
        composition_episodes=args.composition_episodes,
        orders=args.orders,
    )
    results = run(config, progress=not args.quiet)
    print(
        f"done in {results['wall_seconds']:.0f} s: report {results['outputs']['report']}, "
        f"results {results['outputs']['results']}, recording {results['outputs']['recording']}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="loki", description="LOKI skill discovery on the Franka kitchen.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser(
        "run",
        help="the whole method end to end: data, skills, policies, evaluation, report",
        description="Generate (or reuse) demonstrations, discover skills, train beta and the policies, "
        "evaluate on held-out data and in closed loop, and write a report, results.json, figures and a "
        "rerun recording. Finished stages are reused when their inputs are unchanged.",
    )
    run.add_argument("--dataset", dest="dataset_id", default=DEFAULT_DATASET_ID, help="any Minari kitchen id")
    run.add_argument("--out", default="out/run")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--quick", action="store_true", help="a small run in about a minute")
    run.add_argument("--episodes", type=int, default=10, help="closed-loop episodes per task (default 10)")
    run.add_argument(
        "--composition-episodes",
        type=int,
        default=3,
        help="episodes per hand-over cell and per random unseen order (default 3)",
    )
    run.add_argument("--orders", type=int, default=20, help="random unseen orders drawn (default 20)")
    run.add_argument("--quiet", action="store_true")
    run.set_defaults(func=_run)
    gen = sub.add_parser(
        "generate",
        help="scripted demonstrations -> a Minari dataset",
        description="Run the scripted experts in FrankaKitchen-v1 and write a Minari dataset "
        "(MINARI_DATASETS_PATH chooses where).",
    )
    gen.add_argument(
        "--task",
        action="append",
        metavar="T",
        help=f"a code ({', '.join(TASK_CODES)}) or a comma-separated subtask order; repeat for more "
        f"(default: {' '.join(DEFAULT_TASKS)})",
    )
    gen.add_argument(
        "--episodes",
        type=int,
        default=GenerateConfig.episodes,
        help=f"episodes per task (default {GenerateConfig.episodes})",
    )
    gen.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    gen.add_argument("--dataset-id", default=DEFAULT_DATASET_ID, help=f"default {DEFAULT_DATASET_ID}")
    demo = GenerateConfig().demo
    gen.add_argument(
        "--perturb-start", type=int, default=demo.perturb_start, metavar="N", help="N random actions first"
    )
    gen.add_argument(
        "--perturb-actions",
        type=float,
        default=demo.perturb_actions,
        metavar="SIGMA",
        help="noise on the executed action only; the recorded action stays the expert's",
    )
    gen.add_argument("--action-noise", type=float, default=DemoConfig.action_noise, metavar="SIGMA")
    gen.add_argument("--keep-failures", action="store_true", help="keep failed episodes, marked failed")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=_generate)
    dis = sub.add_parser(
        "discover",
        help="stages 1-3: demonstrations -> a skill library",
        description="Fit LOKI's skill discovery and stage 3 (termination, policies) on a kitchen "
        "dataset (a held-out third of each task is only segmented, not fitted) and write an output "
        "folder: library/ (the skill library SkillEnv runs), references/ (LOKI-E, flat BC, the "
        "paper's policy), segments.json and signals.npz (every episode's segments and discovery signals).",
    )
    dis.add_argument("--dataset-id", default=DEFAULT_DATASET_ID)
    dis.add_argument(
        "--out",
        default="out/discovery",
        help="output folder: new, empty or an earlier output, which it replaces (default out/discovery)",
    )
    dis.add_argument(
        "--force",
        action="store_true",
        help="replace --out even if it is not a discovery output (never the working directory)",
    )
    dis.add_argument("--seed", type=int, default=0)
    dis.add_argument(
        "--test-fraction",
        type=float,
        default=DiscoverConfig.test_fraction,
        help="share of each task's episodes held out from fitting (default 1/3; 0 fits on all)",
    )
    dis.add_argument("--quiet", action="store_true")
    dis.set_defaults(func=_discover)
    for name, helptext in (
        ("play", "canonical playback of a task's skill sequence in SkillEnv"),
        ("compose", "play an order of subtasks, named, through the library's skills"),
    ):
        cmd = sub.add_parser(name, help=helptext, description=helptext)
        if name == "play":
            cmd.add_argument("task", help="a task the library was made from (MKSH, MBTH, MSSH by default)")
        else:
            cmd.add_argument("subtasks", help='comma-separated subtask names, e.g. "kettle,microwave"')
        cmd.add_argument("--library", help="skill-library folder (default: the one shipped with loki-gym)")
        cmd.add_argument("--episodes", type=int, default=1)
        cmd.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
        cmd.add_argument("--perturb-start", type=int, default=8, metavar="N", help="random actions first")
        cmd.add_argument(
            "--no-approach",
            action="store_true",
            help="run each skill from wherever the arm is (no approach to its demonstrated starts)",
        )
        cmd.add_argument(
            "--rerun", metavar="FILE.rrd", help="record to a rerun file (or 'viewer' for a live one)"
        )
        cmd.set_defaults(func=_play_or_compose)
    view = sub.add_parser(
        "view",
        help="one dataset episode in rerun: 3D replay, the paper's discovery figures, skill spans",
        description="Replay a dataset episode in the simulator and write a rerun recording with the "
        "3D kitchen, the true subtask spans and, from a skill library, the discovered spans and the "
        "discovery signals (entropy, log-probs, change points, reconstruction error, PCA).",
    )
    view.add_argument("--dataset-id", default=DEFAULT_DATASET_ID)
    view.add_argument("--episode", type=int, default=0)
    view.add_argument(
        "--discovery",
        metavar="DIR",
        help="a `loki discover` output folder made from this dataset: adds its signals and segments",
    )
    view.add_argument("--out", default="out/view.rrd", help="recording to write (default out/view.rrd)")
    view.set_defaults(func=_view)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, DatasetError, LibraryError, RuntimeError) as error:
        print(f"loki {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
