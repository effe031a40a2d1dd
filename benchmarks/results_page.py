"""docs/results.md from the benchmarks' records: every figure with its command, machine and commit.

    python benchmarks/results_page.py [--records docs/results] [--page docs/results.md] [--check]

Reads the records the benchmarks write (`--out docs/results`: skill_env_success.json,
handovers.json with handovers.png, random_orders.json, data_curve.json with data_curve.png,
data_styles.json, high_level.json with high_level_curve.png, skill_env_overhead.json,
vector_envs.json, backends.json) and writes the page; a record that is missing leaves its section out.
`--check` writes nothing and exits 1 when the page differs from what the records make.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

INTRO = """# Results

Every figure on this page is generated from the records in [results/](results/), which the
benchmarks write (`--out docs/results`), by `python benchmarks/results_page.py`. Each section
gives the command that made it, the machine it ran on, the commit and the date. Closed-loop
episodes start from SkillEnv's perturbed start (random actions drawn from the reset seed) on
seeds from 1,000,000 up, disjoint from every demonstration seed; the scripted experts play
the very same starts, as the ceiling. Success is judged strictly: each subtask within the
kitchen's threshold when the skill that carries it out ends, in the named order, and still
within it when the episode ends; the kitchen's own count (a subtask done the moment it first
passes the threshold) is given beside it. A section whose record predates that rule says so.
The main job's own figures are in its report (`out/run/report/report.md`, see
[quickstart.md](quickstart.md)).
"""

#: Said of a section whose record counted success as the kitchen does.
KITCHEN_COUNT_ONLY = (
    "*Measured by the kitchen's own count (a subtask done the moment it first passed the "
    "threshold), before the strict rule.*"
)


def pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def provenance(record: dict) -> str:
    minutes = record["seconds"] / 60
    return (
        f"`{record['command']}` ({minutes:.0f} min), commit `{record['commit']}`, {record['date']}, "
        f"on {record['machine'].split(' | ', 1)[1]}."
    )


def canonical(record: dict) -> str:
    r = record["results"]
    rows = {k: v for k, v in r["rows"].items() if "all" in v}
    levels = sorted({k for v in rows.values() for k in v if k.startswith("p")})
    strict = all("kitchen_all" in v for v in rows.values())
    lines = [
        "## Canonical playback",
        "",
        f"Library `{r['library']}`, {r['episodes']} episodes per row. {provenance(record)}",
        *([] if strict else ["", KITCHEN_COUNT_ONLY]),
        "",
        "| row | all subtasks | " + " | ".join(levels) + " |" + (" the kitchen's count |" if strict else ""),
        "| --- | --- | " + " | ".join("---" for _ in levels) + " |" + (" --- |" if strict else ""),
    ]
    for name, row in rows.items():
        kitchen = f" {pct(row['kitchen_all'])} |" if strict else ""
        lines.append(
            f"| {name} | {pct(row['all'])} | " + " | ".join(pct(row.get(k)) for k in levels) + " |" + kitchen
        )
    own = "within the threshold when it ended" if strict else "completed while it ran"
    lines += ["", f"Each skill's own success (its named subtask {own}):", ""]
    lines += ["| skill | success | executions |", "| --- | --- | --- |"]
    for name, s in r["skills"].items():
        lines.append(f"| {name} | {pct(s['success'])} | {s['executions']} |")
    return "\n".join(lines)


def handovers(record: dict, image: Path | None) -> str:
    r = record["results"]
    n = r["seeds"][1] - r["seeds"][0] + 1
    lines = ["## Hand-overs", ""]
    lines.append(
        f"Library `{r['library']}`: skill B right after skill A (column `start`: B alone), {n} "
        f"episodes per cell, B's success counted where A succeeded. {provenance(record)}"
    )
    if "skills_kitchen" not in r["summary"]:
        lines += ["", KITCHEN_COUNT_ONLY]
    lines.append("")
    kinds = (("skills", "Learned skills"), ("skills_kitchen", "Learned skills, the kitchen's count"))
    for who, label in (*kinds, ("experts", "Scripted experts")):
        s = r["summary"].get(who)
        if s is None:
            continue
        if not s["measurable"]:
            lines.append(f"- {label}: no cell measurable.")
            continue
        lines.append(
            f"- {label}: **{s['passed']} of {s['measurable']}** measurable cells at or above "
            f"{pct(s['pass_mark'])} (of {s['cells']}), median {pct(s['median'])}, lowest {pct(s['lowest'])}."
        )
    mark = r["summary"]["skills"]["pass_mark"]
    failing = sorted(
        (rate, a, b)
        for (a, b), (rate, _) in zip(r["cells"], r["skills"], strict=True)
        if rate is not None and rate < mark
    )
    if failing:
        lines += [
            "",
            f"Cells below {pct(mark)}:",
            "",
            "| skill | after | success | experts |",
            "| --- | --- | --- | --- |",
        ]
        played = zip(r["cells"], r["experts"], strict=True) if "experts" in r else ()
        experts = {tuple(c): e[0] for c, e in played}
        for rate, a, b in failing:
            lines.append(f"| {b} | {a} | {pct(rate)} | {pct(experts.get((a, b)))} |")
    if image is not None:
        lines += ["", f"![hand-over heat maps](results/{image.name})"]
    return "\n".join(lines)


def random_orders(record: dict) -> str:
    r = record["results"]
    n = r["seeds"][1] - r["seeds"][0] + 1
    heads = {"paper": "the paper's execution", "flat_bc": "flat BC"}
    refs = [w for w in heads if r["orders"] and w in r["orders"][0]]
    strict = "kitchen_mean" in r["summary"]
    columns = ["order", "skills", "experts", *(heads[w] for w in refs)]
    columns += ["skills, the kitchen's count"] if strict else []
    lines = [
        "## Random unseen orders",
        "",
        f"Library `{r['library']}`: {len(r['orders'])} of the {r['pool']} orders of four subtasks "
        f"that the experts can do and no demonstration had, drawn with seed {r['draw_seed']}, "
        f"{n} episodes each, all-four success. {provenance(record)}",
        *([] if strict else ["", KITCHEN_COUNT_ONLY]),
        "",
        "| " + " | ".join(columns) + " |",
        "|" + " --- |" * len(columns),
    ]
    for row in r["orders"]:
        others = "".join(f" {pct(row[f'{w}_all'])} |" for w in refs)
        others += f" {pct(row['skills_kitchen_all'])} |" if strict else ""
        shares = f"{pct(row['skills_all'])} | {pct(row.get('experts_all'))}"
        lines.append(f"| {', '.join(row['order'])} | {shares} |{others}")
    s = r["summary"]
    ratio = "-" if s["ratio"] is None else f"{s['ratio']:.2f}"
    ceiling = (
        " (the experts not played)"
        if s["experts_mean"] is None
        else f" against the experts' {100 * s['experts_mean']:.1f}%, a ratio of {ratio}"
    )
    lines += [
        "",
        f"**{s['passed']} of {s['orders']} orders at or above {pct(s['pass_mark'])}; mean all-four success "
        f"{100 * s['mean']:.1f}%{ceiling}.**"
        + (f" The kitchen's own count: {100 * s['kitchen_mean']:.1f}%." if strict else ""),
    ]
    counts = np.concatenate([row["skills"] for row in r["orders"]]) if r["orders"] else np.array([])
    if counts.size:
        levels = ", ".join(f"p{k} {pct(np.mean(counts >= k))}" for k in range(1, 5))
        lines.append(f"Subtasks done per episode, all orders: {levels}.")
    for w in refs:
        lines.append(f"{heads[w][:1].upper() + heads[w][1:]}: mean {100 * s[f'{w}_mean']:.1f}%.")
    return "\n".join(lines)


def overhead(record: dict) -> str:
    r = record["results"]
    return "\n".join(
        [
            "## Cost",
            "",
            f"One {r['task']} canonical episode of {r['low_level_steps']} low-level steps in SkillEnv, then "
            f"bare `FrankaKitchen-v1` stepped with the same actions right after, {r['rounds']} rounds: "
            f"**SkillEnv costs {r['overhead']:+.1%}** (median of the rounds' ratios; "
            f"{r['bare_ms_per_step']:.2f} ms a step bare, {r['skill_env_ms_per_step']:.2f} ms in SkillEnv). "
            f"{provenance(record)}",
        ]
    )


def vector_envs(record: dict) -> str:
    r = record["results"]
    return "\n".join(
        [
            "## Several envs at once",
            "",
            f"One SkillEnv stepped in the benchmark's process, then {r['copies']} copies in Gymnasium's "
            f"`AsyncVectorEnv` (start method {r['context']}), {r['skill_steps']} random skills each, "
            f"{r['rounds']} rounds: **{r['speed_up']:.2f}x the kitchen steps a second** (median of the "
            f"rounds' ratios; {r['one_env_steps_per_s']:.0f} against {r['async_steps_per_s']:.0f} steps a "
            f"second). {provenance(record)}",
        ]
    )


def backends(record: dict) -> str:
    r = record["results"]
    names = list(r["backends"])
    lines = [
        "## Back ends",
        "",
        f"The same episodes ({r['episodes']['demonstrations']} expert demonstrations, "
        f"{r['episodes']['playbacks']} SkillEnv playbacks) on each back end, median of {r['rounds']} "
        f"alternating rounds, each pool warmed up first. {provenance(record)}",
        "",
        "| back end | demonstrations / s | playbacks / s | pool start |",
        "| --- | --- | --- | --- |",
    ]
    for name in names:
        row = r["backends"][name]
        cells = [
            f"{row[w]['episodes_per_second']:.2f} (x{row[w]['speed_over_one_worker']:.2f})"
            for w in ("demonstrations", "playbacks")
        ]
        lines.append(f"| {name} | {cells[0]} | {cells[1]} | {row['pool_start_s']:.1f} s |")
    ray = r["backends"][names[-1]]
    lines += [
        "",
        f"(x: speed over one local worker.) Ray's overhead over local processes with as many workers: "
        f"{1000 * ray['demonstrations']['overhead_per_episode_s']:+.0f} ms per demonstration, "
        f"{1000 * ray['playbacks']['overhead_per_episode_s']:+.0f} ms per playback, besides its start "
        "(a Ray instance and its actors; local processes start with their first job, in the warm-up). "
        "An episode's seed decides it: every back end gave the same actions and the same playbacks.",
    ]
    return "\n".join(lines)


def high_level(record: dict, image: Path | None) -> str:
    r = record["results"]
    runs, ceiling, seeds = r["learned"], r["best_fixed_orders"], r["seeds"]
    config = runs[0]["config"]
    flat = r["flat_ppo"]
    episodes = len(ceiling["tasks"][0]["subtasks_done"])
    lines = [
        "## One high-level policy for every task",
        "",
        f"DQN over the skills, {config['skill_steps']:,} skill steps per training "
        f"seed, trained on {35 - len(runs[0]['held_out'])} of the 35 sets of four subtasks and judged on "
        f"the {len(runs[0]['held_out'])} held out, {episodes} episodes each, all-four success; the "
        f"references on the same tasks and seeds. {provenance(record)}",
        "",
        "| held-out task | "
        + " | ".join(f"learned, seed {s}" for s in seeds)
        + " | best fixed order | random skills | PPO on raw actions |",
        "|" + " --- |" * (len(seeds) + 4),
    ]
    rows = zip(
        *(run["final"]["tasks"] for run in runs),
        ceiling["tasks"],
        r["random_skills"]["tasks"],
        flat["tasks"],
        strict=True,
    )
    for *own, best, random_row, flat_row in rows:
        cells = [pct(o["all"]) for o in own]
        cells += [
            f"{pct(best['all'])} ({', '.join(best['order'])})",
            pct(random_row["all"]),
            pct(flat_row["all"]),
        ]
        lines.append(f"| {', '.join(best['task'])} | " + " | ".join(cells) + " |")
    ratios = ", ".join("-" if x is None else f"{x:.2f}" for x in r["ratios_to_best_orders"])
    minutes = [run["seconds"] / 60 for run in runs]
    share = np.mean([run["seconds_split"]["simulator"] / run["seconds"] for run in runs])
    learner = np.mean([run["seconds_split"]["learner"] / run["seconds"] for run in runs])
    lines += [
        "",
        "**Learned, per training seed: all four "
        + ", ".join(pct(run["final"]["all"]) for run in runs)
        + " (subtasks an episode "
        + ", ".join(f"{run['final']['subtasks']:.2f}" for run in runs)
        + f"); the best fixed orders {pct(ceiling['all'])} ({ceiling['subtasks']:.2f}): ratios {ratios}.**",
        "(The best fixed order of a task: every order of it the experts can do tried on two selection "
        "episodes on other seeds, ties to the first tried, then measured on the evaluation seeds.)",
        f"Random skills: {pct(r['random_skills']['all'])} ({r['random_skills']['subtasks']:.2f} subtasks). "
        f"PPO on raw actions for {flat['low_level_steps']:,} kitchen steps, as many as seed {flat['seed']}'s "
        f"training ({flat['seconds'] / 60:.0f} min): {pct(flat['all'])} ({flat['subtasks']:.2f} subtasks).",
        f"Training took {min(minutes):.0f}-{max(minutes):.0f} min a seed on the machine above: "
        f"{share:.0%} of it in the kitchen and the skills' policies, {learner:.1%} in the learner, the rest "
        "in the held-out evaluations along the way.",
    ]
    if image is not None:
        lines += ["", f"![learning curves on the held-out tasks](results/{image.name})"]
    return "\n".join(lines)


def data_curve(record: dict, image: Path | None) -> str:
    from loki_gym.scorecard import spread_by

    r = record["results"]
    rows = sorted(r["rows"], key=lambda x: (x["budget"], x["seed"]))
    seeds = sorted({x["seed"] for x in rows})
    cell, order = pct(rows[0]["cell_pass"]), pct(rows[0]["order_pass"])
    lines = [
        "## How much data the skills need",
        "",
        f"The kitchen recipe fitted on the first B training demonstrations of each task of "
        f"`{r['dataset_id']}` (the main job's data, a tenth of each task held out), for training "
        f"seeds {', '.join(map(str, seeds))}; each library judged strictly on every hand-over and on "
        f"{r['orders']} random unseen orders, {r['episodes']} episodes a cell and an order. "
        f"{provenance(record)}",
        "",
        f"| demonstrations per task | training seed | hand-over cells at or above {cell} | random orders, "
        f"mean | orders at or above {order} | random orders, the kitchen's count |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for x in rows:
        lines.append(
            f"| {x['budget']} | {x['seed']} | {x['cells_passed']} of {x['cells']} | "
            f"{pct(x['orders_mean'])} | {x['orders_passed']} of {r['orders']} | "
            f"{pct(x['orders_kitchen_mean'])} |"
        )
    lines += ["", "Per budget, over the training seeds (median, lowest-highest):", ""]
    for b in spread_by(rows, "budget"):
        (mean, low, high), (cells, fewest, most) = b["orders_mean"], b["cells_passed"]
        lines.append(
            f"- {b['budget']} per task: random orders {pct(mean)} ({pct(low)}-{pct(high)}); hand-over "
            f"cells at or above {cell} {cells:.0f} ({fewest}-{most}) of {b['cells']}."
        )
    if image is not None:
        lines += ["", f"![composition against demonstrations per task](results/{image.name})"]
    return "\n".join(lines)


def data_styles(record: dict) -> str:
    from loki_gym.scorecard import spread_by

    r = record["results"]
    from loki_gym.recording_styles import STYLES

    rows = sorted(r["rows"], key=lambda x: (list(STYLES).index(x["style"]), x["seed"]))
    cell, order = pct(rows[0]["cell_pass"]), pct(rows[0]["order_pass"])
    lines = [
        "## Two ways of recording",
        "",
        "The same pipeline on demonstrations that go back to the kitchen's start posture after "
        "every subtask (`rest`, the main job's data) and on demonstrations recorded straight on, "
        "as people record (`direct`: `loki generate --handover direct --episodes 100 --dataset-id "
        "loki/kitchen-direct-v1`), each with the kitchen recipe for its style (`Recipe.for_style`), for "
        f"several training seeds; canonical playback {2 * r['episodes']} episodes a task, every "
        f"hand-over and {r['orders']} random unseen orders {r['episodes']} episodes each, judged "
        f"strictly. {provenance(record)}",
        "",
        f"| data | training seed | canonical MBTH, MKSH, MSSH | hand-over cells at or above {cell} "
        f"| random orders, mean | orders at or above {order} | random orders, the kitchen's count |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for x in rows:
        canonical = ", ".join(pct(x["canonical"][k]) for k in sorted(x["canonical"]))
        lines.append(
            f"| {x['style']} | {x['seed']} | {canonical} | {x['cells_passed']} of {x['cells']} | "
            f"{pct(x['orders_mean'])} | {x['orders_passed']} of {r['orders']} | "
            f"{pct(x['orders_kitchen_mean'])} |"
        )
    lines += ["", "Per style, over the training seeds (median, lowest-highest):", ""]
    for s in spread_by(rows, "style"):
        (mean, low, high), (cells, fewest, most) = s["orders_mean"], s["cells_passed"]
        canonical, worst, best = s["canonical_lowest"]
        lines.append(
            f"- {s['style']}: random orders {pct(mean)} ({pct(low)}-{pct(high)}); hand-over cells at or "
            f"above {cell} {cells:.0f} ({fewest}-{most}) of {s['cells']}; the lowest canonical task "
            f"{pct(canonical)} ({pct(worst)}-{pct(best)})."
        )
    return "\n".join(lines)


def _load(records: Path, name: str) -> dict | None:
    path = records / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _spread(triple, percent: bool = True) -> str:
    median, low, high = triple
    show = pct if percent else (lambda x: f"{x:.0f}")
    return f"{show(median)} ({show(low)}-{show(high)})"


def _canonical_row(res: dict) -> tuple[str, str, str]:
    rates = [f"{k.split()[0]} {pct(v['all'])}" for k, v in sorted(res["rows"].items()) if "canonical" in k]
    return (
        f"canonical playback ({res['episodes']} episodes a task, strict)",
        ", ".join(rates),
        "canonical-playback",
    )


def _orders_row(res: dict) -> tuple[str, str, str]:
    m, episodes = res["summary"], res["seeds"][1] - res["seeds"][0] + 1
    named = (("paper_mean", "the paper's execution"), ("flat_bc_mean", "flat BC"))
    refs = "".join(f"; {label} {pct(m[key])}" for key, label in named if key in m)
    figures = (
        f"mean {pct(m['mean'])} (the kitchen's count {pct(m.get('kitchen_mean'))}; experts "
        f"{pct(m['experts_mean'])}), {m['passed']} of {m['orders']} at or above "
        f"{pct(m['pass_mark'])}{refs}"
    )
    what = f"{m['orders']} random orders no demonstration had (of {res['pool']}), {episodes} episodes each"
    return what, figures, "random-unseen-orders"


def _handovers_row(res: dict) -> tuple[str, str, str]:
    h, episodes = res["summary"]["skills"], res["seeds"][1] - res["seeds"][0] + 1
    figures = f"{h['passed']} of {h['measurable']} cells at or above {pct(h['pass_mark'])}"
    figures += f", the lowest {pct(h['lowest'])}"
    what = f"hand-overs: skill B right after skill A, {h['cells']} cells, {episodes} episodes each"
    return what, figures, "hand-overs"


def _spread_figures(group: dict, name: str) -> str:
    figures = f"{name}: orders {_spread(group['orders_mean'])}, cells {_spread(group['cells_passed'], False)}"
    figures += f" of {group['cells']}"
    if "canonical_lowest" in group:
        figures += f", lowest canonical {_spread(group['canonical_lowest'])}"
    return figures


def _curve_row(res: dict) -> tuple[str, str, str]:
    from loki_gym.scorecard import spread_by

    groups = spread_by(sorted(res["rows"], key=lambda x: x["budget"]), "budget")
    figures = "; ".join(_spread_figures(b, f"{b['budget']} a task") for b in groups)
    what = f"how much data (median over seeds, lowest-highest; {res['episodes']} episodes a cell)"
    return what, figures, "how-much-data-the-skills-need"


def _styles_row(res: dict) -> tuple[str, str, str]:
    from loki_gym.scorecard import spread_by

    figures = "; ".join(_spread_figures(x, x["style"]) for x in spread_by(res["rows"], "style"))
    what = f"two ways of recording (median over seeds, lowest-highest; {res['episodes']} episodes a cell)"
    return what, figures, "two-ways-of-recording"


def _high_level_row(res: dict) -> tuple[str, str, str]:
    learned = ", ".join(pct(run["final"]["all"]) for run in res["learned"])
    seeds = ", ".join(map(str, res["seeds"]))
    figures = (
        f"held-out tasks all four {learned} (seeds {seeds}); the best fixed orders "
        f"{pct(res['best_fixed_orders']['all'])}, random skills {pct(res['random_skills']['all'])}, "
        f"PPO on raw actions {pct(res['flat_ppo']['all'])}"
    )
    return "one DQN over the skills for every task", figures, "one-high-level-policy-for-every-task"


def _overhead_row(res: dict) -> tuple[str, str, str]:
    return "SkillEnv's cost over bare `FrankaKitchen-v1` steps", f"{100 * res['overhead']:+.1f}%", "cost"


#: The README's rows: the record each reads and how.
README_ROWS = {
    "skill_env_success": _canonical_row,
    "random_orders": _orders_row,
    "handovers": _handovers_row,
    "data_curve": _curve_row,
    "data_styles": _styles_row,
    "high_level": _high_level_row,
    "skill_env_overhead": _overhead_row,
}


def readme_table(records: Path) -> str:
    """The README's results table: one row a record, its headline figures and its command."""
    rows = ["| | figures | command |", "| --- | --- | --- |"]
    for name, make in README_ROWS.items():
        if (record := _load(records, name)) is not None:
            what, figures, section = make(record["results"])
            rows.append(
                f"| {what} | {figures} | `{record['command']}` ([results](docs/results.md#{section})) |"
            )
    return "\n".join(rows)


README_TABLE = (
    "<!-- results table: generated by benchmarks/results_page.py -->",
    "<!-- end of results table -->",
)


def readme(text: str, records: Path) -> str:
    """`text` (the README) with its results table made from the records."""
    start, end = README_TABLE
    a, b = text.index(start) + len(start), text.index(end)
    return text[:a] + "\n" + readme_table(records) + "\n" + text[b:]


def page(records: Path) -> str:
    def load(name: str) -> dict | None:
        path = records / f"{name}.json"
        return json.loads(path.read_text()) if path.exists() else None

    sections = [INTRO.strip()]
    if (r := load("skill_env_success")) is not None:
        sections.append(canonical(r))
    if (r := load("handovers")) is not None:
        image = records / "handovers.png"
        sections.append(handovers(r, image if image.exists() else None))
    if (r := load("random_orders")) is not None:
        sections.append(random_orders(r))
    if (r := load("data_curve")) is not None:
        image = records / "data_curve.png"
        sections.append(data_curve(r, image if image.exists() else None))
    if (r := load("data_styles")) is not None:
        sections.append(data_styles(r))
    if (r := load("high_level")) is not None:
        image = records / "high_level_curve.png"
        sections.append(high_level(r, image if image.exists() else None))
    if (r := load("skill_env_overhead")) is not None:
        sections.append(overhead(r))
    if (r := load("vector_envs")) is not None:
        sections.append(vector_envs(r))
    if (r := load("backends")) is not None:
        sections.append(backends(r))
    return "\n\n".join(sections) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--records", type=Path, default=ROOT / "docs" / "results", help="folder of records")
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "results.md", help="page to write")
    parser.add_argument(
        "--readme", type=Path, default=ROOT / "README.md", help="README whose results table to write"
    )
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if the page is not what the records make"
    )
    args = parser.parse_args()
    if not args.records.is_dir():
        parser.error(f"--records {args.records} is not a folder of benchmark records")
    sys.path.insert(0, str(ROOT))
    outputs = {args.page: page(args.records), args.readme: readme(args.readme.read_text(), args.records)}
    if args.check:
        stale = [path for path, text in outputs.items() if not path.exists() or path.read_text() != text]
        if stale:
            names = " and ".join(map(str, stale))
            sys.exit(f"{names}: is not what {args.records} makes: run python benchmarks/results_page.py")
        print(f"{args.page} and {args.readme} are up to date")
        return
    from loki_gym.writing import staged_file

    for path, text in outputs.items():
        with staged_file(path) as staging:
            staging.write_text(text)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
