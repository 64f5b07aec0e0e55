import json

import numpy as np
import pytest
from conftest import subprocess_env
from overseg import labelmaps
from overseg.errors import InputError


def test_asprs_default_matches_readme_protocol():
    lm = labelmaps.get("asprs-default")
    raw = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 17, 18, 64, 65, 11, 255, 31], dtype=np.uint8)
    out = lm.apply(raw)
    names = ("ground", "vegetation", "building", "water", "bridge", "structure")
    g, v, b, w, br, st = (lm.class_names.index(n) for n in names)
    assert out.dtype == np.int64
    assert out.tolist() == [-1, -1, g, v, v, v, b, -1, w, br, -1, st, -1, -1, -1, -1]
    assert lm.n_classes == 6


def test_apply_vectorised_large_and_negative():
    lm = labelmaps.get("asprs-default")
    rng = np.random.default_rng(0)
    raw = rng.integers(-5, 300, size=100_000)
    out = lm.apply(raw)
    ref = np.array([lm.mapping.get(int(r), -1) for r in raw])
    np.testing.assert_array_equal(out, ref)


@pytest.mark.parametrize("name,n,first,ignored", [
    ("sensaturban", 13, (0, "ground"), []),
    ("toronto3d", 8, (1, "road"), [0]),
    ("dales", 8, (1, "ground"), [0]),
    ("s3dis", 13, (0, "ceiling"), []),
    ("stpls3d", 20, (0, "ground"), []),
])
def test_dataset_maps(name, n, first, ignored):
    lm = labelmaps.get(name)
    assert lm.n_classes == n
    raw, cls_name = first
    assert lm.class_name(int(lm.apply(np.array([raw]))[0])) == cls_name
    for r in ignored:
        assert lm.apply(np.array([r]))[0] == -1
    # the last raw code maps to the last class; one past it is ignored
    last = max(lm.mapping)
    assert lm.apply(np.array([last, last + 1])).tolist() == [n - 1, -1]


def test_synthetic_identity():
    synthetic = pytest.importorskip("overseg.synthetic")
    lm = labelmaps.get("synthetic")
    k = len(synthetic.CLASS_NAMES)
    np.testing.assert_array_equal(lm.apply(np.arange(-1, k + 1)), np.r_[-1, np.arange(k), -1])


def test_parse_json_string_and_file(tmp_path):
    spec = {"classes": {"ground": [2], "veg": [3, 4]}}
    lm = labelmaps.parse(json.dumps(spec))
    assert lm.apply(np.array([2, 3, 4, 5])).tolist() == [0, 1, 1, -1]
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"mapping": {"7": 1, "1": 0}, "names": ["a", "b"]}))
    lm2 = labelmaps.resolve(str(f))
    assert lm2.name == "m"
    assert lm2.apply(np.array([1, 7, 2])).tolist() == [0, 1, -1]
    assert labelmaps.resolve(lm2) is lm2
    assert labelmaps.parse(lm.to_json()).mapping == lm.mapping


def test_errors():
    with pytest.raises(InputError, match="label_map"):
        labelmaps.get("nope")
    with pytest.raises(InputError, match="label_map"):
        labelmaps.resolve("{not json")
    with pytest.raises(InputError, match="twice"):
        labelmaps.parse('{"classes": {"a": [1], "b": [1]}}')
    with pytest.raises(InputError, match="labels"):
        labelmaps.get("dales").apply(np.array([0.5]))


def test_synthetic_class_table_lives_here():
    # labelmaps owns the table and does not import the scene generator
    import subprocess
    import sys

    code = (
        "import sys, overseg.labelmaps as lm; "
        "assert 'overseg.synthetic' not in sys.modules, 'labelmaps imported synthetic'; "
        "print(len(lm.SYNTHETIC_CLASSES))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        env=subprocess_env(),
    )
    assert out.stdout.strip() == "10"
    from overseg import synthetic

    assert synthetic.CLASS_NAMES == dict(enumerate(labelmaps.SYNTHETIC_CLASSES))
    assert labelmaps.get("synthetic").class_names == labelmaps.SYNTHETIC_CLASSES
