"""The `loki` command (also `python -m loki_gym`): one subcommand per stage of the pipeline.

Exit status: 0 on success; 1 when a command fails, with a one-line message (the traceback
with `--debug` or `LOKI_DEBUG=1`); 2 for a usage error, found before any work starts. Only
the subcommand that runs imports the simulator and torch, so `loki --help` answers at once.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import sys
import time
from collections.abc import Iterator
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from loki_gym.backends import BACKENDS, Backend, BackendError
from loki_gym.checks import as_option
from loki_gym.defaults import (
    DEFAULT_DATASET_ID,
    DEFAULT_TASKS,
    EPISODE_STEPS,
    EPISODES_PER_TASK,
    EXPERT_ACTION_NOISE,
    PERTURB_ACTIONS,
    PERTURB_START,
    RUN_COMPOSITION_EPISODES,
    TASK_CODES,
    TEST_FRACTION,
)
from loki_gym.stopping import clean_stop
from loki_gym.worker import import_robotics_quietly
from skills.saving import remove_empty


class CommandError(Exception):
    """A command that cannot do what was asked; its message says what to do instead."""


class UsageError(Exception):
    """Settings the command cannot take together, found before any work (exit 2)."""


@contextlib.contextmanager
def _settings(args: argparse.Namespace) -> Iterator[None]:
    """Configs built in the block are the command's settings: a refusal is a usage error,
    named by the option that gave the setting."""
    try:
        yield
    except ValueError as error:
        raise UsageError(as_option(str(error), vars(args))) from None


# -- argument types: checked by argparse, so a bad value is a usage error before any work ---------


def _count(least: int, most: int | None = None):
    """An integer >= `least` (and <= `most`, if given)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if most is not None and not least <= value <= most:
            raise argparse.ArgumentTypeError(f"must be an integer in [{least}, {most}], got {value}")
        if value < least:
            raise argparse.ArgumentTypeError(f"must be at least {least}, got {value}")
        return value

    parse.__name__ = f"integer >= {least}"
    return parse


def _number(least: float, below: float | None = None):
    """A number >= `least` (and < `below`, if given)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if below is not None and not least <= value < below:
            raise argparse.ArgumentTypeError(f"must be in [{least:g}, {below:g}), got {value}")
        if value < least:
            raise argparse.ArgumentTypeError(f"must be >= {least:g}, got {value}")
        return value

    parse.__name__ = "number"
    return parse


def _dataset_id(text: str) -> str:
    import_robotics_quietly()
    from loki_gym.data.load import DatasetError, check_dataset_id

    try:
        return check_dataset_id(text)
    except DatasetError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _task(text: str) -> str:
    import_robotics_quietly()
    from loki_gym.kitchen import parse_task

    try:
        parse_task(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def add_backend_options(parser: argparse.ArgumentParser) -> None:
    """`--backend`, `--workers` and `--address`, for every command that fans episodes out."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the episodes run: local processes (default) or a Ray cluster "
        '(pip install "loki-gym[ray]"); the results are the same',
    )
    parser.add_argument(
        "--workers",
        type=_count(1),
        default=None,
        help="worker processes (default: one per core here; with ray, every CPU of the cluster)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: an existing cluster, e.g. HOST:6379 or auto (default RAY_ADDRESS, "
        "else a Ray instance on this machine)",
    )


def backend_from_options(args: argparse.Namespace) -> Backend:
    """The `Backend` that `add_backend_options`' parsed values name (ValueError if none)."""
    return Backend(args.backend, args.workers, args.address)


# -- subcommands --------------------------------------------------------------------------------


def _generate(args: argparse.Namespace) -> None:
    from loki_gym.data.generate import GenerateConfig, generate
    from loki_gym.data.load import dataset_path
    from loki_gym.experts.task import DemoConfig

    with _settings(args):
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
    existing = dataset_path(args.dataset_id)
    if (existing / "data").exists() and not args.force:
        raise CommandError(
            f"dataset {args.dataset_id!r} exists at {existing}; give another --dataset-id, or --force "
            "to replace it (a `loki run` made from it will notice and start again)"
        )
    start = time.perf_counter()
    summary = generate(config, progress=not args.quiet, backend=args.backend)
    for line in summary.lines():
        print(line)
    print(
        f"done in {time.perf_counter() - start:.0f} s; open it with minari.load_dataset({args.dataset_id!r})"
    )


def _discover(args: argparse.Namespace) -> None:
    from loki_gym.discovery import DiscoverConfig, discover

    start = time.perf_counter()
    with _settings(args):
        config = DiscoverConfig(
            dataset_id=args.dataset_id,
            seed=args.seed,
            test_fraction=args.test_fraction,
            train_per_task=args.train_per_task,
        )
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


def _play_or_compose(args: argparse.Namespace) -> None:
    import gymnasium as gym

    import loki_gym  # noqa: F401 - registers the env
    from loki_gym.envs.programs import canonical_program, compose_program, play, play_policy
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from skills.library import SkillLibrary

    library = SkillLibrary.load(args.library or DEFAULT_LIBRARY)
    policy = None
    if getattr(args, "policy", None):
        from loki_gym.high_level.policy import HighLevelPolicy

        policy = HighLevelPolicy.load(args.policy)
        policy.check_library(library)
    elif args.command == "play" and args.task not in library.canonical_sequences:
        raise CommandError(
            f"the library has canonical sequences for {', '.join(library.canonical_sequences)}, not "
            f"{args.task!r}; `loki compose` plays any order of subtasks"
        )
    kwargs = {"library": library, "perturb_start": args.perturb_start}
    if args.no_approach:
        kwargs["approach"] = None
    recording = _recording(args)
    if recording is not None:
        kwargs["rerun"] = recording
    task = args.task if args.command == "play" else args.subtasks
    env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=task, **kwargs)
    u = env.unwrapped
    print(f"library {u.library_path}")
    if policy is not None:
        max_skills = int(policy.settings.get("config", {}).get("max_skills", 8))
        print(f"high-level policy {args.policy}: up to {max_skills} skills an episode")
    elif args.command == "play":
        program = canonical_program(u, args.task)
    else:
        program = compose_program(u, u.tasks_to_complete)
    if policy is None:
        print(f"program: {' -> '.join(u.skill_names[k] for k in program)}")
    wins = kitchen_wins = 0
    for episode in range(args.episodes):
        if policy is None:
            result = play(env, program, seed=args.seed + episode)
        else:
            result = play_policy(env, policy.act, seed=args.seed + episode, max_skills=max_skills)
        wins += result.success
        kitchen_wins += result.kitchen_success
        for s in result.skills:
            own = "its subtask done" if s["name"] in s["within"] else "its subtask not done"
            approach = f" ({s['approach_steps']} approaching)" if s.get("approach_steps") else ""
            print(f"  {s['name']:18s} {s['steps']:4d} steps{approach}, ended by {s['ended_by']:11s} {own}")
        n = len(u.tasks_to_complete)
        print(
            f"episode seed {args.seed + episode}: done {len(result.completed)} of {n} "
            f"({', '.join(result.completed) or 'none'}), the kitchen counts {len(result.kitchen_completed)}; "
            f"{result.low_level_steps} low-level steps{' - success' if result.success else ''}"
        )
    if args.episodes > 1:
        print(f"success {wins}/{args.episodes} (the kitchen counts {kitchen_wins}/{args.episodes})")
    env.close()
    if args.save:
        print(f"rerun recording: {args.save} (open it with: rerun {args.save})")
    _rerun_teardown(args)


def _view(args: argparse.Namespace) -> None:
    from loki_gym.viz.dataset_view import record_episode

    if not (args.connect or args.serve or args.stdout or args.save):
        args.save = "out/view.rrd"
    counts = record_episode(args.dataset_id, args.episode, _recording(args), args.discovery)
    print(f"episode {args.episode} of {args.dataset_id}: {counts.get('poses', 0)} steps in 3D", end="")
    print(f", discovery signals from {args.discovery}" if args.discovery else "")
    if args.save:
        print(f"wrote {args.save}; open it with: rerun {args.save}")
    _rerun_teardown(args)


def _run(args: argparse.Namespace) -> None:
    start = time.perf_counter()
    from loki_gym.run import RunConfig, run

    with _settings(args):
        config = RunConfig(
            dataset_id=args.dataset_id,
            out=args.out,
            seed=args.seed,
            quick=args.quick,
            episodes=args.episodes,
            composition_episodes=args.composition_episodes,
            orders=args.orders,
            backend=args.backend,
        )
    results = run(config, progress=not args.quiet)
    print(
        f"done in {time.perf_counter() - start:.0f} s: report {results['outputs']['report']}, "
        f"results {results['outputs']['results']}, recording {results['outputs']['recording']}"
    )


# -- the parser -----------------------------------------------------------------------------------


class _DeprecatedAlias(argparse.Action):
    """An old spelling of an option: still accepted, with a warning naming the new one."""

    def __init__(self, *args, new: str, **kwargs):
        self.new = new
        super().__init__(*args, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"loki: {option_string} is now {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def _dataset_option(parser: argparse.ArgumentParser, old_spelling: bool = False) -> None:
    parser.add_argument(
        "--dataset-id",
        type=_dataset_id,
        default=DEFAULT_DATASET_ID,
        help=f"a Minari kitchen dataset id (default {DEFAULT_DATASET_ID}); MINARI_DATASETS_PATH "
        "says where datasets live",
    )
    if old_spelling:
        parser.add_argument(
            "--dataset",
            dest="dataset_id",
            type=_dataset_id,
            action=_DeprecatedAlias,
            new="--dataset-id",
            help=argparse.SUPPRESS,
        )


def _rerun_options(parser: argparse.ArgumentParser, save_help: str) -> None:
    """rerun's standard script flags (those of `rr.script_add_args`, which would import rerun
    for `--help`); a recording is made when one of them is given."""
    group = parser.add_argument_group("rerun", "where the recording goes (rerun's script flags)")
    group.add_argument("--save", metavar="FILE.rrd", help=save_help)
    group.add_argument("--connect", action="store_true", help="log to a running viewer (at --url)")
    group.add_argument("--url", help="the viewer to --connect to (default: rerun's own)")
    group.add_argument("--serve", action="store_true", help="serve it and open rerun's web viewer")
    group.add_argument("--stdout", action="store_true", help="log to standard output, for `rerun -`")
    group.add_argument("--headless", action="store_true", help="no viewer of its own (the default here)")


def _recording(args: argparse.Namespace):
    """What the rerun flags ask for: a .rrd path (written whole), a `RecordingStream`, or None."""
    if args.connect or args.serve or args.stdout:
        import rerun as rr

        from loki_gym.viz.recorder import APP_ID

        if args.connect:
            _check_viewer(args.url or VIEWER_URL)

        args.headless = True  # `rr.script_setup` spawns a viewer only without an output
        return rr.script_setup(args, APP_ID)
    if args.save and Path(args.save).suffix == ".rrd":  # made as every command's --out is
        folder = Path(args.save).resolve().parent
        args.made_folders = [p for p in (folder, *folder.parents) if not p.exists()]
        folder.mkdir(parents=True, exist_ok=True)
    return args.save


#: Where rerun's viewer listens by default (`rr.connect_grpc`'s default).
VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


def _viewer_address(url: str) -> tuple[str, int]:
    """The host and port of a rerun viewer's address (a UsageError if it is not one)."""
    from urllib.parse import urlsplit

    parts = urlsplit(url.removeprefix("rerun+"))
    try:
        host, port = parts.hostname, parts.port or 9876
    except ValueError:
        host = port = None
    if parts.scheme not in ("http", "https") or not host:
        raise UsageError(f"argument --url: {url!r} is not a rerun viewer address, such as {VIEWER_URL}")
    return host, port


def _check_viewer(url: str) -> None:
    """Refuse `--connect` to a viewer that does not listen: rerun would wait for it forever."""
    host, port = _viewer_address(url)
    try:
        socket.create_connection((host, port), timeout=3).close()
    except OSError as error:
        raise ValueError(
            f"no rerun viewer listens at {url} ({error.strerror or error}): start one with `rerun`, "
            "or use --save FILE.rrd or --serve"
        ) from None


def _rerun_teardown(args: argparse.Namespace) -> None:
    if args.serve:
        import rerun as rr

        print("serving the recording to the web viewer; Ctrl-C to stop")
        rr.script_teardown(args)


def _seed_option(parser: argparse.ArgumentParser, helptext: str) -> None:
    parser.add_argument("--seed", type=_count(0), default=0, help=helptext)


def _quiet_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _package_version() -> str:
    try:
        return version("loki-gym")
    except PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="loki",
        description="LOKI skill discovery on the Franka kitchen: demonstrations in, named skills out, "
        "run as the actions of a Gymnasium env.",
        epilog="Exit status: 0 success, 1 the command failed (LOKI_DEBUG=1 or --debug for the "
        "traceback), 2 usage error.",
    )
    parser.add_argument("--version", action="version", version=f"loki-gym {_package_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback when a command fails")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser(
        "run",
        help="the whole method end to end: data, skills, policies, evaluation, report (20-40 min)",
        description="Generate (or reuse) demonstrations, discover skills, train beta and the policies, "
        "evaluate on held-out data and in closed loop, and write a report, results.json, figures and a "
        "rerun recording. Finished stages are reused when their inputs are unchanged. 20 to 40 minutes "
        "on 2 cores; --quick about 3.",
    )
    _dataset_option(run, old_spelling=True)
    run.add_argument(
        "--out", default="out/run", help="output folder: new, empty or an earlier run's (default out/run)"
    )
    _seed_option(run, "seeds the split, every model and the evaluation (default 0)")
    run.add_argument(
        "--quick",
        action="store_true",
        help="a small run (6 episodes per task, short training): about 3 minutes",
    )
    run.add_argument(
        "--episodes", type=_count(1), default=10, help="closed-loop episodes per task (default 10)"
    )
    run.add_argument(
        "--composition-episodes",
        type=_count(1),
        default=RUN_COMPOSITION_EPISODES,
        help=f"episodes per hand-over cell and per random unseen order (default {RUN_COMPOSITION_EPISODES})",
    )
    run.add_argument("--orders", type=_count(1), default=20, help="random unseen orders drawn (default 20)")
    add_backend_options(run)
    _quiet_option(run)
    run.set_defaults(func=_run)

    gen = sub.add_parser(
        "generate",
        help="scripted demonstrations -> a Minari dataset (~5 min for the default 150)",
        description="Run the scripted experts in FrankaKitchen-v1 and write a Minari dataset "
        "(MINARI_DATASETS_PATH chooses where). About 2 s per episode on 2 cores.",
    )
    gen.add_argument(
        "--task",
        action="append",
        metavar="T",
        type=_task,
        help=f"a code ({', '.join(TASK_CODES)}) or a comma-separated subtask order; repeat for more "
        f"(default: {' '.join(DEFAULT_TASKS)})",
    )
    gen.add_argument(
        "--episodes",
        type=_count(1),
        default=EPISODES_PER_TASK,
        help=f"episodes per task (default {EPISODES_PER_TASK})",
    )
    _seed_option(gen, "base seed of the episodes' resets (default 0)")
    _dataset_option(gen)
    gen.add_argument("--force", action="store_true", help="replace the dataset if it exists")
    gen.add_argument(
        "--perturb-start",
        type=_count(0, EPISODE_STEPS - 1),
        default=PERTURB_START,
        metavar="N",
        help=f"N random actions before the expert starts (default {PERTURB_START})",
    )
    gen.add_argument(
        "--perturb-actions",
        type=_number(0),
        default=PERTURB_ACTIONS,
        metavar="SIGMA",
        help="noise on the executed action only; the recorded action stays the expert's "
        f"(default {PERTURB_ACTIONS})",
    )
    gen.add_argument(
        "--action-noise",
        type=_number(0),
        default=EXPERT_ACTION_NOISE,
        metavar="SIGMA",
        help=f"noise on the expert's actions, recorded as executed (default {EXPERT_ACTION_NOISE})",
    )
    gen.add_argument("--keep-failures", action="store_true", help="keep failed episodes, marked failed")
    add_backend_options(gen)
    _quiet_option(gen)
    gen.set_defaults(func=_generate)

    dis = sub.add_parser(
        "discover",
        help="stages 1-3: demonstrations -> a skill library (8-14 min on 2 cores)",
        description="Fit LOKI's skill discovery and stage 3 (termination, policies) on a kitchen "
        "dataset (a held-out share of each task is only segmented, not fitted) and write an output "
        "folder: library/ (the skill library SkillEnv runs), references/ (LOKI-E, flat BC, the "
        "paper's policy), segments.json and signals.npz (every episode's segments and discovery signals).",
    )
    _dataset_option(dis)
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
    _seed_option(dis, "seeds the split and every model (default 0)")
    dis.add_argument(
        "--test-fraction",
        type=_number(0, below=1),
        default=TEST_FRACTION,
        help=f"share of each task's episodes held out from fitting (default {TEST_FRACTION}; 0 fits on all)",
    )
    dis.add_argument(
        "--train-per-task",
        type=_count(1),
        default=None,
        metavar="N",
        help="fit on at most N of each task's training episodes, the first by episode id (default: all)",
    )
    _quiet_option(dis)
    dis.set_defaults(func=_discover)

    for name, helptext in (
        ("play", "canonical playback of a task's skill sequence in SkillEnv"),
        ("compose", "play an order of subtasks, named, through the library's skills"),
    ):
        cmd = sub.add_parser(name, help=helptext, description=helptext)
        if name == "play":
            cmd.add_argument(
                "task",
                help="a task the library was made from (MKSH, MBTH, MSSH for the shipped one); with "
                '--policy, any task: a code or comma-separated subtasks, e.g. "kettle,microwave"',
            )
            cmd.add_argument(
                "--policy",
                metavar="DIR",
                help="a high-level policy folder (python -m loki_gym.high_level.train): it picks the skills",
            )
        else:
            cmd.add_argument(
                "subtasks", type=_task, help='comma-separated subtask names, e.g. "kettle,microwave"'
            )
        cmd.add_argument("--library", help="skill-library folder (default: the one shipped with loki-gym)")
        cmd.add_argument("--episodes", type=_count(1), default=1, help="episodes to play (default 1)")
        _seed_option(cmd, "reset seed of the first episode (default 0)")
        cmd.add_argument(
            "--perturb-start",
            type=_count(0, EPISODE_STEPS - 1),
            default=8,
            metavar="N",
            help="random actions first (default 8)",
        )
        cmd.add_argument(
            "--no-approach",
            action="store_true",
            help="run each skill from wherever the arm is (no approach to its demonstrated starts)",
        )
        _rerun_options(cmd, "record the episodes to this .rrd file")
        cmd.add_argument(
            "--rerun", dest="save", action=_DeprecatedAlias, new="--save", help=argparse.SUPPRESS
        )
        cmd.set_defaults(func=_play_or_compose)

    view = sub.add_parser(
        "view",
        help="one dataset episode in rerun: 3D replay, the paper's discovery figures, skill spans",
        description="Replay a dataset episode in the simulator and write a rerun recording with the "
        "3D kitchen, the true subtask spans and, from a discovery output, the discovered spans and the "
        "discovery signals (entropy, log-probs, change points, reconstruction error, PCA).",
    )
    _dataset_option(view)
    view.add_argument("--episode", type=_count(0), default=0, help="the episode id (default 0)")
    view.add_argument(
        "--discovery",
        metavar="DIR",
        help="a `loki discover` output folder made from this dataset: adds its signals and segments",
    )
    _rerun_options(view, "the recording to write (default out/view.rrd, unless streamed elsewhere)")
    view.add_argument("--out", dest="save", action=_DeprecatedAlias, new="--save", help=argparse.SUPPRESS)
    view.set_defaults(func=_view)
    for command in sub.choices.values():  # a usage error found later prints the usage too
        command.set_defaults(usage=command.format_usage)
    return parser


def _usage_error(args: argparse.Namespace, error: UsageError) -> int:
    """Report a usage error as argparse does (the usage, then one line) and return 2."""
    sys.stderr.write(args.usage())
    print(f"loki {args.command}: error: {error}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = args.debug or os.environ.get("LOKI_DEBUG", "") not in ("", "0")
    try:
        if getattr(args, "url", None):
            if not args.connect:
                raise UsageError("--url is the viewer to --connect to; give --connect too")
            _viewer_address(args.url)
        if hasattr(args, "backend"):
            with _settings(args):
                args.backend = backend_from_options(args)
    except UsageError as error:
        return _usage_error(args, error)
    import_robotics_quietly()
    from gymnasium.error import Error as GymnasiumError

    from loki_gym.data.generate import GenerationError

    try:
        with clean_stop(f"loki {args.command}"):
            args.func(args)
    except UsageError as error:
        if debug:
            raise
        return _usage_error(args, error)
    except (CommandError, ValueError, OSError, GenerationError, GymnasiumError, BackendError) as error:
        if debug:
            raise
        print(f"loki {args.command}: error: {error}", file=sys.stderr)
        return 1
    finally:
        remove_empty(getattr(args, "made_folders", []))  # a recording that was not written
    return 0


if __name__ == "__main__":
    sys.exit(main())
