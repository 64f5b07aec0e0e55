"""The validation vocabulary of overseg.validation: one rule each for counts, positive
numbers, numbers >= 0, finite numbers, scheduler addresses and array byte order."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from overseg import SegmentConfig, segment
from overseg.errors import InputError
from overseg.io import PointCloud
from overseg.validation import (
    SCHEDULER_WORDS,
    as_array,
    as_float_matrix,
    as_index_array,
    as_points,
    as_weights,
    check_count,
    check_nonnegative,
    check_number,
    check_positive,
    check_scheduler_address,
    native_byte_order,
)


@pytest.mark.parametrize("good", [1, 7, np.int64(3), np.uint8(2), np.int32(10**6)])
def test_count_accepts_python_and_numpy_integers(good):
    out = check_count(good, "n")
    assert out == int(good) and type(out) is int


@pytest.mark.parametrize("bad", [0, -1, 3.0, 2.5, np.float64(4.0), True, np.bool_(True), "3", [3]])
def test_count_refuses_floats_bools_and_the_rest(bad):
    with pytest.raises(InputError, match=r"^n: expected a positive integer, got "):
        check_count(bad, "n")


def test_count_none_minimum_and_maximum():
    assert check_count(None, "n", allow_none=True) is None
    with pytest.raises(InputError, match="positive integer or None"):
        check_count(0, "n", allow_none=True)
    with pytest.raises(InputError, match="expected a positive integer, got None"):
        check_count(None, "n")
    assert check_count(0, "rounds", minimum=0) == 0
    with pytest.raises(InputError, match=r"rounds: expected an integer >= 0, got -1"):
        check_count(-1, "rounds", minimum=0)
    assert check_count(21, "depth", maximum=21) == 21
    with pytest.raises(InputError, match=r"depth: expected an integer in \[1, 21\], got 22"):
        check_count(22, "depth", maximum=21)


def test_positive_nonnegative_and_finite_numbers():
    assert check_positive(np.float32(0.5), "size") == 0.5
    assert check_positive(2, "size") == 2.0
    assert check_positive(np.inf, "r", allow_inf=True) == np.inf
    assert check_positive(3, "n", integer=True) == 3
    for bad in (0, -1.0, np.nan, np.inf, True, "1", None):
        with pytest.raises(InputError, match="^size: expected a positive"):
            check_positive(bad, "size")
    with pytest.raises(InputError, match="positive integer"):
        check_positive(3.0, "n", integer=True)
    assert check_nonnegative(0, "w") == 0.0
    assert check_nonnegative(np.inf, "r", allow_inf=True) == np.inf
    for bad in (-1e-9, np.nan, np.inf, False, "0"):
        with pytest.raises(InputError, match="^w: expected a finite number >= 0"):
            check_nonnegative(bad, "w")
    with pytest.raises(InputError, match=r"r: expected a number >= 0 \(inf allowed\)"):
        check_nonnegative(np.nan, "r", allow_inf=True)
    assert check_number(-3, "azimuth") == -3.0
    for bad in (np.nan, -np.inf, True, "1"):
        with pytest.raises(InputError, match="^azimuth: expected a finite number"):
            check_number(bad, "azimuth")


@pytest.mark.parametrize(
    "good",
    [
        "tcp://10.0.0.1:8786",
        "tcp://h:1",
        "localhost:8786",
        "  scheduler.example.org:8786 ",
        "tls://node-3.cluster:8786",
        "ucx://10.1.1.1:13337",
        "ws://host:8787/path",
        "tcp://[::1]:8786",
        "[fe80::1]:8786",
        "inproc://10.0.0.1/12345/1",
    ],
)
def test_scheduler_addresses(good):
    assert check_scheduler_address(good) == good.strip()


@pytest.mark.parametrize(
    "bad",
    [
        "",
        "nonsense",
        "tcp://",
        "tcp://host",
        "http//x",
        "http://host:8786",
        "host:0",
        "host:65536",
        "host:123456",
        "tcp://a b:1",
        "::1:8786",
        None,
        8786,
    ],
)
def test_scheduler_address_refusals_name_the_argument(bad):
    with pytest.raises(InputError, match=r"^--scheduler: expected a Dask scheduler address"):
        check_scheduler_address(bad, "--scheduler")


def test_scheduler_words():
    assert SCHEDULER_WORDS == ("serial", "processes", "dask")
    for w in SCHEDULER_WORDS:
        assert check_scheduler_address(f" {w}", words=SCHEDULER_WORDS) == w
    with pytest.raises(InputError, match=r"^scheduler: expected a Dask scheduler address"):
        check_scheduler_address("serial")  # a word only where the caller accepts words
    with pytest.raises(InputError, match=r"'serial', 'processes', 'dask' or a Dask scheduler"):
        check_scheduler_address("thread", words=SCHEDULER_WORDS)


def test_segment_config_uses_the_vocabulary():
    with pytest.raises(InputError, match="k: expected a positive integer, got 8.0"):
        SegmentConfig(k=8.0)
    with pytest.raises(InputError, match="smoothing: expected an integer >= 0, got True"):
        SegmentConfig(smoothing=True)
    with pytest.raises(InputError, match="height_scale: expected a positive finite number"):
        SegmentConfig(height_scale=0.0)
    with pytest.raises(InputError, match="weights.xyz: expected a finite number >= 0"):
        SegmentConfig(weights={"xyz": -1.0})
    assert SegmentConfig(k=np.int64(6)).k == 6 and type(SegmentConfig(k=np.int64(6)).k) is int


XYZ = np.random.default_rng(0).random((50, 3))
#: (module, call, message): counts and positive numbers checked by validation's functions
#: (floats such as 2.0 refused as counts, NaN as a size), with its messages
VOCABULARY_CASES = {
    "n_points": ("synthetic", lambda m: m.generate_scene("urban", n_points=100.0),
                 "n_points: expected an integer >= 0"),
    "seed": ("synthetic", lambda m: m.generate_scene("urban", n_points=100, seed=-1),
             "seed: expected an integer >= 0"),
    "cell": ("attributes", lambda m: m.align_flight_lines(XYZ, XYZ[:, 0], np.zeros(50), cell=0.0),
             "cell: expected a positive finite number"),
    "budget": ("view", lambda m: m.write_view("x.html", XYZ, budget=True),
               "budget: expected a positive integer"),
    "segments_per_image": ("dataset.teachers",
                           lambda m: m.ClassicalMaskGenerator(segments_per_image=20.0),
                           "segments_per_image: expected a positive integer, got 20.0"),
    "n_segments": ("dataset.teachers", lambda m: m.ClassicalMaskGenerator(n_segments=0),
                   "n_segments: expected a positive integer or None"),
    "sigma": ("dataset.teachers", lambda m: m.ClassicalMaskGenerator(sigma=-1.0),
              "sigma: expected a finite number >= 0"),
    "ground_cell": ("dataset.features", lambda m: m.height_above_ground(XYZ, 0.0),
                    "ground_cell: expected a positive finite number"),
    "min_points": ("dataset.blocks", lambda m: m.make_blocks(XYZ, min_points=1.5),
                   "min_points: expected an integer >= 0"),
    "workers": ("dataset.build",
                lambda m: m.build_dataset([PointCloud(XYZ)], "/no/out", workers=2.0),
                "workers: expected a positive integer, got 2.0"),
    "voxel_size": ("model.core", lambda m: m.build_model(voxel_size=float("nan")),
                   "voxel_size: expected a positive finite number"),
    "margin": ("model.loss", lambda m: m.DistillationLoss(margin=0.0),
               "margin: expected a positive finite number"),
    "lam": ("model.loss", lambda m: m.DistillationLoss(lam=-0.1),
            "lam: expected a finite number >= 0"),
    "halo": ("model",
             lambda m: m.inference.embed(m.core.build_model("ptv3", "tiny"), XYZ, halo=-1.0),
             "halo: expected a finite number >= 0"),
    "area_m2": ("evaluate.heldout", lambda m: m.superpoints_for_area(float("inf"), 25.0),
                "area_m2: expected a finite number >= 0"),
    "regularization": ("hierarchy", lambda m: m.check_regularizations([0.5, -1.0]),
                       r"regularization\[1\]: expected a finite number >= 0"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(VOCABULARY_CASES))
def test_library_entry_points_use_the_vocabulary(case):
    module, call, message = VOCABULARY_CASES[case]
    if module.split(".")[0] == "model":
        pytest.importorskip("torch")
    m = importlib.import_module(f"overseg.{module}")
    with pytest.raises(InputError, match=message):
        call(m)


@pytest.mark.parametrize("dtype", [">f4", ">f8", ">i8", ">i4", ">u2", "<f4", "=f8"])
def test_array_helpers_return_native_byte_order(dtype):
    values = np.arange(12).reshape(4, 3)
    x = values.astype(dtype)
    for arr in (as_array(x, "x"), as_float_matrix(x, "x"), as_points(x), native_byte_order(x)):
        assert arr.dtype.isnative
        np.testing.assert_array_equal(arr, values)
    idx = as_index_array(x[:, 0], "x")
    assert idx.dtype == np.int64 and idx.tolist() == [0, 3, 6, 9]
    if np.dtype(dtype).isnative:
        assert native_byte_order(x) is x  # no copy in the usual case
    # a big-endian float keeps its precision: >f4 -> float32, >f8 -> float64
    if np.dtype(dtype).kind == "f":
        assert as_float_matrix(x, "x").dtype.itemsize == np.dtype(dtype).itemsize


def test_segment_takes_big_endian_points_and_features():
    rng = np.random.default_rng(2)
    xyz = rng.random((4000, 3)) * [30.0, 30.0, 3.0]
    feats = rng.random((4000, 2)).astype(np.float32)
    ref = np.asarray(segment(xyz, 40, model=None, features=feats))
    got = np.asarray(segment(xyz.astype(">f8"), 40, model=None, features=feats.astype(">f4")))
    np.testing.assert_array_equal(got, ref)
    ref32 = np.asarray(segment(xyz.astype(np.float32), 40, model=None))
    got32 = np.asarray(segment(xyz.astype(">f4"), 40, model=None))
    np.testing.assert_array_equal(got32, ref32)


def test_as_weights_one_finite_weight_per_node_or_edge():
    w = as_weights(np.array([1, 2, 3], np.int32), "weights", 3, "node", positive=True)
    assert w.dtype == np.float64 and w.flags.c_contiguous and w.tolist() == [1.0, 2.0, 3.0]
    assert as_weights([0.0, 2.0], "edge_weights", 2, "edge", positive=False).tolist() == [0, 2]
    assert len(as_weights([], "weights", 0, "node", positive=True)) == 0
    with pytest.raises(InputError, match=r"weights: expected shape \(3,\) \(one per node\), got "
                       r"array of shape \(2,\) and dtype int64"):
        as_weights(np.array([1, 2]), "weights", 3, "node", positive=True)
    with pytest.raises(InputError, match="weights: expected finite values > 0"):
        as_weights([1.0, 0.0], "weights", 2, "node", positive=True)
    for bad in ([1.0, -1.0], [1.0, np.nan], [np.inf, 1.0]):
        with pytest.raises(InputError, match="edge_weights: expected finite values >= 0"):
            as_weights(bad, "edge_weights", 2, "edge", positive=False)


def test_contract_checks_its_weights():
    from overseg.hierarchy import contract

    edges = np.array([[0, 1], [1, 2]])
    labels, feats = np.array([0, 0, 1]), np.zeros((3, 2))
    with pytest.raises(InputError, match=r"weights: expected shape \(3,\) \(one per node\)"):
        contract(edges, labels, feats, weights=np.ones(2))
    with pytest.raises(InputError, match="edge_weights: expected finite values >= 0"):
        contract(edges, labels, feats, edge_weights=[1.0, -2.0])


def test_container_and_path_helpers():
    from overseg.validation import (
        as_float_array,
        as_list,
        as_path,
        check_mapping,
        check_records,
    )
    from overseg.voxel_graph import check_graph

    assert as_path("a.las", "path") == "a.las"
    assert as_list((1, 2), "x") == [1, 2] and as_list(np.zeros((2, 3)), "x")[1].shape == (3,)
    assert check_records([{"a": 1}], "rows", ("a",)) == [{"a": 1}]
    x = np.zeros((3, 2))
    assert as_float_array(x, "x") is x and as_float_array([True], "x").dtype == np.float64
    assert as_index_array(np.zeros((2, 3), np.int64), "c", ndim=2, cols=3).shape == (2, 3)
    cases = [
        (lambda: as_path("", "path"), r"path: expected a file or folder name .*, got ''"),
        (lambda: as_path(3, "out", "a folder"), r"out: expected a folder, got int"),
        (lambda: as_list("ab", "xs", "a list of names"), r"xs: expected a list of names, got str"),
        (lambda: as_list(3.5, "xs"), r"xs: expected a list, got float"),
        (lambda: check_mapping([], "r", what="a result"), r"r: expected a result, got list"),
        (lambda: check_mapping({}, "r", ("a", "b")), r"r: expected a dict, missing the key\(s\)"),
        (lambda: check_records([{}, 3], "rows"), r"rows\[0\]|rows\[1\]"),
        (lambda: as_float_array(["a"], "v"), r"v: expected a numeric array of shape"),
        (lambda: as_float_array(np.zeros((2, 2, 2)), "v"), r"shape \(N,\) or \(N, C\)"),
        (lambda: as_index_array(np.zeros((2, 2), np.int64), "c", ndim=2, cols=3), r"\(N, 3\)"),
        (lambda: check_graph(np.zeros(3), "cluster"), r"graph: expected an overseg.voxel_graph"),
        (lambda: native_byte_order([1]), r"arr: expected a numpy array, got list"),
    ]
    for call, pattern in cases:
        with pytest.raises(InputError, match=pattern):
            call()
