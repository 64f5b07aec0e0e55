"""overseg.providers: the descriptor-provider interface, the registry, lazy model loading,
and the one-way imports (pipeline -/-> model, model -/-> pipeline)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import overseg
import pytest
from conftest import modules_after
from overseg import InputError, SegmentConfig, pipeline, providers

PKG = Path(overseg.__file__).resolve().parent


def scene(n=8000, seed=1):
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.random((n, 2)) * 20.0, rng.normal(0.0, 0.05, n)]
    xyz[: n // 3, 2] += 3.0 * (xyz[: n // 3, 0] > 10)
    return xyz


class Doubled(providers.GeometricProvider):
    """A third-party provider: geometric descriptors with the eigen columns doubled."""

    name = "doubled"

    def describe(self, graph, request):
        d = super().describe(graph, request)
        d[:, 3:7] *= 2.0
        return d


def test_geometric_provider_is_the_default_and_satisfies_the_protocol():
    p = providers.resolve(None)
    assert isinstance(p, providers.GeometricProvider)
    assert isinstance(p, providers.DescriptorProvider)
    assert p.mode == "geometric" and p.net is None and p.voxel_size(SegmentConfig()) is None
    for spec in ("none", "geometric", ""):
        assert isinstance(providers.resolve(spec), providers.GeometricProvider)
    with pytest.raises(InputError, match="file not found"):
        providers.resolve("/no/such/checkpoint.pt")


def test_a_provider_object_plugs_into_segment():
    xyz = scene()
    p = Doubled()
    assert providers.resolve(p) is p
    det = overseg.segment(xyz, 40, model=p, return_details=True, threads=1)
    assert det.mode == "geometric" and det.n_superpoints > 0
    # the same as clustering the doubled descriptors through the stages
    cfg = SegmentConfig()
    g = pipeline.neighbours(pipeline.voxelize(xyz, voxel_size=det.voxel_size), provider=p)
    target, scale = pipeline.target_and_scale(g, 40, None, cfg.resolution, cfg)
    g = pipeline.describe(g, spatial_scale=scale, provider=p)
    np.testing.assert_array_equal(pipeline.cluster(g, target, threads=1), det.voxel_labels)
    ref = overseg.segment(xyz, 40, threads=1)
    assert not np.array_equal(ref, det.labels)  # the provider's descriptors were used


def test_a_provider_with_another_describe_signature_is_refused():
    class OldStyle(Doubled):
        def describe(self, graph, *, spatial_scale, config, threads, progress, done):
            raise AssertionError("not called")

    with pytest.raises(InputError, match=r"describe\(.*must take \(graph, request\)"):
        overseg.segment(scene(), 40, model=OldStyle())


def test_register_provider_and_the_learned_fallback(monkeypatch):
    monkeypatch.setattr(providers, "_FACTORIES", dict(providers._FACTORIES))
    with pytest.raises(InputError, match="name"):
        providers.register_provider("", lambda m: None)
    with pytest.raises(InputError, match="factory"):
        providers.register_provider("x", 3)

    def unavailable(model):
        raise ImportError("no torch here")

    providers.register_provider(providers.LEARNED, unavailable)
    assert providers.LEARNED in providers.registered_providers()
    with pytest.warns(RuntimeWarning, match="no torch here.*falling back to geometric"):
        assert type(providers.resolve("default")) is providers.GeometricProvider
    with pytest.warns(RuntimeWarning, match="overseg.choose_voxel_size"):
        overseg.choose_voxel_size(scene(500), model="default")
    ck = Path(__file__)  # an existing path that is no checkpoint: an error, not a fallback
    with pytest.raises(InputError, match="could not load"):
        providers.resolve(ck)

    seen = []
    providers.register_provider(providers.LEARNED, lambda m: seen.append(m) or Doubled())
    assert isinstance(providers.resolve("default"), Doubled) and seen == ["default"]


def test_learned_providers_register_themselves_on_first_use():
    pytest.importorskip("torch")
    from overseg.model import provider as model_provider  # noqa: F401 (registers)

    p = providers.resolve("default")
    assert p.name == "hybrid" and p.mode == "model" and p.net is not None
    assert isinstance(p, providers.DescriptorProvider)
    assert providers._FACTORIES[providers.LEARNED] is model_provider.learned_provider
    lay = p.layout(SegmentConfig(), 2)
    geo = providers.geometric_layout(SegmentConfig(), 2)
    assert lay.width == geo.width + p.net.out_dim and lay.feature_columns == geo.feature_columns


def test_geometric_mode_imports_no_model_code():
    code = (
        "import numpy as np, overseg\n"
        "x = np.random.default_rng(0).random((3000, 3)) * 10\n"
        "overseg.segment(x, 20, threads=1)\n"
        "from overseg import providers\n"
        "assert providers.LEARNED not in providers.registered_providers()\n"
    )
    bad = [m for m in modules_after(code) if m == "torch" or m.startswith("overseg.model")]
    assert not bad, bad


def _imports(path: Path) -> set[str]:
    """Absolute overseg module names a file imports (inside functions too)."""
    rel = path.relative_to(PKG.parent).with_suffix("").parts
    pkg = list(rel[:-1]) if path.name != "__init__.py" else list(rel[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return {m for m in out if m.startswith("overseg")}


@pytest.mark.parametrize(
    "unit, forbidden",
    [
        ("pipeline", ("overseg.model", "overseg.tiles", "overseg.cli", "overseg.evaluate")),
        ("providers.py", ("overseg.model", "overseg.pipeline", "overseg._pipeline")),
        # the data container: only the two lowest layers (its check_graph's errors)
        ("voxel_graph.py", ("overseg.",)),
        ("hierarchy.py", ("overseg.pipeline", "overseg.model", "overseg.providers")),
        (
            "model",
            (
                "overseg.pipeline",
                "overseg._pipeline",
                "overseg.evaluate",
                "overseg.dataset",
                "overseg.train",
                "overseg.protocol",
                "overseg.tiles",
            ),
        ),
    ],
)
def test_one_way_imports(unit, forbidden):
    root = PKG / unit
    files = sorted(root.rglob("*.py")) if root.is_dir() else [root]
    for f in files:
        for m in _imports(f):
            if unit == "voxel_graph.py" and m.split(".")[:2] in (["overseg", "errors"],
                                                                ["overseg", "validation"]):
                continue
            bad = [
                p
                for p in forbidden
                if m == p.rstrip(".")
                or m.startswith(p.rstrip(".") + ".")
                or (p.endswith(".") and m.startswith(p))
            ]
            assert not bad, f"{f.relative_to(PKG)} imports {m}"
