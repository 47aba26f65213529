"""The map of docs/architecture.md against the code: every module it names exists, every module
is on it, none is over 600 lines, and the imports of the package form no circle (lazy imports and
TYPE_CHECKING imports included: read from the source, nothing imported)."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "blf_mujoco"
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    """'blf_mujoco.x.y' -> its file (a package by its __init__.py)."""
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        parts = p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's imports of other modules of the package, at any depth of its code."""
    edges: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        seen = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative import
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                if not base.startswith("blf_mujoco"):
                    continue
                for a in node.names:
                    full = f"{base}.{a.name}"
                    seen.add(full if full in mods else base)
            elif isinstance(node, ast.Import):
                seen.update(a.name for a in node.names if a.name in mods)
        seen.discard(name)
        # The package itself is the face every "from blf_mujoco import x" passes; an edge to it is not
        # an edge to its modules.
        edges[name] = {m for m in seen if m in mods and m != "blf_mujoco"}
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_module_is_over_600_lines():
    long = {str(p.relative_to(ROOT)): n for p in _modules().values()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert long == {}


def test_the_imports_form_no_circle():
    edges = _edges(_modules())
    # a package's __init__ that only hands its modules' names on is not a step of a circle
    faces = {m for m, p in _modules().items() if p.name == "__init__.py"}
    inner = {m: {w for w in ws if w not in faces} for m, ws in edges.items() if m not in faces}
    assert _cycles(inner) == []


def test_the_architecture_page_names_every_module_and_only_modules_that_exist():
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    named = set(re.findall(r"`(blf_mujoco/[\w/]+(?:\.py|/))`", text))
    missing = sorted(n for n in named if not (ROOT / n.rstrip("/")).exists())
    assert missing == [], f"docs/architecture.md names files that do not exist: {missing}"
    files = {str(p.relative_to(ROOT)) for p in _modules().values()}
    on_map = {f for f in files if f in named or any(f.startswith(n) for n in named if n.endswith("/"))}
    assert sorted(files - on_map) == [], "modules missing from docs/architecture.md"
