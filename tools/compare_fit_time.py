"""Fit times of this tree against another, fit after fit in one process (prints figures, asserts nothing).

    OPENBLAS_NUM_THREADS=1 taskset -c 0 .venv/bin/python tools/compare_fit_time.py --base ../old SCAN.ply ...

``--base`` is the root of another checkout of this repository (``git worktree add ../old d20eab2``, or
``git archive d20eab2 | tar -x -C ../old``). Both trees are imported side by side under names of their own,
and each scan (with its ``.landmarks.json``) is fitted by both in turn, the order swapped every round. This
machine's speed moves by 10-25% from one minute to the next, so two trees compare only fit by fit like this,
never run against run. The reference hand is built once per tree (cached under ANATOMIC_HAND_CACHE).
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def load_tree(folder: Path, root: Path, name: str):
    """The tree at ``root`` imported as package ``name`` (a link named so in ``folder``, on sys.path)."""
    (folder / name).symlink_to(root.resolve(), target_is_directory=True)
    fit = importlib.import_module(name + ".backend.registration.fit")
    reference = importlib.import_module(name + ".backend.anatomy.reference").reference("right")
    reference.binding, reference.dominant_bones()          # built (or read from the cache) before any timing
    return fit, reference


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scans", nargs="+", help="scan meshes, each with STEM.landmarks.json beside it")
    ap.add_argument("--base", required=True, help="root of the other checkout")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="compare_fit_time_") as links:
        sys.path.insert(0, links)
        trees = {"base": load_tree(Path(links), Path(args.base), "tree_base"),
                 "this": load_tree(Path(links), ROOT, "tree_this")}
        compare(trees, args)
    return 0


def compare(trees: dict, args) -> None:
    """Fit every scan with both trees in turn, the order swapped each round; print the times."""
    from anatomic_hand.backend import io

    scans = {}
    for s in args.scans:
        p = Path(s)
        marks = json.loads(p.with_suffix(".landmarks.json").read_text())["landmarks"]
        scans[p.stem] = (*io.read_mesh(p), {k: np.array(x, float) for k, x in marks.items()})
    times = {(t, s): [] for t in trees for s in scans}
    cpu = {(t, s): [] for t in trees for s in scans}          # this process's processor time
    for r in range(args.rounds):
        for stem, (v, f, marks) in scans.items():
            skins = {}
            for t in (("base", "this") if r % 2 == 0 else ("this", "base")):
                fit, ref = trees[t]
                t0, c0 = time.perf_counter(), time.process_time()
                skins[t] = fit.fit(ref, v, f, marks).registered
                times[t, stem].append(time.perf_counter() - t0)
                cpu[t, stem].append(time.process_time() - c0)
            moved = np.linalg.norm(skins["this"] - skins["base"], axis=1)
            print(f"round {r}: {stem} ({len(v)} vertices): base {times['base', stem][-1]:.2f} s, this "
                  f"{times['this', stem][-1]:.2f} s; registered skins apart by {moved.mean():.2g} mm on average, "
                  f"{moved.max():.2g} at most", flush=True)
    for stem in scans:
        b, n = np.array(times["base", stem]), np.array(times["this", stem])
        print(f"{stem}: base median {np.median(b):.2f} s, this {np.median(n):.2f} s; ratio of the sums "
              f"{n.sum() / b.sum():.3f}, round by round {np.round(n / b, 3).tolist()}; processor time: base "
              f"median {np.median(cpu['base', stem]):.2f} s, this {np.median(cpu['this', stem]):.2f} s")


if __name__ == "__main__":
    sys.exit(main())
