"""`loki view`: one dataset episode in rerun, with the discovery's signals and segments."""

from __future__ import annotations

import argparse

from loki_gym.commands import options, recording

HELP = "one dataset episode in rerun: 3D replay, the paper's discovery figures, skill spans"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "view",
        help=HELP,
        description="Replay a dataset episode in the simulator and write a rerun recording with the "
        "3D kitchen, the true subtask spans and, from a discovery output, the discovered spans and the "
        "discovery signals (entropy, log-probs, change points, reconstruction error, PCA).",
    )
    options.add_dataset(parser)
    parser.add_argument("--episode", type=options.count(0), default=0, help="the episode id (default 0)")
    parser.add_argument(
        "--discovery",
        type=options.in_path,
        metavar="DIR",
        help="a `loki discover` output folder made from this dataset: adds its signals and segments",
    )
    recording.add_rerun(parser, "the recording to write (default out/view.rrd, unless streamed elsewhere)")
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.viz.dataset_view import record_episode

    if not (args.connect or args.serve or args.stdout or args.save):
        args.save = "out/view.rrd"
    counts = record_episode(args.dataset_id, args.episode, recording.recording(args), args.discovery)
    print(f"episode {args.episode} of {args.dataset_id}: {counts.get('poses', 0)} steps in 3D", end="")
    print(f", discovery signals from {args.discovery}" if args.discovery else "")
    if args.save:
        print(f"wrote {args.save}; open it with: rerun {args.save}")
    recording.teardown(args)
