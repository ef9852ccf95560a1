"""The package's modules import only downward: no cycle, counting imports inside functions."""

import ast
from pathlib import Path

import tdil_jax

ROOT = Path(tdil_jax.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports anywhere in its source; `from pkg import sub`
    counts as importing the submodule only."""
    modules = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in modules)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                subs = {f"{node.module}.{a.name}" for a in node.names} & set(modules)
                deps |= subs
                if node.module in modules and len(subs) < len(node.names):  # names defined in the module
                    deps.add(node.module)
        graph[name] = deps - {name}
    return graph


def find_cycle(graph: dict[str, set[str]]):
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                return stack[stack.index(d):] + [d]
            if d not in state and (c := visit(d)):
                return c
        state[m] = "done"
        stack.pop()
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle():
    graph = import_graph()
    assert "tdil_jax.train" in graph and "tdil_jax.run.sweep" in graph["tdil_jax.train"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def layout_order() -> dict[str, int]:
    """docs/USAGE.md's '## Layout' (moved there from the README): the line each module or folder is
    listed on, by its name in the package (`io`, `envs`); the command lines share one line."""
    block = (Path(__file__).resolve().parents[1] / "docs" / "USAGE.md").read_text().split("## Layout", 1)[1].split("```")[1]
    order = {}
    for i, line in enumerate(block.splitlines()):
        if line.startswith("  ") and not line.startswith("   "):
            for name in line.strip().split("  ")[0].split():
                order[name.removesuffix(".py").removesuffix("/")] = i
    return order


def test_modules_import_only_what_the_readme_lists_above_them():
    order, graph = layout_order(), import_graph()
    pos = {m: order.get(m.split(".")[1]) for m in graph if m != "tdil_jax"}   # a folder's modules: its line
    assert [m for m, p in pos.items() if p is None] == [], "modules missing from docs/USAGE.md's Layout"
    upward = [f"{m} -> {d}" for m, deps in graph.items() if m in pos for d in deps if pos[d] > pos[m]]
    assert upward == [], "imports of modules listed below the importer: " + ", ".join(upward)
    assert layout_order()["envs"] < layout_order()["config"] < layout_order()["agent"] < layout_order()["run"]


def test_old_module_paths_are_the_moved_modules():
    """Users' `tdil_jax.<old>` imports still work, as the same module objects; the package
    itself imports only the new paths (an old one would hide from the layering check)."""
    import importlib

    from tdil_jax._moved import MOVED

    for old, new in MOVED.items():
        assert importlib.import_module(f"tdil_jax.{old}") is importlib.import_module(f"tdil_jax.{new}")
    from tdil_jax import sweep
    assert sweep.__name__ == "tdil_jax.run.sweep"
    modules = {module_name(p) for p in ROOT.rglob("*.py")}
    stale = []
    for path in ROOT.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
            stale += [f"{module_name(path)}: {n}" for n in names if n.startswith("tdil_jax.") and n not in modules]
            if isinstance(node, ast.ImportFrom) and node.module == "tdil_jax":
                stale += [f"{module_name(path)}: tdil_jax.{a.name}" for a in node.names if a.name in MOVED]
    assert stale == [], "imports of old module paths: " + ", ".join(stale)


def test_no_module_is_over_350_lines():
    """Small files (issue 45): a module that grows past 350 lines is split by what it does."""
    long = {module_name(p): n for p in ROOT.rglob("*.py") if (n := len(p.read_text().splitlines())) > 350}
    assert long == {}, f"modules over 350 lines: {long}"
