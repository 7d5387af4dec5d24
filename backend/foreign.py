"""Hands of another family for evaluation: the shared MakeHuman hand posed by its own skeleton and skin
weights, and scanned (issue 20's yardstick: ``tools/eval_foreign.py``, ``make eval``, a small version in the
tests).

Every registration figure measured on :mod:`.synth`'s scans comes from our own reference: the same surface
family, the same landmark definitions, the same skinning. Here the subject is an artist's mesh we did not make
(``../shared/data/makehuman_hand``, CC0): its own 21 landmarks (placed by ANATOMY.md's definitions on its own
skeleton) are the truth, carried to every pose by its own skin weights, as surface points (barycentric on the
mesh). Its joint centres are an artist's, good to a few millimetres, so the clean signals are the fingertips
and the surface.

Poses (:func:`random_angles`): "ordinary" ranges, uniform per joint, below the anatomical limits (the sources
of those limits are in :mod:`.anatomy.tables`; these sub-ranges are this evaluation's choice, "design"): finger
MCP flexion 0-60, PIP 0-70, DIP 0-40 degrees, MCP sideways +-8; the thumb's CMC 0-25 toward the palm, MCP 0-35,
IP 0-45; the wrist's flexion -30 ... 30 and deviation -10 ... 15. A finger flexes about the axis across it and
parallel to the palm (toward the palm), sideways about the palm's normal; the thumb bends toward the palm's
centre. :func:`turns` makes the bones' world rotations, :func:`.photo.pose_bones` poses the mesh by them.

Scanner (:func:`scan_mesh`), as :func:`.synth.simulate_scan` does for our own hands but for any mesh: each
triangle split into quads (until the mesh is finer than the scan) and the mesh decimated to a new
triangulation of about 40,000 vertices, the forearm
cut at a random distance from the wrist, a few random patches missing, noise along the normals, a few stray
triangles, a new vertex order.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import geometry, io, naming, photo
from .synth import finish_scan
from .rotations import axis_angle

# ordinary poses, degrees (design: within the anatomical ranges of .anatomy.tables)
FINGER_RANGES = {"mcp": (0.0, 60.0), "pip": (0.0, 70.0), "dip": (0.0, 40.0), "sideways": (-8.0, 8.0)}
THUMB_RANGES = {"cmc": (0.0, 25.0), "mcp": (0.0, 35.0), "ip": (0.0, 45.0)}
WRIST_RANGES = {"flexion": (-30.0, 30.0), "deviation": (-10.0, 15.0)}
SCAN_VERTICES = 40000          # the scanner's triangulation, about
CUT_FROM_WRIST_MM = (90.0, 200.0)   # where the forearm is cut, along the arm from the wrist (random)
INIT_NOISE_MM = 2.0            # annotation noise of the three initialisation landmarks (as synth's)


@dataclass(frozen=True, eq=False)
class ForeignHand:
    """A rigged hand of another family: mesh (mm), skin ``weights (n, B)`` dense rows summing to 1, skeleton
    ``heads``/``tails (B, 3)``, ``parents (B,)``, ``chains`` digit -> bone indices from the metacarpal
    outward, the ``wrist`` bone (its head the wrist's centre) and its landmarks as surface points (``landmark_faces``,
    ``landmark_bary``: where each lies on the rest mesh)."""

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    parents: np.ndarray
    chains: dict
    wrist: int
    landmark_names: tuple
    landmark_faces: np.ndarray
    landmark_bary: np.ndarray

    def joints(self, heads=None, tails=None) -> photo.HandJoints:
        return photo.hand_joints(self.heads if heads is None else heads, self.tails if tails is None else tails,
                                 self.chains, self.wrist)

    def landmarks_on(self, vertices) -> dict:
        """The landmarks on the mesh posed as ``vertices`` (same topology)."""
        pts = geometry.points_on(np.asarray(vertices, float), self.faces, self.landmark_faces, self.landmark_bary)
        return dict(zip(self.landmark_names, pts))

    def joint_centres(self, heads, tails) -> dict:
        """The joints of ``joints.json`` (wrist, mcp1-5, ip1, pip2-5, dip2-5) of the posed skeleton."""
        J = self.joints(heads, tails)
        out = {naming.WRIST: J.wrist}
        for d in naming.DIGITS:
            out[naming.mcp(d)] = J.digits[d][0]
        out[naming.THUMB_IP] = J.digits[1][1]
        for d in naming.FINGERS:
            out[naming.pip(d)] = J.digits[d][1]
            out[naming.dip(d)] = J.digits[d][2]
        return out


def makehuman(folder) -> ForeignHand | None:
    """The shared MakeHuman hand of ``folder`` (its README's files) as a :class:`ForeignHand`, or None when the
    folder lacks it."""
    folder = Path(folder)
    if not (folder / "right_hand_mm.ply").is_file():
        return None
    v, f = io.read_mesh(folder / "right_hand_mm.ply")
    names, parents, heads, tails = io.read_skeleton_segments(folder / "right_arm_skeleton.json")
    weights = photo.weights_from_groups(io.read_json(folder / "right_hand_weights.json")["weights"], names, len(v))
    index = {n: i for i, n in enumerate(names)}
    chains = {d: tuple(index[b + ".R"] for b in c) for d, c in photo.MAKEHUMAN_CHAINS.items()}
    given = io.read_landmarks(folder / "right_hand_landmarks.json")
    lm_names = tuple(sorted(given))
    _, _, fid, bary = geometry.MeshQuery(v, f).closest(np.array([given[k] for k in lm_names]))
    return ForeignHand(v, f, weights, heads, tails, np.asarray(parents), chains, index[photo.MAKEHUMAN_WRIST + ".R"],
                       lm_names, fid, bary)


def _unit(v):
    return v / np.linalg.norm(v)


def random_angles(rng) -> dict:
    """One ordinary pose (module docstring), degrees: ``{(digit, joint): angle}`` and ``("wrist", dof)``."""
    out = {("wrist", k): rng.uniform(*r) for k, r in WRIST_RANGES.items()}
    for d in naming.FINGERS:
        for k, r in FINGER_RANGES.items():
            out[(d, k)] = rng.uniform(*r)
    for k, r in THUMB_RANGES.items():
        out[(1, k)] = rng.uniform(*r)
    return out


def turns(hand: ForeignHand, angles: dict) -> dict:
    """World rotations of the bones (:func:`.photo.pose_bones`' ``turns``) for joint angles in degrees
    (:func:`random_angles`' keys; missing ones are 0). Each joint turns about its axis as posed by the joints
    above it: a bone's world rotation is its parent's times its own local turn."""
    J = hand.joints()
    dorsal = photo.palm_normal(J)
    palmar = -dorsal
    centre = np.mean([J.mcp(d) for d in naming.FINGERS] + [J.wrist], axis=0)
    along = _unit(J.mcp(3) - J.wrist)
    deg = lambda key: np.radians(angles.get(key, 0.0))  # noqa: E731 - a short lookup
    local = {}                                             # bone -> its own turn, in the rest frame
    local[hand.wrist] = axis_angle(_unit(np.cross(along, palmar)), deg(("wrist", "flexion"))) @ axis_angle(
        dorsal, deg(("wrist", "deviation")))
    for d, chain in hand.chains.items():
        if d == 1:
            joints = dict(zip(chain, ("cmc", "mcp", "ip")))
        else:
            joints = dict(zip(chain[1:], ("mcp", "pip", "dip")))
        for b, joint in joints.items():
            direction = _unit(hand.tails[b] - hand.heads[b])
            if d == 1:
                toward = centre - hand.heads[b]
                toward = _unit(toward - (toward @ direction) * direction)
                R = axis_angle(_unit(np.cross(direction, toward)), deg((d, joint)))
            else:
                R = axis_angle(_unit(np.cross(direction, palmar)), deg((d, joint)))
                if joint == "mcp":
                    R = R @ axis_angle(dorsal, deg((d, "sideways")))
            local[b] = R
    # world turns for pose_bones: R_world(b) = R_world(parent) local(b), applied as turn(b) @ R_world(parent)
    world = {}
    out = {}

    def world_of(b):
        if b in world:
            return world[b]
        p = hand.parents[b]
        parent = world_of(p) if p >= 0 else np.eye(3)
        world[b] = parent @ local.get(b, np.eye(3))
        if b in local:
            out[b] = world[b] @ parent.T
        return world[b]

    for b in range(len(hand.heads)):
        world_of(b)
    return out


def posed(hand: ForeignHand, angles: dict):
    """``(vertices, heads, tails)`` of the hand posed by its own weights at joint angles (degrees)."""
    return photo.pose_bones(hand.vertices, hand.weights, hand.heads, hand.tails, hand.parents, turns(hand, angles))


def scan_mesh(vertices, faces, wrist, elbow, rng, noise_mm=0.2, holes=True, outliers=20, target=SCAN_VERTICES,
              cut_mm=None):
    """A simulated scan of any hand mesh (module docstring): ``(vertices, faces)``. ``wrist``/``elbow``: points
    on the arm's axis; the arm is cut ``cut_mm`` (random in :data:`CUT_FROM_WRIST_MM`) from the wrist."""
    import fast_simplification

    sv, sf = np.asarray(vertices, float), np.asarray(faces, np.int64)
    while len(sf) < 3 * int(target):                    # finer than the scan, so decimation picks new vertices
        sv, sf = geometry.subdivide_to_quads(sv, sf)
    dv, df = fast_simplification.simplify(sv, sf.astype(np.int32), target_count=2 * int(target))
    dv, df = dv.astype(float), df.astype(np.int64)
    axis = _unit(np.asarray(elbow, float) - np.asarray(wrist, float))
    cut = rng.uniform(*CUT_FROM_WRIST_MM) if cut_mm is None else float(cut_mm)
    centres = dv[df].mean(axis=1)
    keep = (centres - wrist) @ axis < cut
    if holes:
        for _ in range(int(rng.integers(2, 6))):
            c = centres[rng.integers(len(df))]
            keep &= np.linalg.norm(centres - c, axis=1) > rng.uniform(4.0, 9.0)
    return finish_scan(dv, df[keep], rng, noise_mm, outliers)


@dataclass(frozen=True)
class _Truth:
    posed_vertices: np.ndarray
    faces: np.ndarray


def write_scans(hand: ForeignHand, folder, count, rng, rest=True, noise_mm=0.2) -> list:
    """Simulated scans of the hand in ``folder`` in :mod:`.synth`'s layout (``STEM.ply``, ``STEM.landmarks.json``
    with the three initialisation landmarks and annotation noise, ``STEM.truth.json`` with all its landmarks and
    joints, ``STEM.truth.ply`` the noise-free posed surface): ``rest_pose`` first when ``rest``, then ``count``
    random ordinary poses ``pose_000`` ... Returns the stems."""
    from .anatomy.tables import INIT_LANDMARKS

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    elbow_bone = hand.parents[hand.wrist]
    jobs = ([("rest_pose", {})] if rest else []) + [(f"pose_{k:03d}", random_angles(rng)) for k in range(count)]
    stems = []
    for stem, angles in jobs:
        v, heads, tails = posed(hand, angles)
        sv, sf = scan_mesh(v, hand.faces, heads[hand.wrist], heads[elbow_bone], rng, noise_mm=noise_mm)
        lms = hand.landmarks_on(v)
        init = {k: lms[k] + rng.normal(0.0, INIT_NOISE_MM / np.sqrt(3), 3) for k in INIT_LANDMARKS if k in lms}
        truth = {"units": "mm", "scan": {"has_elbow": False},
                 "landmarks": {k: np.round(p, 6).tolist() for k, p in lms.items()},
                 "joints": {k: np.round(p, 6).tolist() for k, p in hand.joint_centres(heads, tails).items()},
                 "params": {"family": "makehuman", "angles_deg": {f"{a}:{b}": round(float(x), 3)
                                                                  for (a, b), x in angles.items()}}}
        io.write_synthetic_scan(folder / stem, _Scan(sv, sf, init), truth, _Truth(v, hand.faces))
        stems.append(folder / stem)
    return stems


@dataclass(frozen=True)
class _Scan:
    vertices: np.ndarray
    faces: np.ndarray
    landmarks: dict
