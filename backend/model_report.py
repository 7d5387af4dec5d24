"""``anatomic-hand model-report``: a shape model's figures as ``report.json``, its quality curves as
``curves.svg`` and its first modes at -3, 0 and +3 standard deviations, coloured by per-vertex variance
(paper 1 fig. 4), as ``modes.png`` and the labelled ``modes.svg``."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import io, pictures
from .shape_model import ShapeModel

CELL = (130, 420)          # pixels per hand picture
SHOWN_MODES = 4
SHOWN_SD = (-3.0, 0.0, 3.0)


def summary(model: ShapeModel) -> dict:
    q = model.quality
    comp = model.compactness()
    return {
        "n_training": int(len(model.scores)), "n_modes": model.n_modes, "n_vertices": int(len(model.mean)),
        "total_variance_mm2": model.total_variance,
        "variance_explained": {f"mode{k + 1}": float(model.variances[k] / model.total_variance)
                               for k in range(min(10, model.n_modes))},
        "modes_for_90_95_97_99_percent": {str(p): int(np.searchsorted(comp, p / 100 - 1e-12) + 1)
                                         for p in (90, 95, 97, 99) if comp[-1] >= p / 100 - 1e-12},
        "sd_mm": model.sd[:10].tolist(),
        "quality": q,
        "sources": list(model.sources),
    }


def curves_svg(model: ShapeModel) -> str:
    q = model.quality
    comp = [0.0] + [100 * c for c in q.get("compactness", model.compactness().tolist())]
    panels = [{"title": "Compactness (eq. 9, normalised)", "xlabel": "number of modes", "ylabel": "variance (%)",
               "series": [("model", np.arange(len(comp)), comp)]}]
    if "generalisation_mm" in q:
        g = q["generalisation_mm"]
        panels.append({"title": "Generalisation (leave one out)", "xlabel": "number of modes",
                       "ylabel": "mean vertex error (mm)", "series": [("model", np.arange(len(g)), g)]})
    if "specificity_mm" in q:
        s = q["specificity_mm"]
        panels.append({"title": "Specificity (random hands)", "xlabel": "number of modes",
                       "ylabel": "distance to nearest (mm)",
                       "series": [("surface", s["modes"], s["surface_mm"]), ("vertices", s["modes"], s["vertex_mm"])]})
    return pictures.line_charts_svg(panels, width=330 * len(panels))


def modes_picture(model: ShapeModel, n_modes=SHOWN_MODES):
    """``(png bytes, (w, h), labels)``: for each of the first modes, the hand at -3, 0, +3 SD."""
    K = min(n_modes, model.n_modes)
    shapes, colours = [], []
    for k in range(K):
        var = model.variances[k] * (model.modes[k] ** 2).sum(axis=1)     # per-vertex variance of mode k, mm^2
        col = pictures.colour_map(var)
        for z in SHOWN_SD:
            coeff = np.zeros(model.n_modes)
            coeff[k] = z
            shapes.append(model.instance(coeff))
            colours.append(col)
    R = pictures.VIEWS["palmar"]
    allp = np.concatenate(shapes) @ R.T
    lo, hi = allp[:, :2].min(axis=0), allp[:, :2].max(axis=0)
    w, h = CELL
    half = 0.5 * max((hi - lo)[0] * h / w, (hi - lo)[1]) * 1.04
    frame = (0.5 * (lo + hi), half)
    cells = [pictures.render_mesh(v, model.faces, c, CELL, frame=frame) for v, c in zip(shapes, colours)]
    gap = np.full((h, 16, 3), 255, np.uint8)
    row = []
    labels = []
    for k in range(K):
        row.extend(cells[3 * k:3 * k + 3])
        x0 = sum(c.shape[1] for c in row[:-3]) + 16 * k
        share = 100 * model.variances[k] / model.total_variance
        labels.append((x0 + 1.5 * w, 20, f"mode {k + 1} ({share:.1f}% of variance)"))
        for j, z in enumerate(SHOWN_SD):
            labels.append((x0 + (j + 0.5) * w, h + 48, "mean" if z == 0 else f"{z:+.0f} SD"))
        if k < K - 1:
            row.append(gap)
    image = np.concatenate(row, axis=1)
    return pictures.png_bytes(image), (image.shape[1], image.shape[0]), labels


def write_report(model: ShapeModel, out) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rep = summary(model)
    png, size, labels = modes_picture(model)
    with io.atomic_path(out / "modes.png") as tmp:
        tmp.write_bytes(png)
    bar = (10, size[1] + 58, 200, "per-vertex variance (of each mode's largest)", 1.0)
    svg = pictures.labelled_image_svg(png, size, labels, colour_bar=bar)
    with io.atomic_path(out / "modes.svg") as tmp:
        tmp.write_text(svg)
    with io.atomic_path(out / "curves.svg") as tmp:
        tmp.write_text(curves_svg(model))
    io.write_json(out / "report.json", rep)
    return rep
