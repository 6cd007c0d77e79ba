"""The house's figures: the import graph with deferred and typing-only imports counted, its back edges
and cycles, imports of another module's private names, and the longest functions.

    python bench/house_figures.py [--json]

Modules are those of ``emgpost`` and every first-party plugin package. An edge is "a imports b" where a and b are
modules of that set, counted once per pair, wherever the import statement is (module level, inside a function,
under ``TYPE_CHECKING``). A back edge runs from a lower layer of docs/architecture.md to a higher one, or between
the two halves of one layer; a cycle is a strongly connected set of two or more modules.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS = [  # lowest first; a module's layer is the longest prefix it matches
    ("face", ["emgpost"]),
    ("engine|semg", ["emgpost.engine", "emgpost.semg"]),
    ("jobs", ["emgpost.jobs"]),
    ("app|testing|api", ["emgpost.app", "emgpost.testing", "emgpost.api"]),
    ("entry", ["emgpost.__main__"]),  # `python -m emgpost`, above everything (pyproject's layers)
]


def modules() -> dict[str, Path]:
    found: dict[str, Path] = {}
    roots = [ROOT] + [p.parent for p in (ROOT / "plugins").glob("*/*/__init__.py")]
    for base in roots:
        for pkg in [ROOT / "emgpost"] if base == ROOT else [base]:
            for f in pkg.rglob("*.py"):
                if "__pycache__" in f.parts:
                    continue
                rel = f.relative_to(pkg.parent).with_suffix("")
                parts = list(rel.parts)
                if parts[-1] == "__init__":
                    parts = parts[:-1]
                found[".".join(parts)] = f
    return found


def _resolve(mod: str, node: ast.ImportFrom, is_pkg: bool) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(mods: dict[str, Path]) -> Iterator[tuple[str, str, str | None, int]]:
    """(importer, imported module, imported name or None, line)."""
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield mod, a.name, None, node.lineno
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(mod, node, is_pkg)
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    yield (mod, sub, None, node.lineno) if sub in mods else (mod, target, a.name, node.lineno)


def owner(name: str, mods: dict[str, Path]) -> str | None:
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def layer(mod: str) -> int | None:
    best, where = -1, None
    for i, (_n, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (mod == p or mod.startswith(p + ".")) and len(p) > best:
                best, where = len(p), i
    return where if mod.startswith("emgpost") else None


def half(mod: str) -> str:
    parts = mod.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else mod


def sccs(nodes: list[str], edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components, iteratively."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on, stack, out, counter = set(), [], [], [0]
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(sorted(edges.get(root, ()))))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def longest_functions(mods: dict[str, Path], most: int = 10) -> list[tuple[int, str]]:
    rows = []
    for path in mods.values():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno:
                rows.append((node.end_lineno - node.lineno + 1, f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"))
    return sorted(rows, reverse=True)[:most]


def figures() -> dict[str, object]:
    mods = modules()
    edges: dict[str, set[str]] = {}
    private = []
    for a, target, name, line in imports(mods):
        b = owner(target, mods)
        if b is None or b == a:
            continue
        edges.setdefault(a, set()).add(b)
        if name and name.startswith("_") and not name.startswith("__"):
            private.append(f"{mods[a].relative_to(ROOT)}:{line} {name} from {b}")
    n_edges = sum(len(v) for v in edges.values())
    back = []
    for a, bs in edges.items():
        for b in bs:
            la, lb = layer(a), layer(b)
            if la is None or lb is None:
                continue
            if lb > la or (lb == la and la in (1, 3) and half(a) != half(b)):
                back.append(f"{a} -> {b}")
    cycles = sccs(sorted(mods), edges)
    return {
        "modules": len(mods),
        "edges": n_edges,
        "back_edges": sorted(back),
        "cycles": cycles,
        "private_imports": sorted(private),
        "longest_functions": [f"{n} lines {where}" for n, where in longest_functions(mods)],
    }


def package_of(mod: str) -> str:
    """The room a module lives in, as the diagram draws it: emgpost's subpackages, the face, each plugin."""
    parts = mod.split(".")
    if parts[0] != "emgpost":
        return parts[0]
    if len(parts) > 1 and parts[1] in ("app", "jobs", "engine", "semg", "testing", "export"):
        return f"emgpost.{parts[1]}"
    if len(parts) > 1 and parts[1] == "__main__":
        return "python -m emgpost"
    return "emgpost (face)"


ROWS = [  # top to bottom, as docs/architecture.md draws the layers
    ["python -m emgpost"],
    ["emgpost.app", "emgpost.testing"],
    ["emgpost.jobs"],
    ["emgpost.engine", "emgpost.semg"],
    ["emgpost (face)", "emgpost.export"],
]


def diagram(path: Path) -> None:
    """The package-level import graph as an SVG, drawn from the code: rooms by layer, plugins at the bottom."""
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "emgpost"
    import matplotlib.pyplot as plt

    mods = modules()
    edges: dict[tuple[str, str], int] = {}
    for a, target, _name, _line in imports(mods):
        b = owner(target, mods)
        if b is None or b == a:
            continue
        pa, pb = package_of(a), package_of(b)
        if pa != pb:
            edges[pa, pb] = edges.get((pa, pb), 0) + 1
    plugins = sorted({package_of(m) for m in mods} - {p for row in ROWS for p in row})
    rows = [[p for p in row if p in {package_of(m) for m in mods}] for row in ROWS]
    rows += [plugins[0::2], plugins[1::2]]  # two rows of plugins, so their names fit
    row_of = {name: y for y, row in enumerate(rows) for name in row}
    pos = {}
    for y, row in enumerate(rows):
        for x, name in enumerate(row):
            pos[name] = ((x + 0.5) / len(row), 1.0 - y / (len(rows) - 1))

    def allowed(a: str, b: str) -> bool:  # the import rules of docs/architecture.md, room by room
        if a in plugins:
            return b in ("emgpost (face)", "emgpost.export")
        return row_of[b] > row_of[a] or (row_of[b] == row_of[a] == 4)

    fig, ax = plt.subplots(figsize=(15, 9))
    for (a, b), n in sorted(edges.items()):
        (x0, y0), (x1, y1) = pos[a], pos[b]
        ok = allowed(a, b)
        ax.annotate(
            "",
            xy=(x1, y1),
            xytext=(x0, y0),
            arrowprops={
                "arrowstyle": "->",
                "color": "0.65" if ok else "red",
                "lw": 0.4 + 0.12 * min(n, 12),
                "shrinkA": 9,
                "shrinkB": 9,
            },
        )
    for name, (x, y) in pos.items():
        label = name.removeprefix("emgpost_") if name in plugins else name
        fc = "#e8f0ff" if name in plugins else "white"
        ax.text(x, y, label, ha="center", va="center", fontsize=9, bbox={"boxstyle": "round", "fc": fc})
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.06, 1.06)
    ax.set_axis_off()
    ax.set_title(
        "emgpost, drawn from its imports (bench/house_figures.py --svg): rooms by layer, plugins (blue) below; "
        "grey: an import the rules allow, red: one they forbid",
        fontsize=10,
    )
    fig.savefig(path, format="svg", metadata={"Date": None})
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--svg", type=Path, help="also draw the rooms' import graph into this SVG file")
    args = ap.parse_args()
    if args.svg:
        diagram(args.svg)
    f = figures()
    if args.json:
        print(json.dumps(f, indent=1))
        return 0
    print(f"modules {f['modules']}, edges {f['edges']}, back edges {len(f['back_edges'])}, cycles {len(f['cycles'])}")
    for key in ("back_edges", "cycles", "private_imports", "longest_functions"):
        items = f[key]
        assert isinstance(items, list)
        print(f"{key.replace('_', ' ')}: {len(items)}")
        for item in items:
            print(f"  {item}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
