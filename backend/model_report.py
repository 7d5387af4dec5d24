"""``anatomic-hand model-report``: a shape model's figures as ``report.json``, its quality curves as
``curves.svg`` and its first modes at -3, 0 and +3 standard deviations, coloured by per-vertex variance
(paper 1 fig. 4), as ``modes.png`` and ``modes.svg``.

The figures are drawn with matplotlib (the optional ``report`` extra; the backend inside Blender does not
need it), through :class:`matplotlib.figure.Figure` alone, so that no pyplot state or global backend changes.
The numbers (:func:`summary`, ``report.json``) need no matplotlib.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import io
from .errors import AnatomicHandError
from .geometry import face_normals, vertex_normals
from .shape_model import ShapeModel, vertex_variance

SHOWN_MODES = 4
SURVEY_SAMPLES = 500        # random hands measured against the ANSUR II survey (population.against_survey)
SURVEY_SEED = 0
SHOWN_SD = (-3.0, 0.0, 3.0)
PANEL_INCHES = (1.15, 4.3)          # one hand picture (the hand and forearm are about 4x taller than wide)
DPI = 130
# the palmar view as camera rows (image right, image up, toward the viewer) in the ISB world frame (x anterior,
# y up, z right): the palm toward the viewer, fingers up
PALMAR = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
LIGHT = np.array([0.3, 0.4, 0.87]) / np.linalg.norm([0.3, 0.4, 0.87])    # in the camera frame
AMBIENT = 0.3
COLOUR_MAP = "viridis"
LINE_COLOURS = ("#2a6f97", "#c8553d", "#588157")


class NoMatplotlib(AnatomicHandError):
    """matplotlib, which draws the report's figures, is not installed."""


def check_matplotlib():
    """Raise :class:`NoMatplotlib` unless the figures can be drawn."""
    _figure_class()


def _figure_class():
    """matplotlib's ``Figure``, or :class:`NoMatplotlib` with the command that installs it."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise NoMatplotlib("model-report draws its figures with matplotlib, which is not installed: "
                           "pip install 'anatomic-hand[report]'") from None
    return Figure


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


def survey_check(model: ShapeModel, sex=None, samples=SURVEY_SAMPLES, seed=SURVEY_SEED) -> dict | None:
    """How ``samples`` random hands of the model (:func:`.shape_model.sample`), measured as the survey
    measures (:mod:`.measure`), follow the ANSUR II survey's people (``sex`` or everyone):
    :func:`.population.against_survey`. None for a model that is not in the reference's topology."""
    from . import population, shape_model
    from .anatomy.reference import reference

    ref = reference(model.side)
    if model.mean.shape != ref.skin_vertices.shape or not np.array_equal(model.faces, ref.skin_faces):
        return None
    solver = population.solver_for(ref)
    rows = []
    for z in shape_model.sample(model, samples, seed):
        values = solver.measure(model.instance(z), forearm_largest=False)
        rows.append([values[c] for c in population.FITTED_COLUMNS])
    return population.against_survey(np.array(rows), sex)


def curve_panels(model: ShapeModel) -> list:
    """The quality curves as panels ``{"title", "xlabel", "ylabel", "series": [(label, xs, ys)]}``."""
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
    return panels


def curves_figure(model: ShapeModel):
    """A matplotlib ``Figure`` with one line chart per quality curve."""
    panels = curve_panels(model)
    fig = _figure_class()(figsize=(4.2 * len(panels), 3.4), layout="constrained")
    for ax, panel in zip(fig.subplots(1, len(panels), squeeze=False)[0], panels):
        for j, (label, xs, ys) in enumerate(panel["series"]):
            ax.plot(xs, ys, color=LINE_COLOURS[j % len(LINE_COLOURS)], marker="o", markersize=2.5, label=label)
        ax.set(title=panel["title"], xlabel=panel["xlabel"], ylabel=panel["ylabel"])
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        if len(panel["series"]) > 1:
            ax.legend(frameon=False)
    return fig


def hand_polygons(vertices, faces, values, norm, cmap, view=PALMAR):
    """The faces of a closed mesh that look toward the viewer, as an orthographic picture: ``(polygons
    (m, 3, 2), colours (m, 4))`` in drawing order (farthest first, so that nearer faces cover them), coloured
    by per-vertex ``values (n,)`` through ``cmap`` and ``norm`` and shaded by Lambert light from :data:`LIGHT`.
    The faces turned away are hidden behind the near side, so they are left out (half the drawing)."""
    p = np.asarray(vertices, float) @ np.asarray(view, float).T
    f = np.asarray(faces, np.int64)
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    outward = 1.0 if np.einsum("ij,ij->", a, np.cross(b, c)) >= 0 else -1.0     # the sign of the volume
    keep = outward * face_normals(p, f)[:, 2] > 0
    f = f[keep][np.argsort(p[f[keep], 2].mean(axis=1), kind="stable")]
    # Lambert at the vertices (smooth normals), averaged over each face: flat normals of small faces speckle
    light = AMBIENT + (1 - AMBIENT) * np.clip(outward * vertex_normals(p, np.asarray(faces)) @ LIGHT, 0.0, None)
    shade = light[f].mean(axis=1)
    rgba = cmap(norm(np.asarray(values, float)[f].mean(axis=1)))
    rgba[:, :3] *= shade[:, None]
    return p[f][:, :, :2], rgba


def modes_figure(model: ShapeModel, n_modes=SHOWN_MODES):
    """A matplotlib ``Figure``: for each of the first modes the hand at -3, 0 and +3 SD, coloured by the
    mode's per-vertex variance (mm^2, one colour bar per mode), all at one scale."""
    Figure = _figure_class()
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    K = min(n_modes, model.n_modes)
    shapes = {}
    for k in range(K):
        for z in SHOWN_SD:
            coeff = np.zeros(model.n_modes)
            coeff[k] = z
            shapes[k, z] = model.instance(coeff)
    allp = np.concatenate(list(shapes.values())) @ PALMAR.T
    lo, hi = allp[:, :2].min(axis=0), allp[:, :2].max(axis=0)
    pad = 0.02 * (hi - lo).max()
    w, h = PANEL_INCHES
    fig = Figure(figsize=(w * len(SHOWN_SD) * K + 0.3 * (K - 1), h + 1.4), dpi=DPI, layout="constrained")
    cmap = colormaps[COLOUR_MAP]
    for k, sub in enumerate(np.atleast_1d(fig.subfigures(1, K, wspace=0.02))):
        var = vertex_variance(model, k)
        norm = Normalize(0.0, float(var.max()))
        share = 100 * model.variances[k] / model.total_variance
        sub.suptitle(f"mode {k + 1}: {share:.1f}% of the variance", fontsize=10)
        axes = sub.subplots(1, len(SHOWN_SD))
        for ax, z in zip(axes, SHOWN_SD):
            polys, colours = hand_polygons(shapes[k, z], model.faces, var, norm, cmap)
            # each face's edge in its own colour closes the hairline seams between faces
            ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors=colours, linewidths=0.4,
                                             rasterized=True))
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
            ax.set_aspect("equal")
            ax.set_axis_off()
            sd = "mean" if z == 0 else f"{z:+.0f} SD".replace("-", "\u2212")
            ax.set_title(f"mode {k + 1}, {sd}", fontsize=8)
        bar = sub.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, orientation="horizontal",
                           fraction=0.03, aspect=25)
        bar.set_label("per-vertex variance (mm\u00b2)", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    return fig


def _save(fig, path, fmt):
    """Write a figure through a temporary name; SVG text stays text (searchable, editable) and the hand
    pictures in it are one embedded bitmap each (the faces are rasterised)."""
    import matplotlib

    # no date and fixed ids, so that the same model gives the same files
    with io.atomic_path(path) as tmp, matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "anatomic-hand"}):
        fig.savefig(tmp, format=fmt, dpi=DPI, facecolor="white", metadata={"Date": None} if fmt == "svg" else None)


def write_report(model: ShapeModel, out, figures=True, survey=True) -> dict:
    """Write ``report.json`` (with ``survey``, also :func:`survey_check` of everyone) and, with ``figures``,
    ``curves.svg``, ``modes.png`` and ``modes.svg`` into ``out``. Without matplotlib the figures raise
    :class:`NoMatplotlib` before anything is written; the numbers alone (``figures=False``) need no
    matplotlib."""
    if figures:
        check_matplotlib()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rep = summary(model)
    if survey:
        rep["survey"] = survey_check(model)
    if figures:
        modes = modes_figure(model)
        _save(modes, out / "modes.png", "png")
        _save(modes, out / "modes.svg", "svg")
        _save(curves_figure(model), out / "curves.svg", "svg")
    io.write_json(out / "report.json", rep)
    return rep
