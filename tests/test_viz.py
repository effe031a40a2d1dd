"""Rerun recordings, checked with the real `rerun rrd verify` and `rerun rrd print`."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import loki_gym  # noqa: F401
from loki_gym.envs import SkillEnv, make_skill_env
from loki_gym.viz.dataset_view import record_episode
from loki_gym.viz.record_rerun import RecordRerun

TASK = ["light switch", "slide cabinet"]


def rerun_cli() -> str:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def rows_by_entity(path: Path) -> Counter:
    """(entity, archetype) -> rows logged, from `rerun rrd print`, after `rerun rrd verify`."""
    subprocess.run([rerun_cli(), "rrd", "verify", str(path)], check=True, capture_output=True)
    out = subprocess.run([rerun_cli(), "rrd", "print", str(path)], check=True, capture_output=True, text=True)
    rows: Counter = Counter()
    for line in out.stdout.splitlines():
        m = re.search(r"with (\d+) rows .* - (\S+) - data columns: \[(\w+):", line)
        if m:
            rows[(m.group(2), m.group(3))] += int(m.group(1))
    return rows


def recorded(library, target, **settings) -> gym.Env:
    """SkillEnv on `TASK` recorded to `target`, as `gym.make(..., rerun=target)` makes it."""
    return make_skill_env(library=library, tasks_to_complete=TASK, rerun=target, **settings)


def test_the_recording_wrapper_needs_a_traced_env_and_leaves_the_episodes_alone(tiny_library, tmp_path):
    """`RecordRerun` refuses an env that reports no low-level steps; a recorded env plays the
    same episodes, observations and infos as a bare one."""
    bare = SkillEnv(tiny_library, tasks_to_complete=TASK, max_skill_steps=6)
    with pytest.raises(ValueError, match=r"make the env with trace=True"):
        RecordRerun(bare, str(tmp_path / "x.rrd"))
    env = recorded(tiny_library, str(tmp_path / "x.rrd"), max_skill_steps=6)
    assert isinstance(env, RecordRerun) and env.unwrapped.trace
    plain_obs, _ = bare.reset(seed=3)
    obs, _ = env.reset(seed=3)
    assert np.array_equal(obs, plain_obs)
    for k in (0, 1):
        plain, out = bare.step(k), env.step(k)
        assert np.array_equal(plain[0], out[0]) and plain[1:4] == out[1:4]
        trace = out[4].pop("low_level")
        assert len(trace["qpos"]) == len(trace["beta"]) == plain[4]["low_level_steps"]
        assert out[4] == plain[4]
    env.close()
    bare.close()


def test_skill_env_recording(tiny_library, tmp_path):
    rrd = tmp_path / "episode.rrd"
    env = recorded(tiny_library, str(rrd), max_skill_steps=6)
    env.reset(seed=0)
    infos = [env.step(k)[4] for k in (0, 1)]
    env.close()
    steps = sum(i["low_level_steps"] for i in infos)
    policy_steps = steps - sum(i["approach_steps"] for i in infos)  # beta is not asked while approaching
    rows = rows_by_entity(rrd)
    link7 = [e for e, a in rows if "panda0_link7" in e and "geom" not in e and a == "Transform3D"]
    assert len(link7) == 1 and rows[(link7[0], "Transform3D")] == steps + 1  # the start, then every step
    assert rows[("/signals/beta", "Scalars")] == policy_steps
    assert rows[("/signals/threshold", "Scalars")] == policy_steps
    assert sum(n for (e, a), n in rows.items() if e.startswith("/timeline/") and a == "Scalars") == steps
    assert rows[("/log", "TextLog")] >= 3  # episode start and two skills
    assert sum(1 for e, a in rows if a == "Mesh3D") > 20  # the kitchen's meshes
    assert sum(1 for e, a in rows if e.startswith("/world/ee_path/")) == 2  # one path per skill


def test_a_second_recording_of_one_file_is_refused_and_the_first_stays_whole(tiny_library, tmp_path):
    rrd = tmp_path / "same.rrd"
    first = recorded(tiny_library, str(rrd), max_skill_steps=6)
    first.reset(seed=0)
    with pytest.raises(ValueError, match="this process is writing it already"):
        recorded(tiny_library, str(rrd))
    other = f"from loki_gym.viz.recorder import KitchenRecorder; KitchenRecorder.open({str(rrd)!r})"
    done = subprocess.run([sys.executable, "-c", other], capture_output=True, text=True)
    assert done.returncode != 0 and "another process is writing it now" in done.stderr
    first.step(0)
    first.close()  # still has its staging file to move into place
    assert rows_by_entity(rrd)[("/log", "TextLog")] >= 2
    again = recorded(tiny_library, str(rrd))  # free once closed
    again.close()


def test_a_recording_needs_its_folder_to_exist_and_a_place_it_can_write(tiny_library, tmp_path):
    missing = tmp_path / "no" / "such" / "x.rrd"
    with pytest.raises(ValueError, match=r"x.rrd: the folder .*/no/such does not exist; make it first"):
        recorded(tiny_library, str(missing))
    assert not (tmp_path / "no").exists()
    with pytest.raises(ValueError, match=r"/proc/x.rrd: is inside the system folder /proc"):
        recorded(tiny_library, "/proc/x.rrd")


def test_a_recording_the_disk_could_not_take_is_named_and_not_kept(tiny_library, tmp_path, monkeypatch):
    import rerun as rr

    def file_writer_stopped(self, **kwargs):
        raise RuntimeError("File-writer thread shut down prematurely")  # what rerun says on a full disk

    rrd = tmp_path / "full.rrd"
    env = recorded(tiny_library, str(rrd), max_skill_steps=6)
    env.reset(seed=0)
    monkeypatch.setattr(rr.RecordingStream, "flush", file_writer_stopped)
    with pytest.raises(
        OSError, match=r"full.rrd: the recording could not be written whole .* is the disk full"
    ):
        env.close()
    assert list(tmp_path.iterdir()) == []  # no staging file left to keep the disk full


def test_dataset_episode_view(discovery_dataset, tiny_discovery, tmp_path):
    rrd = tmp_path / "view.rrd"
    counts = record_episode(discovery_dataset, 0, rrd, tiny_discovery)
    rows = rows_by_entity(rrd)
    n = counts["spans/true"]
    assert counts["poses"] == n + 1
    assert rows[("/macro/entropy", "Scalars")] == n and rows[("/micro/error", "Scalars")] == n
    assert sum(v for (e, a), v in rows.items() if e.startswith("/spans/true/") and a == "Scalars") == n
    assert sum(v for (e, a), v in rows.items() if e.startswith("/spans/discovered/") and a == "Scalars") == n
    with np.load(tiny_discovery / "signals.npz", allow_pickle=False) as signals:
        change_points = len(signals["0/macro_boundaries"])
    assert rows.get(("/macro/change_points", "Scalars"), 0) == change_points
    assert any(e.startswith("/pca/segments/") for e, _ in rows) and ("/pca/centres", "Points2D") in rows


def test_dataset_view_refuses_the_output_of_another_dataset(small_dataset, tiny_discovery, tmp_path):
    with pytest.raises(ValueError, match="was made from 'loki/test-discovery-v0', not 'loki/test-small-v0'"):
        record_episode(small_dataset, 0, tmp_path / "view.rrd", tiny_discovery)
    assert not (tmp_path / "view.rrd").exists()


@pytest.mark.skipif(
    __import__("loki_gym.viz.screenshot", fromlist=["find_browser"]).find_browser() is None
    or importlib.util.find_spec("websocket") is None,
    reason="needs a Chromium on the PATH (apt install chromium) and websocket-client",
)
def test_the_real_web_viewer_draws_a_skill_env_recording(tmp_path):
    """rerun's own web viewer, in headless Chromium, draws the kitchen: the screenshot is not blank."""
    import numpy as np
    from PIL import Image

    from loki_gym.envs.programs import canonical_program, play
    from loki_gym.viz.screenshot import screenshot

    recording = tmp_path / "play.rrd"
    env = gym.make("LokiKitchenSkills-v0", tasks_to_complete="MKSH", rerun=str(recording), max_skill_steps=40)
    play(env, canonical_program(env.unwrapped, "MKSH")[:1], seed=1_000_000)
    env.close()
    png = screenshot(recording, tmp_path / "viewer.png", wait=40)
    pixels = np.asarray(Image.open(png).convert("L"), dtype=float)
    kitchen = pixels[150:700, 100:800]  # the 3D view: empty, it is one grey with a grid
    assert pixels.shape[1] == 1600 and kitchen.std() > 20
