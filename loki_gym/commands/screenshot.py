"""`loki screenshot RECORDING OUT`: a PNG of a recording in rerun's web viewer."""

from __future__ import annotations

import argparse

from loki_gym.commands import options

HELP = "a PNG of a .rrd recording in rerun's web viewer (headless chromium)"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser("screenshot", help=HELP, description=HELP)
    parser.add_argument("recording", type=options.in_path, help="a .rrd file")
    parser.add_argument("out", type=options.out_path, help="the PNG to write")
    parser.add_argument(
        "--wait", type=options.number(0), default=45.0, help="seconds to let the viewer draw (default 45)"
    )
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.viz.screenshot import screenshot

    print(f"wrote {screenshot(args.recording, args.out, args.wait)}")
