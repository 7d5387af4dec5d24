"""The ``anatomic-hand`` command line. Errors print one line (no traceback) and exit with status 2.

Every command checks its inputs and its output at the door, before any work, and writes through
:mod:`.outputs`: nothing is left behind when it fails or is interrupted, and nothing it did not write is
replaced without ``--overwrite``.
"""
from __future__ import annotations

import argparse
import inspect
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from . import outputs, stops
from .errors import AnatomicHandError
from .stops import Stopped
from .muscles.keys import MAX_FRAMES

MAX_SYNTH_SCANS = 1000
MAX_SAMPLES = 10000            # model-sample: hands (each ~0.5 MB of PLY)
MAX_ANIMATION_FRAMES = MAX_FRAMES   # animate (muscles.keys.MAX_FRAMES, as Bake Muscles)
MAX_POPULATION = 2000          # model: synthetic subjects
MAX_WORKERS = 256


class Parser(argparse.ArgumentParser):
    """argparse with usage errors in one line (the command's name, the fault, where to read more)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def count(lo, hi):
    """An argparse type: a whole number in [lo, hi]."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected a whole number from {lo} to {hi}, got {value}")
        return value
    return parse


def real(lo, hi, lo_open=False):
    """An argparse type: a finite number in [lo, hi] (``(lo, hi]`` with ``lo_open``)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not np.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
            raise argparse.ArgumentTypeError(f"expected a number {'above' if lo_open else 'from'} {lo:g} "
                                             f"{'and at most' if lo_open else 'to'} {hi:g}, got {text}")
        return value
    return parse


def handler(command):
    """The CLI's handler of a typed command function: ``command`` called with the parsed options of its
    parameters' names (so the demo and scripts call the same function with plain values)."""
    names = list(inspect.signature(command).parameters)

    def run(args):
        return command(**{n: getattr(args, n) for n in names})

    run.__name__ = run.__qualname__ = f"cmd_{command.__name__}"
    return run


def add_out(parser, kind, help):
    """``--out`` and ``--overwrite``, the same on every command."""
    parser.add_argument("--out", required=True, help=help)
    parser.add_argument("--overwrite", action="store_true",
                        help=f"write into an existing {kind} that anatomic-hand did not write (only this command's "
                             f"files are replaced)")


def add_side(parser, choices=("right", "left"), default="right", help=None):
    parser.add_argument("--side", choices=choices, default=default, help=help)


def add_reference(parser):
    parser.add_argument("--reference", default=None, metavar="DIR",
                        help="a reference folder (reference --out, warp --out) instead of the built-in reference")


def make_reference(out, side="right", overwrite=False):
    """The reference folder of the built-in hand of ``side`` (``anatomic-hand reference``)."""
    from .anatomy.reference import reference

    outputs.check_folder(out, overwrite, "reference")
    t0 = time.perf_counter()
    ref = reference(side)
    out = Path(out)
    with outputs.output_folder(out, "reference", overwrite) as tmp:
        write_reference(ref, tmp)
    print(f"reference ({side}) written to {out} in {time.perf_counter() - t0:.1f} s: "
          f"{len(ref.skin_vertices)} skin vertices, {len(ref.low_faces)} mechanical triangles, "
          f"{len(ref.bones)} bone meshes")


cmd_reference = handler(make_reference)


def write_reference(ref, out: Path):
    """The reference folder layout that every other command and the add-on read (:mod:`.reference_files`)."""
    from .reference_files import write_reference as write

    write(ref, out)


def cmd_weights(args):
    from . import io
    from .weights import heat_weights

    outputs.check_file(args.out, ".npz", "weights", args.overwrite, inputs=(args.mesh, args.skeleton))
    t0 = time.perf_counter()
    v, f = io.read_mesh(args.mesh, args.units)
    names, parents, heads, tails = io.read_skeleton_segments(args.skeleton, args.units)
    W = heat_weights(v, f, heads, tails, parents=parents)
    with outputs.output_file(args.out, ".npz", "weights", args.overwrite) as tmp:
        io.write_weights(tmp, W, names)
    print(f"weights for {len(v)} vertices x {len(names)} bones written to {args.out} "
          f"in {time.perf_counter() - t0:.2f} s")


def cmd_synth(args):
    from . import io, synth
    from .reference_files import resolve_reference

    outputs.check_folder(args.out, args.overwrite, "synth")
    outputs.check_space(args.out, args.count * 3 * 2 ** 20, f"{args.count} scans")
    ref = resolve_reference(args.reference, args.side)[0]
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    with outputs.output_folder(out, "synth", args.overwrite, inputs=_reference_files(args.reference)) as tmp:
        for k in range(args.count):
            subject = synth.make_subject(ref, rng, pose=args.pose)
            scan = synth.simulate_scan(ref, subject, rng, noise_mm=args.noise_mm, holes=args.holes)
            io.write_synthetic_scan(tmp / f"scan_{k:03d}", scan, synth.truth_dict(ref, subject, scan), subject)
            print(f"{out / f'scan_{k:03d}'}.ply: {len(scan.vertices)} vertices, elbow "
                  f"{'in' if scan.has_elbow else 'not in'} the scan")


def fit_file(scan, landmarks, out, units="mm", side=None, elastic_only=False, no_elastic=False, reference_dir=None,
             overwrite=False):
    """Fit one scan file and write the fit folder (nothing is left behind on failure). Returns the report."""
    import json

    from . import io
    from .reference_files import resolve_reference
    from .registration import fit
    from .registration.init import check_required

    outputs.check_folder(out, overwrite, "fit")

    lms = io.read_landmarks(landmarks, units)
    check_required(lms, landmarks)
    ref = resolve_reference(reference_dir, side)[0]
    v, f = io.read_mesh(scan, units)
    res = fit(ref, v, f, lms, elastic_stage=not no_elastic, articulated_stage=not elastic_only,
              side="check" if side else "follow")
    ref = res.reference
    inputs = (scan, landmarks, *_reference_files(reference_dir))
    with outputs.output_folder(out, "fit", overwrite, inputs=inputs) as tmp:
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
        io.write_npz(tmp / "observed.npz", observed=res.observed)
        io.write_rest_skeleton(tmp / "normalised_skeleton.npz", res.rest_shape, skel.names)
    return res.report


def cmd_fit(args):
    report = fit_file(args.scan, args.landmarks, args.out, args.units, args.side, args.elastic_only, args.no_elastic,
                      args.reference, args.overwrite)
    d = report["distances"]["model_to_scan"]
    if report["side_from_scan"]:
        print(f"the scan shows a {report['side']} hand: fitted as one (pass --side to insist on a side)")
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
    if jobs and not any(lm.is_file() for _, lm, _ in jobs):
        raise AnatomicHandError(f"no scan in {scans_dir} has its landmark file (for {jobs[0][0].name}: "
                                f"{jobs[0][1].name}); each SCAN.ply needs a SCAN.landmarks.json beside it")
    return jobs, done


class Progress:
    """A progress bar on stderr, only where stderr is a terminal (in a pipe or a log it would be noise); an
    error printed while it is open starts on a line of its own."""

    open = False

    @classmethod
    def show(cls, k, n, text):
        if not sys.stderr.isatty():
            return
        bar = "#" * int(30 * k / max(n, 1))
        print(f"\r[{bar:<30}] {k}/{n} {text}", end="\n" if k == n else "", file=sys.stderr, flush=True)
        cls.open = k != n

    @classmethod
    def close(cls):
        if cls.open:
            print(file=sys.stderr)
            cls.open = False


def _progress(k, n, item):
    Progress.show(k, n, f"{Path(item['scan']).name}: {'ok' if item['ok'] else 'FAILED'}")


def _stop_pool(pool):
    """Cancel a process pool's waiting jobs and end the running ones: SIGTERM makes each worker clean up its
    temporary output (forked workers inherit :func:`.stops.install`'s handlers, when the command runs in the
    main thread; workers started afresh, as on macOS, and those of a command run by another thread are ended
    without their cleanup, and their temporary folders go with the next run)."""
    workers = list(getattr(pool, "_processes", {}).values())   # the standard library offers no public handle
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        if proc.is_alive():
            proc.terminate()
    for proc in workers:
        proc.join(timeout=30)


def _scheduler_client(address):
    """A dask client of a running scheduler, reached before any work (a wrong address fails in seconds)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise AnatomicHandError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        return Client(address, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        raise AnatomicHandError(f"cannot reach the dask scheduler at {address} within {SCHEDULER_TIMEOUT_S} s "
                                f"({type(e).__name__}: {e})") from None


SCHEDULER_TIMEOUT_S = 10


def fit_batch(scans_dir, out, units="mm", side=None, elastic_only=False, reference=None, workers=None,
              scheduler=None, overwrite=False):
    """Fit every scan of ``scans_dir`` into ``out`` (``anatomic-hand fit-batch``): local processes, or a dask
    scheduler at ``scheduler``; a scan that fails is listed in ``failures.json`` and the batch goes on."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from . import io
    from .reference_files import resolve_reference

    jobs, done = batch_jobs(scans_dir, out)
    outputs.check_folder(out, overwrite, "fit-batch")
    if reference is not None:
        resolve_reference(reference, side)           # a bad reference folder fails here, not in every job
    client = _scheduler_client(scheduler) if scheduler else None
    out = Path(out)
    params = (units, side, elastic_only, reference)
    results = []
    with outputs.marked_folder(out, "fit-batch", overwrite):
        if client is not None:
            from dask.distributed import as_completed as dask_completed

            with client:
                futures = [client.submit(_batch_item, str(s), str(lm), str(t), *params, pure=False)
                           for s, lm, t in jobs]
                try:
                    for k, fut in enumerate(dask_completed(futures), 1):
                        results.append(fut.result())
                        _progress(k, len(jobs), results[-1])
                except BaseException:
                    client.cancel(futures)        # a stopped batch stops its jobs too
                    raise
        else:
            pool = ProcessPoolExecutor(max_workers=workers)
            try:
                futures = [pool.submit(_batch_item, s, lm, t, *params) for s, lm, t in jobs]
                for k, fut in enumerate(as_completed(futures), 1):
                    results.append(fut.result())
                    _progress(k, len(jobs), results[-1])
            except BaseException:
                _stop_pool(pool)
                raise
            pool.shutdown()
        failures = [r for r in results if not r["ok"]]
        previous = io.read_json(out / "failures.json", "failures") if (out / "failures.json").is_file() else []
        previous = previous if isinstance(previous, list) else []
        kept = [f for f in previous if isinstance(f, dict) and "scan" in f
                and not (out / Path(str(f["scan"])).stem / "report.json").is_file()
                and f["scan"] not in {r["scan"] for r in results}]
        io.write_json(out / "failures.json", kept + [{"scan": r["scan"], "reason": r["reason"]} for r in failures])
    print(f"fit-batch: {len(results) - len(failures)} fitted, {len(failures)} failed, {done} already done "
          f"-> {out}" + (f" (see {out}/failures.json)" if failures else ""))
    if failures:
        raise AnatomicHandError(f"{len(failures)} of {len(results)} scans failed (first: "
                                f"{Path(failures[0]['scan']).name}: {failures[0]['reason']}); see {out}/failures.json")


cmd_fit_batch = handler(fit_batch)


def cmd_evaluate(args):
    from . import evaluation, io

    target = Path(args.fit_dir) / "evaluation.json"
    outputs.check_file(target, ".json", "evaluate", args.overwrite, inputs=(args.truth,))
    ev = evaluation.evaluate(args.fit_dir, args.truth)
    with outputs.output_file(target, ".json", "evaluate", args.overwrite) as tmp:
        io.write_json(tmp, {"written_by": io.written_by("evaluate"), **ev})
    surf = ev.get("surface_error_mm")
    print(f"landmark error {ev['landmark_error_mm']['mean']:.2f} mm, joint-centre error "
          f"{ev['joint_error_mm']['mean']:.2f} mm" + (f", surface error {surf['mean']:.3f} mm" if surf else "")
          + f" (written to {args.fit_dir}/evaluation.json)")


def fit_folders(paths) -> list[Path]:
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


def build_model(out, fit_dirs=(), side="right", modes=None, variance=None, synthetic=50, seed=2026,
                overwrite=False):
    """A PCA shape model of fits (``fit_dirs``) or, without them, of ``synthetic`` hands of the synthetic
    population (``anatomic-hand model``), with its hands' presets fitted (:func:`.builtin.with_presets`)."""
    from . import builtin, io, shape_model
    from .anatomy.reference import reference

    dirs = fit_folders(fit_dirs) if fit_dirs else []
    inputs = [f for d in dirs for f in (d / "normalised.ply", d / "normalised_skeleton.npz")]
    outputs.check_file(out, ".npz", "model", overwrite, inputs=inputs)
    t0 = time.perf_counter()
    if fit_dirs:
        shapes, sources = [], []
        ref = reference(side)
        for d in dirs:
            shape, names = io.read_fit_shape(d)
            if tuple(names) != ref.skeleton.names:
                raise AnatomicHandError(f"{d} is a fit of a {names[0].rsplit('.', 1)[-1]} hand; pass --side to match")
            shapes.append(shape)
            sources.append(str(d))
        model = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=side, n_modes=modes,
                                  variance=variance, sources=sources, seed=seed)
    else:
        from . import synth

        ref = reference(side)
        shapes = synth.population(ref, synthetic, seed)
        model = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=side, n_modes=modes,
                                  variance=variance, seed=seed,
                                  sources=[f"synthetic subject {k} (seed {seed})" for k in range(len(shapes))])
    model = builtin.with_presets(model, ref)        # the presets follow its hands' shape
    with outputs.output_file(out, ".npz", "model", overwrite, inputs=inputs) as tmp:
        io.write_model(tmp, model)
    comp = model.compactness()
    print(f"shape model of {len(model.scores)} hands written to {out} in {time.perf_counter() - t0:.1f} s: "
          f"{model.n_modes} modes, the first explains {100 * comp[0]:.1f}%, "
          f"the first four {100 * comp[min(3, len(comp) - 1)]:.1f}%")


cmd_model = handler(build_model)


def cmd_model_report(args):
    from . import builtin, model_report

    model_report.check_matplotlib()                     # at the door: before the model is read
    outputs.check_folder(args.out, args.overwrite, "model-report")
    model = builtin.load(args.model)
    with outputs.output_folder(args.out, "model-report", args.overwrite) as tmp:
        rep = model_report.write_report(model, tmp)
    q = rep["quality"]
    gen = q.get("generalisation_mm", [])     # entry k: the error with k modes (0: the others' mean)
    shown = min(5, len(gen) - 1)
    five = f", generalisation with {shown} modes {gen[shown]:.2f} mm" if len(gen) > 1 else ""
    survey = rep.get("survey")
    against = "" if survey is None else (
        f"; {survey['n']} random hands against the ANSUR II survey: means within {100 * survey['worst']['mean']:.1f}%, "
        f"SDs within {100 * survey['worst']['sd']:.1f}%, correlations within {survey['worst']['corr']:.2f}")
    print(f"model report written to {args.out} (report.json, curves.svg, modes.png, modes.svg); "
          f"{rep['n_modes']} modes{five}{against}")


def cmd_model_sample(args):
    from . import builtin, io, shape_model

    outputs.check_folder(args.out, args.overwrite, "model-sample")
    model = builtin.load(args.model)
    _check_modes(args.modes, model)
    per_hand = 12 * len(model.mean) + 13 * len(model.faces) + 200
    outputs.check_space(args.out, args.count * per_hand, f"{args.count} hands")
    z = shape_model.sample(model, args.count, args.seed, n_modes=args.modes)
    out = Path(args.out)
    with outputs.output_folder(out, "model-sample", args.overwrite) as tmp:
        for k, zk in enumerate(z):
            io.write_ply(tmp / f"hand_{k:03d}.ply", model.instance(zk), model.faces)
        hands = {f"hand_{k:03d}": np.round(zk, 6).tolist() for k, zk in enumerate(z)}
        io.write_json(tmp / "coefficients.json", {"units": "standard deviations", "hands": hands})
    print(f"{len(z)} random hands written to {out} (hand_NNN.ply, coefficients.json)")


def cmd_model_project(args):
    from . import builtin, io, shape_model

    outputs.check_file(args.out, ".json", "model-project", args.overwrite, inputs=(args.model, args.mesh))
    model = builtin.load(args.model)
    _check_modes(args.modes, model)
    v, _ = io.read_mesh(args.mesh, args.units)
    p = shape_model.project(model, v, n_modes=args.modes, align=not args.no_align)
    shape_model.check_projection(model, v, p, n_modes=args.modes, align=not args.no_align)
    with outputs.output_file(args.out, ".json", "model-project", args.overwrite) as tmp:
        io.write_json(tmp, {"written_by": io.written_by("model-project"), "units": "standard deviations",
                            "coefficients": np.round(p.z, 6).tolist(), "residual_mm": p.residual_mm,
                            "rotation": p.rotation.tolist(), "translation": p.translation.tolist()})
    print(f"{args.mesh}: {model.n_modes} coefficients written to {args.out}; first three "
          f"{', '.join(f'{x:+.2f}' for x in p.z[:3])} SD, residual {p.residual_mm:.2f} mm")


def _check_modes(modes, model):
    if modes is not None and modes > model.n_modes:
        raise AnatomicHandError(f"--modes {modes}: the model has {model.n_modes} modes")


def cmd_muscles(args):
    from .muscles import geometric, table

    for m in table.PSEUDO_MUSCLES:
        acts = ", ".join(f"{a.bone}:{a.label}{'+' if a.sign > 0 else '-'} {a.lever_mm:g} mm" for a in m.actions)
        geo = " [geometric]" if m.id in geometric.REFERENCE_MUSCLES else ""
        print(f"{m.id}{geo}: l0 {m.rest_length_mm:g} mm, {m.relative_tension:g}% ({m.tension_source}); {acts}")


def _reference_files(path) -> list:
    """The files of a reference folder (inputs a command must never replace)."""
    return [p for p in Path(path).rglob("*") if p.is_file()] if path and Path(path).is_dir() else []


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


ANIMATION_FPS_ESTIMATE = 60     # frames simulated per second on one core (make bench), for the estimate


def animate_keys(keys, out, frames=None, reference=None, side=None, overwrite=False, correctives=False):
    """Simulate a keyframe file of muscle contractions into ``out`` (``anatomic-hand animate``); with
    ``correctives`` the skin follows the pose correctives (:mod:`.correctives`), as a Blender hand built with
    them bakes."""
    from . import io
    from .correctives import for_hand
    from .muscles import animate, table
    from .muscles import keys as keyframes
    from .reference_files import resolve_reference

    outputs.check_folder(out, overwrite, "animate")
    k = keyframes.parse_keys(io.read_json(keys, "keyframe file"), [m.id for m in table.PSEUDO_MUSCLES],
                             Path(keys).name)
    n_frames = frames if frames is not None else k.last_frame - k.first_frame + 1
    if n_frames > MAX_ANIMATION_FRAMES:
        raise AnatomicHandError(f"{n_frames} frames would take about {n_frames / ANIMATION_FPS_ESTIMATE / 60:.0f} "
                                f"minutes and {n_frames * 0.17e-3:.1f} GB of point cache; animate at most "
                                f"{MAX_ANIMATION_FRAMES} frames at a time (--frames, or keys closer together)")
    ref, grids = resolve_reference(reference, side)
    outputs.check_space(out, n_frames * len(ref.skin_vertices) * 12, f"a point cache of {n_frames} frames")
    anim = animate.simulate(ref, k, frames=frames, progress=lambda i, n: Progress.show(i, n, "frames"),
                            grids=grids, correctives=for_hand(ref) if correctives else None)
    anim.report["interpenetration"] = animate.interpenetration(ref, anim.frames, anim.skin)
    out = Path(out)
    inputs = (keys, *_reference_files(reference))
    with outputs.output_folder(out, "animate", overwrite, inputs=inputs) as tmp:
        write_animation(ref, anim, tmp)
    r = anim.report
    print(f"{r['frames']} frames written to {out} (bones.json, skin.pc2, report.json): simulated at "
          f"{r['fps_simulated']:.0f} frames/s, range violation {r['max_range_violation_deg']:.3g} deg, "
          f"max spring strain {r['max_spring_strain']:.3f}, deepest digit in another "
          f"{r['interpenetration']['deepest_mm']:.2f} mm ({r['interpenetration']['frames_measured']} frames measured)")


cmd_animate = handler(animate_keys)


def cmd_solve_contractions(args):
    from . import controls, io, schema
    from .muscles import pseudo, solve
    from .reference_files import resolve_reference

    given = [what for what, value in (("a POSE.json", args.pose), ("--preset", args.preset),
                                      ("--random", args.random)) if value]
    if len(given) > 1:
        raise AnatomicHandError(f"give one of a POSE.json, --preset or --random, not {' and '.join(given)}")
    if not given:
        raise AnatomicHandError("give a POSE.json, --preset rest|fist|point|pinch|spread, or --random N")
    outputs.check_file(args.out, ".json", "solve-contractions", args.overwrite, inputs=(args.pose,))
    ref, _ = resolve_reference(args.reference, args.side)
    skel = ref.skeleton
    system = pseudo.build_system(skel, ref.masses_kg)
    if args.random:
        targets = solve.random_targets(ref, system, args.random, seed=args.seed, kind=args.poses)
        doc = {"poses_kind": args.poses, "seed": args.seed,
               "presets": {name: solve.solution_record(system, solve.solve(system, controls.pose_angles(skel, name)))
                           for name in controls.POSES},
               "random": solve.reach_report(system, targets)}
        with outputs.output_file(args.out, ".json", "solve-contractions", args.overwrite) as tmp:
            io.write_json(tmp, {"written_by": io.written_by("solve-contractions"), **doc})
        r = doc["random"]
        print(f"{r['count']} random poses ({args.poses}) written to {args.out}: mean error "
              f"{r['mean_of_means_deg']:.2f} deg, worst pose's mean {r['worst_mean_deg']:.2f}, largest "
              f"{r['worst_deg']:.1f} deg; {r['within_3_and_8']} of {r['count']} within 3 deg on average and 8 at "
              "worst; presets: "
              + ", ".join(f"{n} {v['mean_error_deg']:.1f}/{v['max_error_deg']:.1f}" for n, v in doc["presets"].items()))
        return
    if args.preset:
        angles = controls.pose_angles(skel, args.preset)
    else:
        data = io.read_json(args.pose, "pose file")
        where = schema.Where(Path(args.pose).name)
        if not isinstance(data, dict) or not isinstance(data.get("angles_deg"), dict):
            where.fail("expected {'angles_deg': {'<bone>:<dof>': degrees}} (the pose.json of anatomic-hand fit works)")
        given = data["angles_deg"]
        unknown = [n for n in given if n not in skel.dof_names]
        if unknown:
            where["angles_deg"].fail(f"unknown DOFs {unknown[:3]}; names look like {skel.dof_names[11]}")
        angles = np.radians([schema.number(given.get(n, 0.0), where["angles_deg"][n], -360, 360)
                             for n in skel.dof_names])
    sol = solve.solve(system, angles)
    doc = {"muscles": {m: round(float(c), 6) for m, c in zip(system.ids, sol.contraction) if c > 1e-4},
           "settled_angles_deg": {n: round(float(np.degrees(a)), 4) for n, a in zip(skel.dof_names, sol.settled)},
           "max_error_deg": sol.settled_error_deg, "mean_error_deg": sol.mean_error_deg,
           "out_of_reach": solve.solution_record(system, sol)["out_of_reach"],
           "unreachable_dofs": list(sol.unreachable), "effort": float((sol.contraction ** 2).sum())}
    with outputs.output_file(args.out, ".json", "solve-contractions", args.overwrite) as tmp:
        io.write_json(tmp, {"written_by": io.written_by("solve-contractions"), **doc})
    far = sol.out_of_reach
    print(f"contractions of {len(doc['muscles'])} muscles written to {args.out}: the hand settles within "
          f"{sol.mean_error_deg:.1f} deg of the target on average (largest {sol.settled_error_deg:.1f} deg)"
          + (f"; no muscle moves {', '.join(sol.unreachable)}" if sol.unreachable else "")
          + (f"; {len(far)} joints stay more than {solve.REACH_TOLERANCE_DEG:g} deg off, e.g. {far[0][0]} "
             f"({far[0][1]:.1f} deg: {far[0][2]}); the file lists them all" if far else ""))


WARP_REPORT = "warp_report.json"


def warp_points(points, out, side="auto", view="dorsal", plane="fit", smoothing=0.0, overwrite=False, photo=None,
                read_photo=None):
    """A personal hand from a feature-point file of a photo, in the reference layout (``anatomic-hand warp``);
    with ``photo`` (the picture the points were clicked on) the hand's outline found in it shapes the warp too
    (:func:`.warp.with_photo_outline`). ``read_photo(path, what)`` reads it (default :func:`.image.read_image`,
    PNG; the Blender-aware command line passes one that reads JPEG and the rest through bpy)."""
    from . import image, io, preset_fit, warp
    from .reference_files import WRITTEN, write_reference

    outputs.check_folder(out, overwrite, "warp", inputs=(points, photo), writes=WRITTEN + (WARP_REPORT,))
    clicked = warp.parse_points(io.read_json(points, "feature-point file"), Path(points).name)
    if photo is not None:
        clicked = warp.with_photo_outline(clicked, (read_photo or image.read_image)(photo, "photo"), Path(photo).name)
    res = warp.from_photo(clicked, side=side, view=view, smoothing=smoothing, plane=plane)
    presets = preset_fit.for_reference(res.reference)
    out = Path(out)
    inputs = (points,) if photo is None else (points, photo)
    with outputs.output_folder(out, "warp", overwrite, inputs=inputs) as tmp:
        write_reference(res.reference, tmp, presets=presets)
        io.write_json(tmp / WARP_REPORT, {**res.report, "targets": io.landmark_file(res.targets)["landmarks"]})
    r = res.report
    print(f"personal {r['side']} hand written to {out} (the reference layout): {len(r['points_used'])} feature points, "
          + (f"{r['outline_points']} outline constraints, " if "outline_points" in r else "")
          + f"{r['mm_per_pixel']:.3f} mm per pixel, hand length {r['hand_length_mm']:.0f} mm")
    warn_presets(presets[1], "presets.json")


cmd_warp = handler(warp_points)


def warn_presets(report: dict, where: str):
    """A warning on stderr for each preset of a :func:`.preset_fit.fit_tuning` report short of its limits, in
    words (:func:`.preset_fit.misses`), naming the file that holds the figures."""
    from . import preset_fit

    for said in preset_fit.sentences(report):
        print(f"warning: {said} ({where}): check it in Blender", file=sys.stderr)


def cmd_rig(args, also=None):
    """Rig an artist's mesh: skeleton.json, weights.npz; ``also(folder, rigged, factor)`` adds to the output
    before it is moved into place (the root CLI's rigged.blend, with bpy)."""
    from . import io, rigging

    outputs.check_folder(args.out, args.overwrite, "rig", inputs=(args.mesh, args.landmarks))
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
    with outputs.output_folder(out, "rig", args.overwrite, inputs=(args.mesh, args.landmarks)) as tmp:
        units = args.units if args.units != "auto" else ("mm" if factor == 1 else f"{factor:g} mm")
        io.write_json(tmp / "skeleton.json", rigging.skeleton_document(rigged.skeleton, factor, units))
        io.write_weights(tmp / "weights.npz", rigged.weights, rigged.skeleton.names)
        io.write_json(tmp / "rig_report.json", {**rigged.report, "mm_per_unit": factor,
                                                "landmarks": io.landmark_file(rigged.landmarks)["landmarks"]})
        if also is not None:
            also(tmp, rigged, factor)
    print(f"rigged a {rigged.side} hand: {out}/skeleton.json, {out}/weights.npz ({len(v)} vertices, "
          f"{100 * rigged.report['hand_match_fraction']:.0f}% of the fitted hand within 3 mm of the mesh) in "
          f"{time.perf_counter() - t0:.0f} s")
    warn_presets(rigged.report["presets"], "rig_report.json, presets")
    for warning in rigged.report.get("fit_warnings", ()):     # a hand found but fitted badly says so
        print(f"warning: {warning}", file=sys.stderr)
    return rigged, factor


def cmd_measure(args):
    """The ANSUR II hand measurements of a mesh (:mod:`.measure`): JSON to ``--out``, or to stdout without it
    (then stdout holds the JSON alone; warnings go to stderr, and the fit's progress where stderr is a
    terminal)."""
    import json

    from . import io, measure

    if args.out is not None:
        outputs.check_file(args.out, ".json", "measure", args.overwrite, inputs=(args.mesh,))
    v, f = io.read_mesh(args.mesh, args.units)
    log = (lambda text: print(text, file=sys.stderr, flush=True)) if sys.stderr.isatty() else None
    m = measure.measure(v, f, side=args.side, log=log)
    doc = {"written_by": io.written_by("measure"), **measure.document(m, Path(args.mesh).name)}
    for note in m.notes:
        print(f"warning: {note}", file=sys.stderr)
    if args.out is None:
        print(json.dumps(doc, indent=1))
        return
    with outputs.output_file(args.out, ".json", "measure", args.overwrite, inputs=(args.mesh,)) as tmp:
        io.write_json(tmp, doc)
    print(f"{len(m.values)} measurements of a {m.side} hand written to {args.out} (landmarks from the {m.method}): "
          + ", ".join(f"{k} {x:.1f}" for k, x in m.values.items()) + " mm")


MEASURED_REPORT = "measurements.json"


def hand_from_measurements(measurements, out, side="right", shape_model="builtin", overwrite=False):
    """The shape model's most likely hand given some of the survey's measurements, in the reference layout
    (``anatomic-hand from-measurements``, :mod:`.from_measurements`), with ``measurements.json``."""
    from . import from_measurements as fm
    from . import io, preset_fit
    from .reference_files import WRITTEN, write_reference

    inputs = (measurements,) if shape_model == "builtin" else (measurements, shape_model)
    outputs.check_folder(out, overwrite, "from-measurements", inputs, writes=WRITTEN + (MEASURED_REPORT,))
    asked = fm.parse_measurements(io.read_json(measurements, "measurements file"), Path(measurements).name)
    t0 = time.perf_counter()
    hand, ref = fm.measured_hand(asked, side, shape_model)
    presets = preset_fit.for_reference(ref)
    out = Path(out)
    with outputs.output_folder(out, "from-measurements", overwrite, inputs=inputs) as tmp:
        write_reference(ref, tmp, presets=presets)
        io.write_json(tmp / MEASURED_REPORT, {"written_by": io.written_by("from-measurements"),
                                                  **fm.report(hand, side, str(shape_model))})
    print(f"{side} hand from {len(asked)} measurements written to {out} (the reference layout) in "
          f"{time.perf_counter() - t0:.1f} s, {hand.norm_sd:.1f} SD from the model's mean: "
          + ", ".join(f"{k} {hand.measured[k]:.1f} (asked {x:g})" for k, x in asked.items()) + " mm")
    warn_presets(presets[1], "presets.json")


cmd_from_measurements = handler(hand_from_measurements)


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

    fp = ref.feature_points_on(synth.population(ref, 1, seed)[0].vertices)
    return warp.synthetic_photo(fp, *warp.photo_axes(ref, fp))


def run_command(argv: list, parser=None):
    """Run one command from its argument list as the command line would (the demo's steps), raising its
    errors instead of printing them."""
    args = (parser or build_parser()).parse_args([str(a) for a in argv])
    return args.func(args)


def cmd_demo(args):
    """The built-in demo (``make demo``): every part of the product on built-in data. The root CLI adds the
    Blender part (hand.blend and the renders)."""
    from . import builtin, evaluation, io, model_report, synth
    from .anatomy.reference import reference
    from .weights import heat_weights

    model_report.check_matplotlib()          # the demo ends with the model's report: fail now, not after the fits
    out = Path(args.out)
    t_all = time.perf_counter()

    def step(text, t0):
        print(f"demo: {text} ({time.perf_counter() - t0:.0f} s)", flush=True)

    with outputs.marked_folder(out, "demo", args.overwrite):
        t0 = time.perf_counter()
        for side in ("right", "left"):
            make_reference(out / f"reference_{side}", side, overwrite=args.overwrite)
        step(f"reference hands in {out}/reference_right and {out}/reference_left", t0)

        t0 = time.perf_counter()
        ref = reference("right")
        rng = np.random.default_rng(DEMO_SEED)
        scans = out / "scans"
        with outputs.output_folder(scans, "synth", args.overwrite) as tmp:
            for k in range(DEMO_SCANS):
                subject = synth.make_subject(ref, rng, pose="random")
                scan = synth.simulate_scan(ref, subject, rng, noise_mm=0.2, holes=True)
                io.write_synthetic_scan(tmp / f"scan_{k:03d}", scan, synth.truth_dict(ref, subject, scan), subject)
        step(f"{DEMO_SCANS} synthetic scans (random poses, 0.2 mm noise, holes) with ground truth in {scans}", t0)

        t0 = time.perf_counter()
        try:
            fit_batch(scans, out / "fits", workers=args.workers, overwrite=args.overwrite)
        except AnatomicHandError as e:        # the demo goes on with the scans that fitted
            print(f"demo: {e}", flush=True)
        rows = [evaluation.evaluate(out / "fits" / t.name.replace(".truth.json", ""), t)
                for t in sorted(scans.glob("*.truth.json"))
                if (out / "fits" / t.name.replace(".truth.json", "") / "report.json").is_file()]
        lm = np.mean([r["landmark_error_mm"]["mean"] for r in rows]) if rows else float("nan")
        step(f"fits in {out}/fits (mean landmark error {lm:.2f} mm over {len(rows)} scans)", t0)

        t0 = time.perf_counter()
        build_model(out / "model_fits.npz", [out / "fits"], seed=DEMO_SEED, overwrite=args.overwrite)
        model = builtin.model("right")
        with outputs.output_file(out / "model.npz", ".npz", "model", args.overwrite) as tmp:
            io.write_model(tmp, model)
        with outputs.output_folder(out / "model_report", "model-report", args.overwrite) as tmp:
            model_report.write_report(model, tmp)
        step(f"shape models: {out}/model_fits.npz (of the fits) and {out}/model.npz (the built-in one, first mode "
             f"{100 * model.compactness()[0]:.1f}%), report in {out}/model_report", t0)

        t0 = time.perf_counter()
        io.write_json(out / "fist_keys.json", demo_fist_keys(ref.skeleton, ref.masses_kg))
        animate_keys(out / "fist_keys.json", out / "fist", overwrite=args.overwrite)
        step(f"a fist from muscle contractions: {out}/fist_keys.json -> {out}/fist (bones.json, skin.pc2)", t0)

        t0 = time.perf_counter()
        io.write_json(out / "photo_points.json", demo_photo_points(ref))
        warp_points(out / "photo_points.json", out / "personal_hand", overwrite=args.overwrite)
        step(f"a personal hand from {out}/photo_points.json in {out}/personal_hand", t0)

        shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "makehuman_hand"
        if shared.is_dir():
            t0 = time.perf_counter()
            v, f = io.read_mesh(shared / "right_hand_mm.ply")
            names, parents, heads, tails = io.read_skeleton_segments(shared / "right_arm_skeleton.json")
            with outputs.output_file(out / "makehuman_weights.npz", ".npz", "weights", args.overwrite) as tmp:
                io.write_weights(tmp, heat_weights(v, f, heads, tails, parents=parents), names)
            step(f"heat-diffusion weights of the MakeHuman hand in {out}/makehuman_weights.npz", t0)
    print(f"demo: backend part done in {time.perf_counter() - t_all:.0f} s")


def build_parser():
    """The parser of the backend's commands; :mod:`anatomic_hand.cli` adds the Blender ones."""
    p = Parser(prog="anatomic-hand", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    p.subcommands = sub

    r = sub.add_parser("reference", help="write the procedural reference hand")
    add_out(r, "folder", "output folder")
    add_side(r)
    r.set_defaults(func=cmd_reference)

    w = sub.add_parser("weights", help="heat-diffusion skin weights for a mesh and a skeleton")
    w.add_argument("mesh", help="mesh file (ply, obj, stl, off)")
    w.add_argument("skeleton", help="skeleton JSON: {units, bones: {name: {parent, head, tail}}}")
    add_out(w, "file", "weights.npz to write")
    w.add_argument("--units", choices=("mm", "cm", "m"), default="mm",
                   help="units of the mesh (and of the skeleton, unless its file says otherwise)")
    w.set_defaults(func=cmd_weights)

    s = sub.add_parser("synth", help="synthetic scans with ground truth")
    s.add_argument("--count", type=count(1, MAX_SYNTH_SCANS), default=1)
    add_out(s, "folder", "output folder")
    s.add_argument("--seed", type=count(0, 2 ** 32 - 1), default=0)
    s.add_argument("--noise-mm", type=real(0.0, 5.0), default=0.2)
    s.add_argument("--holes", action="store_true")
    s.add_argument("--pose", choices=("rest", "random"), default="rest")
    add_side(s, default=None, help="right or left (default: the reference's, right for the built-in one)")
    add_reference(s)
    s.set_defaults(func=cmd_synth)

    f = sub.add_parser("fit", help="register the reference onto a scan")
    f.add_argument("scan")
    f.add_argument("--landmarks", required=True)
    add_out(f, "folder", "output folder")
    f.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    add_side(f, default=None, help="right or left (default: the reference's, right for the built-in one)")
    stage = f.add_mutually_exclusive_group()
    stage.add_argument("--elastic-only", action="store_true", help="skip the articulated stage (the baseline)")
    stage.add_argument("--no-elastic", action="store_true", help="stop after the articulated stage")
    add_reference(f)
    f.set_defaults(func=cmd_fit)

    b = sub.add_parser("fit-batch", help="fit every scan of a folder (processes, or a dask cluster)")
    b.add_argument("scans_dir")
    add_out(b, "folder", "output folder (one fit folder per scan, failures.json)")
    b.add_argument("--workers", type=count(1, MAX_WORKERS), default=None, help="local processes (default: all cores)")
    b.add_argument("--scheduler", default=None, help="address of a running dask.distributed scheduler")
    b.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    add_side(b, default=None, help="right or left (default: the reference's, right for the built-in one)")
    b.add_argument("--elastic-only", action="store_true")
    add_reference(b)
    b.set_defaults(func=cmd_fit_batch)

    e = sub.add_parser("evaluate", help="landmark and joint-centre errors of a fit against ground truth")
    e.add_argument("fit_dir")
    e.add_argument("truth")
    e.add_argument("--overwrite", action="store_true",
                   help="replace an evaluation.json in the fit folder that anatomic-hand evaluate did not write")
    e.set_defaults(func=cmd_evaluate)

    m = sub.add_parser("model", help="PCA shape model of pose-normalised fits (or of the synthetic population)")
    m.add_argument("fit_dirs", nargs="*", help="fit folders, or folders of fits (fit-batch output); none: the "
                                               "synthetic population")
    add_out(m, "file", "model.npz to write")
    keep = m.add_mutually_exclusive_group()
    keep.add_argument("--modes", type=count(1, 10000), default=None, help="keep this many modes")
    keep.add_argument("--variance", type=real(0.0, 1.0, lo_open=True), default=None,
                      help="keep the modes explaining this fraction")
    m.add_argument("--synthetic", type=count(3, MAX_POPULATION), default=50,
                   help="population size when no fit folder is given")
    m.add_argument("--seed", type=count(0, 2 ** 32 - 1), default=2026)
    add_side(m)
    m.set_defaults(func=cmd_model)

    mr = sub.add_parser("model-report", help="figures and pictures of a shape model")
    mr.add_argument("model", help="a model file (anatomic-hand model) or builtin")
    add_out(mr, "folder", "folder for report.json, curves.svg, modes.png, modes.svg")
    mr.set_defaults(func=cmd_model_report)

    ms = sub.add_parser("model-sample", help="random plausible hands from a shape model")
    ms.add_argument("model", help="a model file (anatomic-hand model) or builtin")
    ms.add_argument("--count", type=count(1, MAX_SAMPLES), default=10)
    add_out(ms, "folder", "output folder (hand_NNN.ply, coefficients.json)")
    ms.add_argument("--seed", type=count(0, 2 ** 32 - 1), default=0)
    ms.add_argument("--modes", type=count(1, 10000), default=None, help="use only the first modes")
    ms.set_defaults(func=cmd_model_sample)

    mp = sub.add_parser("model-project", help="coefficients of a registered mesh in a shape model")
    mp.add_argument("model", help="a model file (anatomic-hand model) or builtin")
    mp.add_argument("mesh", help="a mesh in the reference topology (registered.ply or normalised.ply)")
    add_out(mp, "file", "coefficients JSON to write")
    mp.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    mp.add_argument("--modes", type=count(1, 10000), default=None)
    mp.add_argument("--no-align", action="store_true", help="the mesh is already in the model's frame")
    mp.set_defaults(func=cmd_model_project)

    mu = sub.add_parser("muscles", help="list the pseudo muscles (paper 2 table 1) and their ids")
    mu.set_defaults(func=cmd_muscles)

    an = sub.add_parser("animate", help="muscle-driven animation of keyframed contractions")
    an.add_argument("keys", help='keyframe JSON: {"fps": 24, "keys": [{"frame": 1, "muscles": {id: value}}]}')
    add_out(an, "folder", "folder for bones.json, skin.pc2, report.json")
    add_reference(an)
    an.add_argument("--frames", type=count(1, MAX_ANIMATION_FRAMES), default=None,
                    help="number of frames (default: first to last key)")
    add_side(an, default=None, help="right or left (default: the reference's, right for the built-in one)")
    an.add_argument("--correctives", action="store_true",
                    help="experimental: the skin follows the pose correctives (docs/correctives.md)")
    an.set_defaults(func=cmd_animate)

    sc = sub.add_parser("solve-contractions", help="minimal-effort contractions that hold a target pose")
    sc.add_argument("pose", nargs="?", help="pose JSON {'angles_deg': {'<bone>:<dof>': degrees}}")
    sc.add_argument("--preset", choices=("rest", "fist", "point", "pinch", "spread"), default=None)
    sc.add_argument("--random", type=count(1, 10000), default=None, metavar="N",
                    help="solve N random poses (and every preset) and write a report of how near each settles")
    sc.add_argument("--poses", choices=("controls", "joints"), default="controls",
                    help="with --random: poses of the rig's curl, spread and wrist controls (default), or every "
                         "joint drawn on its own")
    sc.add_argument("--seed", type=count(0, 2 ** 31), default=0, help="with --random: the random seed")
    add_out(sc, "file", "contractions JSON to write")
    add_reference(sc)
    add_side(sc, default=None, help="right or left (default: the reference's, right for the built-in one)")
    sc.set_defaults(func=cmd_solve_contractions)

    wp = sub.add_parser("warp", help="a personal hand from a photograph's feature points (RBF warp)")
    wp.add_argument("points", help='{"image_size": [w, h], "ruler": {"p0", "p1", "distance_mm"}, "points": {...}}')
    add_out(wp, "folder", "folder to write, in the layout of anatomic-hand reference --out")
    add_side(wp, ("auto", "right", "left"), "auto")
    wp.add_argument("--view", choices=("dorsal", "palmar"), default="dorsal", help="which side the photo shows")
    wp.add_argument("--plane", choices=("fit", "palm"), default="fit",
                    help="target plane: the sources' fitting plane (paper 2) or across the palm's normal")
    wp.add_argument("--smoothing", type=real(0.0, 1000.0), default=0.0,     # warp.MAX_SMOOTHING (not imported here)
                    help="RBF smoothing for noisy clicks (0: exact)")
    wp.add_argument("--photo", default=None, metavar="IMAGE",
                    help="the photo (PNG) the points were clicked on: the hand's outline found in it (on a plain "
                         "background) shapes the digits' widths and the thumb's base too")
    wp.set_defaults(func=cmd_warp, read_photo=None)

    rg = sub.add_parser("rig", help="rig your own hand mesh (skeleton, heat weights; rigged.blend with bpy)")
    rg.add_argument("mesh")
    add_out(rg, "folder", "output folder (skeleton.json, weights.npz, rig_report.json, rigged.blend)")
    rg.add_argument("--landmarks", default=None, help="optional landmark file (else found from the geometry)")
    rg.add_argument("--units", choices=("auto", "mm", "cm", "m"), default="auto",
                    help="units of the mesh (auto: the power of ten that makes it hand-sized)")
    add_side(rg, ("auto", "right", "left"), "auto")
    rg.set_defaults(func=cmd_rig)

    me = sub.add_parser("measure", help="the ANSUR II hand measurements of a hand mesh (JSON)")
    me.add_argument("mesh", help="mesh file (ply, obj, stl, off): a hand, with or without forearm, lying flat")
    me.add_argument("--units", choices=("mm", "cm", "m"), default="mm", help="units of the mesh")
    add_side(me, ("auto", "right", "left"), "auto")
    me.add_argument("--out", default=None, help="measurements JSON to write (default: print it on stdout)")
    me.add_argument("--overwrite", action="store_true",
                    help="replace an existing file that anatomic-hand measure did not write")
    me.set_defaults(func=cmd_measure)

    fm = sub.add_parser("from-measurements",
                        help="the shape model's most likely hand given survey measurements (reference layout)")
    fm.add_argument("measurements", help='JSON: {"handlength": 189, "handbreadth": 85, ...} in mm (or measure --out)')
    add_out(fm, "folder", "output folder (the reference layout, as warp --out, and measurements.json)")
    add_side(fm)
    fm.add_argument("--shape-model", dest="shape_model", default="builtin", metavar="builtin|PATH",
                    help="the built-in model (default) or a model.npz (anatomic-hand model --out)")
    fm.set_defaults(func=cmd_from_measurements)

    d = sub.add_parser("demo", help="run the built-in demo")
    d.add_argument("--out", default="demo")
    d.add_argument("--overwrite", action="store_true",
                   help="write into an existing folder that anatomic-hand did not write")
    d.add_argument("--workers", type=count(1, MAX_WORKERS), default=None,
                   help="processes for the fits (default: all cores)")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None, parser=None):
    """Run one command; its errors print one line on stderr. Exit status: 0 done, 2 refused (bad input, an
    output that may not be written, failed scans of a batch), 3 an internal error (a bug: please report it;
    ANATOMIC_HAND_DEBUG=1 shows its traceback), 128 + the signal when stopped (130 Ctrl-C, 143 SIGTERM, 129
    SIGHUP; nothing partial is left)."""
    import warnings

    args = (parser or build_parser()).parse_args(argv)
    name = f"anatomic-hand {args.command}"
    handlers = stops.install()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # numerical warnings are not messages a user can act on
            args.func(args)
            stops.raise_if_stopped()            # a stop that library code swallowed still ends in its status
    except AnatomicHandError as e:
        Progress.close()
        print(f"{name}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:
        Progress.close()
        where = f" {e.filename}" if e.filename else " the output"
        print(f"{name}: error: cannot read or write{where}: {e.strerror or e}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"{name}: error: out of memory (a smaller input or count needs less)", file=sys.stderr)
        return 2
    except Stopped as e:
        return _stopped(name, e.signum)
    except KeyboardInterrupt:
        return _stopped(name, signal.SIGINT)
    except Exception as e:     # a bug, not the user's input: one line, the traceback on request
        if stops.received() is not None:      # a swallowed stop that left library code broken (a half import)
            return _stopped(name, stops.received())
        if os.environ.get("ANATOMIC_HAND_DEBUG"):
            raise
        print(f"{name}: internal error: {type(e).__name__}: {_one_line(e)} (please report it; set "
              f"ANATOMIC_HAND_DEBUG=1 for the traceback)", file=sys.stderr)
        return 3
    finally:
        stops.restore(handlers)            # a command run in-process leaves the caller's handlers as they were
    return 0


def _stopped(name: str, signum: int) -> int:
    Progress.close()
    if signum == signal.SIGINT:
        print(f"{name}: interrupted; nothing partial was left", file=sys.stderr)
    else:
        print(f"{name}: stopped by signal {signum}; nothing partial was left", file=sys.stderr)
    return 128 + signum


def _one_line(e) -> str:
    return " ".join(str(e).split())


if __name__ == "__main__":
    sys.exit(main())
