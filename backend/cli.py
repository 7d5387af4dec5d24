"""The ``anatomic-hand`` command line. Errors print one line (no traceback) and exit with status 2."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .errors import AnatomicHandError


def cmd_reference(args):
    from .anatomy.reference import reference

    t0 = time.perf_counter()
    ref = reference(args.side)
    out = Path(args.out)
    write_reference(ref, out)
    print(f"reference ({args.side}) written to {out} in {time.perf_counter() - t0:.1f} s: "
          f"{len(ref.skin_vertices)} skin vertices, {len(ref.low_faces)} mechanical triangles, "
          f"{len(ref.bones)} bone meshes")


def write_reference(ref, out: Path):
    """The reference folder layout that every other command and the add-on read (:mod:`.reference_files`)."""
    from .reference_files import write_reference as write

    write(ref, out)


def cmd_weights(args):
    from . import io
    from .weights import heat_weights

    t0 = time.perf_counter()
    v, f = io.read_mesh(args.mesh, args.units)
    names, _parents, heads, tails = io.read_skeleton_segments(args.skeleton, args.units)
    W = heat_weights(v, f, heads, tails)
    io.write_weights(args.out, W, names)
    print(f"weights for {len(v)} vertices x {len(names)} bones written to {args.out} "
          f"in {time.perf_counter() - t0:.2f} s")


def write_synthetic_scan(stem: Path, ref, subject, scan):
    """``stem.ply``, ``stem.landmarks.json``, ``stem.truth.json`` and ``stem.truth.ply`` (noise-free)."""
    from . import io, synth

    io.write_ply(stem.with_suffix(".ply"), scan.vertices, scan.faces)
    io.write_json(Path(f"{stem}.landmarks.json"), io.landmark_file(scan.landmarks))
    io.write_json(Path(f"{stem}.truth.json"), synth.truth_dict(ref, subject, scan))
    io.write_ply(Path(f"{stem}.truth.ply"), subject.posed_vertices, subject.faces)


def cmd_synth(args):
    from . import synth

    ref = _reference_for(args.reference, args.side)[0]
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k in range(args.count):
        subject = synth.make_subject(ref, rng, pose=args.pose)
        scan = synth.simulate_scan(ref, subject, rng, noise_mm=args.noise_mm, holes=args.holes)
        stem = out / f"scan_{k:03d}"
        write_synthetic_scan(stem, ref, subject, scan)
        print(f"{stem}.ply: {len(scan.vertices)} vertices, elbow {'in' if scan.has_elbow else 'not in'} the scan")


def fit_file(scan, landmarks, out, units="mm", side="right", elastic_only=False, no_elastic=False, reference_dir=None):
    """Fit one scan file and write the fit folder (nothing is left behind on failure). Returns the report."""
    import json

    from . import io
    from .registration import fit

    v, f = io.read_mesh(scan, units)
    lms = io.read_landmarks(landmarks, units)
    ref = _reference_for(reference_dir, side)[0]
    res = fit(ref, v, f, lms, elastic_stage=not no_elastic, articulated_stage=not elastic_only)
    with io.atomic_folder(out) as tmp:
        faces = ref.skin_faces
        io.write_ply(tmp / "articulated.ply", res.articulated, faces)
        io.write_ply(tmp / "registered.ply", res.registered, faces)
        io.write_ply(tmp / "normalised.ply", res.normalised, faces)
        skel = ref.skeleton
        io.write_json(tmp / "pose.json", {
            "units": "mm", "root_rotation_rotvec": res.pose.root_rotation.tolist(),
            "root_translation": res.pose.root_translation.tolist(), "global_scale": res.pose.global_scale,
            "angles_deg": {n: round(float(np.degrees(a)), 6) for n, a in zip(skel.dof_names, res.pose.angles)},
            "scales": {k: round(float(x), 6) for k, x in res.groups.items()}})
        io.write_json(tmp / "joints.json", {"units": "mm", "joints": {k: np.round(x, 6).tolist()
                                                                      for k, x in res.joints.items()}})
        io.write_json(tmp / "landmarks.json", io.landmark_file(res.landmarks))
        (tmp / "report.json").write_text(json.dumps(res.report, indent=1))
        with open(tmp / "observed.npz", "wb") as fh:
            np.savez_compressed(fh, observed=res.observed)
        io.write_rest_skeleton(tmp / "normalised_skeleton.npz", res.rest_shape, skel.names)
    return res.report


def cmd_fit(args):
    report = fit_file(args.scan, args.landmarks, args.out, args.units, args.side, args.elastic_only, args.no_elastic,
                      args.reference)
    d = report["distances"]["model_to_scan"]
    print(f"fit written to {args.out} in {report['seconds']:.1f} s; model-to-scan distance median {d['median']:.3f} mm")


def _batch_item(scan, landmarks, out, units, side, elastic_only, reference_dir=None):
    """One fit-batch job (module-level, so processes and dask workers can import it)."""
    try:
        report = fit_file(scan, landmarks, out, units, side, elastic_only, reference_dir=reference_dir)
        return {"scan": str(scan), "ok": True, "seconds": report["seconds"]}
    except AnatomicHandError as e:
        return {"scan": str(scan), "ok": False, "reason": str(e)}
    except Exception as e:  # a batch records any failure of one scan and goes on with the rest
        return {"scan": str(scan), "ok": False, "reason": f"{type(e).__name__}: {e}"}


def batch_jobs(scans_dir, out_dir):
    """(scan, landmarks, fit folder) of every scan in a folder that has no finished fit yet."""
    scans_dir, out_dir = Path(scans_dir), Path(out_dir)
    if not scans_dir.is_dir():
        raise AnatomicHandError(f"{scans_dir} is not a folder")
    jobs, done = [], 0
    for scan in sorted(scans_dir.glob("*.ply")):
        if scan.name.endswith(".truth.ply"):
            continue
        target = out_dir / scan.stem
        if (target / "report.json").is_file():
            done += 1
            continue
        jobs.append((scan, scans_dir / f"{scan.stem}.landmarks.json", target))
    if not jobs and not done:
        raise AnatomicHandError(f"no scans (*.ply) in {scans_dir}")
    return jobs, done


def _progress(k, n, item):
    bar = "#" * int(30 * k / max(n, 1))
    state = "ok" if item["ok"] else "FAILED"
    print(f"\r[{bar:<30}] {k}/{n} {Path(item['scan']).name}: {state}", end="\n" if k == n else "",
          file=sys.stderr, flush=True)


def cmd_fit_batch(args):
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from . import io

    jobs, done = batch_jobs(args.scans_dir, args.out)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = (args.units, args.side, args.elastic_only, getattr(args, "reference", None))
    results = []
    if args.scheduler:
        try:
            from dask.distributed import Client, as_completed as dask_completed
        except ImportError:
            raise AnatomicHandError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
        with Client(args.scheduler) as client:
            futures = [client.submit(_batch_item, str(s), str(lm), str(t), *params, pure=False) for s, lm, t in jobs]
            for k, fut in enumerate(dask_completed(futures), 1):
                results.append(fut.result())
                _progress(k, len(jobs), results[-1])
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = [pool.submit(_batch_item, s, lm, t, *params) for s, lm, t in jobs]
            for k, fut in enumerate(as_completed(futures), 1):
                results.append(fut.result())
                _progress(k, len(jobs), results[-1])
    failures = [r for r in results if not r["ok"]]
    previous = io.read_json(out / "failures.json", "failures") if (out / "failures.json").is_file() else []
    kept = [f for f in previous if not (out / Path(f["scan"]).stem / "report.json").is_file()
            and f["scan"] not in {r["scan"] for r in results}]
    io.write_json(out / "failures.json", kept + [{"scan": r["scan"], "reason": r["reason"]} for r in failures])
    print(f"fit-batch: {len(results) - len(failures)} fitted, {len(failures)} failed, {done} already done "
          f"-> {out}" + (f" (see {out}/failures.json)" if failures else ""))


def evaluate(fit_dir, truth_path):
    """Landmark, joint-centre and surface errors of a fit against a synthetic truth.

    Landmarks and joints the scan cannot show (the elbow pit and elbow when the elbow was cut off) are
    reported apart; the surface error is the distance of the registered vertices the scan saw to the
    noise-free true surface (``*.truth.ply`` beside the truth file), when that file is there.
    """
    from . import geometry, io

    fit_dir = Path(fit_dir)
    truth = io.read_json(truth_path, "truth file")
    lms = io.read_json(fit_dir / "landmarks.json", "fit landmarks")["landmarks"]
    joints = io.read_json(fit_dir / "joints.json", "fit joints")["joints"]
    seen_elbow = truth.get("scan", {}).get("has_elbow", True)
    lm_err = {k: float(np.linalg.norm(np.subtract(lms[k], v))) for k, v in truth["landmarks"].items() if k in lms}
    jt_err = {k: float(np.linalg.norm(np.subtract(joints[k], v))) for k, v in truth["joints"].items() if k in joints}
    hidden = set() if seen_elbow else {"elbow_pit", "elbow"}

    def summary(err):
        seen = [v for k, v in err.items() if k not in hidden]
        return {"mean": float(np.mean(seen)), "mean_all": float(np.mean(list(err.values()))), "per_item": err,
                "not_in_scan": sorted(hidden & set(err))}

    out = {"landmark_error_mm": summary(lm_err), "joint_error_mm": summary(jt_err)}
    truth_mesh = Path(str(truth_path).replace(".truth.json", ".truth.ply"))
    if truth_mesh.is_file() and (fit_dir / "observed.npz").is_file():
        tv, tf = io.read_mesh(truth_mesh)
        rv, _ = io.read_mesh(fit_dir / "registered.ply")
        observed = np.load(fit_dir / "observed.npz")["observed"]
        _, d, _, _ = geometry.MeshQuery(tv, tf).closest(rv[observed])
        out["surface_error_mm"] = {"mean": float(d.mean()), "median": float(np.median(d)),
                                   "p95": float(np.percentile(d, 95)), "observed_vertices": int(observed.sum())}
    return out


def cmd_evaluate(args):
    from . import io

    ev = evaluate(args.fit_dir, args.truth)
    io.write_json(Path(args.fit_dir) / "evaluation.json", ev)
    surf = ev.get("surface_error_mm")
    print(f"landmark error {ev['landmark_error_mm']['mean']:.2f} mm, joint-centre error "
          f"{ev['joint_error_mm']['mean']:.2f} mm" + (f", surface error {surf['mean']:.3f} mm" if surf else "")
          + f" (written to {args.fit_dir}/evaluation.json)")


def fit_dirs(paths) -> list[Path]:
    """Fit folders among ``paths``: each path is a fit folder (it has ``normalised.ply``) or holds fit folders
    (the output of ``fit-batch``)."""
    out = []
    for p in map(Path, paths):
        if (p / "normalised.ply").is_file():
            out.append(p)
        elif p.is_dir():
            found = sorted(d for d in p.iterdir() if (d / "normalised.ply").is_file())
            if not found:
                raise AnatomicHandError(f"{p} holds no fits (folders with normalised.ply from anatomic-hand fit)")
            out.extend(found)
        else:
            raise AnatomicHandError(f"{p} is not a fit folder")
    return out


def cmd_model(args):
    from . import io, shape_model
    from .anatomy.reference import reference

    t0 = time.perf_counter()
    if args.fit_dirs:
        shapes, sources = [], []
        ref = reference(args.side)
        for d in fit_dirs(args.fit_dirs):
            shape, names = io.read_fit_shape(d)
            if tuple(names) != ref.skeleton.names:
                raise AnatomicHandError(f"{d} is a fit of a {names[0].rsplit('.', 1)[-1]} hand; pass --side to match")
            shapes.append(shape)
            sources.append(str(d))
        model = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=args.side, n_modes=args.modes,
                                  variance=args.variance, sources=sources, seed=args.seed)
    else:
        from . import synth

        ref = reference(args.side)
        shapes = synth.population(ref, args.synthetic, args.seed)
        model = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=args.side, n_modes=args.modes,
                                  variance=args.variance, seed=args.seed,
                                  sources=[f"synthetic subject {k} (seed {args.seed})" for k in range(len(shapes))])
    io.write_model(args.out, model)
    comp = model.compactness()
    print(f"shape model of {len(model.scores)} hands written to {args.out} in {time.perf_counter() - t0:.1f} s: "
          f"{model.n_modes} modes, the first explains {100 * comp[0]:.1f}%, "
          f"the first four {100 * comp[min(3, len(comp) - 1)]:.1f}%")


def cmd_model_report(args):
    from . import io, model_report

    model = io.read_model(args.model)
    rep = model_report.write_report(model, args.out)
    q = rep["quality"]
    gen = q.get("generalisation_mm", [])
    five = f", generalisation with 5 modes {gen[min(5, len(gen) - 1)]:.2f} mm" if gen else ""
    print(f"model report written to {args.out} (report.json, curves.svg, modes.png, modes.svg); "
          f"{rep['n_modes']} modes{five}")


def cmd_model_sample(args):
    from . import io, shape_model

    model = io.read_model(args.model)
    z = shape_model.sample(model, args.count, args.seed, n_modes=args.modes)
    out = Path(args.out)
    for k, zk in enumerate(z):
        io.write_ply(out / f"hand_{k:03d}.ply", model.instance(zk), model.faces)
    hands = {f"hand_{k:03d}": np.round(zk, 6).tolist() for k, zk in enumerate(z)}
    io.write_json(out / "coefficients.json", {"units": "standard deviations", "hands": hands})
    print(f"{len(z)} random hands written to {out} (hand_NNN.ply, coefficients.json)")


def cmd_model_project(args):
    from . import io, shape_model

    model = io.read_model(args.model)
    v, _ = io.read_mesh(args.mesh, args.units)
    p = shape_model.project(model, v, n_modes=args.modes, align=not args.no_align)
    io.write_json(args.out, {"units": "standard deviations", "coefficients": np.round(p.z, 6).tolist(),
                             "residual_mm": p.residual_mm, "rotation": p.rotation.tolist(),
                             "translation": p.translation.tolist()})
    print(f"{args.mesh}: {model.n_modes} coefficients written to {args.out}; first three "
          f"{', '.join(f'{x:+.2f}' for x in p.z[:3])} SD, residual {p.residual_mm:.2f} mm")


def cmd_muscles(args):
    from .muscles import geometric, table

    for m in table.PSEUDO_MUSCLES:
        acts = ", ".join(f"{a.bone}:{a.label}{'+' if a.sign > 0 else '-'} {a.lever_mm:g} mm" for a in m.actions)
        geo = " [geometric]" if m.id in geometric.REFERENCE_MUSCLES else ""
        print(f"{m.id}{geo}: l0 {m.rest_length_mm:g} mm, {m.relative_tension:g}% ({m.tension_source}); {acts}")


def _reference_for(path, side):
    """``(reference, muscle grids or None)``: the built-in reference, or a folder in the reference layout
    (``reference --out``, ``warp --out``)."""
    from .anatomy.reference import reference

    if path is None:
        return reference(side), None
    from .reference_files import read_reference

    ref, grids = read_reference(path)
    return ref, (grids or None)


def bones_document(ref, anim) -> dict:
    """``bones.json``: every bone's rotation per frame (Blender pose-bone Euler angles, YXZ mode, and the joint
    angles they come from)."""
    from . import rig

    skel = ref.skeleton
    eulers = [rig.euler_from_angles(skel, a) for a in anim.angles]
    return {"fps": anim.fps, "frames": anim.frames.tolist(), "rotation_mode": rig.EULER_MODE,
            "bones": {name: [list(np.round(e[name], 7)) for e in eulers] for name in eulers[0]},
            "angles_deg": {n: np.round(np.degrees(anim.angles[:, k]), 5).tolist()
                           for k, n in enumerate(skel.dof_names)},
            "contraction": {m: np.round(anim.contraction[:, i], 6).tolist() for i, m in enumerate(anim.muscle_ids)}}


def write_animation(ref, anim, out: Path):
    """``bones.json``, ``skin.pc2`` (the high-res skin in Blender's frame and metres, as the rig's skin mesh
    holds it) and ``report.json``."""
    from . import io, rig

    io.write_json(out / "bones.json", bones_document(ref, anim))
    io.write_pc2(out / "skin.pc2", rig.to_blender(anim.skin.reshape(-1, 3)).reshape(anim.skin.shape),
                 start_frame=float(anim.frames[0]))
    io.write_json(out / "report.json", anim.report)


def cmd_animate(args):
    from . import io
    from .muscles import animate, keys, table

    ref, grids = _reference_for(args.reference, args.side)
    k = keys.parse_keys(io.read_json(args.keys, "keyframe file"), [m.id for m in table.PSEUDO_MUSCLES])
    if args.frames is not None and args.frames < 1:
        raise AnatomicHandError("--frames must be at least 1")

    def progress(i, n):
        bar = "#" * int(30 * i / n)
        print(f"\r[{bar:<30}] frame {i}/{n}", end="\n" if i == n else "", file=sys.stderr, flush=True)

    anim = animate.simulate(ref, k, frames=args.frames, progress=progress, grids=grids)
    out = Path(args.out)
    write_animation(ref, anim, out)
    r = anim.report
    print(f"{r['frames']} frames written to {out} (bones.json, skin.pc2, report.json): simulated at "
          f"{r['fps_simulated']:.0f} frames/s, range violation {r['max_range_violation_deg']:.3g} deg, "
          f"max spring strain {r['max_spring_strain']:.3f}")


def cmd_solve_contractions(args):
    from . import controls, io
    from .muscles import pseudo, solve

    ref, _ = _reference_for(args.reference, args.side)
    skel = ref.skeleton
    if args.preset:
        angles = controls.pose_angles(skel, args.preset)
    else:
        if not args.pose:
            raise AnatomicHandError("give a POSE.json or --preset rest|fist|point|pinch|spread")
        data = io.read_json(args.pose, "pose file")
        given = data.get("angles_deg") if isinstance(data, dict) else None
        if not isinstance(given, dict):
            raise AnatomicHandError(f"{args.pose}: expected {{'angles_deg': {{'<bone>:<dof>': degrees}}}} "
                                    f"(the pose.json of anatomic-hand fit works)")
        unknown = [n for n in given if n not in skel.dof_names]
        if unknown:
            raise AnatomicHandError(f"{args.pose}: unknown DOFs {unknown[:3]}; names look like {skel.dof_names[11]}")
        angles = np.array([np.radians(given.get(n, 0.0)) for n in skel.dof_names])
    system = pseudo.build_system(skel, ref.masses_kg)
    sol = solve.solve(system, angles)
    doc = {"muscles": {m: round(float(c), 6) for m, c in zip(system.ids, sol.contraction) if c > 1e-4},
           "settled_angles_deg": {n: round(float(np.degrees(a)), 4) for n, a in zip(skel.dof_names, sol.settled)},
           "max_error_deg": sol.settled_error_deg, "mean_error_deg": sol.mean_error_deg,
           "unreachable_dofs": list(sol.unreachable), "effort": float((sol.contraction ** 2).sum())}
    io.write_json(args.out, doc)
    print(f"contractions of {len(doc['muscles'])} muscles written to {args.out}: the hand settles within "
          f"{sol.mean_error_deg:.1f} deg of the target on average (largest {sol.settled_error_deg:.1f} deg)"
          + (f"; no muscle moves {', '.join(sol.unreachable)}" if sol.unreachable else ""))


def cmd_warp(args):
    from . import io, warp
    from .reference_files import write_reference

    photo = warp.parse_points(io.read_json(args.points, "feature-point file"))
    res = warp.from_photo(photo, side=args.side, view=args.view, smoothing=args.smoothing, plane=args.plane)
    out = Path(args.out)
    with io.atomic_folder(out) as tmp:
        write_reference(res.reference, tmp)
        io.write_json(tmp / "warp_report.json", {**res.report, "targets": io.landmark_file(res.targets)["landmarks"]})
    r = res.report
    print(f"personal {r['side']} hand written to {out} (the reference layout): {len(r['points_used'])} feature points, "
          f"{r['mm_per_pixel']:.3f} mm per pixel, hand length {r['hand_length_mm']:.0f} mm")


def cmd_rig(args):
    """Rig an artist's mesh: skeleton.json, weights.npz (and rigged.blend through the root CLI with bpy)."""
    from . import io, rigging

    t0 = time.perf_counter()
    raw, f = io.read_mesh(args.mesh, "mm", check_size=False)
    factor = rigging.auto_scale(raw) if args.units == "auto" else io.unit_factor(args.units)
    v = raw * factor
    io.check_hand_size(v, f"mesh in {Path(args.mesh).name}")
    lms = io.read_landmarks(args.landmarks, args.units if args.units != "auto" else "mm") if args.landmarks else None
    if lms and args.units == "auto":
        lms = {k: p * factor for k, p in lms.items()}
    rigged = rigging.rig_mesh(v, f, lms, side=args.side)
    out = Path(args.out)
    with io.atomic_folder(out) as tmp:
        units = args.units if args.units != "auto" else ("mm" if factor == 1 else f"{factor:g} mm")
        io.write_json(tmp / "skeleton.json", rigging.skeleton_document(rigged.skeleton, factor, units))
        io.write_weights(tmp / "weights.npz", rigged.weights, rigged.skeleton.names)
        io.write_json(tmp / "rig_report.json", {**rigged.report, "mm_per_unit": factor,
                                                "landmarks": io.landmark_file(rigged.landmarks)["landmarks"]})
    print(f"rigged a {rigged.side} hand: {out}/skeleton.json, {out}/weights.npz ({len(v)} vertices, "
          f"{100 * rigged.report['hand_match_fraction']:.0f}% of the fitted hand within 3 mm of the mesh) in "
          f"{time.perf_counter() - t0:.0f} s")
    return rigged, factor


DEMO_SCANS = 20
DEMO_SEED = 2026


def demo_fist_keys(skel, masses, frames=36) -> dict:
    """The demo's keyframe document: from rest to the minimal-effort fist (solved) and back."""
    from .controls import pose_angles
    from .muscles import keys, pseudo, solve

    system = pseudo.build_system(skel, masses)
    sol = solve.solve(system, pose_angles(skel, "fist"))
    pairs = {m: [(1, 0.0), (frames // 2, float(c)), (frames, 0.0)]
             for m, c in zip(system.ids, sol.contraction) if c > 1e-3}
    return keys.keys_document(24, pairs)


def demo_photo_points(ref, seed=DEMO_SEED) -> dict:
    """An example feature-point file: an orthographic "photograph" of a synthetic person's hand."""
    from . import synth, warp

    fp = warp.feature_points_on(ref, synth.population(ref, 1, seed)[0].vertices)
    return warp.synthetic_photo(fp, *warp.photo_axes(ref, fp))


def cmd_demo(args):
    """The built-in demo (``make demo``): every part of the product on built-in data. The root CLI adds the
    Blender part (hand.blend and the renders)."""
    from argparse import Namespace

    from . import io, model_report, shape_model, synth
    from .anatomy.reference import reference
    from .weights import heat_weights

    out = Path(args.out)
    t_all = time.perf_counter()

    def step(text, t0):
        print(f"demo: {text} ({time.perf_counter() - t0:.0f} s)", flush=True)

    t0 = time.perf_counter()
    for side in ("right", "left"):
        write_reference(reference(side), out / f"reference_{side}")
    step(f"reference hands in {out}/reference_right and {out}/reference_left", t0)

    t0 = time.perf_counter()
    ref = reference("right")
    rng = np.random.default_rng(DEMO_SEED)
    scans = out / "scans"
    for k in range(DEMO_SCANS):
        subject = synth.make_subject(ref, rng, pose="random")
        scan = synth.simulate_scan(ref, subject, rng, noise_mm=0.2, holes=True)
        write_synthetic_scan(scans / f"scan_{k:03d}", ref, subject, scan)
    step(f"{DEMO_SCANS} synthetic scans (random poses, 0.2 mm noise, holes) with ground truth in {scans}", t0)

    t0 = time.perf_counter()
    cmd_fit_batch(Namespace(scans_dir=str(scans), out=str(out / "fits"), workers=args.workers, scheduler=None,
                            units="mm", side="right", elastic_only=False, reference=None))
    rows = [evaluate(out / "fits" / t.name.replace(".truth.json", ""), t) for t in sorted(scans.glob("*.truth.json"))
            if (out / "fits" / t.name.replace(".truth.json", "") / "report.json").is_file()]
    lm = np.mean([r["landmark_error_mm"]["mean"] for r in rows]) if rows else float("nan")
    step(f"fits in {out}/fits (mean landmark error {lm:.2f} mm over {len(rows)} scans)", t0)

    t0 = time.perf_counter()
    cmd_model(Namespace(fit_dirs=[str(out / "fits")], out=str(out / "model_fits.npz"), modes=None, variance=None,
                        synthetic=0, seed=DEMO_SEED, side="right"))
    model = shape_model.builtin("right")
    io.write_model(out / "model.npz", model)
    model_report.write_report(model, out / "model_report")
    step(f"shape models: {out}/model_fits.npz (of the fits) and {out}/model.npz (the built-in one, first mode "
         f"{100 * model.compactness()[0]:.1f}%), report in {out}/model_report", t0)

    t0 = time.perf_counter()
    io.write_json(out / "fist_keys.json", demo_fist_keys(ref.skeleton, ref.masses_kg))
    cmd_animate(Namespace(keys=str(out / "fist_keys.json"), out=str(out / "fist"), reference=None, frames=None,
                          side="right"))
    step(f"a fist from muscle contractions: {out}/fist_keys.json -> {out}/fist (bones.json, skin.pc2)", t0)

    t0 = time.perf_counter()
    io.write_json(out / "photo_points.json", demo_photo_points(ref))
    cmd_warp(Namespace(points=str(out / "photo_points.json"), out=str(out / "personal_hand"), side="auto",
                       view="dorsal", smoothing=0.0, plane="fit"))
    step(f"a personal hand from {out}/photo_points.json in {out}/personal_hand", t0)

    shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "makehuman_hand"
    if shared.is_dir():
        t0 = time.perf_counter()
        v, f = io.read_mesh(shared / "right_hand_mm.ply")
        names, _p, heads, tails = io.read_skeleton_segments(shared / "right_arm_skeleton.json")
        io.write_weights(out / "makehuman_weights.npz", heat_weights(v, f, heads, tails), names)
        step(f"heat-diffusion weights of the MakeHuman hand in {out}/makehuman_weights.npz", t0)
    print(f"demo: backend part done in {time.perf_counter() - t_all:.0f} s")


def build_parser():
    """The parser of the backend's commands; :mod:`anatomic_hand.cli` adds the Blender ones."""
    p = argparse.ArgumentParser(prog="anatomic-hand", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    p.subcommands = sub

    r = sub.add_parser("reference", help="write the procedural reference hand")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--side", choices=("right", "left"), default="right")
    r.set_defaults(func=cmd_reference)

    w = sub.add_parser("weights", help="heat-diffusion skin weights for a mesh and a skeleton")
    w.add_argument("mesh", help="mesh file (ply, obj, stl, off)")
    w.add_argument("skeleton", help="skeleton JSON: {units, bones: {name: {parent, head, tail}}}")
    w.add_argument("--out", required=True, help="weights.npz to write")
    w.add_argument("--units", choices=("mm", "cm", "m"), default="mm", help="units of mesh and skeleton")
    w.set_defaults(func=cmd_weights)

    s = sub.add_parser("synth", help="synthetic scans with ground truth")
    s.add_argument("--count", type=int, default=1)
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise-mm", type=float, default=0.2)
    s.add_argument("--holes", action="store_true")
    s.add_argument("--pose", choices=("rest", "random"), default="rest")
    s.add_argument("--side", choices=("right", "left"), default="right")
    s.add_argument("--reference", default=None, metavar="DIR",
                   help="a reference folder (reference --out, warp --out) instead of the built-in reference")
    s.set_defaults(func=cmd_synth)

    f = sub.add_parser("fit", help="register the reference onto a scan")
    f.add_argument("scan")
    f.add_argument("--landmarks", required=True)
    f.add_argument("--out", required=True)
    f.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    f.add_argument("--side", choices=("right", "left"), default="right")
    stage = f.add_mutually_exclusive_group()
    stage.add_argument("--elastic-only", action="store_true", help="skip the articulated stage (the baseline)")
    stage.add_argument("--no-elastic", action="store_true", help="stop after the articulated stage")
    f.add_argument("--reference", default=None, metavar="DIR",
                   help="a reference folder (reference --out, warp --out) instead of the built-in reference")
    f.set_defaults(func=cmd_fit)

    b = sub.add_parser("fit-batch", help="fit every scan of a folder (processes, or a dask cluster)")
    b.add_argument("scans_dir")
    b.add_argument("--out", required=True)
    b.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    b.add_argument("--scheduler", default=None, help="address of a running dask.distributed scheduler")
    b.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    b.add_argument("--side", choices=("right", "left"), default="right")
    b.add_argument("--elastic-only", action="store_true")
    b.add_argument("--reference", default=None, metavar="DIR",
                   help="a reference folder (reference --out, warp --out) instead of the built-in reference")
    b.set_defaults(func=cmd_fit_batch)

    e = sub.add_parser("evaluate", help="landmark and joint-centre errors of a fit against ground truth")
    e.add_argument("fit_dir")
    e.add_argument("truth")
    e.set_defaults(func=cmd_evaluate)

    m = sub.add_parser("model", help="PCA shape model of pose-normalised fits (or of the synthetic population)")
    m.add_argument("fit_dirs", nargs="*", help="fit folders, or folders of fits (fit-batch output); none: the "
                                               "synthetic population")
    m.add_argument("--out", required=True, help="model.npz to write")
    keep = m.add_mutually_exclusive_group()
    keep.add_argument("--modes", type=int, default=None, help="keep this many modes")
    keep.add_argument("--variance", type=float, default=None, help="keep the modes explaining this fraction")
    m.add_argument("--synthetic", type=int, default=50, help="population size when no fit folder is given")
    m.add_argument("--seed", type=int, default=2026)
    m.add_argument("--side", choices=("right", "left"), default="right")
    m.set_defaults(func=cmd_model)

    mr = sub.add_parser("model-report", help="figures and pictures of a shape model")
    mr.add_argument("model")
    mr.add_argument("--out", required=True, help="folder for report.json, curves.svg, modes.png, modes.svg")
    mr.set_defaults(func=cmd_model_report)

    ms = sub.add_parser("model-sample", help="random plausible hands from a shape model")
    ms.add_argument("model")
    ms.add_argument("--count", type=int, default=10)
    ms.add_argument("--out", required=True)
    ms.add_argument("--seed", type=int, default=0)
    ms.add_argument("--modes", type=int, default=None, help="use only the first modes")
    ms.set_defaults(func=cmd_model_sample)

    mp = sub.add_parser("model-project", help="coefficients of a registered mesh in a shape model")
    mp.add_argument("model")
    mp.add_argument("mesh", help="a mesh in the reference topology (registered.ply or normalised.ply)")
    mp.add_argument("--out", required=True, help="coefficients JSON to write")
    mp.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    mp.add_argument("--modes", type=int, default=None)
    mp.add_argument("--no-align", action="store_true", help="the mesh is already in the model's frame")
    mp.set_defaults(func=cmd_model_project)

    mu = sub.add_parser("muscles", help="list the pseudo muscles (paper 2 table 1) and their ids")
    mu.set_defaults(func=cmd_muscles)

    an = sub.add_parser("animate", help="muscle-driven animation of keyframed contractions")
    an.add_argument("keys", help='keyframe JSON: {"fps": 24, "keys": [{"frame": 1, "muscles": {id: value}}]}')
    an.add_argument("--out", required=True, help="folder for bones.json, skin.pc2, report.json")
    an.add_argument("--reference", default=None, help="a reference folder (reference --out or warp --out)")
    an.add_argument("--frames", type=int, default=None, help="number of frames (default: first to last key)")
    an.add_argument("--side", choices=("right", "left"), default="right")
    an.set_defaults(func=cmd_animate)

    sc = sub.add_parser("solve-contractions", help="minimal-effort contractions that hold a target pose")
    sc.add_argument("pose", nargs="?", help="pose JSON {'angles_deg': {'<bone>:<dof>': degrees}}")
    sc.add_argument("--preset", choices=("rest", "fist", "point", "pinch", "spread"), default=None)
    sc.add_argument("--out", required=True, help="contractions JSON to write")
    sc.add_argument("--reference", default=None)
    sc.add_argument("--side", choices=("right", "left"), default="right")
    sc.set_defaults(func=cmd_solve_contractions)

    wp = sub.add_parser("warp", help="a personal hand from a photograph's feature points (RBF warp)")
    wp.add_argument("points", help='{"image_size": [w, h], "ruler": {"p0", "p1", "distance_mm"}, "points": {...}}')
    wp.add_argument("--out", required=True, help="folder to write, in the layout of anatomic-hand reference --out")
    wp.add_argument("--side", choices=("auto", "right", "left"), default="auto")
    wp.add_argument("--view", choices=("dorsal", "palmar"), default="dorsal", help="which side the photo shows")
    wp.add_argument("--plane", choices=("fit", "palm"), default="fit",
                    help="target plane: the sources' fitting plane (paper 2) or across the palm's normal")
    wp.add_argument("--smoothing", type=float, default=0.0, help="RBF smoothing for noisy clicks (0: exact)")
    wp.set_defaults(func=cmd_warp)

    rg = sub.add_parser("rig", help="rig your own hand mesh (skeleton, heat weights; rigged.blend with bpy)")
    rg.add_argument("mesh")
    rg.add_argument("--out", required=True)
    rg.add_argument("--landmarks", default=None, help="optional landmark file (else found from the geometry)")
    rg.add_argument("--units", choices=("auto", "mm", "cm", "m"), default="auto",
                    help="units of the mesh (auto: the power of ten that makes it hand-sized)")
    rg.add_argument("--side", choices=("auto", "right", "left"), default="auto")
    rg.set_defaults(func=cmd_rig)

    d = sub.add_parser("demo", help="run the built-in demo")
    d.add_argument("--out", default="demo")
    d.add_argument("--workers", type=int, default=None, help="processes for the fits (default: all cores)")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None, parser=None):
    args = (parser or build_parser()).parse_args(argv)
    try:
        args.func(args)
    except AnatomicHandError as e:
        print(f"anatomic-hand {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
