"""Rerun recordings of kitchen episodes: the 3D scene, the skill timeline, beta, completions.

    recorder = KitchenRecorder.open("episode.rrd")     # or "viewer" for a live viewer
    recorder.start_episode(model, data, seed)
    recorder.step(t, data, skill=k, beta=b)             # every low-level step
    recorder.skill_started(t, k, name) / recorder.completed(t, names)
    recorder.flush(); recorder.close()

Per-step values are buffered and sent as columns at every skill end (`flush`), so logging
the poses of all moving bodies every step stays cheap.
"""

from __future__ import annotations

import colorsys
import contextlib
import os
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from loki_gym.display import has_display
from loki_gym.viz.scene import PoseBuffer, log_model
from loki_gym.writing import check_file_writable, exclusive, recover
from skills.saving import staging_path

APP_ID = "loki-gym"
EE_SITE = "end_effector"


def skill_colour(k: int, n: int) -> list[int]:
    r, g, b = colorsys.hsv_to_rgb((k / max(n, 1)) % 1.0, 0.75, 0.95)
    return [int(255 * r), int(255 * g), int(255 * b)]


def episode_blueprint() -> rrb.Blueprint:
    """3D kitchen on the left; beta, the skill timeline and the event log on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="kitchen"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="signals", name="beta(s, k) and threshold"),
                rrb.TimeSeriesView(origin="timeline", name="skills"),
                rrb.TextLogView(origin="log", name="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class KitchenRecorder:
    """Logs kitchen episodes to one rerun recording."""

    def __init__(
        self,
        recording: rr.RecordingStream,
        skill_names: list[str] | None = None,
        threshold=None,
        files: tuple[Path, Path] | None = None,
    ):
        self.rec = recording
        self._files = files  # (staging, target): the file is moved into place on close
        self._lock: contextlib.ExitStack | None = None  # held on the target while recording
        self.skill_names = list(skill_names or [])
        self.threshold = threshold
        self._poses: PoseBuffer | None = None
        self._model_logged = False
        self._reset_buffers()

    @classmethod
    def open(cls, target: str | os.PathLike | rr.RecordingStream, **kwargs) -> KitchenRecorder:
        """`target`: a `RecordingStream` (logged to as it is), a path ending in `.rrd`
        (written beside it, moved into place when closed, so an unfinished recording never
        replaces a good one) or "viewer" (spawn one)."""
        if isinstance(target, rr.RecordingStream):
            target.send_blueprint(episode_blueprint())
            return cls(target, **kwargs)
        rec = rr.RecordingStream(APP_ID)
        if str(target) == "viewer":
            check_display()
            rec.spawn()
            rec.send_blueprint(episode_blueprint())
            return cls(rec, **kwargs)
        path = check_recording_path(target)
        lock = contextlib.ExitStack()
        # one recording of a file at a time: a second would remove the first's staging file
        lock.enter_context(exclusive(path, ValueError, reentrant=False))
        try:
            recover(path)
            check_recording_path(path)  # again, with the lock held
            files = (staging_path(path), path)
            try:
                rec.save(str(files[0]))
            except RuntimeError as problem:  # rerun's file sink: a folder it cannot write in
                raise OSError(f"{path}: cannot write a recording there ({problem})") from None
            rec.send_blueprint(episode_blueprint())
        except BaseException:
            lock.close()
            raise
        recorder = cls(rec, files=files, **kwargs)
        recorder._lock = lock
        return recorder

    def _reset_buffers(self) -> None:
        self._steps: list[int] = []
        self._beta: list[float] = []
        self._skill: list[int] = []
        self._ee: list[np.ndarray] = []

    def start_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, seed: int | None, step: int = 0
    ) -> None:
        if not self._model_logged:
            log_model(model, data, self.rec)
            self._poses = PoseBuffer(model)
            self._ee_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, EE_SITE)
            n = len(self.skill_names)
            for k, name in enumerate(self.skill_names):
                rr.log(
                    f"timeline/{k}_{name.replace(' ', '_')}",
                    rr.SeriesPoints(colors=[skill_colour(k, n)], names=[name], marker_sizes=[3.0]),
                    static=True,
                    recording=self.rec,
                )
            rr.log(
                "signals/beta",
                rr.SeriesLines(colors=[[40, 40, 40]], names=["beta"]),
                static=True,
                recording=self.rec,
            )
            rr.log(
                "signals/threshold",
                rr.SeriesLines(colors=[[220, 40, 40]], names=["threshold"], widths=[1.0]),
                static=True,
                recording=self.rec,
            )
            rr.log(
                "signals/completed",
                rr.SeriesPoints(colors=[[0, 160, 60]], names=["subtask completed"], markers=["diamond"]),
                static=True,
                recording=self.rec,
            )
            self._model_logged = True
        self.rec.set_time("step", sequence=step)
        rr.log("log", rr.TextLog(f"episode starts (seed {seed})", level="INFO"), recording=self.rec)
        self.step(step, data)

    def step(self, t: int, data: mujoco.MjData, skill: int | None = None, beta: float | None = None) -> None:
        self._poses.add(t, data)
        self._ee.append(data.site_xpos[self._ee_id].copy())
        self._steps.append(t)
        self._beta.append(np.nan if beta is None else float(beta))
        self._skill.append(-1 if skill is None else int(skill))

    def skill_started(self, t: int, skill: int, name: str) -> None:
        self.rec.set_time("step", sequence=t)
        rr.log("log", rr.TextLog(f"skill {skill}: {name}", level="INFO"), recording=self.rec)

    def completed(self, t: int, names: list[str]) -> None:
        self.rec.set_time("step", sequence=t)
        for name in names:
            rr.log("log", rr.TextLog(f"completed {name}", level="INFO"), recording=self.rec)
        rr.log("signals/completed", rr.Scalars(1.0), recording=self.rec)

    def flush(self) -> int:
        """Send the buffered steps; returns how many."""
        if not self._steps:
            return 0
        steps = np.asarray(self._steps)
        beta = np.asarray(self._beta)
        ok = ~np.isnan(beta)
        if ok.any():
            rr.send_columns(
                "signals/beta",
                indexes=[rr.TimeColumn("step", sequence=steps[ok])],
                columns=rr.Scalars.columns(scalars=beta[ok]),
                recording=self.rec,
            )
            if self.threshold is not None:
                rr.send_columns(
                    "signals/threshold",
                    indexes=[rr.TimeColumn("step", sequence=steps[ok])],
                    columns=rr.Scalars.columns(scalars=np.full(ok.sum(), float(self.threshold))),
                    recording=self.rec,
                )
        # beta is not computed while a skill approaches its start: break the line there
        for i in np.flatnonzero(~ok & np.r_[True, ok[:-1]]):
            self.rec.set_time("step", sequence=int(steps[i]))
            for path in ("signals/beta", "signals/threshold"):
                rr.log(path, rr.Clear(recursive=False), recording=self.rec)
        skills = np.asarray(self._skill)
        for k in np.unique(skills[skills >= 0]):
            mask = skills == k
            rr.send_columns(
                f"timeline/{k}_{self.skill_names[k].replace(' ', '_')}",
                indexes=[rr.TimeColumn("step", sequence=steps[mask])],
                columns=rr.Scalars.columns(scalars=np.full(mask.sum(), float(k))),
                recording=self.rec,
            )
        self.rec.set_time("step", sequence=int(steps[-1]))
        colour = skill_colour(int(skills[-1]), len(self.skill_names)) if skills[-1] >= 0 else [150, 150, 150]
        rr.log(
            f"world/ee_path/{int(steps[0]):05d}",
            rr.LineStrips3D([np.stack(self._ee)], colors=[colour], radii=[0.004]),
            recording=self.rec,
        )
        self._poses.flush(self.rec)
        n = len(steps)
        self._reset_buffers()
        return n

    def close(self) -> None:
        """Send what is buffered and, for a file, move it into place (or, if it could not be
        written whole, remove it and raise OSError naming the file)."""
        try:
            self.flush()
            try:
                self.rec.flush()
                stopped = None
            except RuntimeError as problem:  # the file-writer stopped: a full or vanished disk
                stopped = problem
            self.rec.disconnect()
            if self._files is None:
                if stopped is not None:
                    raise ConnectionError(f"the recording could not be sent whole to its viewer ({stopped})")
                return
            staging, target = self._files
            self._files = None
            if stopped is not None:
                staging.unlink(missing_ok=True)
                raise OSError(
                    f"{target}: the recording could not be written whole ({stopped}); nothing was "
                    "kept: is the disk full?"
                ) from None
            os.replace(staging, target)
        finally:
            if self._lock is not None:
                self._lock.close()
                self._lock = None


def check_display() -> None:
    """Refuse to spawn a viewer where there is no screen to show it (it would wait for ever)."""
    if not has_display():
        raise ValueError(
            "rerun target 'viewer' spawns a viewer window, but there is no display here (DISPLAY and "
            "WAYLAND_DISPLAY are unset); give a path ending in .rrd and open it with `rerun FILE.rrd`"
        )


#: The first bytes of every rerun recording file: the one kind of file `--save` replaces.
RRD_MAGIC = b"RRF2"


def check_recording_path(target: str | os.PathLike) -> Path:
    """`target` as an absolute path if it can take a rerun recording: a file ending in .rrd,
    new or a recording already (never a link, a folder or another file)."""
    path = Path(target)
    if path.suffix != ".rrd":
        raise ValueError(f"rerun target must be a path ending in .rrd or 'viewer', got {str(target)!r}")
    path = check_file_writable(path, "rerun recording", RRD_MAGIC, ValueError)
    if not path.parent.is_dir():
        raise ValueError(f"{path}: the folder {path.parent} does not exist; make it first")
    return path
