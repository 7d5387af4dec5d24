"""The survey population's figures (docs/population.md): how well people drawn from ANSUR II and scaled into
the reference (backend/population.py), and random hands of a PCA shape model of them, follow the survey.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_population.py [--count 200 ...] [--samples 500]
       [--seed 21] [--source distribution|survey] [--tries 1] [--modes K] [--out FILE.json]

For each count N: N people drawn from the survey's distribution (population.draw_survey, as the built-in model's
population would be drawn; ``--source survey``: N of the survey's own people, population.draw_people), fitted and
measured (backend/measure.py's columns); a shape model (shape_model.build with ``--modes`` modes, every one by
default) of them, and of their men and their women apart, each sampled (shape_model.sample) and measured the
same way. Against the whole survey (and, for the population, against the drawn people's own survey values): the
relative error of each column's mean and SD, and the largest difference of a pairwise correlation, pooled and
per sex. The issue's targets: means within 1%, SDs within 10%, every correlation within 0.1.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

GROUPS = ("pooled", "male", "female")
MIN_GROUP = 3           # fewer people of a group give no shape model and no correlations
SHORT = {"handlength": "hl", "handbreadth": "hb", "handcircumference": "hc", "palmlength": "pl",
         "wristcircumference": "wc", "radialestylionlength": "rs", "forearmcircumferenceflexed": "fc"}


def compare(X, Y) -> dict:
    """Figures of sample ``X (N, k)`` against reference ``Y (M, k)``: the relative mean and SD errors per
    column, and the pairwise correlation differences (``(k, k)``, 0 on the diagonal)."""
    mean = X.mean(axis=0) / Y.mean(axis=0) - 1.0
    sd = X.std(axis=0, ddof=1) / Y.std(axis=0, ddof=1) - 1.0
    corr = np.corrcoef(X.T) - np.corrcoef(Y.T)
    return {"mean": mean, "sd": sd, "corr": corr}


def summary(fig, names, keep=None) -> dict:
    """The worst of each figure over the columns ``keep`` (indices; all by default), with where it is."""
    keep = list(range(len(names))) if keep is None else list(keep)
    c = np.abs(fig["corr"])[np.ix_(keep, keep)]
    i, j = np.unravel_index(np.argmax(c), c.shape)
    m = int(np.argmax(np.abs(fig["mean"][keep])))
    s = int(np.argmax(np.abs(fig["sd"][keep])))
    return {"mean": float(fig["mean"][keep][m]), "mean_at": names[keep[m]],
            "sd": float(fig["sd"][keep][s]), "sd_at": names[keep[s]],
            "corr": float(fig["corr"][np.ix_(keep, keep)][i, j]),
            "corr_at": f"{SHORT[names[keep[i]]]}-{SHORT[names[keep[j]]]}"}


def meets(s) -> bool:
    """Whether a :func:`summary` meets issue 21's targets (population.TARGETS)."""
    from anatomic_hand.backend.population import TARGETS

    return all(abs(s[k]) <= TARGETS[k] for k in ("mean", "sd", "corr"))


def measure_all(solver, vertices_list) -> np.ndarray:
    from anatomic_hand.backend.population import MEASURED_COLUMNS

    rows = []
    for v in vertices_list:
        values = solver.measure(v)
        rows.append([values[c] for c in MEASURED_COLUMNS])
    return np.array(rows)


def model_samples(ref, shapes, count, rng, n_modes=None) -> list:
    """Skins of ``count`` random hands of a shape model of ``shapes`` (``n_modes`` modes or every one,
    truncated normals)."""
    from anatomic_hand.backend import shape_model

    model = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=ref.side, quality=False,
                              n_modes=n_modes)
    return [model.instance(z) for z in shape_model.sample(model, count, rng)]


def evaluate(count, samples, seed, tries=1, source="distribution", n_modes=None) -> dict:
    from anatomic_hand.backend import population as P
    from anatomic_hand.backend.anatomy.reference import reference

    ref = reference("right")
    rng = np.random.default_rng(seed)
    survey = P.ansur_people()
    names = list(P.MEASURED_COLUMNS)
    t0 = time.time()
    subjects = P.subjects(ref, count, rng, people=survey if source == "survey" else None, tries=tries)
    t_pop = time.time() - t0
    solver = P.ScaleSolver(ref)
    measured = measure_all(solver, [s.shape.vertices for s in subjects])
    residual = np.array([s.scales.residual_mm for s in subjects])
    sexes = np.array([s.person.sex for s in subjects])
    factors = np.array([[s.scales.factors[k] for k in P.SOLVED] for s in subjects])
    out = {"count": count, "samples": samples, "seed": seed, "tries": tries, "source": source, "modes": n_modes,
           "columns": names,
           "population_s": t_pop, "fit": {"max_mm": float(residual.max()), "median_mm": float(np.median(residual)),
                                          "within_1mm": float((residual <= 1.0).mean())},
           "factors": {k: {"mean": float(factors[:, i].mean()), "min": float(factors[:, i].min()),
                           "max": float(factors[:, i].max()),
                           "at_bound": float(np.isclose(factors[:, i, None], P.FACTOR_BOUNDS).any(axis=1).mean())}
                       for i, k in enumerate(P.SOLVED)},
           "figures": {}}
    t0 = time.time()
    for group in GROUPS:
        pick = np.ones(count, bool) if group == "pooled" else sexes == group
        if pick.sum() < MIN_GROUP:
            continue
        everyone = P.columns([p for p in survey if group == "pooled" or p.sex == group])
        # people drawn from the distribution have the fitted columns only: the forearm's is NaN for them
        drawn = np.array([[s.person.values.get(c, np.nan) for c in names] for s, k in zip(subjects, pick) if k])
        shapes = [s.shape for s, k in zip(subjects, pick) if k]
        model = measure_all(solver, model_samples(ref, shapes, samples, rng, n_modes))
        out["figures"][group] = {
            "n": int(pick.sum()),
            "population_vs_survey": compare(measured[pick], everyone),
            "population_vs_drawn": compare(measured[pick], drawn),
            "drawn_vs_survey": compare(drawn, everyone),
            "model_vs_survey": compare(model, everyone)}
    out["model_s"] = time.time() - t0
    return out


def report(res) -> None:
    names = res["columns"]
    fitted = list(range(len(names) - 1))          # the forearm's circumference is not fitted (population.py)
    draw = "the survey's distribution" if res["source"] == "distribution" else f"best of {res['tries']} draws"
    print(f"\nN = {res['count']} people ({draw}; {res['modes'] or 'all'} modes; {res['samples']} samples per model), "
          f"seed {res['seed']}: "
          f"population {res['population_s']:.0f} s, models and their samples {res['model_s']:.0f} s")
    f = res["fit"]
    print(f"fit of the six fitted columns: largest residual {f['max_mm']:.2f} mm, median {f['median_mm']:.3f} mm, "
          f"{100 * f['within_1mm']:.1f}% of people within 1 mm in every column")
    print("solved factors (mean, min-max, share at a bound): " + "; ".join(
        f"{k} {v['mean']:.3f} ({v['min']:.2f}-{v['max']:.2f}, {100 * v['at_bound']:.0f}%)"
        for k, v in res["factors"].items()))
    pooled = res["figures"]["pooled"]
    print("\npooled, per column (relative error of the mean / of the SD), against the whole survey")
    print(f"{'column':28s} {'population':>17s} {'model samples':>17s}")
    for k, c in enumerate(names):
        p, m = pooled["population_vs_survey"], pooled["model_vs_survey"]
        print(f"{c:28s} {100 * p['mean'][k]:+7.2f}% {100 * p['sd'][k]:+7.1f}% {100 * m['mean'][k]:+7.2f}% "
              f"{100 * m['sd'][k]:+7.1f}%")
    print("\nworst over the six fitted columns (worst over all seven in brackets); targets mean 1%, SD 10%, corr 0.1")
    print(f"{'group':8s} {'n':>5s} {'comparison':22s} {'mean':>16s} {'SD':>16s} {'corr':>22s} ok")
    for group in res["figures"]:
        g = res["figures"][group]
        for what in ("population_vs_survey", "population_vs_drawn", "drawn_vs_survey", "model_vs_survey"):
            s, a = summary(g[what], names, fitted), summary(g[what], names)
            print(f"{group:8s} {g['n']:5d} {what:22s} {100 * s['mean']:+6.2f}% ({100 * a['mean']:+6.2f}%) "
                  f"{100 * s['sd']:+6.1f}% ({100 * a['sd']:+6.1f}%) {s['corr']:+.2f} {s['corr_at']} "
                  f"({a['corr']:+.2f} {a['corr_at']}) {'yes' if meets(s) else 'no'}")


def jsonable(x):
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return np.round(x, 5).tolist()
    return x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, nargs="+", default=[200], help="population sizes N (default 200)")
    ap.add_argument("--samples", type=int, default=500, help="random hands of each shape model (default 500)")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--source", choices=("distribution", "survey"), default="distribution",
                    help="people from the survey's distribution (population.draw_survey, default) or its own people")
    ap.add_argument("--tries", type=int, default=1,
                    help="with --source survey: the most representative of this many draws (population.draw_people)")
    ap.add_argument("--modes", type=int, help="modes of each shape model (default: every one)")
    ap.add_argument("--out", help="write every figure to this JSON file")
    args = ap.parse_args(argv)
    results = []
    for n in args.count:
        res = evaluate(n, args.samples, args.seed, args.tries, args.source, args.modes)
        report(res)
        results.append(res)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(jsonable(results), fh, indent=1)


if __name__ == "__main__":
    main()
