"""Material-dependent LiDAR attributes of the synthetic scenes (generate_scene(attributes=True))."""

from __future__ import annotations

import numpy as np
import pytest
from overseg import io, synthetic
from overseg.errors import InputError
from overseg.synthetic.materials import MATERIALS, Renderer, material_id

KINDS = ["urban", "street", "indoor"]
NEW = ("return_number", "number_of_returns", "point_source_id", "material")


@pytest.fixture(scope="module")
def scenes():
    return {
        k: synthetic.generate_scene(k, 150_000, seed=4, rgb=True, attributes=True, nir=True)
        for k in KINDS
    }


@pytest.fixture(scope="module")
def city():
    # big enough for flat roofs with terraces, hedges, cars and several flight lines
    return synthetic.generate_scene("urban", 600_000, seed=5, rgb=True, attributes=True, nir=True)


def _mat(cloud, name):
    return cloud.attributes["material"] == material_id(name)


@pytest.mark.parametrize("kind", KINDS)
def test_geometry_is_the_same_with_and_without_attributes(scenes, kind):
    plain = synthetic.generate_scene(kind, 150_000, seed=4, rgb=True)
    c = scenes[kind]
    np.testing.assert_array_equal(plain.xyz, c.xyz)
    np.testing.assert_array_equal(plain.labels, c.labels)
    for name in ("instance", "classification"):
        np.testing.assert_array_equal(plain.attributes[name], c.attributes[name])
    assert not set(NEW + ("nir",)) & set(plain.attributes)
    assert "sensor" not in plain.meta and "materials" not in plain.meta
    # the material model replaces the plain intensity and colours
    assert not np.array_equal(plain.attributes["intensity"], c.attributes["intensity"])
    assert not np.array_equal(plain.attributes["red"], c.attributes["red"])


@pytest.mark.parametrize("kind", KINDS)
def test_dtypes_and_ranges(scenes, kind):
    a = scenes[kind].attributes
    assert a["intensity"].dtype == np.uint16
    assert a["return_number"].dtype == np.uint8 and a["number_of_returns"].dtype == np.uint8
    assert a["point_source_id"].dtype == np.uint16 and a["material"].dtype == np.uint8
    for ch in ("red", "green", "blue", "nir"):
        assert a[ch].dtype == np.uint16
    rn, nr = a["return_number"].astype(int), a["number_of_returns"].astype(int)
    assert np.all(rn >= 1) and np.all(rn <= nr) and np.all(nr <= 5)
    assert set(np.unique(a["material"])) <= set(range(len(MATERIALS)))
    assert np.all(a["point_source_id"] >= 1)
    # not saturated: at most a few percent at either end of the range
    inten = a["intensity"]
    assert np.mean(inten == 65535) < 0.03 and np.mean(inten == 0) < 0.03
    assert scenes[kind].meta["materials"] == synthetic.MATERIAL_NAMES


@pytest.mark.parametrize("kind", KINDS)
def test_deterministic_and_seeded(kind):
    a = synthetic.generate_scene(kind, 20_000, seed=9, rgb=True, attributes=True)
    b = synthetic.generate_scene(kind, 20_000, seed=9, rgb=True, attributes=True)
    c = synthetic.generate_scene(kind, 20_000, seed=10, rgb=True, attributes=True)
    for k in a.attributes:
        np.testing.assert_array_equal(a.attributes[k], b.attributes[k])
    assert a.meta["sensor"] == b.meta["sensor"]
    assert not np.array_equal(a.attributes["intensity"], c.attributes["intensity"][:20_000])


def test_hard_pairs_have_distinct_statistics(city):
    a = city.attributes
    inten = a["intensity"].astype(float)
    nir = a["nir"].astype(float)
    red, green = a["red"].astype(float), a["green"].astype(float)
    nr = a["number_of_returns"].astype(float)

    def med(x, name):
        m = _mat(city, name)
        assert m.sum() > 200, name
        return float(np.median(x[m]))

    # road vs lawn (both class ground): intensity, NIR and colour
    assert med(inten, "grass") > 2.5 * med(inten, "asphalt")
    assert med(nir, "grass") > 3 * med(nir, "asphalt")
    gr = green / np.maximum(red, 1)
    assert med(gr, "grass") > 1.2 * med(gr, "asphalt")
    # flat roof vs terrace (both class building)
    assert med(inten, "terrace") > 1.8 * med(inten, "roof_flat")
    assert med(red, "terrace") > 1.5 * med(red, "roof_flat")
    # hedge vs wall: returns, NIR, colour
    assert np.mean(nr[_mat(city, "hedge")] > 1) > 0.4
    assert np.mean(nr[_mat(city, "facade")] > 1) == 0.0
    ndvi = (nir - red) / np.maximum(nir + red, 1)  # both 16-bit scaled
    assert med(ndvi, "hedge") > med(ndvi, "facade") + 0.4
    assert med(ndvi, "grass") > med(ndvi, "asphalt") + 0.3
    assert med(gr, "hedge") > 1.4 * med(gr, "facade")
    # car vs ground: paint spreads the intensity far more than any ground material
    cv = {n: inten[_mat(city, n)].std() / inten[_mat(city, n)].mean()
          for n in ("car_paint", "asphalt", "concrete", "paving", "grass")}  # fmt: skip
    assert cv["car_paint"] > 1.8 * max(v for k, v in cv.items() if k != "car_paint")
    # class labels do not separate these pairs, the materials do
    assert set(np.unique(city.labels[_mat(city, "asphalt") | _mat(city, "grass")])) == {0}
    assert set(np.unique(city.labels[_mat(city, "terrace") | _mat(city, "roof_flat")])) == {1}


def test_return_numbers_follow_the_surface(city):
    a = city.attributes
    rn, nr = a["return_number"].astype(int), a["number_of_returns"].astype(int)
    asphalt = _mat(city, "asphalt")
    assert np.mean(nr[asphalt] == 1) > 0.99
    leaves = _mat(city, "leaves")
    assert nr[leaves].mean() > 2.0 and set(np.unique(rn[leaves])) >= {1, 2}
    # pulses through the canopy reach the ground as their last return
    under = (city.labels == 0) & (nr > 1)
    assert under.sum() > 50 and np.all(rn[under] == nr[under])
    # a roof edge splits the pulse: its point is the first of two
    roof = city.labels == 1
    split = roof & (nr == 2)
    assert 0 < split.sum() < 0.2 * roof.sum() and np.all(rn[split] == 1)


def test_flight_lines_and_their_calibration(city):
    sensor = city.meta["sensor"]
    lines = sensor["calibration"]
    assert sensor["kind"] == "als" and len(lines) >= 2
    src = city.attributes["point_source_id"]
    assert set(np.unique(src)) == {c["point_source_id"] for c in lines}
    # in the overlap both lines see the same asphalt: calibrated, their means agree
    y = city.xyz[:, 1]
    ly = np.asarray(sensor["lines_y"])
    both = (np.abs(y[:, None] - ly[None, :2]) <= sensor["half_swath"]).all(1)
    m = both & _mat(city, "asphalt")
    inten = city.attributes["intensity"].astype(float) / 65535
    raw, cal = [], []
    for c in lines[:2]:
        s = m & (src == c["point_source_id"])
        assert s.sum() > 500
        raw.append(inten[s].mean())
        cal.append((inten[s].mean() - c["offset"]) / c["gain"])
    assert abs(np.log(cal[0] / cal[1])) < 0.5 * abs(np.log(raw[0] / raw[1]))


def test_indoor_stations_and_street_heads(scenes):
    ind = scenes["indoor"]
    n_rooms = ind.meta["n_rooms"]
    assert set(np.unique(ind.attributes["point_source_id"])) == set(range(1, n_rooms + 1))
    assert np.all(ind.attributes["number_of_returns"] == 1)  # a TLS: single returns
    st = scenes["street"]
    assert set(np.unique(st.attributes["point_source_id"])) == {1, 2}
    left = st.attributes["point_source_id"] == 1
    assert np.median(st.xyz[left, 1]) < np.median(st.xyz[~left, 1])
    # windows: the return behind the glass is the second of two
    glass = _mat(st, "glass")
    assert glass.sum() > 0 and np.all(st.attributes["return_number"][glass] == 2)


def test_intensity_falls_with_range_in_the_street(scenes):
    st = scenes["street"]
    asphalt = _mat(st, "asphalt")
    d = np.abs(st.xyz[:, 1] + 1.75)  # lateral distance to the scanner
    inten = st.attributes["intensity"].astype(float)
    near = inten[asphalt & (d < 1.5)].mean()
    far = inten[asphalt & (d > 3.0)].mean()
    assert far < 0.7 * near


def test_renderer_reference():
    # one material, two sensors, known geometry: the mean follows refl * cos * falloff
    rng = np.random.default_rng(0)
    r = Renderer(rng, 2, r_ref=10.0, r0=5.0, sun=False, rgb=False, nir=False)
    n = 200_000
    mat = np.full(n, material_id("concrete"))
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    refl = MATERIALS[material_id("concrete")][1]
    for dist, cos in ((10.0, 1.0), (20.0, 1.0), (10.0, 0.5)):
        ray = np.tile([0.0, dist * np.sqrt(1 - cos**2), -dist * cos], (n, 1))
        for s in (1, 2):
            inten, col, nir = r.render(mat, normal, ray, np.full(n, s))
            assert col is None and nir is None
            fall = (25 + 100) / (25 + dist**2)
            want = r.gain[s] * refl * cos * fall + r.offset[s]
            assert abs(inten.mean() - want) < 0.003, (dist, cos, s)


def test_written_and_read_back_through_io(tmp_path, scenes):
    for kind in KINDS:
        c = scenes[kind]
        path = tmp_path / f"{kind}.las"
        io.write(path, c)
        back = io.read(path)
        for name in ("intensity", "return_number", "number_of_returns", "point_source_id",
                     "red", "green", "blue", "nir", "material"):  # fmt: skip
            np.testing.assert_array_equal(
                np.asarray(back.attributes[name]).astype(np.int64),
                c.attributes[name].astype(np.int64), err_msg=name,
            )  # fmt: skip


def test_empty_scene_and_bad_arguments():
    c = synthetic.generate_scene("urban", 0, attributes=True, nir=True)
    assert len(c) == 0 and all(len(c.attributes[k]) == 0 for k in NEW + ("nir",))
    with pytest.raises(InputError, match="attributes"):
        synthetic.generate_scene("urban", 100, attributes="yes")
    with pytest.raises(InputError, match="nir"):
        synthetic.generate_scene("urban", 100, nir=True)
