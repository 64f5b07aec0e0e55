"""overseg.attributes: which scan attributes the segmentation uses, normalised how."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import attributes as A
from overseg.errors import InputError
from overseg.io import PointCloud

SIGMA = 1.4826


def _cloud(n=200, seed=0, **fields):
    rng = np.random.default_rng(seed)
    return PointCloud(xyz=rng.random((n, 3)), attributes=fields)


def _cli_rule(cloud, spec):
    """The CLI's --features rule (cli.common.features_from), written out as the reference."""
    if spec is None or spec.lower() == "none":
        return None, []
    attrs = cloud.attributes
    if spec == "auto":
        names = [n for n in ("intensity", "red", "green", "blue") if n in attrs]
    else:
        names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        return None, []
    cols = [np.asarray(attrs[n], np.float64).reshape(len(cloud.xyz), -1) for n in names]
    return np.concatenate(cols, 1), names


def _rich(n=500, seed=1):
    rng = np.random.default_rng(seed)
    nr = rng.integers(1, 4, n)
    return _cloud(
        n, seed,
        intensity=rng.integers(0, 65535, n).astype(np.uint16),
        red=rng.integers(0, 65535, n).astype(np.uint16),
        green=rng.integers(0, 65535, n).astype(np.uint16),
        blue=rng.integers(0, 65535, n).astype(np.uint16),
        return_number=(1 + (rng.random(n) * nr).astype(int)).astype(np.uint8),
        number_of_returns=nr.astype(np.uint8),
        classification=np.full(n, 2, np.uint8),
    )  # fmt: skip


# ------------------------------------------------------------------ the CLI's rule, extended


@pytest.mark.parametrize("spec", ["auto", "none", "intensity", "intensity,red", "blue,intensity"])
def test_superset_of_the_cli_rule(spec):
    c = _rich()
    ref, ref_names = _cli_rule(c, spec)
    got = A.point_attributes(c, spec, normalise=False)
    if ref is None:
        assert got.features is None and got.names == ()
        return
    k = ref.shape[1]
    assert list(got.names[:k]) == ref_names
    np.testing.assert_array_equal(got.values[:, :k], ref)
    if spec == "auto":  # the superset: the return columns follow the CLI's
        assert got.names[k:] == A.RETURN_COLUMNS
    else:
        assert got.values.shape[1] == k


def test_same_columns_as_the_cli_function_itself():
    # the CLI's own rule: if it moves or goes, this test must fail, not skip (since issue 21
    # it is point_attributes itself, through overseg.pipeline.inputs.attribute_columns)
    from overseg.cli.common import features_from as fn

    c = _cloud(100, 3, intensity=np.arange(100, dtype=np.uint16),
               red=np.arange(100, dtype=np.uint16) * 3)  # fmt: skip
    for spec in ("auto", "red,intensity"):
        ref, names = fn(c, spec)
        got = A.point_attributes(c, spec)  # the CLI now uses the rule itself, normalised
        assert list(got.names) == names
        np.testing.assert_array_equal(got.values, ref)
    assert fn(c, "none") == (None, [])


def test_empty_clouds_give_empty_columns():
    c = _cloud(0, 0, intensity=np.zeros(0, np.uint16), red=np.zeros(0, np.uint16),
               return_number=np.zeros(0, np.uint8), number_of_returns=np.zeros(0, np.uint8))
    for normalise in (True, False):
        got = A.point_attributes(c, "auto", normalise=normalise)
        assert got.values.shape == (0, 2 + len(A.RETURN_COLUMNS))
        assert got.names == ("intensity", "red", *A.RETURN_COLUMNS)


def test_auto_order_and_report():
    c = _rich()
    a = A.point_attributes(c)
    assert a.names == ("intensity", "red", "green", "blue") + A.RETURN_COLUMNS
    assert a.values.dtype == np.float32 and a.values.shape == (500, 8)
    r = a.report
    assert r.used == ("intensity", "red", "green", "blue", "return_number", "number_of_returns")
    assert r.absent == ("nir",)
    assert r.colour_depth == 16 and r.nir_depth is None and not r.per_line
    assert r.to_dict()["columns"] == list(a.names)


# ------------------------------------------------------------------ normalisation references


def test_robust_standardise_by_hand():
    x = np.array([10.0, 20.0, 30.0, 40.0, 1000.0])
    # median 30; |x - 30| = 20, 10, 0, 10, 970 -> MAD 10
    want = np.clip((x - 30.0) / (SIGMA * 10.0), -A.CLIP, A.CLIP)
    np.testing.assert_allclose(A.robust_standardise(x), want)
    assert A.robust_standardise(x)[-1] == A.CLIP
    # MAD 0 -> IQR / 1.349: median 1, |y - 1| has six zeros -> MAD 0; q75 2, q25 1
    y = np.array([1.0] * 6 + [2.0, 3.0, 4.0])
    np.testing.assert_allclose(A.robust_standardise(y), (y - 1.0) / (1.0 / 1.349))
    # MAD 0 and IQR 0 -> the standard deviation
    y = np.array([5.0] * 7 + [6.0, 9.0])
    np.testing.assert_allclose(A.robust_standardise(y), (y - 5.0) / y.std())
    np.testing.assert_array_equal(A.robust_standardise(np.full(7, 3.0)), np.zeros(7))


def test_intensity_column_by_hand():
    inten = np.array([100, 200, 300, 400, 500, 600, 700], np.uint16)
    a = A.point_attributes(_cloud(7, intensity=inten))
    # median 400, MAD = median(300, 200, 100, 0, 100, 200, 300) = 200
    np.testing.assert_allclose(a.values[:, 0], (inten - 400.0) / (SIGMA * 200.0), rtol=1e-6)


def _two_lines(seed=5, n=40_000):
    """Two flight lines over a 100 m square, overlapping in 30 < x < 70; the surfaces are
    stripes of three materials, and line 8 has another calibration (1.4 x + 900)."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.random(n) * 100, rng.random(n) * 100, rng.random(n)])
    x = xyz[:, 0]
    refl = np.array([800.0, 3000.0, 9000.0])[(np.floor(xyz[:, 1] / 7) % 3).astype(int)]
    refl = np.where(x < 30, 800.0, refl)  # line 3's own part: mostly dark road
    base = refl * (1 + 0.1 * rng.standard_normal(n))
    line = np.where(x < 30, 3, np.where(x > 70, 8, np.where(rng.random(n) < 0.5, 3, 8)))
    inten = np.where(line == 3, base, 1.4 * base + 900.0)
    return xyz, base, line, inten


def test_overlapping_flight_lines_are_aligned():
    xyz, base, line, inten = _two_lines()
    aligned, calib = A.align_flight_lines(xyz, inten, line)
    by_id = {c["point_source_id"]: c for c in calib}
    ref = max(by_id, key=lambda i: np.sum(line == i))
    other = 8 if ref == 3 else 3
    assert by_id[ref]["method"] == "reference" and by_id[other]["method"] == "overlap"
    assert by_id[other]["cells"] > 100
    # line 8 -> line 3: (v - 900) / 1.4; line 3 -> line 8: 1.4 v + 900
    g, o = (1 / 1.4, -900 / 1.4) if other == 8 else (1.4, 900.0)
    assert abs(by_id[other]["gain"] / g - 1) < 0.03
    assert abs(by_id[other]["offset"] - o) < 0.03 * 9000
    # the same surface gives the same value whichever line saw it
    mid = (xyz[:, 0] > 30) & (xyz[:, 0] < 70)
    for lo, hi in ((0, 1500), (2000, 5000), (6000, 20000)):
        s = mid & (base > lo) & (base < hi)
        gap = np.median(aligned[s & (line == 3)]) - np.median(aligned[s & (line == 8)])
        assert abs(gap) < 0.015 * 9000, (lo, hi, gap)
    # the standardised column uses it; standardising each line on its own would not do,
    # because the lines' material mixes differ
    a = A.point_attributes(PointCloud(xyz=xyz, attributes={"intensity": inten,
                                                           "point_source_id": line}))  # fmt: skip
    assert a.report.per_line and a.report.n_lines == 2
    assert {c["method"] for c in a.report.line_calibration} == {"reference", "overlap"}
    own = A.point_attributes({"intensity": inten, "point_source_id": line})
    assert {c["method"] for c in own.report.line_calibration} == {"own"}
    for lo, hi in ((2000, 5000), (6000, 20000)):
        s = mid & (base > lo) & (base < hi)

        def gap(v, s=s):
            return abs(np.median(v[s & (line == 3)]) - np.median(v[s & (line == 8)]))

        assert gap(a.values[:, 0]) < 0.25 * gap(own.values[:, 0]), (lo, hi)


def test_lines_without_overlap_are_standardised_on_their_own():
    rng = np.random.default_rng(5)
    base = rng.gamma(3.0, 2000.0, 4000)
    line = np.repeat([3, 8], 2000)
    xyz = np.column_stack([np.where(line == 3, 0.0, 500.0) + rng.random(4000) * 50,
                           rng.random(4000) * 50, np.zeros(4000)])  # fmt: skip
    inten = np.where(line == 3, base, 1.4 * base + 900.0)
    a = A.point_attributes(PointCloud(xyz=xyz, attributes={"intensity": inten,
                                                           "point_source_id": line}))  # fmt: skip
    assert [c["method"] for c in a.report.line_calibration] == ["own", "own"]
    z = a.values[:, 0]
    np.testing.assert_allclose(z[:2000], A.robust_standardise(base[:2000]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(z[2000:], A.robust_standardise(base[2000:]), rtol=1e-5, atol=1e-5)
    plain = A.point_attributes(PointCloud(xyz=xyz, attributes={"intensity": inten}), "intensity")
    assert not plain.report.per_line
    assert abs(np.median(plain.values[2000:, 0]) - np.median(plain.values[:2000, 0])) > 0.5


def test_small_flight_lines_use_the_scan_statistics():
    inten = np.arange(100, dtype=np.float64)
    line = np.zeros(100, int)
    line[:5] = 1  # 5 points: below MIN_LINE_POINTS
    a = A.point_attributes({"intensity": inten, "point_source_id": line}, "intensity")
    assert [c["method"] for c in a.report.line_calibration] == ["own", "scan"]
    whole = A.robust_standardise(inten)
    own = A.robust_standardise(inten[5:])
    np.testing.assert_allclose(a.values[:5, 0], whole[:5], rtol=1e-6)
    np.testing.assert_allclose(a.values[5:, 0], own, rtol=1e-6)


def test_one_flight_line_is_a_plain_scan():
    inten = np.random.default_rng(2).random(300) * 1000
    one = A.point_attributes(_cloud(300, intensity=inten, point_source_id=np.full(300, 7)))
    none = A.point_attributes(_cloud(300, intensity=inten))
    assert not one.report.per_line and one.report.n_lines == 1
    np.testing.assert_array_equal(one.values, none.values)


def test_colour_depth_8_and_16_bit_give_the_same_columns():
    rng = np.random.default_rng(4)
    rgb8 = rng.integers(0, 256, (300, 3))
    c8 = _cloud(300, red=rgb8[:, 0], green=rgb8[:, 1], blue=rgb8[:, 2])
    c16 = _cloud(300, red=rgb8[:, 0] * 257, green=rgb8[:, 1] * 257, blue=rgb8[:, 2] * 257)
    a8, a16 = A.point_attributes(c8, "rgb"), A.point_attributes(c16, "rgb")
    assert a8.report.colour_depth == 8 and a16.report.colour_depth == 16
    np.testing.assert_allclose(a8.values, a16.values, rtol=1e-5, atol=1e-5)
    # by hand: scaled to [0, 1] by the depth, then standardised
    r = rgb8[:, 0] / 255.0
    np.testing.assert_allclose(a8.values[:, 0], A.robust_standardise(r), rtol=1e-5, atol=1e-6)
    assert A.colour_depth(np.array([0, 255])) == 8 and A.colour_depth(np.array([256])) == 16


def test_return_columns_by_hand():
    rn = np.array([1, 1, 2, 3, 0, 4], np.uint8)
    nr = np.array([1, 2, 2, 3, 2, 2], np.uint8)
    a = A.point_attributes(_cloud(6, return_number=rn, number_of_returns=nr), "returns")
    assert a.names == A.RETURN_COLUMNS
    # rn 0 -> 1; rn 4 > nr 2 -> nr 4: two points clamped
    rn_c = np.array([1, 1, 2, 3, 1, 4.0])
    nr_c = np.array([1, 2, 2, 3, 2, 4.0])
    want = np.stack([rn_c / nr_c, np.clip((nr_c - 1) / 4, 0, 1), rn_c == nr_c, nr_c == 1], 1)
    np.testing.assert_allclose(a.values, want, rtol=1e-6)
    assert a.report.invalid_returns == 2


# ------------------------------------------------------------------ degenerate inputs


def test_constant_fields():
    zeros, ones = np.zeros(50), np.ones(50)
    c = _cloud(50, intensity=np.full(50, 0, np.uint16), red=zeros, green=zeros, blue=zeros,
               return_number=ones, number_of_returns=ones)  # fmt: skip
    auto = A.point_attributes(c)
    assert auto.features is None and auto.names == ()
    assert set(auto.report.constant) == {"intensity", "red", "green", "blue", "return_number",
                                         "number_of_returns"}  # fmt: skip
    listed = A.point_attributes(c, "intensity")  # asked for: kept (zeros), reported constant
    assert listed.names == ("intensity",) and listed.report.constant == ("intensity",)
    np.testing.assert_array_equal(listed.values, np.zeros((50, 1)))


def test_missing_fields_are_reported_or_refused():
    c = _cloud(10, intensity=np.arange(10))
    with pytest.raises(InputError, match="'red'"):
        A.point_attributes(c, "intensity,red")
    with pytest.raises(InputError, match="return_number"):
        A.point_attributes(c, ["returns"])
    a = A.point_attributes(c, "intensity,red,returns", missing="skip")
    assert a.names == ("intensity",)
    assert a.report.absent == ("red", "return_number", "number_of_returns")
    bare = A.point_attributes(PointCloud(xyz=np.zeros((4, 3))))
    assert bare.features is None and bare.values.shape == (4, 0)
    assert set(bare.report.absent) == {"intensity", "red", "green", "blue", "nir",
                                       "return_number", "number_of_returns"}  # fmt: skip
    assert A.point_attributes(c, "none").names == () and A.point_attributes(c, None).names == ()
    # a bare (N, 3) array stays geometry-only
    arr = A.point_attributes(np.zeros((5, 3)))
    assert arr.features is None and arr.values.shape == (5, 0) and "intensity" in arr.report.absent
    with pytest.raises(InputError, match="intensity"):
        A.point_attributes(np.zeros((5, 3)), "intensity")


def test_nan_is_refused():
    inten = np.arange(20, dtype=np.float64)
    inten[7] = np.nan
    with pytest.raises(InputError, match=r"intensity.*NaN.*row 7"):
        A.point_attributes(_cloud(20, intensity=inten))
    with pytest.raises(InputError, match="NaN"):
        A.point_attributes({"nir": np.array([1.0, np.inf])}, "nir")


def test_names_aliases_dicts_and_extra_fields():
    n = 40
    d = {"Intensity": np.arange(n), "scalar_NIR": np.arange(n) * 2,
         "Reflectance": np.linspace(-5, 5, n), "normal": np.ones((n, 3))}  # fmt: skip
    a = A.point_attributes(d, "intensity,nir,Reflectance,normal")
    assert a.names == ("intensity", "nir", "Reflectance", "normal[0]", "normal[1]", "normal[2]")
    assert a.report.used == ("Intensity", "scalar_NIR", "Reflectance", "normal")
    assert a.report.constant == ("normal",)
    with pytest.raises(InputError, match="rows"):
        A.point_attributes({"intensity": np.arange(3), "red": np.arange(4)}, "intensity,red")
    with pytest.raises(InputError, match="attributes"):
        A.point_attributes(d, 3)
    with pytest.raises(InputError, match="missing"):
        A.point_attributes(d, missing="zero")
    with pytest.raises(InputError, match="cloud"):
        A.point_attributes(np.zeros(3))


@pytest.mark.parametrize("seed", [2, 7])
def test_synthetic_flight_lines_are_aligned(seed):
    synthetic = pytest.importorskip("overseg.synthetic")
    c = synthetic.generate_scene("urban", 300_000, seed=seed, attributes=True)
    a = A.point_attributes(c, "intensity")
    assert a.report.per_line and a.report.n_lines == len(c.meta["sensor"]["calibration"])
    assert {m["method"] for m in a.report.line_calibration} == {"reference", "overlap"}
    # where both lines saw the same surfaces, their standardised intensities come closer
    # (not equal: the lines see them at other ranges and angles)
    src = c.attributes["point_source_id"]
    cells = np.floor(c.xyz[:, :2] / A.LINE_CELL).astype(np.int64)
    key = cells[:, 0] * 100_000 + cells[:, 1]
    shared = np.isin(key, np.intersect1d(key[src == 1], key[src == 2]))
    plain = A.robust_standardise(c.attributes["intensity"].astype(float))
    q = [25, 50, 75]

    def gap(v):
        one, two = v[shared & (src == 1)], v[shared & (src == 2)]
        return np.abs(np.percentile(one, q) - np.percentile(two, q)).max()

    assert gap(plain) > 0.1 and gap(a.values[:, 0]) < 0.7 * gap(plain)


# ------------------------------------------------------------------ differences to neighbours


def _loop_differences(v, nb):
    m, c = v.shape
    mean_abs = np.zeros((m, c))
    max_abs = np.zeros((m, c))
    contrast = np.zeros((m, c))
    for i in range(m):
        js = [j for j in nb[i] if j >= 0 and j != i]
        if js:
            d = v[js] - v[i]
            mean_abs[i] = np.abs(d).mean(0)
            max_abs[i] = np.abs(d).max(0)
            contrast[i] = v[i] - v[js].mean(0)
    return np.concatenate([mean_abs, max_abs, contrast], 1)


def test_neighbour_differences_against_a_loop():
    v = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, -1.0], [10.0, 0.0], [3.0, 3.0]])
    nb = np.array([[1, 2, -1], [0, 1, 2], [1, 1, 3], [-1, -1, -1], [0, 4, 3]])
    stats = ("mean_abs", "max_abs", "mean")
    got, names = A.neighbour_differences(v, nb, stats=stats, names=["i", "r"])
    assert names == ("i:mean_abs", "r:mean_abs", "i:max_abs", "r:max_abs", "i:mean", "r:mean")
    np.testing.assert_allclose(got, _loop_differences(v, nb), rtol=1e-6)
    # row 0 by hand: neighbours 1, 2 -> |2-0|, |4-0| -> mean 3, max 4; contrast 0 - 3 = -3
    np.testing.assert_allclose(got[0, [0, 2, 4]], [3.0, 4.0, -3.0])
    assert np.all(got[3] == 0)  # no neighbour
    chunked, _ = A.neighbour_differences(v, nb, stats=stats, chunk=2)
    np.testing.assert_array_equal(chunked, got)
    rng = np.random.default_rng(0)
    big = rng.random((300, 4))
    nbb = rng.integers(-1, 300, (300, 7))
    g, _ = A.neighbour_differences(big, nbb, stats=stats, chunk=64)
    np.testing.assert_allclose(g, _loop_differences(big, nbb), rtol=1e-5, atol=1e-6)


def test_neighbour_differences_refuse_bad_input():
    v = np.zeros((3, 2))
    with pytest.raises(InputError, match="neighbors"):
        A.neighbour_differences(v, np.zeros((2, 3), int))
    with pytest.raises(InputError, match="neighbors"):
        A.neighbour_differences(v, np.full((3, 2), 3))
    with pytest.raises(InputError, match="NaN"):
        A.neighbour_differences(np.array([[np.nan, 0.0]] * 3), np.zeros((3, 1), int))
    with pytest.raises(InputError, match="stats"):
        A.neighbour_differences(v, np.zeros((3, 1), int), stats=("median",))


def test_edge_differences():
    v = np.array([[0.0, 1.0], [3.0, -1.0], [1.0, 1.0]])
    e = np.array([[0, 1], [2, 0], [1, 2]])
    np.testing.assert_allclose(A.edge_differences(v, e), [[3, 2], [1, 0], [2, 2]])
    assert A.edge_differences(v, np.zeros((0, 2), int)).shape == (0, 2)
    with pytest.raises(InputError, match="edges"):
        A.edge_differences(v, np.array([[0, 3]]))


def test_neighbour_table_from_ops_knn():
    ops = pytest.importorskip("overseg.ops")
    rng = np.random.default_rng(3)
    xyz = rng.random((6, 3))
    v = rng.random((6, 2))
    for dtype in (np.int64, np.int32):
        nb = ops.knn(xyz, 8, return_distances=False, index_dtype=dtype)  # k > n: -1 padding
        assert (nb == -1).any()
        got, _ = A.neighbour_differences(v, nb, stats=("mean_abs", "max_abs", "mean"))
        np.testing.assert_allclose(got, _loop_differences(v, nb), rtol=1e-6)


@pytest.mark.parametrize("gain,offset", [(2.5, -40.0), (0.01, 3.0), (1.0, 1e6)])
def test_standardising_is_affine_invariant(gain, offset):
    x = np.random.default_rng(8).gamma(2.0, 10.0, 1000)
    np.testing.assert_allclose(
        A.robust_standardise(gain * x + offset), A.robust_standardise(x), rtol=1e-6, atol=1e-6
    )
    # and so is the intensity column: another sensor's scale gives the same input
    a = A.point_attributes({"intensity": x})
    b = A.point_attributes({"intensity": gain * x + offset})
    np.testing.assert_allclose(a.values, b.values, rtol=1e-5, atol=1e-5)
