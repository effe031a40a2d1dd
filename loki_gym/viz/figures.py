"""The paper's figures as PNG files, from a skill library and its dataset (matplotlib, no display).

The same data as the rerun views (`loki view`), drawn for reports and the docs:
Fig. 3 (code entropy, per-code log probabilities, macro change points), Fig. 4
(reconstruction error with candidate, refined and final splits), Fig. 5 (2-D PCA of the
segment embeddings by true subtask, with skill centres), success bars, hand-over heat
maps and the high-level policy's learning curves.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from sklearn.decomposition import PCA  # noqa: E402

from loki_gym.data.load import load_trajectories, load_truth  # noqa: E402
from skills.align import edges  # noqa: E402


def _true_spans(ax, truth, n: int) -> None:
    colours = plt.get_cmap("tab10")
    for j, ((a, b), name) in enumerate(
        zip(edges(truth.boundaries(), n)[-len(truth.subtasks) :], truth.subtasks, strict=True)
    ):
        ax.axvspan(a, b, color=colours(j), alpha=0.12, lw=0)
        ax.text(
            (a + b) / 2, 1.0, name, transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7
        )


def segment_points(segments: dict, truth: dict, lengths: dict[str, int]):
    """Every segment of `segments.json` whose episode is in `lengths`: its embedding, its skill
    id and its majority true subtask ("start" for a perturbed start, "?" without truth)."""
    points, skills, labels = [], [], []
    for key, entry in segments.items():
        if key not in lengths:
            continue
        episode = truth.get(int(key))
        steps = episode.labels(lengths[key]) if episode is not None else None
        for j, (a, b) in enumerate(edges(entry["boundaries"], lengths[key])):
            points.append(entry["embeddings"][j])
            skills.append(entry["skills"][j])
            if steps is None:
                labels.append("?")
                continue
            votes = steps[a:b][steps[a:b] >= 0]
            labels.append(episode.subtasks[int(np.bincount(votes).argmax())] if len(votes) else "start")
    return np.asarray(points), np.asarray(skills), labels


def paper_figures(discovery: str | Path, dataset_id: str, episode_id: int, out_dir: str | Path) -> list[Path]:
    """Write fig3_entropy.png, fig4_error.png and fig5_pca.png for one episode of the
    discovery output folder `discovery` (made from `dataset_id`); returns the paths."""
    from loki_gym.kitchen_discovery import DiscoveryOutput

    output = DiscoveryOutput.open(discovery, dataset_id)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    segments = output.segments()
    truth = load_truth(dataset_id)
    key = str(episode_id)
    signals = {name: value for name, value in output.signals().items() if name.startswith(f"{key}/")}
    signals = {name.split("/", 1)[1]: value for name, value in signals.items()}
    episode_truth = truth.get(episode_id)
    title = f"Fig. 3: macro-segmentation, episode {episode_id} ({segments[key]['task']}); red: change points"
    written = [
        _entropy_figure(signals, episode_truth, title, out_dir / "fig3_entropy.png"),
        _error_figure(signals, segments[key]["boundaries"], episode_truth, out_dir / "fig4_error.png"),
    ]
    lengths = {str(t.episode_id): len(t) for t in load_trajectories(dataset_id)}
    points = segment_points(segments, truth, lengths)
    written.append(_embedding_figure(*points, output.library().skill_names, out_dir / "fig5_pca.png"))
    return written


def _entropy_figure(signals: dict, episode_truth, title: str, path: Path) -> Path:
    """Fig. 3: the code distribution's entropy with its change points, and the codes' log p."""
    entropy, logp = signals["entropy"], signals["code_log_probs"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 4.5), sharex=True)
    top.plot(entropy, color="k", lw=1.2, label="entropy of p(k)")
    for b in signals["macro_boundaries"]:
        top.axvline(b, color="r", ls="--", lw=0.8)
    top.set_ylabel("entropy")
    top.legend(loc="upper right", fontsize=7)
    for k in range(logp.shape[1]):
        bottom.plot(logp[:, k], lw=0.9, label=f"log p(code {k})")
    bottom.set_ylabel("log p")
    bottom.set_xlabel("step")
    bottom.legend(loc="lower right", fontsize=7, ncol=3)
    if episode_truth is not None:
        _true_spans(top, episode_truth, len(entropy))
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _error_figure(signals: dict, boundaries, episode_truth, path: Path) -> Path:
    """Fig. 4: the sequence VAE's reconstruction error, its candidate splits and the final boundaries."""
    error, cand, refined = signals["error"], signals["candidates"], signals.get("refined_boundaries")
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(error, color="k", lw=1.0, label="reconstruction error")
    ax.scatter(cand, error[cand], marker="v", color="orange", zorder=3, label="candidate splits")
    if refined is not None and len(refined):
        ax.scatter(refined, error[refined], marker="o", color="tab:blue", zorder=3, label="after refinement")
    for b in boundaries:
        ax.axvline(b, color="g", lw=1.2)
    ax.plot([], [], color="g", label="final boundaries")
    if episode_truth is not None:
        _true_spans(ax, episode_truth, len(signals["entropy"]))
    ax.set_xlabel("step")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title("Fig. 4: micro-segmentation (shaded: true subtasks)", fontsize=10, pad=14)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _embedding_figure(points, skills, labels, names, path: Path) -> Path:
    """Fig. 5: the segments' embeddings in two principal components, coloured by true subtask."""
    xy = PCA(n_components=2).fit_transform(points)
    fig, ax = plt.subplots(figsize=(6, 5))
    for i, name in enumerate(sorted(set(labels))):
        mask = np.array([lab == name for lab in labels])
        ax.scatter(*xy[mask].T, s=12, alpha=0.6, color=plt.get_cmap("tab10")(i), label=name)
    for k in np.unique(skills):
        c = xy[skills == k].mean(axis=0)
        ax.scatter(*c, marker="*", s=250, color="w", edgecolor="k", zorder=4)
        ax.annotate(names[k], c, fontsize=7, xytext=(5, 5), textcoords="offset points")
    ax.legend(fontsize=7, loc="best")
    ax.set_title("Fig. 5: PCA of segment embeddings (colour: true subtask; stars: skills)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def success_bars(
    rows: dict[str, dict[str, float]], out: str | Path, title: str = "closed-loop success"
) -> Path:
    """rows: label -> {"p1": .., "p2": .., "p3": .., "p4": ..}; a grouped bar chart."""
    out = Path(out)
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(rows)), 3.5))
    levels = ["p1", "p2", "p3", "p4"]
    width = 0.8 / len(levels)
    for i, level in enumerate(levels):
        values = [r.get(level, 0.0) for r in rows.values()]
        ax.bar(np.arange(len(rows)) + i * width, values, width, label=level)
    ax.set_xticks(np.arange(len(rows)) + 0.4 - width / 2, list(rows), rotation=20, ha="right", fontsize=7)
    ax.set_ylim(0, 1)
    ax.set_ylabel("share of episodes")
    ax.legend(fontsize=7, ncol=4)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def handover_heat_maps(matrix: dict, path: str | Path) -> Path:
    """The hand-over matrix (`loki_gym.composition.handover_matrix`) as heat maps, the
    learned skills beside the experts where they played: success of skill B (rows) after
    skill A (columns)."""
    cells = [tuple(c) for c in matrix["cells"]]
    names = list(dict.fromkeys(b for _, b in cells))
    cols = ["start", *names]
    panels = [p for p in (("skills", "learned skills"), ("experts", "scripted experts")) if p[0] in matrix]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 5.2), constrained_layout=True)
    axes = np.atleast_1d(axes)
    for ax, (who, title) in zip(axes, panels, strict=True):
        grid = np.full((len(names), len(cols)), np.nan)
        for (a, b), (rate, _) in zip(cells, matrix[who], strict=True):
            if rate is not None:
                grid[names.index(b), cols.index(a)] = 100 * rate
        image = ax.imshow(grid, vmin=0, vmax=100, cmap="RdYlGn")
        for i, j in zip(*np.nonzero(~np.isnan(grid)), strict=True):
            ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(cols)), cols, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_xlabel("after skill A")
        ax.set_ylabel("skill B")
        ax.set_title(f"{title}: success of B (%)")
    fig.colorbar(image, ax=list(axes), shrink=0.8)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def learning_curves(curves: dict[str, list[dict]], path: str | Path) -> Path:
    """Held-out all-four success and subtasks done against training skill steps, one line per
    labelled curve (`loki_gym.high_level.train`'s `curve`)."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.2))
    for label, curve in curves.items():
        steps = [c["skill_steps"] for c in curve]
        left.plot(steps, [100 * c["all"] for c in curve], marker="o", label=label)
        right.plot(steps, [c["subtasks"] for c in curve], marker="o", label=label)
    left.set(
        xlabel="training skill steps", ylabel="all four done (%)", ylim=(-2, 102), title="held-out tasks"
    )
    right.set(xlabel="training skill steps", ylabel="subtasks done per episode", ylim=(-0.1, 4.1))
    if len(curves) > 1:
        right.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def data_curve(rows: list[dict], path: str | Path) -> Path:
    """Random orders' mean and hand-over cells passed against demonstrations per task,
    a point per training seed and the median through them."""
    budgets = sorted({r["budget"] for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, key, label, scale in (
        (axes[0], "orders_mean", "random unseen orders, mean all-four success (%)", 100),
        (
            axes[1],
            "cells_passed",
            f"hand-over cells at or above {rows[0]['cell_pass']:.0%} (of {rows[0]['cells']})",
            1,
        ),
    ):
        for r in rows:
            ax.scatter(r["budget"], r[key] * scale, color="tab:blue", alpha=0.6, s=18)
        medians = [np.median([r[key] * scale for r in rows if r["budget"] == b]) for b in budgets]
        ax.plot(budgets, medians, color="tab:blue", label="median over training seeds")
        ax.set_xlabel("demonstrations per task")
        ax.set_ylabel(label)
        ax.set_xticks(budgets)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    fig.suptitle("How much data the skills need (strict success)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
