"""The package's shape: no import cycles (lazy imports included), and the layering of docs/design.md, "Layout".

The import graph is read statically from every module's source (``import`` and ``from`` statements
anywhere in the file, inside functions too, except those under ``if TYPE_CHECKING:``), so a cycle
hidden by a lazy import is still a cycle.
"""

import ast
import pathlib

import pytest

import simassembly

ROOT = pathlib.Path(simassembly.__file__).parent
FRONT_ENDS = {
    "run", "compare", "regress", "train", "train_baselines", "bench_trial", "bench_pose", "dataset",
    "scene", "serve", "sweep", "bench_scan_accuracy", "bench_pool", "bench_soak", "bench_serve", "pairs", "view", "__main__",
}


def _module_name(path: pathlib.Path) -> str:
    parts = ("simassembly", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    return isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def _imports(path: pathlib.Path, modules: set[str]) -> set[str]:
    """The package modules ``path`` imports (a ``from X import y`` of a submodule y counts as X.y)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("simassembly"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("simassembly"):
                out.add(target)
                out.update(f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in out if m in modules and m != name}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in ROOT.rglob("*.py")}
    modules = set(paths)
    return {m: _imports(p, modules) for m, p in paths.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state:
                found = dfs(v)
                if found:
                    return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state:
            found = dfs(u)
            if found:
                return found
    return None


def test_the_graph_is_read(graph):
    assert "simassembly.control.planner" in graph and "simassembly.sim.robot" in graph["simassembly.control.planner"]
    assert "simassembly.families.registry" in graph["simassembly.families.cup"]


def test_no_import_cycles(graph):
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_a_cycle_would_be_found():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def _floor(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_policies_and_learning_import_no_simulator(graph):
    for m, deps in graph.items():
        if _floor(m) in ("policies", "learning"):
            bad = {d for d in deps if _floor(d) in ("sim", "control", "eval", "tasks", "families")}
            assert not bad, (m, bad)


def test_lower_floors_do_not_import_upper_ones(graph):
    order = ["families", "tasks", "sim", "control", "eval"]
    for m, deps in graph.items():
        if _floor(m) in order:
            above = set(order[order.index(_floor(m)) + 1:])
            bad = {d for d in deps if _floor(d) in above}
            assert not bad, (m, bad)
        if _floor(m) in ("families", "tasks", "sim", "control"):
            assert "simassembly.seeding" not in deps and "simassembly.eval.runner" not in deps, m


def test_no_library_module_imports_a_front_end(graph):
    front = {f"simassembly.{n}" for n in FRONT_ENDS}
    for m, deps in graph.items():
        if m not in front:
            assert not deps & front, (m, deps & front)
