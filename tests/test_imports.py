"""The package's import graph: no circle (counting imports inside functions, and the package
``__init__`` files an import runs), and nothing outside ``globaldiff.cli`` imports the CLI."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if package else parts)] = (path, package)
    return out


def import_graph() -> dict[str, set[str]]:
    """``{module: the globaldiff modules it imports}``, every import statement anywhere in it."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, (path, package) in modules.items():
        here = name.split(".") if package else name.split(".")[:-1]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module != "__future__":
                base = here[: len(here) - node.level + 1] if node.level else []
                module = ".".join([*base, *([node.module] if node.module else [])])
                targets = [module, *(f"{module}.{alias.name}" for alias in node.names)]
            else:
                continue
            for target in targets:
                while target not in modules and "." in target:
                    target = target.rsplit(".", 1)[0]
                if target not in modules:
                    continue
                parts = target.split(".")
                # importing a.b.c runs a/__init__ and a/b/__init__ first
                for k in range(2, len(parts) + 1):
                    parent = ".".join(parts[:k])
                    if parent in modules and parent != name and not name.startswith(parent + "."):
                        deps.add(parent)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_every_module():
    graph = import_graph()
    assert {"globaldiff.training", "globaldiff.config", "globaldiff.cli.train"} <= set(graph)
    assert "globaldiff.training" in graph["globaldiff.cli.train"]


def test_no_import_circle():
    assert _cycles(import_graph()) == []


def test_a_circle_would_be_found():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_nothing_outside_the_cli_imports_it():
    offenders = {
        name: sorted(d for d in deps if d.startswith("globaldiff.cli"))
        for name, deps in import_graph().items()
        if not name.startswith("globaldiff.cli")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_only_librosa_import_imports_librosa():
    """Every librosa call goes through ``import_librosa``: an import beside it would compile
    librosa's numba kernels without the lock, and processes starting together can corrupt the
    cache (docs/faults.md). Tests and notebooks are held to it too: xdist runs them at once."""
    root = SRC.parent
    sources = [
        *SRC.rglob("*.py"),
        *(root / "tests").rglob("*.py"),
        *(root / "benchmarks").rglob("*.py"),
    ]
    offenders = []
    for path in sources:
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [alias.name for alias in node.names] if isinstance(node, ast.Import)
                else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            )  # fmt: skip
            if any(n == "librosa" or n.startswith("librosa.") for n in names):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    allowed = {"src/globaldiff/utils/librosa_import.py"}
    assert {o for o in offenders if o.split(":")[0] not in allowed} == set()
    notebooks = [
        p for p in (root / "notebooks").glob("*.ipynb") if "import librosa" in p.read_text()
    ]
    assert notebooks == []
