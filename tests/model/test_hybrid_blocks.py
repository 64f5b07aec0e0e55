"""The fused hybrid describe (overseg.model.hybrid.hybrid_describe): block by block, on
worker threads, bit for bit the whole-array recipe (the reference below is the recipe of
hybrid_inputs before the fusion, kept verbatim) followed by hybrid_embed."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from overseg import ops, segment, synthetic  # noqa: E402
from overseg.config import DEFAULT_CONFIG  # noqa: E402
from overseg.model import hybrid  # noqa: E402
from overseg.model.hybrid import (  # noqa: E402
    HYBRID_INPUTS,
    HybridEncoder,
    build_hybrid,
    hybrid_describe,
    hybrid_embed,
    hybrid_inputs,
)
from overseg.spatial import height_above_ground  # noqa: E402


def inputs_ref(local_xyz, neighbors, counts, height, voxel_size, eigen):
    """The (M, 18) inputs as whole-array numpy (the recipe hybrid_inputs must keep)."""
    m = len(local_xyz)
    out = np.empty((m, len(HYBRID_INPUTS)), dtype=np.float32)
    out[:, 0:4] = eigen
    z = np.asarray(local_xyz[:, 2], dtype=np.float32)
    zc = z - np.float32(z.mean())
    cols = np.empty((m, 6), dtype=np.float32)
    cols[:, 0:4] = eigen
    cols[:, 4] = zc
    cols[:, 5] = zc * zc
    s1 = ops.smooth_rows(cols, neighbors, 1, threads=1)
    s3 = ops.smooth_rows(s1, neighbors, 2, threads=1)
    out[:, 4:8] = s1[:, 0:4]
    out[:, 8:12] = s3[:, 0:4]
    out[:, 12] = np.log1p(np.maximum(np.asarray(height, dtype=np.float32), 0.0) / np.float32(4.0))
    inv_v = np.float32(1.0 / float(voxel_size))
    for col, s in ((13, s1), (15, s3)):
        mean_z = s[:, 4]
        spread = np.sqrt(np.maximum(s[:, 5] - mean_z * mean_z, 0.0))
        out[:, col] = np.tanh((zc - mean_z) * inv_v / np.float32(4.0))
        out[:, col + 1] = np.log1p(spread * inv_v)
    c = np.asarray(counts, dtype=np.float32)
    out[:, 17] = np.log(np.maximum(c, 1.0) / np.float32(max(float(np.median(c)), 1.0)))
    return out


@pytest.fixture(scope="module")
def graph():
    cloud = synthetic.generate_scene("urban", n_points=60_000, seed=5)
    size = 0.3
    g = ops.voxelize(cloud.xyz, size, threads=1)
    local = (g.means - g.origin).astype(np.float32)
    nb, _ = ops.knn_graph(local, 12, 1, threads=1)
    eigen = ops.geometric_features(local, nb, threads=1).as_array()
    h = height_above_ground(local, cell=1.0, window=25.0, origin=g.origin, threads=1)
    return dict(local=local, nb=nb, counts=g.counts, h=h, size=size, eigen=eigen)


def trained_like(seed=0, embed_weight=1.0):
    """A hybrid net with non-trivial weights and standardisation."""
    torch.manual_seed(seed)
    net = build_hybrid(embed_weight=embed_weight)
    rng = np.random.default_rng(seed)
    net.set_standardisation(rng.normal(size=18) * 0.3, rng.random(18) + 0.5)
    return net.eval()


def same_bits(a, b):
    return a.shape == b.shape and np.array_equal(a.view(np.uint32), b.view(np.uint32))


def test_inputs_equal_the_whole_array_recipe(graph):
    g = graph
    want = inputs_ref(g["local"], g["nb"], g["counts"], g["h"], g["size"], g["eigen"])
    s1 = ops.smooth_rows(g["eigen"], g["nb"], 1, threads=1)
    for kw in ({}, {"eigen": g["eigen"]}, {"eigen": g["eigen"], "eigen_s1": s1}):
        got = hybrid_inputs(
            g["local"], g["nb"], g["counts"], g["h"], voxel_size=g["size"], threads=2, **kw
        )
        assert same_bits(got, want)


@pytest.mark.parametrize("embed_weight", [1.0, 0.7])
def test_describe_equals_inputs_then_embed_for_any_block_and_thread_count(
    graph, monkeypatch, embed_weight
):
    g = graph
    net = trained_like(1, embed_weight)
    x = inputs_ref(g["local"], g["nb"], g["counts"], g["h"], g["size"], g["eigen"])
    want = hybrid_embed(net, x, threads=1, scale=net.embed_weight)
    s1 = ops.smooth_rows(g["eigen"], g["nb"], 1, threads=1)
    m = len(x)
    for block, threads in ((1 << 14, 1), (1000, 2), (777, 3), (m + 5, 2)):
        monkeypatch.setattr(hybrid, "_BLOCK", block)
        # written into the right-hand columns of a wider matrix, as the provider does
        desc = np.full((m, 5 + 8), -7.0, dtype=np.float32)
        stages = []
        hybrid_describe(
            net, g["local"], g["nb"], g["counts"], g["h"], voxel_size=g["size"],
            out=desc[:, 5:], eigen=g["eigen"], eigen_s1=s1, threads=threads,
            done=stages.append,
        )  # fmt: skip
        assert stages == ["descriptors"]
        assert same_bits(np.ascontiguousarray(desc[:, 5:]), want)
        assert (desc[:, :5] == -7.0).all()


def test_block_mlp_equals_forward_and_a_custom_forward_is_kept(graph):
    rng = np.random.default_rng(2)
    x = (rng.normal(size=(5000, 18)) * 3).astype(np.float32)
    for seed in (0, 3):
        net = trained_like(seed)
        with torch.inference_mode():
            want = net(torch.from_numpy(x.copy())).numpy()
        out = np.empty((len(x), 8), dtype=np.float32)
        mlp = hybrid._BlockMlp(net, 2048)
        assert mlp.plain
        with torch.inference_mode():
            for a in range(0, len(x), 2048):
                mlp(x[a : a + 2048].copy(), out[a : a + 2048], 1.0)
        assert same_bits(out, want)

    class Doubled(HybridEncoder):
        def forward(self, t):
            return 2 * super().forward(t)

    net2 = Doubled(trained_like(4).config)
    net2.load_state_dict(trained_like(4).state_dict())
    net2.eval()
    assert not hybrid._BlockMlp(net2, 16).plain
    g = graph
    out = np.empty((len(g["local"]), 8), dtype=np.float32)
    hybrid_describe(
        net2, g["local"], g["nb"], g["counts"], g["h"], voxel_size=g["size"], out=out, threads=2
    )
    x = inputs_ref(g["local"], g["nb"], g["counts"], g["h"], g["size"], g["eigen"])
    assert same_bits(out, hybrid_embed(net2, x, threads=1))


def test_describe_restores_torch_threads_and_raises_worker_errors(graph):
    g = graph
    before = torch.get_num_threads()
    out = np.empty((len(g["local"]), 8), dtype=np.float32)

    class Broken(HybridEncoder):
        def forward(self, t):
            raise RuntimeError("broken forward")

    bad = Broken(trained_like(0).config).eval()
    with pytest.raises(RuntimeError, match="broken forward"):
        hybrid_describe(
            bad, g["local"], g["nb"], g["counts"], g["h"], voxel_size=g["size"], out=out,
            threads=2,
        )  # fmt: skip
    assert torch.get_num_threads() == before


@pytest.mark.parametrize(
    "weights", [{}, {"normal": 0.5}, {"eigen": 0.5}, {"eigen": 0.0}, {"eigen": 2.0, "xyz": 0.0}]
)
@pytest.mark.parametrize("smoothing", [1, 2])
def test_provider_descriptors_are_the_geometric_columns_then_the_embedding(
    graph, weights, smoothing
):
    """The provider's shortcuts (its first round made by hybrid_rounds when the geometric
    eigen columns are exactly that round, or read back from them) change no bit."""
    from dataclasses import replace

    from overseg.model.provider import HybridProvider, _fuse_first_round
    from overseg.providers import DescribeRequest, GeometricProvider
    from overseg.voxel_graph import VoxelGraph

    g = graph
    cfg = replace(
        DEFAULT_CONFIG, smoothing=smoothing, weights=replace(DEFAULT_CONFIG.weights, **weights)
    )
    assert _fuse_first_round(cfg) == (smoothing == 1 and not weights.get("eigen") == 0.0
                                      and "normal" not in weights)  # fmt: skip
    vg = VoxelGraph(
        voxel_size=g["size"], origin=np.zeros(3), inverse=np.zeros(0, np.int64),
        n_voxels=len(g["local"]), coords=None, centroids=None, local=g["local"],
        counts=g["counts"], features=None, neighbors=g["nb"],
    )  # fmt: skip
    net = trained_like(7, 0.8)
    got = HybridProvider(net).describe(vg, DescribeRequest(3.0, cfg, threads=2))
    want_geo = GeometricProvider().columns(vg, 3.0, cfg, 1)
    h = height_above_ground(g["local"], cell=1.0, window=25.0, origin=np.zeros(3), threads=1)
    x = inputs_ref(g["local"], g["nb"], g["counts"], h, g["size"], g["eigen"])
    want = np.concatenate([want_geo, hybrid_embed(net, x, threads=1, scale=0.8)], axis=1)
    assert same_bits(got, want)


def test_segment_gives_the_same_labels_for_any_thread_count():
    cloud = synthetic.generate_scene("urban", n_points=30_000, seed=8)
    net = trained_like(6)
    a = segment(cloud.xyz, 200, model=net, threads=2)
    b = segment(cloud.xyz, 200, model=net, threads=1)
    assert np.array_equal(a, b)


def test_provider_descriptor_rows_start_on_cache_lines(graph):
    """The descriptor array (geometric columns + embedding) starts on a 64-byte boundary, so
    each 16-value row the clustering gathers is one cache line; values as before."""
    from overseg.model.provider import HybridProvider
    from overseg.providers import DescribeRequest, GeometricProvider
    from overseg.voxel_graph import VoxelGraph

    g = graph
    vg = VoxelGraph(
        voxel_size=g["size"], origin=np.zeros(3), inverse=np.zeros(0, np.int64),
        n_voxels=len(g["local"]), coords=None, centroids=None, local=g["local"],
        counts=g["counts"], features=None, neighbors=g["nb"],
    )  # fmt: skip
    for prov in (HybridProvider(trained_like(3)), GeometricProvider()):
        d = prov.describe(vg, DescribeRequest(2.0, DEFAULT_CONFIG, threads=2))
        assert d.ctypes.data % 64 == 0 and d.flags.c_contiguous and d.dtype == np.float32
