"""The error promise, over every command: a bad or awkward input exits with status 2 and one line on stderr (no
traceback), leaves no file or folder behind, touches no input, and fails at the door (before any fitting).

Each case is an argument list with ``{w}`` for the workspace (valid inputs made once per module, bad ones
made by the case's setup). The commands run in-process through the real entry point; a few run as separate
processes too (Ctrl-C, the real console script).
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

FAST_S = 20.0      # every refusal comes well before a fit would end (a fit takes 20-40 s here)


# ------------------------------------------------------------------------------------------------ workspace
@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """Valid inputs of every kind: a scan with landmarks and truth, a reference folder, a shape model, keys,
    feature points, a skeleton, a small mesh, and a fit-like folder."""
    from anatomic_hand.backend import cli, io
    from anatomic_hand.backend.anatomy.reference import reference

    w = tmp_path_factory.mktemp("ws")
    cli.run_command(["synth", "--count", 1, "--out", w / "scans", "--seed", 3])
    cli.run_command(["reference", "--out", w / "ref"])
    cli.run_command(["model", "--synthetic", 3, "--out", w / "model.npz"])
    ref = reference("right")
    io.write_json(w / "keys.json", {"fps": 24, "keys": [{"frame": 1, "muscles": {"lumbrical_2": 0.0}},
                                                        {"frame": 4, "muscles": {"lumbrical_2": 0.5}}]})
    io.write_json(w / "points.json", cli.demo_photo_points(ref))
    bones = {}
    for b, name in enumerate(ref.skeleton.names):
        p = ref.skeleton.parents[b]
        bones[name] = {"parent": ref.skeleton.names[p] if p >= 0 else None,
                       "head": ref.skeleton.heads[b].tolist(), "tail": ref.skeleton.tails[b].tolist()}
    io.write_json(w / "skeleton.json", {"units": "mm", "bones": bones})
    io.write_ply(w / "skin.ply", ref.skin_vertices, ref.skin_faces)
    truth = json.loads((w / "scans" / "scan_000.truth.json").read_text())
    fit = w / "fitlike"
    fit.mkdir()
    io.write_json(fit / "landmarks.json", {"units": "mm", "landmarks": truth["landmarks"]})
    io.write_json(fit / "joints.json", {"units": "mm", "joints": truth["joints"]})
    return w


@pytest.fixture(scope="module", autouse=True)
def _no_addon_left_registered():
    """The Blender commands run in-process register the add-on in the bpy module; the other test modules
    register it themselves, so it goes again at the end."""
    yield
    bpy = sys.modules.get("bpy")
    if bpy is not None and hasattr(bpy.types.Object, "anatomic_hand_muscles"):
        from anatomic_hand import addon

        addon.unregister()


def snapshot(root: Path) -> dict:
    """Every file and folder under ``root`` (hidden ones too) with a hash of each file's bytes."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = "dir"
        for f in filenames:
            p = os.path.join(dirpath, f)
            out[os.path.relpath(p, root)] = hashlib.sha1(Path(p).read_bytes()).hexdigest()
    return out


def run_in_process(argv, capsys):
    from anatomic_hand import cli

    capsys.readouterr()
    t0 = time.perf_counter()
    try:
        rc = cli.main([str(a) for a in argv])
    except SystemExit as e:      # argparse's usage errors
        rc = e.code
    seconds = time.perf_counter() - t0
    out = capsys.readouterr()
    return rc, out.out, out.err, seconds


# ------------------------------------------------------------------------------------------------ bad files
def write(path, text):
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(text)
    return path


def write_json(path, doc):
    return write(path, json.dumps(doc))


def edited_json(src, dst, change):
    doc = json.loads(Path(src).read_text())
    change(doc)
    return write_json(dst, doc)


def copy_reference(w, name, change=None):
    """A copy of the valid reference folder; ``change(folder)`` breaks it."""
    import shutil

    dst = w / "bad" / name
    if dst.is_dir():                 # the same broken folder serves several commands
        return dst
    shutil.copytree(w / "ref", dst)
    if change:
        change(dst)
    return dst


def save_npz(path, **arrays):
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def model_with(w, name, change):
    z = dict(np.load(w / "model.npz"))
    change(z)
    return save_npz(w / "bad" / name, **z)


def sphere(path, radius=60.0):
    import trimesh

    from anatomic_hand.backend import io

    m = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    io.write_ply(path, m.vertices, m.faces)
    return path


def cylinder(path):
    import trimesh

    from anatomic_hand.backend import io

    m = trimesh.creation.cylinder(radius=20.0, height=200.0, sections=64)
    io.write_ply(path, m.vertices, m.faces)
    return path


def landmarks_with(w, name, change):
    return edited_json(w / "scans" / "scan_000.landmarks.json", w / "bad" / name, change)


def points_with(w, name, change):
    return edited_json(w / "points.json", w / "bad" / name, change)


def keys_with(w, name, doc):
    return write(w / "bad" / name, doc) if isinstance(doc, str) else write_json(w / "bad" / name, doc)


def skeleton_with(w, name, change):
    return edited_json(w / "skeleton.json", w / "bad" / name, change)


def first_bone(doc):
    return next(iter(doc["bones"]))


def bone(doc, base):
    return doc["bones"][f"{base}.R"]


SCAN = "{w}/scans/scan_000.ply"
LMS = "{w}/scans/scan_000.landmarks.json"
TRUTH = "{w}/scans/scan_000.truth.json"
FOLDER_OUTPUT_COMMANDS = {
    "reference": ["reference"],
    "synth": ["synth"],
    "fit": ["fit", SCAN, "--landmarks", LMS],
    "fit-batch": ["fit-batch", "{w}/scans"],
    "model-report": ["model-report", "{w}/model.npz"],
    "model-sample": ["model-sample", "{w}/model.npz"],
    "animate": ["animate", "{w}/keys.json"],
    "warp": ["warp", "{w}/points.json"],
    "rig": ["rig", "{w}/skin.ply"],
    "demo": ["demo"],
    "from-measurements": ["from-measurements", "{w}/bad/m.json"],
}
FILE_OUTPUT_COMMANDS = {
    "weights": (["weights", "{w}/skin.ply", "{w}/skeleton.json"], ".npz"),
    "model": (["model", "--synthetic", "3"], ".npz"),
    "model-project": (["model-project", "{w}/model.npz", "{w}/skin.ply"], ".json"),
    "solve-contractions": (["solve-contractions", "--preset", "fist"], ".json"),
    "measure": (["measure", "{w}/skin.ply"], ".json"),
}


def _foreign_folder(w):
    d = w / "bad" / "theirs"
    write(d / "thesis.txt", "four years of work")
    return d


def _cases():
    """(id, argv with {w}, setup(w) or None, expected text in the message or None)."""
    cases = []

    def case(name, argv, setup=None, expect=None):
        cases.append(pytest.param(argv, setup, expect, id=name))

    # --- outputs that may not be written, every command
    for cmd, argv in FOLDER_OUTPUT_COMMANDS.items():
        case(f"{cmd}-out-foreign-folder", argv + ["--out", "{w}/bad/theirs"], _foreign_folder, "did not write")
        case(f"{cmd}-out-is-a-file", argv + ["--out", "{w}/keys.json"], None, "not a folder")
        case(f"{cmd}-out-unwritable-parent", argv + ["--out", "/proc/nonexistent/x"], None, "cannot create")
    for cmd, (argv, suffix) in FILE_OUTPUT_COMMANDS.items():
        case(f"{cmd}-out-is-a-folder", argv + ["--out", f"{{w}}/ref{suffix}"],
             lambda w, s=suffix: (w / f"ref{s}").mkdir(exist_ok=True), "is a folder")
        case(f"{cmd}-out-dev-null", argv + ["--out", "/dev/null"], None, "must end in")
        case(f"{cmd}-out-wrong-suffix", argv + ["--out", "{w}/bad/out.txt"], None, "must end in")
        case(f"{cmd}-out-foreign-file", argv + ["--out", f"{{w}}/bad/theirs{suffix}"],
             lambda w, s=suffix: write(w / "bad" / f"theirs{s}", "{}" if s == ".json" else "x"), "not written by")
        case(f"{cmd}-out-unwritable-parent", argv + ["--out", f"/proc/nonexistent/x{suffix}"], None, "cannot create")
    case("solve-out-is-its-input", ["solve-contractions", "{w}/bad/pose.json", "--out", "{w}/bad/pose.json",
                                     "--overwrite"],
         lambda w: write_json(w / "bad" / "pose.json", {"angles_deg": {}}), "also an input")

    # --- argparse: options out of range, missing arguments, bad choices
    for name, argv in {
        "synth-count-0": ["synth", "--count", "0", "--out", "{w}/o"],
        "synth-count-negative": ["synth", "--count", "-3", "--out", "{w}/o"],
        "synth-count-huge": ["synth", "--count", "10000000", "--out", "{w}/o"],
        "synth-count-word": ["synth", "--count", "ten", "--out", "{w}/o"],
        "synth-noise-nan": ["synth", "--noise-mm", "nan", "--out", "{w}/o"],
        "synth-noise-negative": ["synth", "--noise-mm", "-1", "--out", "{w}/o"],
        "synth-seed-negative": ["synth", "--seed", "-1", "--out", "{w}/o"],
        "fit-batch-workers-0": ["fit-batch", "{w}/scans", "--out", "{w}/o", "--workers", "0"],
        "fit-batch-workers-negative": ["fit-batch", "{w}/scans", "--out", "{w}/o", "--workers", "-3"],
        "model-modes-0": ["model", "--modes", "0", "--out", "{w}/o.npz"],
        "model-modes-negative": ["model", "--modes", "-1", "--out", "{w}/o.npz"],
        "model-variance-0": ["model", "--variance", "0", "--out", "{w}/o.npz"],
        "model-variance-1.5": ["model", "--variance", "1.5", "--out", "{w}/o.npz"],
        "model-variance-nan": ["model", "--variance", "nan", "--out", "{w}/o.npz"],
        "model-synthetic-1": ["model", "--synthetic", "1", "--out", "{w}/o.npz"],
        "model-both-modes-and-variance": ["model", "--modes", "2", "--variance", "0.9", "--out", "{w}/o.npz"],
        "model-sample-count-0": ["model-sample", "{w}/model.npz", "--count", "0", "--out", "{w}/o"],
        "model-sample-count-negative": ["model-sample", "{w}/model.npz", "--count", "-3", "--out", "{w}/o"],
        "model-sample-count-huge": ["model-sample", "{w}/model.npz", "--count", "10000000", "--out", "{w}/o"],
        "model-sample-modes-0": ["model-sample", "{w}/model.npz", "--modes", "0", "--out", "{w}/o"],
        "model-project-modes-0": ["model-project", "{w}/model.npz", "{w}/skin.ply", "--modes", "0", "--out",
                                  "{w}/o.json"],
        "animate-frames-0": ["animate", "{w}/keys.json", "--frames", "0", "--out", "{w}/o"],
        "animate-frames-huge": ["animate", "{w}/keys.json", "--frames", "10000000", "--out", "{w}/o"],
        "warp-smoothing-negative": ["warp", "{w}/points.json", "--smoothing", "-1", "--out", "{w}/o"],
        "warp-smoothing-nan": ["warp", "{w}/points.json", "--smoothing", "nan", "--out", "{w}/o"],
        "demo-workers-0": ["demo", "--workers", "0", "--out", "{w}/o"],
        "fit-side-up": ["fit", SCAN, "--landmarks", LMS, "--side", "up", "--out", "{w}/o"],
        "fit-units-parsec": ["fit", SCAN, "--landmarks", LMS, "--units", "parsec", "--out", "{w}/o"],
        "fit-no-out": ["fit", SCAN, "--landmarks", LMS],
        "fit-no-landmarks": ["fit", SCAN, "--out", "{w}/o"],
        "fit-both-stages-off": ["fit", SCAN, "--landmarks", LMS, "--elastic-only", "--no-elastic", "--out", "{w}/o"],
        "unknown-command": ["frobnicate"],
        "no-command": [],
        "rig-units-parsec": ["rig", "{w}/skin.ply", "--units", "parsec", "--out", "{w}/o"],
        "render-samples-0": ["render", "model", "--samples", "0", "--out", "{w}/o"],
        "render-count-0": ["render", "random", "--count", "0", "--out", "{w}/o"],
        "render-step-0": ["render", "animation", "{w}/keys.json", "--step", "0", "--out", "{w}/o"],
        "render-sd-99": ["render", "model", "--sd", "99", "--out", "{w}/o"],
        "render-what-unknown": ["render", "movie", "--out", "{w}/o"],
        "blend-side-up": ["blend", "--side", "up", "--out", "{w}/o.blend"],
    }.items():
        case(name, argv)

    # --- meshes
    case("fit-scan-missing", ["fit", "{w}/nothing.ply", "--landmarks", LMS, "--out", "{w}/o"], None, "does not exist")
    case("fit-scan-is-a-folder", ["fit", "{w}/ref", "--landmarks", LMS, "--out", "{w}/o"], None, "is a folder")
    case("fit-scan-text", ["fit", "{w}/bad/scan.ply", "--landmarks", LMS, "--out", "{w}/o"],
         lambda w: write(w / "bad" / "scan.ply", "this is not a mesh"), "cannot read")
    case("fit-scan-empty-file", ["fit", "{w}/bad/empty.ply", "--landmarks", LMS, "--out", "{w}/o"],
         lambda w: write(w / "bad" / "empty.ply", ""))
    case("fit-scan-nan", ["fit", "{w}/bad/nan.obj", "--landmarks", LMS, "--out", "{w}/o"],
         lambda w: write(w / "bad" / "nan.obj", "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n"))
    case("fit-scan-wrong-units", ["fit", SCAN, "--landmarks", LMS, "--units", "m", "--out", "{w}/o"], None,
         "plausible hand")
    sphere_marks = {"units": "mm", "landmarks": {"wrist_radial": [0, 30, -52], "wrist_ulnar": [0, -30, -52],
                                                 "tip3": [0, 0, 60]}}
    case("fit-scan-sphere", ["fit", "{w}/bad/sphere.ply", "--landmarks", "{w}/bad/sphere.json", "--out", "{w}/o"],
         lambda w: (sphere(w / "bad" / "sphere.ply"), write_json(w / "bad" / "sphere.json", sphere_marks)),
         "does not look like a hand")
    case("fit-scan-tiny", ["fit", "{w}/bad/tiny.obj", "--landmarks", LMS, "--out", "{w}/o"],
         lambda w: write(w / "bad" / "tiny.obj", "v 0 0 0\nv 100 0 0\nv 0 190 0\nf 1 2 3\n"), "too little")
    case("rig-cylinder", ["rig", "{w}/bad/cyl.ply", "--out", "{w}/o"], lambda w: cylinder(w / "bad" / "cyl.ply"),
         "hand")
    case("rig-sphere", ["rig", "{w}/bad/sphere.ply", "--out", "{w}/o"], lambda w: sphere(w / "bad" / "sphere.ply"))
    case("rig-mesh-missing", ["rig", "{w}/nothing.ply", "--out", "{w}/o"], None, "does not exist")
    case("measure-sphere", ["measure", "{w}/bad/sphere.ply", "--out", "{w}/o.json"],
         lambda w: sphere(w / "bad" / "sphere.ply"))
    case("measure-mesh-missing", ["measure", "{w}/nothing.ply", "--out", "{w}/o.json"], None, "does not exist")
    case("measure-units-parsec", ["measure", "{w}/skin.ply", "--units", "parsec", "--out", "{w}/o.json"])
    case("rig-landmarks-words", ["rig", "{w}/skin.ply", "--landmarks", "{w}/bad/lw.json", "--out", "{w}/o"],
         lambda w: landmarks_with(w, "lw.json", lambda d: d["landmarks"]["tip3"].__setitem__(1, "here")),
         'landmarks.tip3[1]: expected a number, got "here"')
    case("weights-mesh-missing", ["weights", "{w}/nothing.ply", "{w}/skeleton.json", "--out", "{w}/o.npz"], None,
         "does not exist")
    case("model-project-wrong-topology", ["model-project", "{w}/model.npz", "{w}/bad/sphere.ply", "--out",
                                          "{w}/o.json"], lambda w: sphere(w / "bad" / "sphere.ply"), "topology")

    # --- landmark files
    for name, change, expect in (
            ("words", lambda d: d["landmarks"]["tip3"].__setitem__(1, "here"), 'expected a number, got "here"'),
            ("number-as-string", lambda d: d["landmarks"]["tip3"].__setitem__(0, "12.5"), "expected a number"),
            ("bool", lambda d: d["landmarks"]["tip3"].__setitem__(0, True), "expected a number"),
            ("two-numbers", lambda d: d["landmarks"]["tip3"].pop(), "expected 3 numbers"),
            ("not-a-list", lambda d: d["landmarks"].__setitem__("tip3", 5), "expected a list"),
            ("landmarks-a-list", lambda d: d.__setitem__("landmarks", [1, 2, 3]), "expected an object"),
            ("no-landmarks-key", lambda d: d.pop("landmarks"), "lacks 'landmarks'"),
            ("units-parsec", lambda d: d.__setitem__("units", "parsec"), "unknown unit"),
            ("units-number", lambda d: d.__setitem__("units", 3), "unknown unit"),
            ("units-metres", lambda d: d.__setitem__("units", "metres"), "from the scan"),
            ("lacks-tip3", lambda d: d["landmarks"].pop("tip3"), "lacks tip3"),
            ("off-the-scan", lambda d: d["landmarks"].__setitem__("tip3", [900.0, 0.0, 0.0]), "from the scan"),
            ("1e308", lambda d: d["landmarks"].__setitem__("tip3", [1e308, 0.0, 0.0]), "expected a number between"),
            ("wrist-collapsed", lambda d: d["landmarks"].__setitem__("wrist_ulnar", d["landmarks"]["wrist_radial"]),
             None)):
        case(f"fit-landmarks-{name}", ["fit", SCAN, "--landmarks", f"{{w}}/bad/lm_{name}.json", "--out", "{w}/o"],
             lambda w, n=name, c=change: landmarks_with(w, f"lm_{n}.json", c), expect)
    case("fit-landmarks-not-json", ["fit", SCAN, "--landmarks", "{w}/bad/lm.json", "--out", "{w}/o"],
         lambda w: write(w / "bad" / "lm.json", "{tip3: here"), "not valid JSON")
    case("fit-landmarks-nan-constant", ["fit", SCAN, "--landmarks", "{w}/bad/lm.json", "--out", "{w}/o"],
         lambda w: write(w / "bad" / "lm.json", '{"landmarks": {"tip3": [NaN, 0, 0]}}'), "not valid JSON")
    case("fit-landmarks-binary", ["fit", SCAN, "--landmarks", "{w}/bad/lm.json", "--out", "{w}/o"],
         lambda w: (w / "bad").mkdir(exist_ok=True) or (w / "bad" / "lm.json").write_bytes(b"\x80\x81\xff" * 10),
         "not valid JSON")
    case("fit-landmarks-units-twice", ["fit", SCAN, "--landmarks", "{w}/bad/lm.json", "--out", "{w}/o"],
         lambda w: write(w / "bad" / "lm.json", '{"units": "mm", "units": "m", "landmarks": {}}'), "given twice")
    case("fit-into-the-scans-folder", ["fit", SCAN, "--landmarks", LMS, "--out", "{w}/scans"], None,
         "another anatomic-hand command wrote")
    case("synth-over-a-reference", ["synth", "--out", "{w}/ref"], None, "another anatomic-hand command wrote")
    case("weights-over-a-model", ["weights", "{w}/skin.ply", "{w}/skeleton.json", "--out", "{w}/model.npz"], None,
         "not written by anatomic-hand weights")
    case("evaluate-over-the-users-file", ["evaluate", "{w}/bad/fit2", TRUTH],
         lambda w: _fit_like_with_users_evaluation(w), "not written by anatomic-hand evaluate")
    case("warp-over-its-own-input", ["warp", "{w}/bad/wp/feature_points.json", "--out", "{w}/bad/wp", "--overwrite"],
         lambda w: write_json(w / "bad" / "wp" / "feature_points.json", json.loads((w / "points.json").read_text())),
         "is an input of warp")
    case("from-measurements-over-its-own-input", ["from-measurements", "{w}/bad/fm/measurements.json", "--out",
                                                  "{w}/bad/fm", "--overwrite"],
         lambda w: write_json(w / "bad" / "fm" / "measurements.json", {"handlength": 189, "handbreadth": 85}),
         "is an input of from-measurements")
    case("reference-through-a-link", ["reference", "--out", "{w}/bad/linked"], lambda w: _linked_reference(w),
         "symbolic link")
    case("fit-landmarks-missing", ["fit", SCAN, "--landmarks", "{w}/nothing.json", "--out", "{w}/o"], None,
         "does not exist")
    case("fit-left-scan-as-right", ["fit", "{w}/left/scan_000.ply", "--landmarks",
                                    "{w}/left/scan_000.landmarks.json", "--side", "right", "--out", "{w}/o"],
         lambda w: _left_scan(w), "pass --side left")

    # --- reference folders (fit --reference, synth --reference, animate --reference, blend --reference)
    def broken(name, change):
        return lambda w: copy_reference(w, name, change)

    refs = {
        "missing": (None, "does not exist"),
        "a-file": (lambda w: (w / "bad").mkdir(exist_ok=True) or (w / "bad" / "a-file").write_text("{}"),
                   "is a file, not a folder"),
        "not-a-reference": (lambda w: (w / "bad" / "not-a-reference").mkdir(parents=True, exist_ok=True),
                            "not a reference folder"),
        "parent-cycle": (broken("parent-cycle", lambda d: edited_json(d / "skeleton.json", d / "skeleton.json",
                                lambda s: bone(s, "metacarpal3").__setitem__("parent", "proximal3.R"))), "cycle"),
        "own-parent": (broken("own-parent", lambda d: edited_json(d / "skeleton.json", d / "skeleton.json",
                              lambda s: bone(s, "radius").__setitem__("parent", "radius.R"))), "own parent"),
        "head-words": (broken("head-words", lambda d: edited_json(d / "skeleton.json", d / "skeleton.json",
                              lambda s: bone(s, "radius")["head"].__setitem__(0, "left"))), "expected a number"),
        "frame-not-rotation": (broken("frame-not-rotation", lambda d: edited_json(
            d / "skeleton.json", d / "skeleton.json", lambda s: bone(s, "radius").__setitem__(
                "frame", [[2, 0, 0], [0, 1, 0], [0, 0, 1]]))), "not a rotation"),
        "mass-words": (broken("mass-words", lambda d: edited_json(d / "skeleton.json", d / "skeleton.json",
                              lambda s: bone(s, "radius").__setitem__("mass_kg", "heavy"))), "expected a number"),
        "missing-bone": (broken("missing-bone", lambda d: edited_json(d / "skeleton.json", d / "skeleton.json",
                                lambda s: s["bones"].pop("distal5.R"))), "missing distal5"),
        "weights-corrupt": (broken("weights-corrupt", lambda d: (d / "weights.npz").write_bytes(b"PK\x03\x04junk")),
                            "damaged"),
        "weights-text": (broken("weights-text", lambda d: (d / "weights.npz").write_text("hello")),
                         "not an .npz file"),
        "weights-truncated": (broken("weights-truncated", lambda d: (d / "weights.npz").write_bytes(
            (d / "weights.npz").read_bytes()[:5000])), "damaged"),
        "weights-pickled": (broken("weights-pickled", lambda d: save_npz(d / "weights.npz", data=np.array(
            [{"a": 1}], dtype=object))), "never loaded"),
        "weights-missing-keys": (broken("weights-missing-keys", lambda d: save_npz(d / "weights.npz", data=np.ones(3))),
                                 "lacks"),
        "weights-inconsistent": (broken("weights-inconsistent", lambda d: _inconsistent_weights(d)), "damaged"),
        "embedding-corrupt": (broken("embedding-corrupt", lambda d: (d / "embedding.npz").write_bytes(b"\0" * 100)),
                              "not an .npz"),
        "embedding-wrong-size": (broken("embedding-wrong-size", lambda d: save_npz(
            d / "embedding.npz", faces=np.zeros(5, np.int64), coords=np.zeros((5, 3)))), "does not match"),
        "landmarks-lacking": (broken("landmarks-lacking", lambda d: edited_json(
            d / "landmarks.json", d / "landmarks.json", lambda s: s["landmarks"].pop("tip3"))), "lacks tip3"),
        "muscles-nan": (broken("muscles-nan", lambda d: edited_json(
            d / "muscles.json", d / "muscles.json",
            lambda s: next(iter(s["muscles"].values())).__setitem__("thickness_mm", [1, "x"]))), "muscle"),
        "skin-missing": (broken("skin-missing", lambda d: (d / "skin.ply").unlink()), "missing skin.ply"),
    }
    for name, (setup, expect) in refs.items():
        folder = f"{{w}}/bad/{name}"
        case(f"fit-reference-{name}", ["fit", SCAN, "--landmarks", LMS, "--reference", folder, "--out", "{w}/o"],
             setup, expect)
        if name in ("parent-cycle", "weights-corrupt", "missing", "embedding-wrong-size"):
            case(f"synth-reference-{name}", ["synth", "--reference", folder, "--out", "{w}/o"], setup, expect)
            case(f"animate-reference-{name}", ["animate", "{w}/keys.json", "--reference", folder, "--out", "{w}/o"],
                 setup, expect)
            case(f"fit-batch-reference-{name}", ["fit-batch", "{w}/scans", "--reference", folder, "--out", "{w}/o"],
                 setup, expect)
            case(f"solve-reference-{name}", ["solve-contractions", "--preset", "fist", "--reference", folder,
                                             "--out", "{w}/o.json"], setup, expect)
    case("fit-reference-other-side", ["fit", SCAN, "--landmarks", LMS, "--reference", "{w}/ref", "--side", "left",
                                      "--out", "{w}/o"], None, "holds a right hand")

    # --- skeleton files (weights)
    skeletons = {
        "cycle": (lambda s: bone(s, "metacarpal3").__setitem__("parent", "distal3.R"), "cycle"),
        "own-parent": (lambda s: bone(s, "radius").__setitem__("parent", "radius.R"), "own parent"),
        "missing-parent": (lambda s: bone(s, "radius").__setitem__("parent", "radiu.R"), "not in the file"),
        "two-roots": (lambda s: bone(s, "radius").__setitem__("parent", None), "exactly one root"),
        "zero-length": (lambda s: bone(s, "proximal2").__setitem__("tail", bone(s, "proximal2")["head"]), "coincide"),
        "units-parsec": (lambda s: s.__setitem__("units", "parsec"), "unknown unit"),
        "head-words": (lambda s: bone(s, "radius")["head"].__setitem__(2, "up"), "expected a number"),
        "no-tail": (lambda s: bone(s, "radius").pop("tail"), "lacks 'tail'"),
        "no-bones": (lambda s: s.__setitem__("bones", {}), "holds no bone"),
        "bones-a-list": (lambda s: s.__setitem__("bones", [1]), "expected an object"),
        "parent-number": (lambda s: bone(s, "radius").__setitem__("parent", 3), "expected a bone name"),
        "units-metres-mismatch": (lambda s: s.__setitem__("units", "m"), "same units"),
    }
    for name, (change, expect) in skeletons.items():
        case(f"weights-skeleton-{name}", ["weights", "{w}/skin.ply", f"{{w}}/bad/sk_{name}.json", "--out",
                                          "{w}/o.npz"], lambda w, n=name, c=change: skeleton_with(w, f"sk_{n}.json", c),
             expect)
    case("weights-skeleton-not-json", ["weights", "{w}/skin.ply", "{w}/bad/sk.json", "--out", "{w}/o.npz"],
         lambda w: write(w / "bad" / "sk.json", "bones:"), "not valid JSON")

    # --- shape models
    models = {
        "text": (lambda w: write(w / "bad" / "text.npz", "not a model"), "not an .npz file"),
        "pickled": (lambda w: save_npz(w / "bad" / "pickled.npz", mean=np.array([object()], dtype=object)),
                    "never loaded"),
        "lacking": (lambda w: save_npz(w / "bad" / "lacking.npz", mean=np.zeros((3, 3))), "lacks"),
        "nan": (lambda w: model_with(w, "nan.npz", lambda z: z["modes"].__setitem__((0, 0, 0), np.nan)), "damaged"),
        "zero-variance": (lambda w: model_with(w, "zero-variance.npz", lambda z: z["variances"].__setitem__(0, 0.0)),
                          "damaged"),
        "bad-meta": (lambda w: model_with(w, "bad-meta.npz", lambda z: z.__setitem__("meta", np.array("{"))),
                     "not an anatomic-hand shape model"),
        "truncated": (lambda w: (w / "bad" / "truncated.npz").write_bytes((w / "model.npz").read_bytes()[:2000]),
                      "damaged"),
        "wrong-shapes": (lambda w: model_with(w, "wrong-shapes.npz", lambda z: z.__setitem__("mean", z["mean"][:10])),
                         "damaged"),
    }
    for name, (setup, expect) in models.items():
        path = f"{{w}}/bad/{name}.npz"
        case(f"model-report-{name}", ["model-report", path, "--out", "{w}/o"], setup, expect)
        case(f"model-sample-{name}", ["model-sample", path, "--out", "{w}/o"], setup, expect)
        case(f"model-project-{name}", ["model-project", path, "{w}/skin.ply", "--out", "{w}/o.json"], setup, expect)
    case("model-report-missing", ["model-report", "{w}/nothing.npz", "--out", "{w}/o"], None, "does not exist")
    case("model-report-folder", ["model-report", "{w}/ref", "--out", "{w}/o"], None, "is a folder")
    case("model-sample-more-modes", ["model-sample", "{w}/model.npz", "--modes", "99", "--out", "{w}/o"], None,
         "the model has")
    case("model-project-left-mesh", ["model-project", "{w}/model.npz", "{w}/bad/left.ply", "--out", "{w}/o.json"],
         lambda w: _mirrored_mean(w), "left hand")
    case("model-project-misplaced-no-align", ["model-project", "{w}/model.npz", "{w}/bad/far.ply", "--no-align",
                                              "--out", "{w}/o.json"], lambda w: _moved_mean(w), "without --no-align")
    case("model-fit-dirs-not-fits", ["model", "{w}/ref", "--out", "{w}/o.npz"], None, "holds no fits")
    case("model-fit-dir-missing", ["model", "{w}/nothing", "--out", "{w}/o.npz"], None, "not a fit folder")

    # --- evaluate
    case("evaluate-fit-dir-missing", ["evaluate", "{w}/nothing", TRUTH], None, "not a fit folder")
    case("evaluate-truth-missing", ["evaluate", "{w}/fitlike", "{w}/nothing.json"], None, "does not exist")
    case("evaluate-truth-lacks-joints", ["evaluate", "{w}/fitlike", "{w}/bad/t.json"],
         lambda w: edited_json(w / "scans" / "scan_000.truth.json", w / "bad" / "t.json", lambda d: d.pop("joints")),
         "lacks 'joints'")
    case("evaluate-truth-string-landmarks", ["evaluate", "{w}/fitlike", "{w}/bad/t.json"],
         lambda w: edited_json(w / "scans" / "scan_000.truth.json", w / "bad" / "t.json",
                               lambda d: d["landmarks"].__setitem__("tip3", "here")), "expected a list")
    case("evaluate-truth-of-another-kind", ["evaluate", "{w}/fitlike", "{w}/bad/t.json"],
         lambda w: write_json(w / "bad" / "t.json", {"landmarks": {"nose": [0, 0, 0]}, "joints": {"knee": [0, 0, 0]}}),
         "shares no landmark")
    case("evaluate-truth-a-list", ["evaluate", "{w}/fitlike", "{w}/bad/t.json"],
         lambda w: write_json(w / "bad" / "t.json", [1, 2]), "expected an object")
    case("evaluate-observed-damaged", ["evaluate", "{w}/bad/fit", TRUTH], lambda w: _fit_with_bad_observed(w),
         "observed")

    # --- keyframes (animate)
    good_key = {"frame": 1, "muscles": {"lumbrical_2": 0.5}}
    keyfiles = {
        "same-frame-twice": ({"keys": [{"frame": 1, "muscles": {"lumbrical_2": 0.0}},
                                       {"frame": 1, "muscles": {"lumbrical_2": 0.8}}]}, "keyed twice"),
        "frame-ten-million": ({"keys": [good_key, {"frame": 10_000_000, "muscles": {"lumbrical_2": 0.0}}]},
                              "between -1e+06 and 1e+06"),
        "frame-words": ({"keys": [{"frame": "one", "muscles": {"lumbrical_2": 0.5}}]}, "expected a number"),
        "value-1.5": ({"keys": [{"frame": 1, "muscles": {"lumbrical_2": 1.5}}]}, "between 0 and 1"),
        "value-words": ({"keys": [{"frame": 1, "muscles": {"lumbrical_2": "high"}}]}, "expected a number"),
        "unknown-muscle": ({"keys": [{"frame": 1, "muscles": {"flexor_digitorum": 0.5}}]}, "unknown muscle"),
        "fps-0": ({"fps": 0, "keys": [good_key]}, "fps"),
        "fps-words": ({"fps": "fast", "keys": [good_key]}, "fps"),
        "no-keys": ({"fps": 24}, "keyframe file is"),
        "keys-empty": ({"keys": []}, "no key names a muscle"),
        "muscle-twice-in-one-key": ('{"keys": [{"frame": 1, "muscles": {"lumbrical_2": 0.5, "lumbrical_2": 0.9}}]}',
                                    "given twice"),
        "key-not-object": ({"keys": [5]}, "expected an object"),
        "muscles-a-list": ({"keys": [{"frame": 1, "muscles": ["lumbrical_2"]}]}, "expected an object"),
        "a-list": ([1, 2, 3], "keyframe file is"),
    }
    for name, (doc, expect) in keyfiles.items():
        case(f"animate-keys-{name}", ["animate", f"{{w}}/bad/k_{name}.json", "--out", "{w}/o"],
             lambda w, n=name, d=doc: keys_with(w, f"k_{n}.json", d), expect)
    case("animate-keys-missing", ["animate", "{w}/nothing.json", "--out", "{w}/o"], None, "does not exist")
    case("render-animation-keys-twice", ["render", "animation", "{w}/bad/k.json", "--out", "{w}/o"],
         lambda w: keys_with(w, "k.json", keyfiles["same-frame-twice"][0]), "keyed twice")

    # --- poses (solve-contractions)
    poses = {
        "words": ({"angles_deg": {"middle2.R:flexion": "ninety"}}, "expected a number"),
        "unknown-dof": ({"angles_deg": {"knee.R:flexion": 10}}, "unknown DOFs"),
        "no-angles": ({"pose": {}}, "angles_deg"),
        "huge-angle": ({"angles_deg": {"middle2.R:flexion": 1e9}}, "between"),
        "a-list": ([1], "angles_deg"),
    }
    for name, (doc, expect) in poses.items():
        case(f"solve-pose-{name}", ["solve-contractions", f"{{w}}/bad/p_{name}.json", "--out", "{w}/o.json"],
             lambda w, n=name, d=doc: write_json(w / "bad" / f"p_{n}.json", d), expect)
    case("solve-no-pose-no-preset", ["solve-contractions", "--out", "{w}/o.json"], None, "give a POSE.json")
    case("solve-pose-and-preset", ["solve-contractions", "{w}/keys.json", "--preset", "fist", "--out", "{w}/o.json"],
         None, "not a POSE.json and --preset")
    case("solve-pose-missing", ["solve-contractions", "{w}/nothing.json", "--out", "{w}/o.json"], None,
         "does not exist")

    # --- feature points (warp)
    warps = {
        "ruler-20px": (lambda d: d["ruler"].__setitem__("p1", [d["ruler"]["p0"][0] + 20, d["ruler"]["p0"][1]]),
                       "px apart"),
        "ruler-0.001mm": (lambda d: d["ruler"].__setitem__("distance_mm", 0.001), "no hand is"),
        "ruler-1e-9mm": (lambda d: d["ruler"].__setitem__("distance_mm", 1e-9), "no hand is"),
        "ruler-2000mm": (lambda d: d["ruler"].__setitem__("distance_mm", 2000), "no hand is"),
        "ruler-negative": (lambda d: d["ruler"].__setitem__("distance_mm", -200), "positive distance_mm"),
        "ruler-1e308mm": (lambda d: d["ruler"].__setitem__("distance_mm", 1e308), "positive distance_mm"),
        "ruler-same-clicks": (lambda d: d["ruler"].__setitem__("p1", d["ruler"]["p0"]), "two different clicks"),
        "ruler-missing": (lambda d: d.pop("ruler"), "lacks 'ruler'"),
        "ruler-words": (lambda d: d["ruler"].__setitem__("distance_mm", "twenty"), "expected a number"),
        "point-words": (lambda d: d["points"]["tip3"].__setitem__(0, "left"), "expected a number"),
        "point-outside": (lambda d: d["points"].__setitem__("tip3", [-50, 10]), "outside"),
        "point-unknown": (lambda d: d["points"].__setitem__("nose", [10, 10]), "unknown feature points"),
        "too-few-points": (lambda d: d.__setitem__("points", dict(list(d["points"].items())[:10])), "at least 16"),
        "image-size-zero": (lambda d: d.__setitem__("image_size", [0, 0]), "at least 1 pixel"),
        "points-a-list": (lambda d: d.__setitem__("points", [[1, 2]]), "expected an object"),
        "tip-swapped-with-mcp": (lambda d: d["points"].update(tip2=d["points"]["mcp2"], mcp2=d["points"]["tip2"]),
                                 "contradict"),
    }
    for name, (change, expect) in warps.items():
        case(f"warp-{name}", ["warp", f"{{w}}/bad/w_{name}.json", "--out", "{w}/o"],
             lambda w, n=name, c=change: points_with(w, f"w_{n}.json", c), expect)
    case("warp-points-missing", ["warp", "{w}/nothing.json", "--out", "{w}/o"], None, "does not exist")
    case("warp-photo-missing", ["warp", "{w}/points.json", "--photo", "{w}/nothing.png", "--out", "{w}/o"], None,
         "does not exist")
    case("warp-photo-not-an-image", ["warp", "{w}/points.json", "--photo", "{w}/keys.json", "--out", "{w}/o"])
    case("warp-photo-truncated-png", ["warp", "{w}/points.json", "--photo", "{w}/bad/cut.png", "--out", "{w}/o"],
         lambda w: (w / "bad" / "cut.png").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00"))

    # --- hands from measurements
    measurements = {
        "unknown-column": ({"handlength": 190, "shoesize": 44}, "shoesize"),
        "not-measured-on-a-hand": ({"stature": 1750}, "stature"),
        "words": ({"handlength": "long"}, "expected a number"),
        "negative": ({"handlength": -190}, "positive"),
        "centimetres-as-mm": ({"handlength": 19.0}, "beyond any hand"),
        "empty": ({}, "no measurements"),
        "a-list": ([190, 85], "expected an object"),
        "units-parsec": ({"units": "parsec", "handlength": 190}, "expected mm, cm or m"),
        "contradicting": ({"handlength": 235, "palmlength": 92}, "together"),
    }
    def measurements_file(w, name, doc):
        # the built-in model's measured modes are built (cached) first: a checkout's first use builds the model,
        # which is not the refusal's time (the zip and the wheel ship it)
        from anatomic_hand.backend.from_measurements import builtin_measured

        builtin_measured("right")
        write_json(w / "bad" / f"m_{name}.json", doc)

    for name, (doc, expect) in measurements.items():
        case(f"from-measurements-{name}", ["from-measurements", f"{{w}}/bad/m_{name}.json", "--out", "{w}/o"],
             lambda w, n=name, d=doc: measurements_file(w, n, d), expect)
    case("from-measurements-missing", ["from-measurements", "{w}/nothing.json", "--out", "{w}/o"], None,
         "does not exist")
    case("from-measurements-side-middle", ["from-measurements", "{w}/bad/m.json", "--side", "middle", "--out",
                                           "{w}/o"], lambda w: write_json(w / "bad" / "m.json", {"handlength": 190}))
    case("from-measurements-model-not-a-model", ["from-measurements", "{w}/bad/m.json", "--shape-model",
                                                 "{w}/keys.json", "--out", "{w}/o"],
         lambda w: write_json(w / "bad" / "m.json", {"handlength": 190}))

    # --- batches and Blender commands
    case("fit-batch-scans-missing", ["fit-batch", "{w}/nothing", "--out", "{w}/o"], None, "not a folder")
    case("fit-batch-no-scans", ["fit-batch", "{w}/bad/empty", "--out", "{w}/o"],
         lambda w: (w / "bad" / "empty").mkdir(parents=True, exist_ok=True), "no scans")
    case("fit-batch-no-landmarks", ["fit-batch", "{w}/ref", "--out", "{w}/o"], None, "has its landmark file")
    case("fit-batch-scheduler-unreachable", ["fit-batch", "{w}/scans", "--scheduler", "tcp://127.0.0.1:1",
                                             "--out", "{w}/o"], None, "cannot reach the dask scheduler")
    case("render-animation-no-source", ["render", "animation", "--out", "{w}/o"], None, "needs its source")
    case("render-resolution-words", ["render", "model", "--resolution", "big", "--out", "{w}/o"], None, "480x640")
    case("render-resolution-zero", ["render", "model", "--resolution", "0x0", "--out", "{w}/o"], None, "between 16")
    case("render-blend-missing", ["render", "blend", "{w}/nothing.blend", "--out", "{w}/o"], None, "does not exist")
    case("render-scan-not-a-fit", ["render", "scan", "{w}/ref", "--out", "{w}/o"], None, "not a fit folder")
    case("render-out-foreign", ["render", "model", "--out", "{w}/bad/theirs"], _foreign_folder, "did not write")
    case("render-days-of-work", ["render", "animation", "{w}/keys.json", "--step", "1", "--samples", "4096",
                                 "--resolution", "8192x8192", "--out", "{w}/o"], None, "hours on the CPU")
    case("blend-out-folder", ["blend", "--out", "{w}/ref"], None, "must end in")
    case("blend-out-dev-null", ["blend", "--out", "/dev/null"], None, "must end in")
    case("blend-out-foreign", ["blend", "--out", "{w}/bad/scene.blend"],
         lambda w: write(w / "bad" / "scene.blend", "an artist's scene"), "not written by")
    case("blend-reference-broken", ["blend", "--reference", "{w}/bad/parent-cycle", "--out", "{w}/o.blend"],
         refs["parent-cycle"][0], "cycle")
    return cases


def _fit_like_with_users_evaluation(w):
    import shutil

    d = w / "bad" / "fit2"
    if not d.is_dir():
        shutil.copytree(w / "fitlike", d)
        (d / "evaluation.json").write_text("my own notes")


def _linked_reference(w):
    """A reference folder of ours whose bones/ is a link to a folder of the user's elsewhere."""
    import shutil

    d, theirs = w / "bad" / "linked", w / "bad" / "their_bones"
    if not d.is_dir():
        shutil.copytree(w / "ref", d)
        shutil.rmtree(d / "bones")
        theirs.mkdir()
        (theirs / "capitate.R.ply").write_text("mine")
        (d / "bones").symlink_to(theirs)


def _left_scan(w):
    from anatomic_hand.backend import cli

    if not (w / "left").is_dir():
        cli.run_command(["synth", "--count", 1, "--side", "left", "--pose", "random", "--seed", 5, "--out", w / "left"])


def _inconsistent_weights(d):
    from anatomic_hand.backend import io

    W, names = io.read_weights(d / "weights.npz")
    save_npz(d / "weights.npz", data=W.data, indices=W.indices + 1000, indptr=W.indptr, shape=np.array(W.shape),
             bones=np.array(names))


def _mirrored_mean(w):
    from anatomic_hand.backend import io
    from anatomic_hand.backend.skeleton import MIRROR

    m = io.read_model(w / "model.npz")
    io.write_ply(w / "bad" / "left.ply", m.mean @ MIRROR, m.faces[:, ::-1])


def _moved_mean(w):
    from anatomic_hand.backend import io

    m = io.read_model(w / "model.npz")
    io.write_ply(w / "bad" / "far.ply", m.mean + [400.0, 0.0, 0.0], m.faces)


def _fit_with_bad_observed(w):
    import shutil

    from anatomic_hand.backend import io

    d = w / "bad" / "fit"
    shutil.copytree(w / "fitlike", d)
    sv, sf = io.read_mesh(w / "skin.ply")
    io.write_ply(d / "registered.ply", sv, sf)
    io.write_npz(d / "observed.npz", observed=np.ones(5, bool))


CASES = _cases()


def test_the_corpus_is_large():
    assert len(CASES) >= 150


@pytest.mark.parametrize("argv, setup, expect", CASES)
def test_bad_input_is_refused_cleanly(ws, argv, setup, expect, capsys):
    if argv and argv[0] in ("render", "blend"):
        pytest.importorskip("bpy")
    if setup is not None:
        setup(ws)
    argv = [a.replace("{w}", str(ws)) for a in argv]
    inputs = [Path(a) for a in argv if a.startswith(str(ws)) and Path(a).exists()]
    before = snapshot(ws)
    rc, out, err, seconds = run_in_process(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2, f"exit {rc}; stderr: {err}"
    assert len(lines) == 1 and lines[0].startswith("anatomic-hand"), err
    assert "Traceback" not in err and "internal error" not in err
    if expect:
        assert expect in err, err
    assert snapshot(ws) == before, "the command left, removed or changed files"
    assert all(p.exists() for p in inputs)
    assert seconds < FAST_S, f"refused only after {seconds:.1f} s"


# ------------------------------------------------------------------------------------------------ data loss
def cli(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "anatomic_hand.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, **kw)


def test_an_existing_folder_of_the_users_is_never_emptied(ws, tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.txt").write_text("x")
    r = cli("warp", ws / "points.json", "--out", d)
    assert r.returncode == 2 and "did not write" in r.stderr and "Traceback" not in r.stderr
    assert (d / "thesis.txt").read_text() == "x" and sorted(os.listdir(d)) == ["thesis.txt"]
    # the current folder, named as "."
    r = cli("warp", ws / "points.json", "--out", ".", cwd=d)
    assert r.returncode == 2 and "Traceback" not in r.stderr and sorted(os.listdir(d)) == ["thesis.txt"]
    # --overwrite writes the command's files beside the user's, and replaces only its own
    r = cli("warp", ws / "points.json", "--out", d, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert (d / "thesis.txt").read_text() == "x" and (d / "skin.ply").is_file() and (d / "bones").is_dir()
    assert not [p for p in os.listdir(d) if p.endswith(".partial")]


def test_a_folder_the_tool_wrote_is_replaced_whole_without_stale_files(tmp_path):
    out = tmp_path / "r"
    assert cli("reference", "--out", out).returncode == 0
    (out / "notes.txt").write_text("mine")
    assert any(p.name.endswith(".R.ply") for p in (out / "bones").iterdir())
    r = cli("reference", "--side", "left", "--out", out)
    assert r.returncode == 0, r.stderr
    names = [p.name for p in (out / "bones").iterdir()]
    assert names and all(n.endswith(".L.ply") for n in names), names       # no stale .R bone meshes
    assert (out / "notes.txt").read_text() == "mine"                        # the user's file stays
    mode = (out / "skin.ply").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == 0o777 & ~umask and mode == 0o666 & ~umask


def test_output_files_the_tool_did_not_write_are_kept(ws, tmp_path):
    theirs = tmp_path / "contractions.json"
    theirs.write_text('{"mine": true}')
    r = cli("solve-contractions", "--preset", "rest", "--out", theirs)
    assert r.returncode == 2 and "not written by" in r.stderr and theirs.read_text() == '{"mine": true}'
    ours = tmp_path / "c.json"
    assert cli("solve-contractions", "--preset", "rest", "--out", ours).returncode == 0
    assert cli("solve-contractions", "--preset", "rest", "--out", ours).returncode == 0   # its own: replaced


def _as_from_a_shell():
    """In a command's child process before it starts: SIGINT, SIGTERM and SIGHUP at their defaults and not
    blocked, as a user's shell starts it (a test worker's own handling would be inherited otherwise, and a suite
    run under ``nohup`` passes SIGHUP on ignored, which the command then rightly keeps ignoring)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGHUP})


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["INT", "TERM", "HUP"])
def test_a_stopped_command_leaves_nothing_partial(ws, tmp_path, sig):
    out = tmp_path / "many"
    p = subprocess.Popen([sys.executable, "-m", "anatomic_hand.cli", "model-sample", str(ws / "model.npz"), "--count",
                          "10000", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_as_from_a_shell)
    # stopped while it writes: once its hidden folder holds a few hands (a fixed wait after the folder appears
    # let the whole batch finish on a quiet machine first)
    t0 = time.time()
    seen = 0
    while time.time() < t0 + 60 and seen < 20:
        time.sleep(0.02)
        seen = sum(len(list(d.iterdir())) for d in tmp_path.glob(".many.*"))
    try:        # what the child does with the signal, for the message if it is not stopped
        disposition = [ln for ln in Path(f"/proc/{p.pid}/status").read_text().splitlines() if ln.startswith("Sig")]
    except OSError as e:
        disposition = [str(e)]
    p.send_signal(sig)
    stdout, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, (f"exit {p.returncode} after {time.time() - t0:.1f} s, {seen} hands seen "
                                       f"when signalled, {disposition}; stdout {stdout[-300:]!r}; stderr {err!r}")
    assert "nothing partial was left" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == [], os.listdir(tmp_path)


def test_a_stop_that_library_code_swallows_still_publishes_nothing(tmp_path):
    """A signal's exception can be caught on its way up by code that catches everything around a call
    (numpy's C wrapper of npy_ctypes_check, reached from trimesh's PLY writer, clears it): the stop is
    recorded, no writer moves its output into place after it, and the command ends with its status. A
    command after it in the same process starts afresh; a held block finishes before the stop."""
    script = f"""
import os, signal, sys, time
from pathlib import Path
from anatomic_hand.backend import io, outputs
from anatomic_hand.backend import stops
from anatomic_hand.backend.stops import Stopped
stops.install()
try:                                  # library code that swallows everything
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(1)
except BaseException:
    pass
base = Path({str(tmp_path)!r})
def folder():
    with outputs.output_folder(base / "f", "x") as tmp:
        (tmp / "b").write_text("b")
for write in (lambda: io.write_json(base / "a.json", {{}}), folder):
    try:
        write()
        print("written")
    except Stopped as e:
        print("stopped", e.signum)
from anatomic_hand.backend import cli               # a command after it, in the same process, starts afresh
print("exit", cli.main(["solve-contractions", "--preset", "rest", "--out", str(base / "c.json")]))
import argparse                                     # a command that swallows its stop still ends stopped
ap = argparse.ArgumentParser()
def swallowing(args):
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)
    except BaseException:
        pass
def broken(args):                                   # ... and one whose swallowed stop broke a half-done import
    swallowing(args)
    raise AttributeError("module 'trimesh' has no attribute 'exchange'")
sub = ap.add_subparsers(dest="command")
sub.add_parser("swallow").set_defaults(func=swallowing)
sub.add_parser("broken").set_defaults(func=broken)
print("exit", cli.main(["swallow"], ap))
print("exit", cli.main(["broken"], ap))
stops.install()                                     # a held block finishes; the stop comes after it
try:
    with stops.held():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.5)
        print("held")
except Stopped:
    print("after")
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                       preexec_fn=_as_from_a_shell)
    assert r.returncode == 0 and r.stdout.split()[:4] == ["stopped", str(int(signal.SIGTERM))] * 2, r
    stopped = str(128 + signal.SIGTERM)
    assert r.stdout.split()[-8:] == ["exit", "0", "exit", stopped, "exit", stopped, "held", "after"], r
    assert "internal error" not in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["c.json"]


def test_a_command_run_in_process_from_a_worker_thread_runs(tmp_path):
    """Only the main thread may set signal handlers: a caller that runs a command in its own worker thread
    gets the command's result, not "signal only works in main thread", and its handlers stay its own; the
    main thread's record of stops is its command's: the worker's command neither raises it nor clears it."""
    import threading

    from anatomic_hand import cli as anatomic_cli
    from anatomic_hand.backend import stops

    before = {s: signal.getsignal(s) for s in stops.SIGNALS}
    result = {}
    stops._received.append(signal.SIGTERM)       # a stop the main thread's command has on record

    def run():
        try:
            result["rc"] = anatomic_cli.main(["solve-contractions", "--preset", "rest", "--out",
                                              str(tmp_path / "c.json")])
        except BaseException as e:       # noqa: BLE001 (what the caller's thread would have died of)
            result["error"] = repr(e)

    try:
        worker = threading.Thread(target=run)
        worker.start()
        worker.join(120)
        assert stops.received() == signal.SIGTERM
    finally:
        stops._received.clear()
    assert result == {"rc": 0} and json.loads((tmp_path / "c.json").read_text())
    assert {s: signal.getsignal(s) for s in before} == before


@pytest.mark.slow
def test_a_command_started_with_sighup_ignored_keeps_ignoring_it(ws, tmp_path):
    """``nohup anatomic-hand ...`` survives the terminal closing."""
    def ignoring_hup():
        _as_from_a_shell()
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    out = tmp_path / "some"
    p = subprocess.Popen([sys.executable, "-m", "anatomic_hand.cli", "model-sample", str(ws / "model.npz"), "--count",
                          "300", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=ignoring_hup)
    t0 = time.time()
    while time.time() < t0 + 60 and sum(len(list(d.iterdir())) for d in tmp_path.glob(".some.*")) < 5:
        time.sleep(0.02)
    assert p.poll() is None           # signalled while it writes
    p.send_signal(signal.SIGHUP)
    stdout, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert len(list(out.glob("hand_*.ply"))) == 300


def test_a_killed_runs_temporary_folder_goes_with_the_next_run(ws, tmp_path):
    from anatomic_hand.backend import outputs

    dead = tmp_path / f".r.{outputs._host()}.999999999.abcd.partial"       # no process has that id
    dead.mkdir()
    (dead / "skin.ply").write_text("half")
    r = cli("reference", "--out", tmp_path / "r")
    assert r.returncode == 0 and sorted(os.listdir(tmp_path)) == ["r"]


def test_a_long_folder_name_is_fine(tmp_path):
    out = tmp_path / ("a" * 250)
    r = cli("solve-contractions", "--preset", "rest", "--out", tmp_path / "c.json")
    assert r.returncode == 0
    r = cli("reference", "--out", out)
    assert r.returncode == 0, r.stderr
    assert (out / "skin.ply").is_file()


@pytest.mark.slow
def test_a_batch_with_failed_scans_exits_non_zero(ws, tmp_path):
    import shutil

    scans = tmp_path / "scans"
    scans.mkdir()
    (scans / "broken.ply").write_text("no mesh")
    shutil.copy(ws / "scans" / "scan_000.landmarks.json", scans / "broken.landmarks.json")
    r = cli("fit-batch", scans, "--out", tmp_path / "fits", "--workers", 1)
    assert r.returncode == 2 and "1 of 1 scans failed" in r.stderr and "Traceback" not in r.stderr
    assert json.loads((tmp_path / "fits" / "failures.json").read_text())[0]["scan"].endswith("broken.ply")


@pytest.mark.blender
def test_blender_leaves_no_backup_or_temporary_files(tmp_path):
    pytest.importorskip("bpy")
    out = tmp_path / "hand.blend"
    assert cli("blend", "--out", out, "--no-bones").returncode == 0
    r = cli("blend", "--out", out, "--no-bones")           # a .blend may hold an artist's work: not replaced ...
    assert r.returncode == 2 and "--overwrite" in r.stderr
    r = cli("blend", "--out", out, "--no-bones", "--overwrite")                    # ... unless asked
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["hand.blend"]


def test_a_rerun_keeps_what_the_user_added_or_edited(tmp_path):
    from anatomic_hand.backend import outputs

    out = tmp_path / "o"
    with outputs.output_folder(out, "synth") as tmp:
        (tmp / "a.txt").write_text("run 1")
        (tmp / "old.txt").write_text("run 1")
    (out / "b.txt").write_text("user data")          # a name the next run writes too
    with pytest.raises(outputs.OutputError, match="b.txt"):
        with outputs.output_folder(out, "synth") as tmp:
            (tmp / "a.txt").write_text("run 2")
            (tmp / "b.txt").write_text("run 2")
    assert (out / "b.txt").read_text() == "user data" and (out / "a.txt").read_text() == "run 1"
    (out / "b.txt").unlink()
    time.sleep(0.01)
    (out / "old.txt").write_text("edited by the user")   # the tool's file, changed since: the user's now
    with outputs.output_folder(out, "synth") as tmp:
        (tmp / "a.txt").write_text("run 2")
    assert (out / "a.txt").read_text() == "run 2" and (out / "old.txt").read_text() == "edited by the user"
    assert not [p for p in os.listdir(tmp_path / "o") if p.endswith(".partial")]


def test_rigs_own_skeleton_units_are_read_back(ws, tmp_path):
    """rig writes units like "1000 mm" for a mesh in metres; weights reads its skeleton.json back."""
    from anatomic_hand.backend import io

    v, f = io.read_mesh(ws / "skin.ply")
    doc = json.loads((ws / "skeleton.json").read_text())
    for bone in doc["bones"].values():
        bone["head"] = (np.array(bone["head"]) / 1000).tolist()
        bone["tail"] = (np.array(bone["tail"]) / 1000).tolist()
    doc["units"] = "1000 mm"
    write_json(tmp_path / "sk.json", doc)
    names, parents, heads, _ = io.read_skeleton_segments(tmp_path / "sk.json")
    assert np.allclose(heads, np.array([b["head"] for b in doc["bones"].values()]) * 1000)


def test_elastic_only_fits_check_the_side_too(ws, capsys):
    _left_scan(ws)
    rc, _, err, seconds = run_in_process(["fit", ws / "left" / "scan_000.ply", "--landmarks",
                                          ws / "left" / "scan_000.landmarks.json", "--side", "right",
                                          "--elastic-only", "--out", ws / "o"], capsys)
    assert rc == 2 and "pass --side left" in err and not (ws / "o").exists()
