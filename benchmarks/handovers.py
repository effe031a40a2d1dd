"""Hand-over matrix: how each skill does right after every other skill, and from the start.

    python benchmarks/handovers.py [--library PATH] [--episodes 20] [--perturb-start 8]
        [--no-experts] [--out out/handovers]

A cell (A, B) plays skill A, then skill B, in SkillEnv from a perturbed start (random actions
drawn from the reset seed); the column "start" plays B alone. B's success is counted over
the episodes in which A left its subtask done, judged strictly (`loki_gym.success`: B's
subtask within the threshold when B ends, A's still at the end); the kitchen's own count is
printed beside it. The experts play the same pairs from the very
same starts, as the ceiling (`loki_gym.composition`). Seeds from 1,000,000 up, disjoint
from the demonstration seeds. Prints both tables and a summary, and writes `handovers.png`
(heat maps) and the record `handovers.json` to `--out`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, shown_path, write_record  # noqa: E402

from loki_gym.protocol import PROTOCOL  # noqa: E402


def table(matrix: dict, who: str, title: str) -> str:
    cells = {tuple(c): r for c, r in zip(matrix["cells"], matrix[who], strict=True)}
    names = list(dict.fromkeys(b for _, b in cells))
    cols = ["start", *names]
    width = 14
    lines = [title, f"{'skill B / after A':18s}" + "".join(f"{c[: width - 1]:>{width}s}" for c in cols)]
    for b in names:
        row = f"{b:18s}"
        for a in cols:
            if (a, b) not in cells:
                row += f"{'-':>{width}s}"
                continue
            rate, n = cells[(a, b)]
            row += f"{'n/a' if rate is None else f'{100 * rate:.0f}% ({n})':>{width}s}"
        lines.append(row)
    return "\n".join(lines)


def summary(matrix: dict, who: str) -> str:
    s = matrix["summary"][who]
    if not s["measurable"]:
        return "no cell measurable"
    failing = sorted(
        (r, a, b)
        for (a, b), (r, _) in zip(matrix["cells"], matrix[who], strict=True)
        if r is not None and r < s["pass_mark"]
    )
    where = ", ".join(
        f"{b} {'from the start' if a == 'start' else f'after {a}'} {100 * r:.0f}%" for r, a, b in failing
    )
    return (
        f"{s['passed']} of {s['measurable']} measurable cells at or above {s['pass_mark']:.0%} "
        f"({s['cells'] - s['measurable']} not measurable: A never succeeded), median "
        f"{100 * s['median']:.0f}%, lowest {100 * s['lowest']:.0f}%\n"
        f"  below {s['pass_mark']:.0%}: {where or 'none'}"
    )


def main() -> None:
    from loki_gym.commands.options import add_backend, backend_from_options
    from loki_gym.composition import handover_matrix
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from loki_gym.players import worker_pool
    from loki_gym.viz.figures import handover_heat_maps
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per cell (default 20)")
    parser.add_argument("--perturb-start", type=int, default=PROTOCOL.perturb_start)
    parser.add_argument("--out", default="out/handovers", help="folder for handovers.png and .json")
    parser.add_argument(
        "--no-experts",
        action="store_true",
        help="skills only: the experts' ceiling depends on the starts, not the library",
    )
    add_backend(parser)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    library = SkillLibrary.load(args.library)
    start = time.perf_counter()
    with worker_pool(backend=backend_from_options(args)) as pool:
        protocol = dataclasses.replace(PROTOCOL, perturb_start=args.perturb_start)
        matrix = handover_matrix(library, args.episodes, protocol, pool=pool, experts=not args.no_experts)
    seconds = time.perf_counter() - start
    first, last = matrix["seeds"]
    print(
        f"library {library.path}: {len(matrix['cells'])} cells, {args.episodes} episodes each, "
        f"seeds {first}-{last}\n"
    )
    print(table(matrix, "skills", "learned skills: success of B (%) where A succeeded (n)"))
    if "experts" in matrix:
        print()
        print(
            table(matrix, "experts", "scripted experts, same starts: success of B (%) where A succeeded (n)")
        )
    print(f"\nlearned skills: {summary(matrix, 'skills')}")
    print(f"learned skills by the kitchen's own count: {summary(matrix, 'skills_kitchen')}")
    if "experts" in matrix:
        print(f"scripted experts: {summary(matrix, 'experts')}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    handover_heat_maps(matrix, out / "handovers.png")
    write_record(out / "handovers.json", "handovers", {"library": shown_path(library.path)} | matrix, seconds)
    print(f"wrote {out / 'handovers.png'} and {out / 'handovers.json'} in {seconds:.0f} s")


if __name__ == "__main__":
    main()
