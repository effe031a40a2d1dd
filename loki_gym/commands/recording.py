"""Where a command's rerun recording goes: rerun's own script flags, as its examples take them."""

from __future__ import annotations

import argparse
import socket
from pathlib import Path

from loki_gym.commands.options import UsageError
from loki_gym.writing import check_path_length, make_folders

#: Where rerun's viewer listens by default (`rr.connect_grpc`'s default).
VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


def add_rerun(parser: argparse.ArgumentParser, save_help: str) -> None:
    """rerun's standard script flags (those of `rr.script_add_args`, which would import rerun
    for `--help`); a recording is made when one of them is given."""
    group = parser.add_argument_group("rerun", "where the recording goes (rerun's script flags)")
    group.add_argument("--save", metavar="FILE.rrd", type=recording_file, help=save_help)
    group.add_argument("--connect", action="store_true", help="log to a running viewer (at --url)")
    group.add_argument("--url", help="the viewer to --connect to (default: rerun's own)")
    group.add_argument("--serve", action="store_true", help="serve it and open rerun's web viewer")
    group.add_argument("--stdout", action="store_true", help="log to standard output, for `rerun -`")
    group.add_argument("--headless", action="store_true", help="no viewer of its own (the default here)")


def recording_file(text: str) -> str:
    """A path for `--save`: it must end in .rrd and be writable as a recording (checked again
    when written), so that a bad one is a usage error before any work."""
    from loki_gym.viz.recorder import check_recording_path

    if Path(text).suffix != ".rrd":
        raise argparse.ArgumentTypeError(f"{text!r} does not end in .rrd; give a file such as episode.rrd")
    try:
        check_path_length(text)
        if Path(text).parent.exists():
            check_recording_path(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def check_rerun(args: argparse.Namespace) -> None:
    """The usage errors of the rerun flags, before any work."""
    if getattr(args, "url", None):
        if not args.connect:
            raise UsageError("--url is the viewer to --connect to; give --connect too")
        viewer_address(args.url)


def recording(args: argparse.Namespace):
    """What the rerun flags ask for: a .rrd path (written whole), a `RecordingStream`, or None.
    The folder of `--save` is made, as every command's `--out` is (`args.made_folders`: what
    to remove again if the command fails)."""
    if args.connect or args.serve or args.stdout:
        import rerun as rr

        from loki_gym.viz.recorder import APP_ID

        if args.connect:
            _check_viewer(args.url or VIEWER_URL)
        args.headless = True  # `rr.script_setup` spawns a viewer only without an output
        return rr.script_setup(args, APP_ID)
    if args.save and Path(args.save).suffix == ".rrd":
        args.made_folders = make_folders(Path(args.save).resolve().parent)
    return args.save


def viewer_address(url: str) -> tuple[str, int]:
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


#: The start of an HTTP/2 connection, and an empty SETTINGS frame: a gRPC server (as rerun's
#: viewer is) answers with a SETTINGS frame of its own.
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
SETTINGS_FRAME = 4


def _check_viewer(url: str) -> None:
    """Refuse `--connect` to a viewer that does not listen (rerun would wait for it forever)
    or to a listener that is not one (rerun would fail after the work)."""
    host, port = viewer_address(url)
    try:
        with socket.create_connection((host, port), timeout=3) as connection:
            connection.sendall(HTTP2_PREFACE)
            answer = connection.recv(9)
    except OSError as error:
        raise ValueError(
            f"no rerun viewer listens at {url} ({error.strerror or error}): start one with `rerun`, "
            "or use --save FILE.rrd or --serve"
        ) from None
    if len(answer) < 4 or answer[3] != SETTINGS_FRAME:
        raise ValueError(
            f"what listens at {url} is not a rerun viewer (it does not answer gRPC); give the address "
            "`rerun` prints, or use --save FILE.rrd or --serve"
        )


def teardown(args: argparse.Namespace) -> None:
    """Keep serving a `--serve` recording until Ctrl-C; say where a saved one is."""
    if args.serve:
        import rerun as rr

        print("serving the recording to the web viewer; Ctrl-C to stop")
        rr.script_teardown(args)
