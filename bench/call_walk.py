"""The walk a newcomer takes through the code from a command's entry point: a static call graph
from `tdil_jax/train.py:_main` (or any MODULE:FUNCTION), depth first, each package function entered
once, calls in the order Python evaluates them (a call's arguments before the call). Prints the modules visited and how many calls take the walk back
into a module it had already entered and left (a chain that runs straight down counts none),
and the same count with every return from a callee into its caller's module added. Measures issue 45's "walk from train.py's arguments".

    python bench/call_walk.py                       # this checkout
    python bench/call_walk.py --root /tmp/old       # another checkout (e.g. git worktree add /tmp/old b5fbf1c)

Resolved calls: `f(...)` of a function defined in or imported into the module, `mod.f(...)` of
an imported package module (`from tdil_jax import loop` / `import tdil_jax.loop as loop`),
`Class(...)` (its __init__), `self.m(...)` in a class, and `Class.m(...)`; calls through other
objects (attributes, values) are not followed, the same on every checkout measured.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path


def load(root: Path) -> dict:
    """{module: (tree, {local name: (module, attr or None)})} of every module under root/tdil_jax."""
    pkg = root / "tdil_jax"
    mods = {}
    for p in pkg.rglob("*.py"):
        parts = p.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    out = {}
    for name, p in mods.items():
        tree = ast.parse(p.read_text())
        names = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("tdil_jax"):
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    names[a.asname or a.name] = (sub, None) if sub in mods else (node.module, a.name)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in mods:
                        names[a.asname or a.name.split(".")[0]] = (a.name, None) if a.asname else (a.name.split(".")[0], None)
        out[name] = (tree, names)
    return out


def functions(tree) -> dict:
    """{qualified name: node} of module-level functions, classes' methods, classes (-> __init__)."""
    out = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out[node.name] = node
        elif isinstance(node, ast.ClassDef):
            for m in node.body:
                if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    out[f"{node.name}.{m.name}"] = m
    return out


def walk(root: Path, module: str, func: str) -> tuple[list, list, list]:
    """(module of each step of the walk, module of each function entered, and (module, function,
    caller) of each function entered), depth first from module:func."""
    mods = load(root)
    funcs = {m: functions(t) for m, (t, _) in mods.items()}
    seen, seq, calls_into, records = set(), [], [], []

    def resolve(mod, cls, call):
        f = call.func
        names = mods[mod][1]
        if isinstance(f, ast.Name):
            if f.id in funcs[mod]:
                return mod, f.id
            if f"{f.id}.__init__" in funcs[mod]:
                return mod, f"{f.id}.__init__"
            if f.id in names:
                m, attr = names[f.id]
                if attr and m in funcs:
                    if attr in funcs[m]:
                        return m, attr
                    if f"{attr}.__init__" in funcs[m]:
                        return m, f"{attr}.__init__"
        elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            base = f.value.id
            if base == "self" and cls and f"{cls}.{f.attr}" in funcs[mod]:
                return mod, f"{cls}.{f.attr}"
            if f"{base}.{f.attr}" in funcs[mod]:
                return mod, f"{base}.{f.attr}"
            if base in names and names[base][1] is None and names[base][0] in funcs:
                m = names[base][0]
                if f.attr in funcs[m]:
                    return m, f.attr
                if f"{f.attr}.__init__" in funcs[m]:
                    return m, f"{f.attr}.__init__"
        return None

    def visit(mod, qual, caller=None):
        seen.add((mod, qual))
        seq.append(mod)
        calls_into.append(mod)
        records.append((mod, qual, caller))
        node, cls = funcs[mod][qual], qual.split(".")[0] if "." in qual else None
        calls = sorted((n for n in ast.walk(node) if isinstance(n, ast.Call)), key=lambda n: (n.end_lineno, n.end_col_offset))
        for call in calls:
            target = resolve(mod, cls, call)
            if target and target not in seen and target[1] in funcs[target[0]]:
                visit(*target, (mod, qual))
                seq.append(mod)   # back in the caller

    visit(module, func)
    return seq, calls_into, records


def returns(seq: list[str], calls_into: list[str]) -> tuple[int, int, int]:
    """(modules visited, calls that enter a module the walk had already left, and the same
    counting the steps back into each caller's module as well)."""
    back_all, left = 0, set()
    for prev, m in zip(seq, seq[1:]):
        if m != prev:
            left.add(prev)
            back_all += m in left
    # calls only: the walk enters callee modules in `calls_into` order; a call re-enters a module
    # when that module was entered before and the walk has been elsewhere since
    entered, reenter = set(), 0
    for i, m in enumerate(calls_into):
        if m in entered and (i == 0 or calls_into[i - 1] != m):
            reenter += 1
        entered.add(m)
    return len(set(seq)), reenter, back_all


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", default=str(Path(__file__).resolve().parents[1]))
    p.add_argument("--start", default="tdil_jax.train:_main", metavar="MODULE:FUNCTION")
    p.add_argument("--verbose", action="store_true", help="print the walk's module sequence")
    p.add_argument("--list", action="store_true", help="print each call back into a module already left")
    a = p.parse_args(argv)
    module, func = a.start.split(":")
    seq, calls_into, recs = walk(Path(a.root), module, func)
    n, reenter, back_all = returns(seq, calls_into)
    if a.verbose:
        collapsed = [m for i, m in enumerate(seq) if i == 0 or m != seq[i - 1]]
        print(" -> ".join(x.removeprefix("tdil_jax.") for x in collapsed))
    if a.list:
        for i, (m, q, c) in enumerate(recs):
            if any(r[0] == m for r in recs[:i]) and recs[i - 1][0] != m:
                print(f"  {c[0].removeprefix('tdil_jax.')}.{c[1]} -> {m.removeprefix('tdil_jax.')}.{q}")
    print(f"{a.start}: {n} modules; {reenter} calls back into a module already left "
          f"({back_all} counting each return into the caller's module too)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
