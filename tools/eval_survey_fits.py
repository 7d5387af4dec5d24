"""Fits of hands proportioned like real people (issue 21's foreign family) beside our own family's.

Survey people: independent draws from ANSUR II's distribution (``population.draw_person``; not moment-matched,
so a few hands carry chance), each solved onto the reference
(``population.subject_scales``: the reference's scaling groups set so that ``measure`` reads that person's six
columns), with the individual surface variation; our own family: ``synth.make_subject``. Both are in the
reference's topology, so their joints are known. Each hand is rigged without landmarks
(``rigging.fit_skeleton``) at rest, in the Fist and spread, and registered from a scan in a random pose
(``synth.simulate_scan``: 0.2 mm noise, holes; the fit with its three initialisation landmarks, as
``anatomic-hand fit``). Prints a line a hand and fit (mean joint-centre error, mm; landmarks for the scans),
then per family the means.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_survey_fits.py [--people 6] [--seed 21] [--workers 2]
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

RIG_POSES = ("rest", "fist", "spread")


def subject(ref, family: str, k: int, seed: int):
    """Hand ``k`` of a family: a :class:`~anatomic_hand.backend.synth.Subject` in the rest pose at the origin."""
    from anatomic_hand.backend import kinematics, population, synth

    rng = np.random.default_rng([seed, k, family == "survey"])
    if family == "own":
        person = synth.make_subject(ref, rng, pose="rest")
        return synth.repose(ref, person, np.zeros(ref.skeleton.n_dofs), root_rotation=np.zeros(3)), rng
    person = population.draw_person(rng)
    rest = ref.skin_vertices + synth.surface_variation(ref, rng)
    scales = population.subject_scales(ref, person, rng, rest=rest, solver=population.solver_for(ref))
    skel = ref.skeleton
    pose = kinematics.Pose(angles=np.zeros(skel.n_dofs), root_rotation=np.zeros(3), root_translation=np.zeros(3),
                           scales=kinematics.bone_scales(skel, scales.groups), global_scale=scales.global_scale)
    blank = synth.Subject(sex=person.sex, pose=pose, group_scales=scales.groups, rest_vertices=rest,
                          posed_vertices=None, faces=ref.skin_faces, landmarks={}, joints={})
    return synth.repose(ref, blank, pose.angles), rng


def one_hand(args) -> list:
    """Every fit of one hand: ``[(family, fit, joints mm, landmarks mm or None), ...]``."""
    family, k, seed = args
    from anatomic_hand.backend import controls, rigging, synth
    from anatomic_hand.backend.anatomy.reference import reference
    from anatomic_hand.backend.registration import fit

    ref = reference("right")
    skel = ref.skeleton
    person, rng = subject(ref, family, k, seed)
    out = []
    for name in RIG_POSES:
        posed = synth.repose(ref, person, controls.pose_angles(skel, name))
        rigged = rigging.fit_skeleton(posed.posed_vertices, posed.faces, side="right").skeleton
        err = [np.linalg.norm(rigged.heads[b] - posed.joints[j]) for j, b in ref.joint_bones().items() if j != "elbow"]
        out.append((family, f"rig {name}", float(np.mean(err)), None))
    angles = synth.sample_hand_pose(ref, rng, "random", person.pose.scales, person.pose.global_scale)
    posed = synth.repose(ref, person, angles, root_rotation=synth.random_rotation(rng, 0.6))
    scan = synth.simulate_scan(ref, posed, rng, holes=True, noise_mm=0.2)
    res = fit(ref, scan.vertices, scan.faces, scan.landmarks)
    seen = [j for j in posed.joints if j != "elbow" or scan.has_elbow]
    marks = [m for m in posed.landmarks if m != "elbow_pit" or scan.has_elbow]
    out.append((family, "scan random pose", float(np.mean([np.linalg.norm(res.joints[j] - posed.joints[j])
                                                            for j in seen])),
                float(np.mean([np.linalg.norm(res.landmarks[m] - posed.landmarks[m]) for m in marks]))))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--people", type=int, default=6, help="hands per family")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    jobs = [(family, k, args.seed) for k in range(args.people) for family in ("survey", "own")]
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for (family, k, _), got in zip(jobs, pool.map(one_hand, jobs)):
            for fam, what, joints, marks in got:
                rows.append((fam, what, joints, marks))
                extra = f", landmarks {marks:.2f}" if marks is not None else ""
                print(f"{fam:6s} {k:2d} {what:18s} joints {joints:.2f} mm{extra}", flush=True)
    print("\nfamily  " + "  ".join(f"{w:>18s}" for w in [f"rig {p}" for p in RIG_POSES]) + "  scan joints / marks")
    for fam in ("survey", "own"):
        cells = []
        for what in [f"rig {p}" for p in RIG_POSES]:
            v = [j for f, w, j, _ in rows if f == fam and w == what]
            cells.append(f"{np.mean(v):.2f} (max {np.max(v):.2f})")
        j = [j for f, w, j, _ in rows if f == fam and w == "scan random pose"]
        m = [m for f, w, _, m in rows if f == fam and w == "scan random pose"]
        cells.append(f"{np.mean(j):.2f} / {np.mean(m):.2f} (max {np.max(j):.2f} / {np.max(m):.2f})")
        print(f"{fam:7s} " + "  ".join(f"{c:>18s}" for c in cells[:-1]) + "  " + cells[-1])


if __name__ == "__main__":
    main()
