"""The `loki` command: every subcommand's success path, its main errors, and the exit codes."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from loki_gym.cli import build_parser, main


def test_help_and_version_answer_at_once(capsys):
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "loki_gym", "--help"], capture_output=True, text=True, check=True
    )
    assert "run" in result.stdout and "Exit status" in result.stdout
    assert time.perf_counter() - start < 10  # the simulator and torch are not imported
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith("loki-gym ")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--episodes", "0"], "argument --episodes: must be at least 1, got 0"),
        (["generate", "--dataset-id", "no-version"], "dataset id 'no-version' is not valid"),
        (["generate", "--task", "fridge"], "unknown task 'fridge'"),
        (["discover", "--test-fraction", "1"], "must be in [0, 1), got 1.0"),
        (["compose", "kettle,kettle"], "repeats a subtask"),
        (["play", "MKSH", "--episodes", "-1"], "must be at least 1"),
        (["view", "--episode", "x"], "'x' is not an integer"),
    ],
)
def test_usage_errors_exit_2_before_any_work(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["generate", "--seed", "-1"], "argument --seed: must be at least 0, got -1"),
        (["generate", "--seed", "4000000000"], "argument --seed: must be an integer in [0, 997800]"),
        (["generate", "--episodes", "100000000000"], "--episodes: must be an integer in [1, 249500]"),
        (["generate", "--action-noise", "nan"], "argument --action-noise: must be a finite number >= 0.0"),
        (["generate", "--perturb-start", "100000"], "--perturb-start: must be an integer in [0, 799]"),
        (["run", "--seed", "18446744073709551616"], "argument --seed: must be an integer in [0, 997800]"),
        (["run", "--address", "host:6379"], "an address is for the ray back end, not the local one"),
        (["discover", "--seed", "-3"], "argument --seed: must be an integer in [0, 4294967295], got -3"),
        (["play", "MKSH", "--perturb-start", "800"], "--perturb-start: must be an integer in [0, 799]"),
        (["play", "MKSH", "--seed", "-1"], "argument --seed: must be an integer in [0, 4294967295], got -1"),
        (["play", "MKSH", "--url", "rerun+http://127.0.0.1:9/proxy"], "--url is the viewer to --connect to"),
        (["compose", "kettle", "--connect", "--url", "ftp://x"], "argument --url: 'ftp://x' is not a rerun"),
        (["train", "--learning-rate", "-1"], "--learning-rate: must be a finite number in (0.0, 1.0]"),
        (["train", "--held-out", "35"], "argument --held-out: must be an integer number of tasks in [1, 34]"),
        (["train", "--net-arch", "0"], "argument --net-arch: must be 1 to 8 layer sizes"),
    ],
)
def test_settings_a_config_refuses_are_usage_errors_named_by_their_option(
    argv, message, tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.splitlines()[-1].startswith(f"loki {argv[0]}: error: ") and message in err.splitlines()[-1]
    assert not list(tmp_path.iterdir()), "a usage error wrote something"


def test_a_failing_command_exits_1_with_one_line_and_a_traceback_on_request(minari_root, capsys, monkeypatch):
    assert main(["discover", "--dataset-id", "loki/none-v0", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("loki discover: error: no Minari dataset 'loki/none-v0'") and err.count("\n") == 1
    from loki_gym.data.load import DatasetError

    with pytest.raises(DatasetError):
        main(["--debug", "discover", "--dataset-id", "loki/none-v0", "--quiet"])
    monkeypatch.setenv("LOKI_DEBUG", "1")
    with pytest.raises(DatasetError):
        main(["discover", "--dataset-id", "loki/none-v0", "--quiet"])


@pytest.mark.parametrize("command", [["generate", "--task", "kettle"], ["discover"], ["view"]])
def test_a_datasets_folder_that_is_a_file_is_named(command, tmp_path, monkeypatch, capsys):
    (tmp_path / "datasets").write_text("not a folder")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    monkeypatch.chdir(tmp_path)
    assert main([*command, "--quiet"] if command[0] != "view" else command) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "datasets folder" in err and "(MINARI_DATASETS_PATH)" in err
    assert "it is a file" in err and sorted(p.name for p in tmp_path.iterdir()) == ["datasets"]


def test_generate_writes_a_dataset_and_replaces_it_only_with_force(minari_root, capsys):
    argv = [
        "generate",
        "--dataset-id",
        "loki/test-cli-v0",
        "--task",
        "light switch",
        "--episodes",
        "1",
        "--quiet",
    ]
    assert main(argv) == 0
    assert "minari.load_dataset('loki/test-cli-v0')" in capsys.readouterr().out
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "dataset 'loki/test-cli-v0' exists at" in err and "or --force to replace it" in err
    assert main([*argv, "--force", "--task", "microwave"]) == 0
    from loki_gym.data.load import load_trajectories

    assert {t.task for t in load_trajectories("loki/test-cli-v0")} == {"light switch", "microwave"}


def test_discover_writes_an_output_folder(discovery_dataset, tmp_path, capsys):
    out = tmp_path / "discovery"
    assert main(["discover", "--dataset-id", discovery_dataset, "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "skills" in printed and f"the skill library is {out / 'library'}" in printed
    assert (out / "discovery.json").is_file()


def test_play_compose_and_view(tiny_discovery, discovery_dataset, tmp_path, capsys):
    library = str(tiny_discovery / "library")
    task = json.loads((tiny_discovery / "library" / "manifest.json").read_text())["tasks"][0]
    assert main(["play", task, "--library", library, "--perturb-start", "0"]) == 0
    assert "episode seed 0: done" in capsys.readouterr().out
    assert main(["play", "MKSH", "--library", library]) == 1
    assert "`loki compose` plays any order" in capsys.readouterr().err
    recording = tmp_path / "new" / "compose.rrd"  # --save makes its folder, as --out does
    assert main(["compose", task, "--library", library, "--save", str(recording)]) == 0
    assert recording.stat().st_size > 0 and f"rerun {recording}" in capsys.readouterr().out
    out = tmp_path / "view.rrd"
    view = ["view", "--dataset-id", discovery_dataset, "--save", str(out)]
    assert main([*view, "--discovery", str(tiny_discovery)]) == 0
    assert out.stat().st_size > 0 and "discovery signals from" in capsys.readouterr().out
    assert main(["view", "--dataset-id", discovery_dataset, "--episode", "99", "--save", str(out)]) == 1
    assert "episode 99 is not in" in capsys.readouterr().err


def test_connect_to_no_viewer_is_refused_before_playing(tiny_library, capsys):
    import socket

    with socket.socket() as free:  # a port nobody listens on once it is closed
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    play = ["compose", "light switch", "--library", str(tiny_library.path), "--connect", "--url", url]
    assert main(play) == 1
    assert f"no rerun viewer listens at {url}" in capsys.readouterr().err
    assert main([*play[:-1], "ftp://nowhere"]) == 2  # a usage error
    assert "is not a rerun viewer address" in capsys.readouterr().err


def test_connect_to_a_listener_that_is_no_viewer_is_refused_before_playing(tiny_library, capsys):
    import http.server
    import threading

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"rerun+http://127.0.0.1:{server.server_address[1]}/proxy"
        play = ["compose", "light switch", "--library", str(tiny_library.path), "--connect", "--url", url]
        assert main(play) == 1
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and f"what listens at {url} is not a rerun viewer" in error
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize(
    ("signum", "name", "code"), [(signal.SIGINT, "Ctrl-C", 130), (signal.SIGTERM, "SIGTERM", 143)]
)
def test_a_stopped_command_says_so_in_one_line(tiny_library, signum, name, code):
    loki = Path(sys.executable).parent / "loki"
    play = [str(loki), "compose", "light switch", "--library", str(tiny_library.path), "--episodes", "100000"]
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    # As in a terminal: a shell that started these tests in the background ignores Ctrl-C for
    # its children, and Python keeps an ignored SIGINT ignored.
    child = subprocess.Popen(
        play,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    while "program:" not in child.stdout.readline():  # playing now
        assert child.poll() is None
    child.send_signal(signum)
    _, err = child.communicate(timeout=120)
    assert child.returncode == code
    assert (
        err.strip().splitlines()[-1]
        == f"loki compose: stopped by {name}; finished outputs are kept, unfinished ones are not"
    )
    assert "Traceback" not in err


def test_play_with_a_high_level_policy(tiny_library, tmp_path, capsys):
    from stable_baselines3 import DQN

    from loki_gym.envs import SkillEnv
    from loki_gym.high_level.policy import HighLevelPolicy

    model = DQN(
        "MlpPolicy", SkillEnv(tiny_library, tasks_to_complete="random"), policy_kwargs={"net_arch": [8]}
    )
    HighLevelPolicy.from_dqn(model, tiny_library, []).save(tmp_path / "policy")
    play = ["play", "kettle,light switch", "--policy", str(tmp_path / "policy"), "--perturb-start", "0"]
    assert main([*play, "--library", str(tiny_library.path)]) == 0
    assert "high-level policy" in capsys.readouterr().out
    assert main(play) == 1  # the shipped library is not the one it chose skills of
    assert "trained over another skill library" in capsys.readouterr().err


def test_the_rerun_flags_are_rerun_s_own():
    import argparse

    import rerun as rr

    flags = [
        "--save",
        "x.rrd",
        "--connect",
        "--url",
        "rerun+http://h:1/proxy",
        "--serve",
        "--stdout",
        "--headless",
    ]
    theirs = argparse.ArgumentParser()
    rr.script_add_args(theirs)
    expected = vars(theirs.parse_args(flags))
    ours = vars(build_parser().parse_args(["play", "MKSH", *flags]))
    assert {k: ours[k] for k in expected} == expected


def test_loki_is_the_one_command_line():
    """Every entry point is a `loki` subcommand: no module of the package has one of its own."""
    package = Path(__file__).resolve().parent.parent / "loki_gym"
    own = [
        str(path.relative_to(package))
        for path in package.rglob("*.py")
        if 'if __name__ == "__main__"' in path.read_text() and path.name not in ("cli.py", "__main__.py")
    ]
    assert not own, f"{own} have a command line of their own"


def test_the_reference_page_documents_every_option():
    """docs/cli.md names every subcommand and each of its options."""
    from pathlib import Path

    page = (Path(__file__).resolve().parent.parent / "docs" / "cli.md").read_text()
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    missing = []
    for name, sub in commands.items():
        if f"`loki {name}" not in page:
            missing.append(name)
        for action in sub._actions:
            shown = [o for o in action.option_strings if o.startswith("--") and o != "--help"]
            if shown and not any(f"`{o}" in page for o in shown) and action.help != argparse.SUPPRESS:
                missing.append(f"{name} {shown[0]}")
    assert not missing, f"docs/cli.md does not document {missing}"
