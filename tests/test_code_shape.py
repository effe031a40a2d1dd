"""The code stays readable in one screen: no function over 60 lines, no class over 200,
in the toolkit and the Gymnasium side."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MOST = {ast.FunctionDef: 60, ast.AsyncFunctionDef: 60, ast.ClassDef: 200}


@pytest.mark.parametrize("package", ["skills", "loki_gym"])
def test_no_function_over_60_lines_and_no_class_over_200(package):
    long = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            most = MOST.get(type(node))
            if most is not None and node.end_lineno - node.lineno + 1 > most:
                where = f"{path.relative_to(ROOT)}:{node.lineno}"
                long.append(f"{where} {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert not long, f"over the limit: {long}"


def _imports() -> dict[str, set[str]]:
    """Module -> the modules of `skills` and `loki_gym` it imports, at the top or inside a
    function (a package's `__init__` importing its own modules aside: Python runs it first)."""
    modules = {}
    for package in ("skills", "loki_gym"):
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path

    def resolve(target: str) -> str | None:
        while target and target not in modules:
            target = target.rpartition(".")[0]
        return target or None

    graph = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets |= {resolve(f"{node.module}.{a.name}") for a in node.names}
            elif isinstance(node, ast.Import):
                targets |= {resolve(a.name) for a in node.names}
        graph[name] = {t for t in targets if t and t != name and not name.startswith(f"{t}.")}
        if path.name == "__init__.py":
            graph[name] = {t for t in graph[name] if not t.startswith(f"{name}.")}
    return graph


def test_the_house_has_no_import_loop_hidden_or_not_and_the_toolkit_no_kitchen():
    graph = _imports()
    assert not [
        (m, t) for m, ts in graph.items() if m.startswith("skills") for t in ts if t.startswith("loki_gym")
    ]
    assert_no_loop(graph)


def assert_no_loop(graph: dict[str, set[str]]) -> None:
    """AssertionError naming the loop if `graph` (node -> the nodes it imports) has one."""
    state: dict[str, int] = {}  # 1: on the path being walked, 2: done

    def walk(node: str, path: list[str]) -> None:
        state[node] = 1
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 1:
                loop = path[path.index(target) :] + [target]
                raise AssertionError(f"import loop: {' -> '.join(loop)}")
            if target not in state:
                walk(target, [*path, target])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            walk(node, [node])


def test_the_toolkit_never_names_the_application():
    """skills/ is arrays in, arrays out: its writer's stamp and its messages come from its caller."""
    named = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted((ROOT / "skills").glob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if re.search(r"loki[-_]gym|`loki |kitchen", line, re.IGNORECASE)
    ]
    assert not named, named


#: Sub-packages drawn as one box in the import graph.
GROUPS = (
    "loki_gym.commands",
    "loki_gym.motion",
    "loki_gym.experts",
    "loki_gym.envs",
    "loki_gym.data",
    "loki_gym.viz",
    "loki_gym.high_level",
    "skills.refiners",
)


def _group(module: str, toolkit_as_one: bool) -> str:
    if toolkit_as_one and module.startswith("skills"):
        return "skills"
    return next((g for g in GROUPS if module == g or module.startswith(f"{g}.")), module)


def import_graph(toolkit_as_one: bool) -> dict[str, set[str]]:
    """The import graph between the boxes (`GROUPS`, every other module its own box)."""
    boxes: dict[str, set[str]] = {}
    for module, targets in _imports().items():
        if not toolkit_as_one and not module.startswith("skills"):
            continue
        box = _group(module, toolkit_as_one)
        boxes.setdefault(box, set()).update(_group(t, toolkit_as_one) for t in targets)
        boxes[box].discard(box)
    return boxes


def draw(graph: dict[str, set[str]]) -> str:
    """One line a box that imports something, from the top (imported by none) down."""
    depth: dict[str, int] = {}

    def height(box: str) -> int:  # the longest way down from `box`
        if box not in depth:
            depth[box] = 1 + max((height(t) for t in graph.get(box, ())), default=-1)
        return depth[box]

    def short(box: str) -> str:
        return box.removeprefix("loki_gym.")

    order = sorted(graph, key=lambda b: (-height(b), b))
    return "\n".join(f"{short(b)} -> {', '.join(sorted(map(short, graph[b])))}" for b in order if graph[b])


def test_the_boxes_import_downwards_only():
    """No loop between sub-packages either: an arrow back up would make one."""
    for toolkit_as_one in (True, False):
        assert_no_loop(import_graph(toolkit_as_one))


def test_the_design_notes_draw_the_import_graph_as_it_is():
    text = (ROOT / "docs" / "design.md").read_text()
    for name, toolkit_as_one in (("loki_gym", True), ("skills", False)):
        drawn = draw(import_graph(toolkit_as_one))
        block = f"<!-- import graph: {name} -->\n```text\n{drawn}\n```"
        assert block in text, f"docs/design.md's {name} import graph is stale; it is now:\n{block}"


def test_the_envs_move_the_arm_without_the_demonstrators():
    """The skills' movers and the experts share `loki_gym.motion`; the envs never import the
    experts (what demonstrates is not what runs the skills)."""
    graph = import_graph(toolkit_as_one=True)
    assert "loki_gym.experts" not in graph["loki_gym.envs"]
    assert "loki_gym.motion" in graph["loki_gym.experts"]
