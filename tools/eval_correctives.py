"""The figures of the pose-space correctives (docs/correctives.md, issue 19) on the built-in right hand.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_correctives.py [--build] [--repeat 50] [--dofs 11 14]
       [--out FILE.json]

Prints, for every DOF moved alone to each end of its range, the closed skin's volume change (cm3) and the
number of self-intersecting face pairs with linear blend skinning (LBS) and with the correctives
(``correctives.pose_corrected`` through the keys, as the add-on poses the skin); the worst midpoint between
each DOF's samples; the PIP cross-section share of each finger flexed to its limit (the bisector plane of the
proximal and middle phalanges through the PIP centre, the finger's own skin); the presets Fist, Point, Pinch
and Spread with the summed keys; the time of one corrected pose against LBS (best of ``--repeat``); and, with
``--build``, the time of building the correctives from scratch (else they come from the cache).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from bench import best_of


def main(argv=None):
    from anatomic_hand.backend import controls, correctives, geometry, naming, skinning
    from anatomic_hand.backend import kinematics as K
    from anatomic_hand.backend.anatomy.reference import reference

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--build", action="store_true", help="time a build from scratch (minutes)")
    p.add_argument("--repeat", type=int, default=50)
    p.add_argument("--dofs", type=int, nargs="*", default=None, help="DOF indices (default all)")
    p.add_argument("--out", default=None, help="write the figures as JSON here too")
    args = p.parse_args(argv)

    ref = reference("right")
    skel, f, rest = ref.skeleton, ref.skin_faces, ref.skin_vertices
    binding = ref.binding
    figures = {}
    if args.build:
        t0 = time.perf_counter()
        corr = correctives.build(ref, log=lambda m: print("  built", m, flush=True))
        figures["build_s"] = time.perf_counter() - t0
        print(f"build: {figures['build_s']:.0f} s, {len(corr.names)} keys, {corr.deltas.nnz // 3} vertex offsets")
    else:
        t0 = time.perf_counter()
        corr = correctives.of_reference(ref)
        print(f"correctives: {len(corr.names)} keys, {corr.deltas.nnz // 3} vertex offsets "
              f"({time.perf_counter() - t0:.1f} s from the cache or built)")
    v0 = geometry.mesh_volume(rest, f) / 1000.0
    print(f"rest volume {v0:.1f} cm3, {len(rest)} vertices")

    def pose(angles):
        st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
        lbs = skinning.pose_vertices(st, binding, rest)
        fixed = correctives.pose_corrected(st, binding, rest, corr, angles)
        return st, lbs, fixed

    def measure(x):
        return geometry.mesh_volume(x, f) / 1000.0 - v0, len(geometry.self_intersections(x, f))

    print("\nDOF alone at its limits: volume change cm3 / self-intersecting face pairs, LBS -> corrected")
    rows = []
    for i in (range(skel.n_dofs) if args.dofs is None else args.dofs):
        cells = []
        for limit in (skel.dof_min[i], skel.dof_max[i]):
            if limit == 0.0:
                continue
            angles = np.zeros(skel.n_dofs)
            angles[i] = limit
            _, lbs, fixed = pose(angles)
            (dl, sl), (dc, sc) = measure(lbs), measure(fixed)
            rows.append({"dof": skel.dof_names[i], "deg": float(np.degrees(limit)), "lbs_dv": dl, "lbs_si": sl,
                         "dv": dc, "si": sc})
            cells.append(f"{np.degrees(limit):+5.0f}: {dl:+8.2f}/{sl:3d} -> {dc:+6.2f}/{sc:3d}")
        print(f"{skel.dof_names[i]:30s} " + " | ".join(cells), flush=True)
    figures["dofs"] = rows
    worst = max(rows, key=lambda r: abs(r["dv"]))
    print(f"largest corrected volume change {worst['dv']:+.3f} cm3 ({worst['dof']} {worst['deg']:+.0f}); "
          f"self-intersecting pairs: {sum(r['si'] for r in rows)} corrected, {sum(r['lbs_si'] for r in rows)} LBS")

    print("\nbetween the samples (the keys interpolate linearly): the worst midpoint per DOF, corrected")
    between = []
    for i in (range(skel.n_dofs) if args.dofs is None else args.dofs):
        peaks = np.sort(np.concatenate([[0.0], corr.knots[corr.dofs == i, 1]]))
        worst = None
        for a, b in zip(peaks[:-1], peaks[1:]):
            angles = np.zeros(skel.n_dofs)
            angles[i] = 0.5 * (a + b)
            dv, si = measure(pose(angles)[2])
            if worst is None or (si, abs(dv)) > (worst[2], abs(worst[1])):
                worst = (float(np.degrees(angles[i])), dv, si)
        if worst is not None:
            between.append({"dof": skel.dof_names[i], "deg": worst[0], "dv": worst[1], "si": worst[2]})
            print(f"{skel.dof_names[i]:30s} {worst[0]:+5.0f}: {worst[1]:+6.2f}/{worst[2]:3d}")
    figures["between"] = between

    print("\nPIP flexed to its limit: bisector cross-section / rest, LBS -> corrected")
    st0 = K.forward(skel, K.Pose.rest(skel))
    figures["pip"] = {}
    for d in naming.FINGERS:
        angles = np.zeros(skel.n_dofs)
        dof = skel.dof(naming.middle(d), "flexion")
        angles[dof] = skel.dof_max[dof]
        st, lbs, fixed = pose(angles)
        a0 = correctives.pip_section(ref, rest, st0, d)
        share = (correctives.pip_section(ref, lbs, st, d) / a0, correctives.pip_section(ref, fixed, st, d) / a0)
        figures["pip"][naming.DIGIT_NAMES[d]] = share
        print(f"{naming.DIGIT_NAMES[d]:7s} rest {a0:6.1f} mm2: {share[0]:.1%} -> {share[1]:.1%}")

    print("\npresets (summed keys): volume change cm3 / self-intersecting face pairs, LBS -> corrected")
    figures["presets"] = {}
    for name in ("fist", "point", "pinch", "spread"):
        angles = controls.pose_angles(skel, name)
        _, lbs, fixed = pose(angles)
        (dl, sl), (dc, sc) = measure(lbs), measure(fixed)
        figures["presets"][name] = {"lbs_dv": dl, "lbs_si": sl, "dv": dc, "si": sc}
        print(f"{name:7s} {dl:+7.2f}/{sl:3d} -> {dc:+6.2f}/{sc:3d}")

    print(f"\none pose, best of {args.repeat} (OPENBLAS_NUM_THREADS as set), ms")
    figures["timing_ms"] = {}
    for name in ("fist", "single"):
        if name == "single":
            angles = np.zeros(skel.n_dofs)
            angles[skel.dof(naming.middle(2), "flexion")] = np.radians(70.0)
        else:
            angles = controls.pose_angles(skel, name)
        st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
        best = {}
        for label, call in (("lbs", lambda: skinning.pose_vertices(st, binding, rest)),
                            ("corrected", lambda: correctives.pose_corrected(st, binding, rest, corr, angles))):
            call()
            best[label] = 1000.0 * best_of(call, args.repeat)
        figures["timing_ms"][name] = best
        print(f"{name:7s} LBS {best['lbs']:.2f}  corrected {best['corrected']:.2f}  "
              f"({best['corrected'] / best['lbs']:.2f} x)")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(figures, fh, indent=1)


if __name__ == "__main__":
    main()
