"""The layout of overseg.ops: one module per kernel family (as cpp/bindings/), the package
re-exports every public name, and only ops/ imports the native module."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import overseg
from overseg import ops

PACKAGE = Path(overseg.__file__).resolve().parent
FAMILIES = {
    "voxel": "voxel",
    "neighbors": "neighbors",
    "bev": "bev",
    "regions": "regions",
    "cluster": "cluster",
    "serialize": "serialization",
    "sparse": "sparse",
    "features": "features",
    "metrics": "metrics",
    "baselines": "baselines",
    "hybrid_rounds": "hybrid_rounds",
    "laz": "laz",
}


def test_one_module_per_binding_file():
    bindings = {p.stem for p in (PACKAGE.parents[1] / "cpp" / "bindings").glob("*.cpp")}
    if bindings:  # an sdist-less install has no cpp/ next to python/
        assert bindings - {"module"} == set(FAMILIES)
    modules = {p.stem for p in (PACKAGE / "ops").glob("*.py")}
    assert modules == set(FAMILIES.values()) | {"__init__", "common"}


def test_package_reexports_every_family_name():
    names = ["hardware_threads"]
    for mod in FAMILIES.values():
        m = importlib.import_module(f"overseg.ops.{mod}")
        for name in m.__all__:
            assert getattr(ops, name) is getattr(m, name), name
        names += m.__all__
    assert sorted(ops.__all__) == sorted(names)
    assert len(set(names)) == len(names)
    # the function, not the module of the same family
    assert callable(ops.serialize) and ops.serialize.__module__ == "overseg.ops.serialization"


def _imports_core(tree: ast.AST, module: str) -> bool:
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            if any(a.name.split(".")[:2] == ["overseg", "_core"] for a in node.names):
                return True
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")[: -node.level]
                base = ".".join(parts + ([base] if base else []))
            named = {a.name for a in node.names}
            if base.startswith("overseg._core") or (base == "overseg" and "_core" in named):
                return True
    return False


def test_only_ops_imports_the_native_module():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        module = ".".join(rel.parts)
        if path.name == "__init__.py":
            module = module[: -len(".__init__")] + ".__init__"
        if module.startswith("overseg.ops."):
            continue
        if _imports_core(ast.parse(path.read_text(encoding="utf-8")), module):
            offenders.append(module)
    assert offenders == []


def test_the_check_catches_a_core_import():
    assert _imports_core(ast.parse("from . import _core"), "overseg.render")
    assert _imports_core(ast.parse("from .._core import knn_f32"), "overseg.io.las")
    assert _imports_core(ast.parse("import overseg._core"), "overseg.render")
    assert not _imports_core(ast.parse("from . import ops"), "overseg.render")
