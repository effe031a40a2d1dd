"""Back ends: an episode's seed alone decides it, whichever back end and however many workers."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import minari
import numpy as np
import pytest

from loki_gym.backends import Backend, BackendError, WorkerDied
from loki_gym.cli import main
from loki_gym.data.generate import GenerateConfig, generate
from loki_gym.envs.skill_env import DEFAULT_LIBRARY
from loki_gym.players import fan_out

#: One worker (in this process), two local processes, Ray on a local instance of 2 CPUs.
BACKENDS = {
    "one worker": Backend(workers=1),
    "local, 2 workers": Backend(workers=2),
    "ray, 2 CPUs": Backend("ray", workers=2),
}
ORDERS = [["microwave"], ["kettle", "light switch"]]
SEEDS = [1_000_000 + i for i in range(3)]


def test_settings_are_checked_and_say_what_is_valid():
    with pytest.raises(ValueError, match="backend must be one of local, ray, got 'dask'"):
        Backend("dask")
    with pytest.raises(ValueError, match="workers must be an integer number of worker processes >= 1, got 0"):
        Backend(workers=0)
    with pytest.raises(ValueError, match="an address is for the ray back end, not the local one"):
        Backend(address="10.0.0.1:6379")


def test_a_bad_combination_is_a_usage_error_before_any_work(capsys):
    assert main(["generate", "--address", "10.0.0.1:6379", "--dataset-id", "loki/test-never-v0"]) == 2
    assert "loki generate: error: an address is for the ray back end" in capsys.readouterr().err


def test_ray_asked_for_but_missing_is_named_and_nothing_is_written(minari_root, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if not installed
    config = GenerateConfig(tasks=("microwave",), episodes=1, dataset_id="loki/test-no-ray-v0")
    missing = r'needs Ray, which is not installed: pip install "loki-gym\[ray\]"'
    with pytest.raises(BackendError, match=missing):
        generate(config, progress=False, backend=Backend("ray"))
    assert not minari.storage.get_dataset_path(config.dataset_id).exists()


@pytest.mark.sim
@pytest.mark.slow
def test_every_back_end_records_the_same_dataset_and_plays_the_same_episodes(minari_root):
    pytest.importorskip("ray", reason='the ray back end is an extra: pip install "loki-gym[ray]"')
    datasets, played = {}, {}
    for name, backend in BACKENDS.items():
        dataset_id = f"loki/test-backend-{len(datasets)}-v0"
        config = GenerateConfig(tasks=("light switch", "microwave"), episodes=3, dataset_id=dataset_id)
        generate(config, progress=False, backend=backend)
        episodes = list(minari.load_dataset(config.dataset_id).iterate_episodes())
        datasets[name] = [(e.observations["observation"], e.actions) for e in episodes]
        with backend.pool() as pool:
            played[name] = fan_out(pool, "skills", DEFAULT_LIBRARY, ORDERS, SEEDS)
    reference = datasets.pop("one worker")
    assert len(reference) == 6
    for episodes in datasets.values():
        assert len(episodes) == len(reference)
        for (obs, act), (ref_obs, ref_act) in zip(episodes, reference, strict=True):
            np.testing.assert_array_equal(obs, ref_obs)
            np.testing.assert_array_equal(act, ref_act)
    assert played["local, 2 workers"] == played["one worker"] == played["ray, 2 CPUs"]
    assert [len(runs) for runs in played["one worker"]] == [3, 3]


def test_an_unreachable_ray_cluster_is_named(minari_root):
    pytest.importorskip("ray", reason='the ray back end is an extra: pip install "loki-gym[ray]"')
    config = GenerateConfig(tasks=("microwave",), episodes=1, dataset_id="loki/test-no-cluster-v0")
    with pytest.raises(BackendError, match="no Ray cluster answers at 127.0.0.1:9: Connection refused"):
        generate(config, progress=False, backend=Backend("ray", address="127.0.0.1:9"))
    assert not minari.storage.get_dataset_path(config.dataset_id).exists()


@pytest.mark.parametrize("backend", [Backend(workers=2), Backend("ray", workers=2)], ids=["local", "ray"])
def test_a_worker_that_dies_is_named_and_its_results_are_not_used(backend):
    with backend.pool() as pool, pytest.raises(WorkerDied, match="worker .*died.*were not written"):
        list(pool.map(os._exit, [1, 1]))  # each worker ends itself mid-task


def test_a_killed_local_worker_is_named_by_its_pid_and_signal():
    with Backend(workers=2).pool() as pool, pytest.raises(WorkerDied) as died:
        list(pool.map(signal.raise_signal, [signal.SIGKILL]))
    named = r"worker process \d+ \(SIGKILL\) of the local back end died after 0 jobs had finished"
    assert re.search(named, str(died.value))


def test_a_worker_killed_before_the_jobs_are_handed_out_is_named():
    with Backend(workers=2).pool() as pool:
        list(pool.map(abs, [1, 2]))  # the workers are up
        victim = next(iter(pool._processes))
        os.kill(victim, signal.SIGKILL)
        for _ in range(100):  # the pool notices the loss on its own thread
            if pool._broken:
                break
            time.sleep(0.05)
        with pytest.raises(WorkerDied, match=rf"worker process {victim} \(SIGKILL\) .*died after 0 jobs"):
            list(pool.map(abs, [1, 2]))


_KILLED_PARENT = """
import sys, time
from functools import partial
from loki_gym.backends import Backend
from skills.parallel import fit_all

with Backend(workers=2).pool() as pool:
    pool.submit(time.sleep, 600)
    pool.submit(time.sleep, 600)
    if sys.argv[1] == "fits":
        fit_all({"a": partial(time.sleep, 600), "b": partial(time.sleep, 600)}, n_jobs=2)
    time.sleep(600)
"""


def _children(pid: int) -> set[int]:
    """Every live process whose parent is `pid`, read from /proc."""
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                found.add(int(entry))
    return found


def _alive(pids: set[int]) -> set[int]:
    return {pid for pid in pids if os.path.exists(f"/proc/{pid}") and _state(pid) != "Z"}


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("work", ["episodes", "fits"])
def test_workers_end_soon_after_their_command_is_killed(work):
    parent = subprocess.Popen([sys.executable, "-c", _KILLED_PARENT, work])
    try:
        wanted = 3 if work == "episodes" else 6  # workers and their resource trackers
        deadline = time.monotonic() + 120
        while len(children := _children(parent.pid)) < wanted and time.monotonic() < deadline:
            time.sleep(0.5)
        time.sleep(5)  # every worker started and at work
        children = _children(parent.pid)
        assert len(children) >= wanted, children
    finally:
        parent.kill()  # SIGKILL: the parent runs no clean-up of its own
        parent.wait()
    deadline = time.monotonic() + 15
    while _alive(children) and time.monotonic() < deadline:
        time.sleep(0.5)
    left = _alive(children)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"{len(left)} of {len(children)} child processes outlived their killed parent"


def test_sigterm_stops_the_ray_back_end_in_one_line_with_its_processes(minari_root):
    pytest.importorskip("ray", reason='the ray back end is an extra: pip install "loki-gym[ray]"')
    loki = Path(sys.executable).parent / "loki"
    generate = [str(loki), "generate", "--backend", "ray", "--workers", "2", "--episodes", "40"]
    generate += ["--task", "microwave", "--dataset-id", "loki/test-ray-stop-v0"]
    env = os.environ | {"PYTHONUNBUFFERED": "1", "MINARI_DATASETS_PATH": minari_root}
    child = subprocess.Popen(generate, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    seen = ""
    while "1/40" not in seen:  # the pool is up and has recorded an episode
        assert child.poll() is None, seen
        seen += child.stderr.read(1)
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=120)
    assert child.returncode == 143, seen + err
    assert (
        err.strip()
        .splitlines()[-1]
        .endswith("stopped by SIGTERM; finished outputs are kept, unfinished ones are not")
    )
    deadline = time.monotonic() + 20
    while _session_processes(child.pid) and time.monotonic() < deadline:
        time.sleep(1)
    assert _session_processes(child.pid) == []  # Ray's raylet, GCS and agents ended with it


def _session_processes(session: int) -> list[str]:
    listing = subprocess.run(["ps", "-eo", "sid=,stat=,args="], capture_output=True, text=True).stdout
    rows = (line.split(None, 2) for line in listing.splitlines())
    return [row[2] for row in rows if len(row) == 3 and int(row[0]) == session and not row[1].startswith("Z")]
