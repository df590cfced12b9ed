"""The rows of docs/developing.md ("What may import what"), checked on every import in delis/.

Each module imports only from its own row or the rows below it, counting the imports inside
functions too, and no two modules import each other, directly or round a circle."""

from __future__ import annotations

import ast
from pathlib import Path

import delis

PKG = Path(delis.__file__).parent
ROWS = [
    {"errors", "classes", "calib", "progress", "_native", "_lzf"},
    {"geometry", "sample", "angles", "ground", "crop", "context", "segment", "sensors", "heap"},
    {"io", "boxes", "parallel", "track", "native"},
    {"clusters", "config"},
    {"classify", "pipeline", "evaluate"},
    {"api", "batch", "train", "view", "simulate"},
    {"cli"},
    {"experiments"},
]
ROW = {name: i for i, row in enumerate(ROWS) for name in row}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """The delis modules ``path`` imports, anywhere in it, as dotted names."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "delis"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "delis":
                continue
            # `from . import x` and `from .io import readers` name modules in the names
            for a in node.names:
                sub = f"{target}.{a.name}"
                found.add(sub if (PKG.parent / sub.replace(".", "/")).with_suffix(".py").exists()
                          or (PKG.parent / sub.replace(".", "/")).is_dir() else target)
    return found - {me}


def top(name: str) -> str:
    return name.split(".")[1] if "." in name else ""


GRAPH = {module_name(p): imports(p) for p in PKG.rglob("*.py")}


def test_every_top_level_module_has_a_row():
    names = {top(m) for m in GRAPH} - {"", "__main__"}
    assert names - set(ROW) == set(), "add them to a row here and in docs/developing.md"


def test_no_import_runs_up_a_row():
    up = [f"{m} (row {ROW[top(m)] + 1}) imports {t} (row {ROW[top(t)] + 1})"
          for m, targets in GRAPH.items() if top(m) in ROW
          for t in targets if top(t) in ROW and ROW[top(t)] > ROW[top(m)]]
    assert up == []


def test_no_import_circle():
    # modules only: a package's __init__ that re-exports its own modules is not a circle
    graph = {m: {t for t in ts if t in GRAPH and not m.startswith(t + ".") and not t.startswith(m + ".")}
             for m, ts in GRAPH.items()}
    done, stack, circles = set(), [], []

    def visit(m):
        if m in stack:
            circles.append(stack[stack.index(m):] + [m])
            return
        if m in done:
            return
        stack.append(m)
        for t in sorted(graph[m]):
            visit(t)
        stack.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)
    assert circles == []
