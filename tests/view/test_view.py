"""overseg.view: the self-contained HTML viewer.

The data embedded in the page is decoded back here and checked against the cloud; a real
headless Chromium (Debian package ``chromium``; skipped when absent) opens the page from
file://, renders it with SwiftShader WebGL, and the test checks the page's ready flag, that
it reported no console/JS errors, that the screenshot is not blank, and that a click (sent
through the page's ``#pick=X,Y`` option) finds a superpoint. Set OVERSEG_VIEW_PNG=path to
keep the screenshot (docs/view.png is made that way).
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import cli_argv, run_overseg
from overseg import io, labelmaps, synthetic, view
from overseg.errors import InputError

_DTYPES = {"uint8": np.uint8, "uint16": np.uint16, "uint32": np.uint32, "int32": np.int32}


def _page_data(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    m = re.search(r'<script id="overseg-data" type="application/json">(.*?)</script>', text, re.S)
    assert m, "data block missing"
    return json.loads(m.group(1))


def _arr(spec: dict) -> np.ndarray:
    return np.frombuffer(
        base64.b64decode(spec["b64"]), dtype=np.dtype(_DTYPES[spec["dtype"]]).newbyteorder("<")
    )


@pytest.fixture(scope="module")
def scene():
    cloud = synthetic.generate_scene("urban", n_points=40_000, seed=3)
    from overseg import segment

    ids = segment(cloud.xyz, 150, model=None, threads=1)
    return cloud, ids


def test_embedded_data_matches_the_cloud(tmp_path, scene):
    cloud, ids = scene
    coarse = ids // 4
    out = view.write_view(
        tmp_path / "v.html",
        cloud.xyz,
        {"superpoint": ids, "superpoint_1": coarse},
        labels=cloud.labels,
        label_names=labelmaps.get("synthetic").class_names,
        budget=10_000,
        threads=1,
    )
    text = out.read_text()
    assert "<script src" not in text and "http://" not in text and "https://" not in text  # offline
    d = _page_data(out)
    assert d["n"] == 10_000 and d["n_total"] == len(cloud)
    q = _arr(d["xyz"]).reshape(-1, 3).astype(np.float64)
    lo, hi = np.array(d["lo"]), np.array(d["hi"])
    xyz = lo + q / 65535.0 * (hi - lo)
    # every shown point is a point of the cloud (nearest within the quantisation step)
    from scipy.spatial import cKDTree

    dist, nearest = cKDTree(cloud.xyz).query(xyz)
    assert dist.max() <= np.linalg.norm((hi - lo) / 65535.0) + 1e-9
    assert len(d["levels"]) == 2
    for lv, full in zip(d["levels"], (ids, coarse)):
        index, sp_ids, sizes = _arr(lv["index"]), _arr(lv["ids"]), _arr(lv["sizes"])
        assert lv["count"] == len(np.unique(full)) == len(sp_ids)
        np.testing.assert_array_equal(sizes, np.bincount(np.searchsorted(sp_ids, full)))
        # the sampled point's superpoint is the one of the cloud point it quantises
        agree = sp_ids[index] == full[nearest]
        assert agree.mean() > 0.99
        maj, pur = _arr(lv["majority"]), _arr(lv["purity"])
        s = int(np.flatnonzero(sizes == sizes.max())[0])
        members = cloud.labels[full == sp_ids[s]]
        vals, cnt = np.unique(members, return_counts=True)
        assert maj[s] == vals[np.argmax(cnt)]
        assert abs(pur[s] - round(1000 * cnt.max() / len(members))) <= 1
        assert _arr(lv["color"]).max() < len(d["palette"])
    li = _arr(d["labels"]["index"])
    assert set(np.unique(li)) <= set(range(len(d["labels"]["names"]) + 1))


def test_budget_and_errors(tmp_path, scene):
    cloud, ids = scene
    d = _page_data(
        view.write_view(tmp_path / "a.html", cloud.xyz, {"superpoint": ids}, budget=123, threads=1)
    )
    assert d["n"] == 123 and "labels" not in d
    d2 = _page_data(
        view.write_view(tmp_path / "b.html", cloud.xyz, {"superpoint": ids}, budget=123, threads=1)
    )
    assert d2["xyz"] == d["xyz"]  # fixed-seed sample
    with pytest.raises(InputError, match="budget"):
        view.write_view(tmp_path / "c.html", cloud.xyz, {"superpoint": ids}, budget=0)
    with pytest.raises(InputError, match="at least one point"):
        view.write_view(tmp_path / "c.html", np.zeros((0, 3)), {})
    with pytest.raises(InputError, match="levels"):
        view.write_view(tmp_path / "c.html", cloud.xyz, {"superpoint": ids[:-1]})
    with pytest.raises(InputError, match="does not exist"):
        view.write_view(tmp_path / "no" / "c.html", cloud.xyz, {"superpoint": ids})
    with pytest.raises(InputError, match="no superpoint field"):
        view.view_cloud(cloud, tmp_path / "c.html")
    assert not list(tmp_path.glob(".*partial"))


def test_cli_view_levels_and_rgb(tmp_path, scene):
    cloud, ids = scene
    c = cloud.copy()
    c.attributes["superpoint"] = ids.astype(np.uint32)
    c.attributes["superpoint_2"] = (ids // 3).astype(np.uint32)
    c.attributes["red"] = np.full(len(c), 200, np.uint16) * 257
    c.attributes["green"] = np.zeros(len(c), np.uint16)
    c.attributes["blue"] = np.zeros(len(c), np.uint16)
    src = io.write(tmp_path / "in.laz", c)
    out = tmp_path / "v.html"
    r = run_overseg(*cli_argv("view", src, o=out, labels="label", budget=5000, threads=1))
    assert r.returncode == 0, r.stderr
    d = _page_data(out)
    assert [lv["field"] for lv in d["levels"]] == ["superpoint", "superpoint_2"]
    assert (
        d["n"] == 5000 and "rgb" in d and _arr(d["rgb"]).reshape(-1, 3)[0].tolist() == [200, 0, 0]
    )
    r = run_overseg("view", src, "-o", out, "--field", "nope")
    assert r.returncode == 2 and "no field 'nope'" in r.stderr


# ---------------------------------------------------------------- real browser

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio",
    "--no-first-run", "--disable-extensions", "--enable-logging=stderr",
    # software WebGL where there is no GPU (ANGLE on SwiftShader)
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]


def _chromium() -> str | None:
    for name in (
        os.environ.get("OVERSEG_CHROMIUM"),
        "chromium",
        "chromium-browser",
        "google-chrome",
    ):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def run_browser(
    page: Path, tmp: Path, fragment: str = "", size=(1000, 650)
) -> tuple[str, str, np.ndarray]:
    """Open ``page`` in headless Chromium: (DOM after the scripts ran, stderr log, screenshot)."""
    from PIL import Image

    exe = _chromium()
    shot = tmp / f"shot{abs(hash(fragment))}.png"
    cmd = [
        exe,
        *CHROMIUM_FLAGS,
        f"--user-data-dir={tmp / 'chromium-profile'}",
        f"--window-size={size[0]},{size[1]}",
        "--virtual-time-budget=15000",
        "--dump-dom",
        f"--screenshot={shot}",
        page.resolve().as_uri() + fragment,
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    assert shot.exists(), "no screenshot written"
    return r.stdout, r.stderr, np.asarray(Image.open(shot).convert("RGB"))


def _body_attr(dom: str, name: str) -> str | None:
    m = re.search(r"<body([^>]*)>", dom)
    a = re.search(rf'{name}="([^"]*)"', m.group(1)) if m else None
    return a.group(1) if a else None


def _check_page(dom: str, log: str, img: np.ndarray) -> None:
    errors = re.search(r'<pre id="errors">(.*?)</pre>', dom, re.S)
    assert errors is not None, dom[-500:]
    if "WebGL is not available" in errors.group(1):
        pytest.skip("this Chromium has no WebGL (not even SwiftShader)")
    assert errors.group(1).strip() == "", errors.group(1)
    assert _body_attr(dom, "data-ready") == "1", dom[-800:]
    assert "<title>overseg view: ready</title>" in dom
    console = [
        ln for ln in log.splitlines() if "CONSOLE" in ln and ("Uncaught" in ln or "rror" in ln)
    ]
    assert not console, console
    assert img.std() > 20  # not blank
    # the points: many colours and a good share of the canvas away from the background
    bg = np.array([21, 23, 28])
    away = np.abs(img.astype(int) - bg).sum(axis=2) > 30
    assert away.mean() > 0.05
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50


@pytest.mark.skipif(
    _chromium() is None, reason="headless Chromium not installed (apt-get install chromium)"
)
def test_browser_renders_the_page(tmp_path, scene):
    cloud, ids = scene
    page = view.write_view(
        tmp_path / "view.html",
        cloud.xyz,
        {"superpoint": ids},
        labels=cloud.labels,
        label_names=labelmaps.get("synthetic").class_names,
        label_field="class",
        title="overseg demo",
        threads=1,
    )
    dom, log, img = run_browser(page, tmp_path)
    _check_page(dom, log, img)
    for key in ("decode", "webgl", "draw"):
        assert _body_attr(dom, f"data-{key}-ms") is not None
    keep = os.environ.get("OVERSEG_VIEW_PNG")
    if keep:
        from PIL import Image

        Image.fromarray(img).save(keep, optimize=True)
    # a click in the middle of the canvas finds a superpoint with its size and majority label
    dom2, log2, img2 = run_browser(page, tmp_path, "#mode=error&pick=500,325")
    _check_page(dom2, log2, img2)
    info = re.search(r'<div id="info"([^>]*)>(.*?)</div>', dom2, re.S)
    assert info is not None
    sp = re.search(r'data-superpoint="(\d+)"', info.group(1))
    size = re.search(r'data-size="(\d+)"', info.group(1))
    assert sp and size, info.group(0)
    assert int(size.group(1)) == int((ids == int(sp.group(1))).sum())
    assert "majority label:" in info.group(2)
    assert not np.array_equal(img, img2)  # another colouring


def test_levels_from_a_text_file(tmp_path):
    xyz = np.random.default_rng(0).random((500, 3)) * 10
    c = io.PointCloud(xyz, {"superpoint_1": (np.arange(500) // 50).astype(np.uint32),
                            "superpoint_frac": np.full(500, 0.5)})
    back = io.read(io.write(tmp_path / "t.csv", c, np.arange(500) // 10))
    assert back.attributes["superpoint_1"].dtype == np.float64
    assert view.superpoint_fields(back.attributes) == ["superpoint", "superpoint_1"]
    d = _page_data(view.view_cloud(back, tmp_path / "t.html", threads=1))
    assert [lv["count"] for lv in d["levels"]] == [50, 10]


HOSTILE = '<!--<script x="</script>">&amp; a\u2028b'


def test_embedded_json_escapes_markup():
    text = view.embed_json({"title": HOSTILE, "k": ["<", ">", "&"]})
    assert "<" not in text and ">" not in text and "&" not in text
    assert json.loads(text) == {"title": HOSTILE, "k": ["<", ">", "&"]}


def _hostile_page(tmp_path, scene) -> Path:
    """The viewer of ``scene`` with HOSTILE as its title, level field, label field and names."""
    cloud, ids = scene
    return view.write_view(
        tmp_path / "v.html",
        cloud.xyz,
        {HOSTILE: ids},
        labels=cloud.labels,
        label_names=[HOSTILE] * 16,
        label_field=HOSTILE,
        title=HOSTILE,
        threads=1,
    )


def test_hostile_names_stay_data(tmp_path, scene):
    """A title, level field or label field containing ``<!--<script`` used to make the
    browser's parser swallow the viewer script (the page stayed on "loading")."""
    page = _hostile_page(tmp_path, scene)
    text = page.read_text(encoding="utf-8")
    assert text.count("<script") == 2  # the data block and the viewer, nothing from the names
    d = _page_data(page)
    assert d["title"] == HOSTILE and d["levels"][0]["field"] == HOSTILE
    assert d["labels"]["field"] == HOSTILE


@pytest.mark.skipif(
    _chromium() is None, reason="headless Chromium not installed (apt-get install chromium)"
)
def test_browser_renders_a_page_with_hostile_names(tmp_path, scene):
    page = _hostile_page(tmp_path, scene)
    dom, log, img = run_browser(page, tmp_path)
    _check_page(dom, log, img)
