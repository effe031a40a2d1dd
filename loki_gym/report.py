"""The report of `loki run`: `results.json`, `report.md`, PNG figures, a rerun recording.

Every number in the report is read from the same `results` dict that is written to
`results.json`, so the two always agree.
"""

from __future__ import annotations

import json
from pathlib import Path

from loki_gym.writing import write_folder
from skills.saving import SavedFileError


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


#: `loki run`'s report folder and what it holds.
REPORT_DIR = "report"
REPORT_FILES = {"report.md", "results.json", "recording.rrd", "figures"}


def write_report(results: dict, out: Path, discovery_dir: Path, dataset_id: str, trajectories) -> Path:
    """Write `<out>/report/` (report.md, results.json, figures/, recording.rrd) whole or not at
    all: it is built beside the old one and swapped in, so a kill never leaves a mix."""
    from loki_gym.kitchen_discovery import DiscoveryOutput

    folder = Path(out).resolve() / REPORT_DIR
    segments = DiscoveryOutput.open(discovery_dir, dataset_id).segments()
    held_out = [int(k) for k, v in segments.items() if v["split"] == "test"] or [int(next(iter(segments)))]
    episode = held_out[0]
    results["outputs"] = {
        "report": str(folder / "report.md"),
        "results": str(folder / "results.json"),
        "recording": str(folder / "recording.rrd"),
        "recorded_episode": episode,
    }

    def build(staging: Path) -> None:
        from loki_gym.viz.dataset_view import record_episode
        from loki_gym.viz.figures import handover_heat_maps, paper_figures, success_bars

        figures = staging / "figures"
        figures.mkdir()
        paper_figures(discovery_dir, dataset_id, episode, figures)
        rows = {k: v for k, v in results["closed_loop"]["rows"].items() if "p1" in v}
        if rows:
            success_bars(rows, figures / "success.png", "closed-loop success (p_k: at least k subtasks)")
        handover_heat_maps(results["closed_loop"]["handovers"], figures / "handovers.png")
        record_episode(dataset_id, episode, staging / "recording.rrd", discovery_dir)
        pngs = sorted(f.name for f in figures.glob("*.png"))
        results["outputs"]["figures"] = [str(folder / "figures" / name) for name in pngs]
        (staging / "results.json").write_text(json.dumps(results, indent=1, default=str))
        (staging / "report.md").write_text(markdown(results))

    return write_folder(folder, build, "report.md", "loki run report", SavedFileError, REPORT_FILES)


#: How the report judges success.
STRICT_RULE = (
    "Success is judged strictly: every subtask within the kitchen's threshold when the skill "
    "that carries it out ends, in the named order, and still within it when the episode ends. "
    "The kitchen's own count (a subtask done the moment it first passes the threshold) is "
    "given beside it."
)


def markdown(r: dict) -> str:
    """The report, a section after another, from `loki run`'s results."""
    ev, loop, paper = r["evaluation"], r["closed_loop"], r["paper"]
    sections = (
        _header(r),
        _segmentation(ev),
        _termination(ev, paper),
        _action_table(ev, paper),
        _skill_names(ev),
        _closed_loop(loop),
        _composition(loop["handovers"], loop["random_orders"]),
        _figures_and_reproduce(r),
    )
    return "\n".join(line for section in sections for line in section)


def _header(r: dict) -> list[str]:
    ev = r["evaluation"]
    return [
        "# LOKI on the Franka kitchen: run report",
        "",
        f"Command `{r['command']}`, seed {r['config']['seed']}, quick: {r['config']['quick']}; "
        f"stages {sum(r['stage_seconds'].values()):.0f} s when they ran "
        f"({', '.join(f'{k} {v:.0f} s' for k, v in r['stage_seconds'].items())}), this invocation "
        f"{r['wall_seconds']:.0f} s, on {r['machine']}.",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in r["versions"].items()) + ".",
        "",
        "## Dataset",
        "",
        f"`{r['data']['dataset_id']}`: {sum(r['data']['tasks'].values())} episodes, "
        f"{r['data']['steps']} steps; "
        + ", ".join(f"{t}: {n}" for t, n in r["data"]["tasks"].items())
        + f". Fitted on {ev['trained_on']}, evaluated on {ev['held_out']} held-out episodes.",
        "",
    ]


def _segmentation(ev: dict) -> list[str]:
    lines = [
        "## Segmentation against the ground truth (held-out episodes)",
        "",
        "| method | F1 +-4 | P +-10 | R +-10 | F1 +-10 | per-step accuracy |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, row in ev["segmentation"]["rows"].items():
        acc = f"{row['accuracy']:.3f}" if "accuracy" in row else "-"
        lines.append(
            f"| {name} | {row['f1_4']:.3f} | {row['precision_10']:.3f} | {row['recall_10']:.3f} | "
            f"{row['f1_10']:.3f} | {acc} |"
        )
    canon = ev["segmentation"]["canonical_correct"]
    return [*lines, "", f"Canonical sequences right: {sum(canon.values())} of {len(canon)} ({canon}).", ""]


def _termination(ev: dict, paper: dict) -> list[str]:
    return [
        "## Termination",
        "",
        f"beta fires within +-4 steps of the segment end: {_pct(ev['termination']['discovered_ends'])} of "
        f"{ev['termination']['discovered_n']} discovered held-out segments; "
        f"{_pct(ev['termination']['true_ends'])} of {ev['termination']['true_n']} true subtask ends. "
        f"Paper: {_pct(paper['termination_accuracy'])}.",
        "",
    ]


def _action_table(ev: dict, paper: dict) -> list[str]:
    """Table I: one-step action MSE of each policy, beside the paper's averages."""
    lines = ["## Table I: one-step action MSE on held-out episodes (x 1e-3, mean +- std over steps)", ""]
    table = ev["policies"]["table"]
    tasks = [k for k in next(iter(table.values())) if k != "average"]
    lines += ["| method | " + " | ".join([*tasks, "average", "paper average"]) + " |"]
    lines += ["| --- " * (len(tasks) + 3) + "|"]
    paper_names = {"OPAL-style": "OPAL", "DADS-style": "DADS"}
    for method, cells in table.items():
        p = paper["table_average"].get(paper_names.get(method, method))
        lines.append(
            f"| {method} | "
            + " | ".join(f"{cells[c][0]:.2f} +- {cells[c][1]:.2f}" for c in [*tasks, "average"])
            + f" | {p if p is not None else '-'} |"
        )
    ratio = ev["policies"]["loki_o_over_flat_bc"]
    compared = (
        []
        if ratio is None
        else [f"LOKI-O / flat BC = {ratio:.2f} (the paper's ratio 3.3; the paper's units differ from ours)."]
    )
    missing = [m for m in ("flat BC", "LOKI-E", "OPAL-style", "DADS-style") if m not in table]
    if missing:
        compared.append(
            f"{', '.join(missing)} (the paper's averages: "
            + ", ".join(str(paper["table_average"][paper_names.get(m, m)]) for m in missing)
            + ") train at the policy's length, as long as the library's own training: "
            "`python benchmarks/stage3_scores.py` measures them beside LOKI-O."
        )
    return [*lines, "", " ".join(compared), ""]


def _skill_names(ev: dict) -> list[str]:
    lines = [
        "## Skill names",
        "",
        "| id | name | majority true subtask | agrees |",
        "| --- | --- | --- | --- |",
    ]
    for s in ev["names"]["skills"]:
        lines.append(f"| {s['id']} | {s['name']} | {s['true_majority']} | {'yes' if s['agrees'] else 'no'} |")
    return [*lines, "", f"{ev['names']['agree']} of {ev['names']['of']} agree.", ""]


def _closed_loop(loop: dict) -> list[str]:
    """Canonical playback per task, strict and the kitchen's count, and each skill's own success."""
    lines = [
        f"## Closed loop ({loop['episodes']} episodes per row, perturbed starts of {loop['perturb_start']} "
        f"random actions, seeds from {loop['seeds_from']})",
        "",
        STRICT_RULE,
        "",
        "| program | all | p1 | p2 | p3 | p4 | all, the kitchen's count |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, row in loop["rows"].items():
        if "error" in row:
            lines.append(f"| {name} | cannot compose: {row['error']} | | | | |")
            continue
        lines.append(
            f"| {name} | {_pct(row['all'])} | "
            + " | ".join(_pct(row.get(f"p{k}")) for k in range(1, 5))
            + f" | {_pct(row.get('kitchen_all'))} |"
        )
    lines += ["", "Each skill's own success (its named subtask within the threshold when it ended):", ""]
    for name, s in loop["skills"].items():
        lines.append(f"- {name}: {_pct(s['success'])} of {s['executions']} executions")
    return lines


def _composition(hand: dict, orders: dict) -> list[str]:
    """The hand-over matrix's summary and the random unseen orders, each order a row."""
    lines = ["", "## Composition", ""]
    ceiling = (
        "with the scripted experts on the same starts"
        if "experts" in hand
        else "the scripted experts' ceiling on the same starts: `python benchmarks/handovers.py`"
    )
    lines += [
        f"Hand-overs ({hand['seeds'][1] - hand['seeds'][0] + 1} episodes per cell; success of skill B "
        f"right after skill A, or from the start, where A succeeded; {ceiling}):",
        "",
        f"| | cells at or above {hand['summary']['skills']['pass_mark']:.0%} | median | lowest |",
        "| --- | --- | --- | --- |",
    ]
    for who in ("skills", "experts", "skills_kitchen"):
        h = hand["summary"].get(who)
        if h is None:
            continue
        label = "skills, the kitchen's count" if who == "skills_kitchen" else who
        lines.append(
            f"| {label} | {h['passed']} of {h['measurable']} measurable ({h['cells']}) | "
            f"{_pct(h['median'])} | {_pct(h['lowest'])} |"
        )
    m = orders["summary"]
    per_order = orders["seeds"][1] - orders["seeds"][0] + 1
    played = bool(orders["orders"]) and "experts" in orders["orders"][0]
    if played:
        ratio = "-" if m["ratio"] is None else f"{m['ratio']:.2f}"
        ceiling = f"the experts {_pct(m['experts_mean'])}; ratio {ratio}"
    else:
        ceiling = "the experts on the same starts: `python benchmarks/random_orders.py`"
    lines += [
        "",
        f"{m['orders']} random orders of four subtasks that no demonstration had (of {orders['pool']}, "
        f"drawn with seed {orders['draw_seed']}; {per_order} episodes each): all four done in "
        f"{_pct(m['mean'])} of episodes on average ({ceiling}), {m['passed']} orders at or "
        f"above {m['pass_mark']:.0%}; by the kitchen's own count {_pct(m.get('kitchen_mean'))}.",
        "",
        "| order | skills, all four |"
        + (" experts, all four |" if played else "")
        + " skills, the kitchen's count |",
        "| --- | --- | --- |" + (" --- |" if played else ""),
    ]
    for row in orders["orders"]:
        expert = f" {_pct(row['experts_all'])} |" if played else ""
        lines.append(
            f"| {', '.join(row['order'])} | {_pct(row['skills_all'])} |{expert} "
            f"{_pct(row.get('skills_kitchen_all'))} |"
        )
    return lines


def _figures_and_reproduce(r: dict) -> list[str]:
    return [
        "",
        "## Figures and recording",
        "",
        "![Fig. 3](figures/fig3_entropy.png)",
        "![Fig. 4](figures/fig4_error.png)",
        "![Fig. 5](figures/fig5_pca.png)",
        "![success](figures/success.png)",
        "![hand-overs](figures/handovers.png)",
        "",
        f"Rerun recording of held-out episode {r['outputs']['recorded_episode']}: `recording.rrd` "
        "(open with `rerun recording.rrd`). Machine-readable results: `results.json`.",
        "",
        "## Reproduce",
        "",
        f"`{r['command']}` (stages are reused when unchanged; "
        f"delete `{r['config']['out']}/stages` to redo them).",
        "",
    ]
