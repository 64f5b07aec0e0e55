"""Pictures of evaluation results: metric-versus-count curves and the per-scene BEV pictures
of superpoints and errors (Figure 3)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

from ..errors import InputError
from ..validation import as_path
from .tables import check_result

__all__ = ["plot_curves", "render_figures"]


_PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
]


def plot_curves(
    result: dict[str, Any], path: str, *, metrics: Sequence[str] = ("br", "ooa", "bp")
) -> None:
    """Draw metric-vs-count curves (one panel per metric, one line per method) as a PNG (Pillow)."""
    from PIL import Image, ImageDraw, ImageFont

    summary = check_result(result, ("summary",))["summary"]
    path = as_path(path, "path")
    methods = list(dict.fromkeys(s["method"] for s in summary))
    pw, ph, ml, mr, mt, mb = 420, 320, 60, 20, 40, 50
    width = len(metrics) * (pw + ml + mr) + 10
    height = ph + mt + mb + 22 * ((len(methods) + 2) // 3) + 10
    img = Image.new("RGB", (width, height), (255, 255, 255))
    dr = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    counts = [s["mean_superpoints"] for s in summary if s["mean_superpoints"] > 0]
    if not counts:
        raise InputError("plot_curves: no results to draw")
    xlo, xhi = math.log10(min(counts)) - 0.05, math.log10(max(counts)) + 0.05
    names = {"br": "BR (%)", "ooa": "OOA (%)", "bp": "BP (%)"}
    for pi, met in enumerate(metrics):
        x0 = 10 + pi * (pw + ml + mr) + ml
        y0 = mt
        vals = [s[met] for s in summary if not math.isnan(s[met])]
        ylo = math.floor(min(vals) / 5.0) * 5.0 if vals else 0.0
        yhi = min(100.0, math.ceil(max(vals) / 5.0) * 5.0) if vals else 100.0
        if yhi <= ylo:
            yhi = ylo + 5.0

        def px(c: float, x0: float = x0) -> float:
            return x0 + (math.log10(c) - xlo) / (xhi - xlo) * pw

        def py(v: float, y0: float = y0, ylo: float = ylo, yhi: float = yhi) -> float:
            return y0 + ph - (v - ylo) / (yhi - ylo) * ph

        dr.rectangle([x0, y0, x0 + pw, y0 + ph], outline=(0, 0, 0))
        dr.text((x0 + pw / 2 - 20, 10), names.get(met, met), fill=(0, 0, 0), font=font)
        steps = 5
        for i in range(steps + 1):
            v = ylo + (yhi - ylo) * i / steps
            y = py(v)
            dr.line([x0 - 4, y, x0, y], fill=(0, 0, 0))
            dr.line([x0 + 1, y, x0 + pw - 1, y], fill=(230, 230, 230))
            dr.text((x0 - 40, y - 6), f"{v:.0f}", fill=(0, 0, 0), font=font)
        for t in sorted(set(int(s["target"]) for s in summary)):
            x = px(t)
            if x0 <= x <= x0 + pw:
                dr.line([x, y0 + ph, x, y0 + ph + 4], fill=(0, 0, 0))
                dr.text((x - 12, y0 + ph + 8), str(t), fill=(0, 0, 0), font=font)
        dr.text((x0 + pw / 2 - 40, y0 + ph + 24), "superpoints (log)", fill=(0, 0, 0), font=font)
        for mi, m in enumerate(methods):
            col = _PALETTE[mi % len(_PALETTE)]
            pts = sorted(
                (s["mean_superpoints"], s[met])
                for s in summary
                if s["method"] == m and not math.isnan(s[met])
            )
            xy = [(px(c), py(v)) for c, v in pts]
            if len(xy) > 1:
                dr.line(xy, fill=col, width=2)
            for x, y in xy:
                dr.ellipse([x - 3, y - 3, x + 3, y + 3], fill=col)
    ly = mt + ph + mb
    for mi, m in enumerate(methods):
        col = _PALETTE[mi % len(_PALETTE)]
        lx = 10 + ml + (mi % 3) * 220
        yy = ly + 22 * (mi // 3)
        dr.rectangle([lx, yy + 3, lx + 14, yy + 13], fill=col)
        dr.text((lx + 20, yy + 2), m, fill=(0, 0, 0), font=font)
    img.save(path, format="PNG")


def render_figures(result: dict[str, Any], out_dir: str, *, threads: int = 0) -> list[str]:
    """Figure 3: BEV superpoint picture + error map per scene and method (needs
    keep_superpoints)."""
    from .. import render

    check_result(result, ())
    os.makedirs(as_path(out_dir, "out_dir"), exist_ok=True)
    paths = []
    scenes = {sc.name: sc for sc in result.get("_scenes", [])}
    for (scene, method, target), sp in result.get("_superpoints", {}).items():
        sc = scenes[scene]
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in scene)
        path = os.path.join(out_dir, f"{safe}__{method}__{target}.png")
        render.render_figure(sc.xyz, sp, sc.labels, title=f"{scene}: {method}, target {target}",
                             path=path, threads=threads)
        paths.append(path)
    return paths
