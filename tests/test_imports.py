"""The Python package has no import cycle, counting the imports inside functions too: a
cycle closed by a lazy import is still a cycle (docs/architecture.md, "Layers")."""

from __future__ import annotations

import ast
from pathlib import Path

import seqslam_rs

PACKAGE = Path(seqslam_rs.__file__).parent


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package (sources and extensions)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*")):
        if path.suffix not in (".py", ".so", ".pyd"):
            continue
        # the extension _core.abi3.so is the module _core
        parts = ("seqslam_rs",) + path.relative_to(PACKAGE).parent.parts + (path.name.split(".")[0],)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package's modules that ``name`` imports anywhere in its file, except under
    ``if TYPE_CHECKING:`` (never run)."""
    if path.suffix != ".py":
        return set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = {id(n) for node in ast.walk(tree)
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for n in ast.walk(node)}
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            within = package[:len(package) - node.level + 1] if node.level else []
            base = ".".join(within + ([node.module] if node.module else []))
            # `from . import plots` imports the module plots; `from . import x` a name of `.`
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in modules and t != name}
    return out


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    path: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        path.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                return path[path.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        state[n] = 2
        path.pop()
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_the_package_has_no_import_cycle():
    modules = _modules()
    graph = {name: _imports(name, path, modules) for name, path in modules.items()}
    assert "seqslam_rs.matching" in graph["seqslam_rs"]  # the graph is read at all
    cycle = _cycle(graph)
    assert cycle is None, " -> ".join(cycle)
