"""`loki view`: one dataset episode in rerun, with the paper's figures beside the 3D replay.

The episode is replayed in the simulator from its seed with its executed actions, so the
kitchen is shown in 3D step by step. With the output folder of `loki discover` on the same
dataset (its `segments.json` and `signals.npz`) it also shows the codebook entropy and per-code log
probabilities with the macro change points (the paper's Fig. 3), the reconstruction error
with the candidate and refined split points (Fig. 4), the discovered skill spans beside the
true subtask spans, and the 2-D PCA of all segment embeddings coloured by true subtask with
the skill centres (Fig. 5). Ground truth is read here only to be shown.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from sklearn.decomposition import PCA

from loki_gym.data.load import actions_taken, load_trajectories, load_truth
from loki_gym.experts.base import start_posture_distance
from loki_gym.kitchen import SUBTASKS, make_kitchen
from loki_gym.kitchen_discovery import DiscoveryOutput, check_contents
from loki_gym.viz.figures import segment_points
from loki_gym.viz.recorder import APP_ID, check_recording_path, skill_colour
from loki_gym.viz.scene import PoseBuffer, log_model
from loki_gym.writing import staged_file
from skills.align import edges


def dataset_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="kitchen replay"),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin="macro", name="Fig. 3: code entropy, log p(k), macro change points"
                ),
                rrb.TimeSeriesView(origin="micro", name="Fig. 4: reconstruction error, splits"),
                rrb.TimeSeriesView(origin="spans", name="true subtasks vs discovered skills"),
                rrb.TimeSeriesView(origin="posture", name="arm's distance from the start posture"),
            ),
            rrb.Spatial2DView(origin="pca", name="Fig. 5: PCA of segment embeddings"),
            column_shares=[3, 3, 2],
        ),
        collapse_panels=True,
    )


def _series(rec, path: str, steps: np.ndarray, values: np.ndarray) -> None:
    rr.send_columns(
        path,
        indexes=[rr.TimeColumn("step", sequence=np.asarray(steps))],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        recording=rec,
    )


def _style(rec, path: str, name: str, colour, points: bool = False) -> None:
    kind = (
        rr.SeriesPoints(colors=[colour], names=[name], marker_sizes=[4.0])
        if points
        else rr.SeriesLines(colors=[colour], names=[name])
    )
    rr.log(path, kind, static=True, recording=rec)


def _spans(rec, root: str, bounds, ids, names, n_steps: int, n_colours: int) -> None:
    for (a, b), k in zip(edges(bounds, n_steps), ids, strict=True):
        path = f"{root}/{names[k].replace(' ', '_')}"
        _style(rec, path, names[k], skill_colour(k, n_colours), points=True)
        _series(rec, path, np.arange(a, b), np.full(b - a, float(k)))


def record_episode(
    dataset_id: str,
    episode_id: int,
    out: str | Path | rr.RecordingStream,
    discovery: str | Path | None = None,
) -> dict[str, int]:
    """Record one episode to `out`, a `.rrd` path (written whole: beside it, then renamed) or
    a `RecordingStream` (a viewer, a server); returns entity -> rows logged.

    `discovery` (a `loki discover` output folder) must have been made from `dataset_id`: its
    segments and signals are keyed by episode id, and another dataset's ids name other
    episodes. Every input is read and checked before the replay."""
    stream = out if isinstance(out, rr.RecordingStream) else None
    target = None if stream is not None else check_recording_path(out)
    output = None if discovery is None else DiscoveryOutput.open(discovery, dataset_id)
    trajectories = {t.episode_id: t for t in load_trajectories(dataset_id)}
    if episode_id not in trajectories:
        raise ValueError(f"episode {episode_id} is not in {dataset_id}; it has 0..{max(trajectories)}")
    found = None  # everything read from the discovery output, checked before the long replay
    if output is not None:
        found = output.library(), output.segments(), output.signals()
        if str(episode_id) not in found[1]:
            raise ValueError(f"{output.root}/segments.json has no episode {episode_id}")
        lengths = {str(k): len(t) for k, t in trajectories.items()}
        check_contents(found[1], found[2], lengths, found[0].n_skills, output.root)
    episode = (dataset_id, episode_id, trajectories, found)
    if stream is not None:
        stream.send_blueprint(dataset_blueprint())
        return _log_episode(stream, *episode)
    with staged_file(target) as staging:
        rec = rr.RecordingStream(APP_ID)
        rec.save(str(staging))
        rec.send_blueprint(dataset_blueprint())
        counts = _log_episode(rec, *episode)
        rec.flush()
        rec.disconnect()
    return counts


def _log_episode(rec, dataset_id: str, episode_id: int, trajectories: dict, found) -> dict[str, int]:
    """The 3D replay, the true spans and the discovery's figures, logged to `rec`."""
    traj = trajectories[episode_id]
    executed = actions_taken(dataset_id, episode_id)
    counts: dict[str, int] = {}

    env = make_kitchen(max_steps=len(executed) + 1)
    env.reset(seed=traj.seed)
    u = env.unwrapped
    log_model(u.model, u.data, rec)
    poses = PoseBuffer(u.model)
    poses.add(0, u.data)
    for t, a in enumerate(executed, start=1):
        env.step(a)
        poses.add(t, u.data)
    counts["poses"] = poses.flush(rec)
    env.close()
    rec.set_time("step", sequence=0)
    rr.log("log", rr.TextLog(f"{dataset_id} episode {episode_id}, task {traj.task}"), recording=rec)

    # Back at the start posture between subtasks, or straight on (then far from it throughout).
    _style(rec, "posture/from_start", "largest joint distance from the start posture, rad", [90, 90, 90])
    away = start_posture_distance(traj.observations)
    _series(rec, "posture/from_start", np.arange(len(away)), away)
    counts["posture/from_start"] = len(away)

    n = len(traj.actions)
    all_truth = load_truth(dataset_id)
    truth = all_truth.get(episode_id)
    if truth is not None:
        order = [SUBTASKS.index(s) for s in truth.subtasks]
        bounds = truth.boundaries()
        ids = order if len(bounds) + 1 == len(order) else [-1] * (len(bounds) + 1 - len(order)) + order
        names = {SUBTASKS.index(s): f"true {s}" for s in SUBTASKS} | {-1: "true start"}
        _spans(rec, "spans/true", bounds, ids, names, n, len(SUBTASKS))
        counts["spans/true"] = n
    if found is not None:
        lengths = {str(k): len(t) for k, t in trajectories.items()}
        counts |= _discovery(rec, *found, all_truth, episode_id, n, lengths)
    return counts


def _discovery(
    rec, library, segments: dict, sig: dict, truth: dict, episode_id: int, n: int, lengths: dict
) -> dict[str, int]:
    key = str(episode_id)
    entry, counts = segments[key], {}
    names = library.skill_names
    _spans(rec, "spans/discovered", entry["boundaries"], entry["skills"], names, n, len(names))
    counts["spans/discovered"] = n
    steps = np.arange(n)
    entropy = sig[f"{key}/entropy"]
    _style(rec, "macro/entropy", "entropy", [30, 30, 30])
    _series(rec, "macro/entropy", steps, entropy)
    log_probs = sig[f"{key}/code_log_probs"]
    for k in range(log_probs.shape[1]):
        _style(rec, f"macro/log_p/{k}", f"log p(code {k})", skill_colour(k, log_probs.shape[1]))
        _series(rec, f"macro/log_p/{k}", steps, log_probs[:, k])
    macro = sig[f"{key}/macro_boundaries"]
    _style(rec, "macro/change_points", "macro change points", [220, 30, 30], points=True)
    _series(rec, "macro/change_points", macro, entropy[macro])
    error = sig[f"{key}/error"]
    _style(rec, "micro/error", "reconstruction error", [30, 30, 30])
    _series(rec, "micro/error", steps, error)
    for name, colour in (("candidates", [240, 160, 0]), ("refined_boundaries", [0, 120, 220])):
        if f"{key}/{name}" in sig:
            at = sig[f"{key}/{name}"]
            _style(rec, f"micro/{name}", name.replace("_", " "), colour, points=True)
            _series(rec, f"micro/{name}", at, error[at])
    final = np.asarray(entry["boundaries"], dtype=int)
    _style(rec, "micro/final", "final boundaries", [0, 170, 60], points=True)
    _series(rec, "micro/final", final, error[final])
    counts["macro/entropy"] = n
    counts |= _pca(rec, segments, library, truth, lengths)
    return counts


def _pca(rec, segments: dict, library, truth: dict, lengths: dict) -> dict[str, int]:
    """Fig. 5: every segment's embedding in 2-D, coloured by its majority true subtask."""
    points, skills, labels = segment_points(segments, truth, lengths)
    if len(points) < 2:
        return {}
    xy = PCA(n_components=2).fit_transform(points)
    for name in sorted(set(labels)):
        k = SUBTASKS.index(name) if name in SUBTASKS else len(SUBTASKS)
        colours = skill_colour(k, len(SUBTASKS) + 1)
        mask = np.array([lab == name for lab in labels])
        rr.log(
            f"pca/segments/{name.replace(' ', '_')}",
            rr.Points2D(xy[mask], colors=[colours], radii=[0.06], labels=[name] * int(mask.sum())),
            static=True,
            recording=rec,
        )
    centres = np.stack([xy[skills == k].mean(axis=0) for k in np.unique(skills)])
    rr.log(
        "pca/centres",
        rr.Points2D(
            centres,
            colors=[[0, 0, 0]],
            radii=[0.15],
            labels=[library.skill_names[k] for k in np.unique(skills)],
            show_labels=True,
        ),
        static=True,
        recording=rec,
    )
    return {"pca/segments": len(points)}
