"""The layering ARCHITECTURE.md states, checked on the import graph of the package.

Every ``import`` / ``from ... import`` of an overseg module counts, at module level or inside a
function (optional third-party packages are not part of the graph). The units are the
top-level modules and packages of ``python/overseg``; ``LAYERS`` lists them bottom-up. A unit
may import units of lower layers and itself, nothing of its own layer or above. Also checked:
no import cycle between units, no private name (``_x``) imported from another module or read
as ``module._x``, only ``ops`` imports ``_core``, no module over 800 lines, and ``tests/``
mirrors the package folders.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "python" / "overseg"
TESTS = Path(__file__).resolve().parent

ARCHITECTURE = PKG.parents[1] / "ARCHITECTURE.md"


def _layers_from_architecture() -> list[tuple[str, ...]]:
    """The layer table of ARCHITECTURE.md (``| N | `unit`, `unit` | ... |``), bottom-up: the
    document states the layering and this test holds the code to it."""
    rows = {}
    for line in ARCHITECTURE.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\|\s*(\d+)\s*\|([^|]*)\|", line)
        if m:
            rows[int(m.group(1))] = tuple(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", m.group(2)))
    return [rows[i] for i in sorted(rows)]


# bottom-up; a unit sees only the units of the layers below it
LAYERS: list[tuple[str, ...]] = _layers_from_architecture()
# the deprecated aliases of moved modules forward to their new home; they are leaves that
# nothing inside the package may import
ALIASES: tuple[str, ...] = ("_pipeline",)
MAX_LINES = 800

LAYER_OF = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def _module_name(path: Path) -> tuple[str, bool]:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join(parts), is_pkg


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _resolve(node: ast.ImportFrom, module: str, is_pkg: bool) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_module(dotted: str) -> bool:
    if dotted == "overseg._core":  # the compiled extension
        return True
    path = PKG.parent.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


class _Imports(ast.NodeVisitor):
    """Collects (target module, imported names, line) and ``alias._private`` reads."""

    def __init__(self, module: str, is_pkg: bool):
        self.module, self.is_pkg = module, is_pkg
        self.found: list[tuple[str, list[str], int]] = []
        self.module_aliases: dict[str, str] = {}
        self.private_reads: list[tuple[str, str, int]] = []

    def visit_Import(self, node: ast.Import) -> None:
        for a in node.names:
            if a.name == "overseg" or a.name.startswith("overseg."):
                self.found.append((a.name, [], node.lineno))
                if a.asname:
                    self.module_aliases[a.asname] = a.name
        self.generic_visit(node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        target = _resolve(node, self.module, self.is_pkg)
        if target == "overseg" or target.startswith("overseg."):
            names = [a.name for a in node.names]
            self.found.append((target, names, node.lineno))
            for a in node.names:
                sub = f"{target}.{a.name}"
                if _is_module(sub):
                    self.module_aliases[a.asname or a.name] = sub
        self.generic_visit(node)

    def visit_Attribute(self, node: ast.Attribute) -> None:
        if (
            isinstance(node.value, ast.Name)
            and node.value.id in self.module_aliases
            and _private(node.attr)
        ):
            self.private_reads.append((self.module_aliases[node.value.id], node.attr, node.lineno))
        self.generic_visit(node)


def _scan() -> dict[str, tuple[Path, _Imports]]:
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        module, is_pkg = _module_name(path)
        v = _Imports(module, is_pkg)
        v.visit(ast.parse(path.read_text(), str(path)))
        out[module] = (path, v)
    return out


SCAN = _scan()


def _edges() -> list[tuple[str, str, str, int]]:
    """(importing module, imported module, its unit, line) for every overseg import."""
    edges = []
    for module, (_, v) in SCAN.items():
        for target, names, line in v.found:
            if target == "overseg" and names and all(n.startswith("__") for n in names):
                continue  # package metadata (__version__) is no dependency on the facade
            targets = [target]
            if target == "overseg":  # from overseg import x: the unit is x when x is a module
                targets = [f"overseg.{n}" for n in names if _is_module(f"overseg.{n}")] or [target]
            for t in targets:
                edges.append((module, t, _unit(t), line))
    return edges


def test_architecture_states_the_layers():
    assert len(LAYERS) >= 10 and all(LAYERS), LAYERS
    assert LAYERS[0] == ("errors", "_core") and "cli" in LAYERS[-2]
    seen = [u for layer in LAYERS for u in layer]
    assert len(seen) == len(set(seen)), "a unit named in two layers"


def test_every_unit_has_a_layer():
    units = {_unit(m) for m in SCAN} | {"_core"}
    missing = sorted(u for u in units - set(LAYER_OF) if u not in ALIASES)
    assert not missing, f"top-level units without a layer in LAYERS: {missing}"


def test_no_upward_or_sideways_import():
    bad = []
    for module, target, unit, line in _edges():
        src = _unit(module)
        if src == unit or src in ALIASES:
            continue
        if unit in ALIASES:
            bad.append(f"{module}:{line} imports the deprecated alias {target}")
            continue
        if src in LAYER_OF and unit in LAYER_OF and LAYER_OF[unit] >= LAYER_OF[src]:
            bad.append(
                f"{module}:{line} imports {target} (layer {LAYER_OF[unit]} >= {LAYER_OF[src]})"
            )
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_cycle_between_units():
    graph: dict[str, set[str]] = {}
    for module, _, unit, _ in _edges():
        src = _unit(module)
        if src != unit:
            graph.setdefault(src, set()).add(unit)
    # Tarjan's strongly connected components
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles between top-level units: {cycles}"


def test_no_private_name_across_modules():
    bad = []
    for module, (_, v) in SCAN.items():
        for target, names, line in v.found:
            if target == module:
                continue
            last = target.rsplit(".", 1)[-1]
            if _private(last) and last != "_core":
                # a private module may be used inside its own package only
                if not module.startswith(target.rsplit(".", 1)[0] + "."):
                    bad.append(f"{module}:{line} imports the private module {target}")
            for n in names:
                if _private(n) and n != "_core":
                    bad.append(f"{module}:{line} imports {n} from {target}")
        for target, attr, line in v.private_reads:
            if target != module:
                bad.append(f"{module}:{line} reads {target}.{attr}")
    assert not bad, "private names used across modules:\n" + "\n".join(bad)


def test_only_ops_imports_core():
    bad = [f"{m}:{line}" for m, t, unit, line in _edges() if unit == "_core" and _unit(m) != "ops"]
    assert not bad, f"_core imported outside ops: {bad}"


def test_no_module_over_the_size_limit():
    big = []
    for _, (path, _) in SCAN.items():
        n = len(path.read_text().splitlines())
        if n > MAX_LINES:
            big.append(f"{path.relative_to(PKG)} ({n} lines)")
    assert not big, f"modules over {MAX_LINES} lines: {big}"


def test_tests_mirror_the_package():
    units = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    units |= {p.stem for p in PKG.glob("*.py")}
    extra = {"docs", "benchmarks", "packaging", "data"}  # tests of things outside the package
    folders = {p.name for p in TESTS.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))}
    stray = sorted(f for f in folders - units - extra)
    assert not stray, f"test folders that match no package unit: {stray}"
    loose = sorted(p.name for p in TESTS.glob("test_*.py"))
    allowed = {"test_layers.py", "test_lint.py"}
    assert not [n for n in loose if n not in allowed], (
        "test files outside the folders that mirror the package: "
        f"{[n for n in loose if n not in allowed]}"
    )
