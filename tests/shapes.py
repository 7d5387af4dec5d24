"""Meshes and mesh measures only the tests need: rings for loose-part tests, rods, edge lengths, and the
rigging family (posed hands with known joints, cut, turned, mirrored, coarse or dense, wearing loose shells;
tests/test_rigging.py and tools/eval_rigging.py)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from anatomic_hand.backend import geometry, naming
from anatomic_hand.backend.rotations import axis_angle


def torus(centre, axis, major, minor, n_major=24, n_minor=10):
    """A closed torus (a ring) around ``axis`` through ``centre``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0, 0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(axis, [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    phi, theta = 2 * np.pi * i / n_major, 2 * np.pi * j / n_minor
    radial = np.cos(phi)[..., None] * u + np.sin(phi)[..., None] * w
    pts = (np.asarray(centre, float) + (major + minor * np.cos(theta))[..., None] * radial
           + (minor * np.sin(theta))[..., None] * axis)
    idx = (i * n_minor + j)
    i1 = ((i + 1) % n_major) * n_minor + j
    j1 = i * n_minor + (j + 1) % n_minor
    ij1 = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    faces = np.concatenate([np.stack([idx, i1, ij1], -1).reshape(-1, 3), np.stack([idx, ij1, j1], -1).reshape(-1, 3)])
    return pts.reshape(-1, 3), faces


def rod(length, radius, step=2.0, n_around=24):
    """A closed rod with hemispherical ends (a capsule) along z, rings every ``step`` mm (no long edges)."""
    half = length / 2
    z = np.arange(-half - radius, half + radius + step / 2, step)[1:-1]
    r = np.where(np.abs(z) <= half, radius, np.sqrt(np.maximum(radius ** 2 - (np.abs(z) - half) ** 2, 0.0)))
    phi = 2 * np.pi * np.arange(n_around) / n_around
    ring = np.stack([np.cos(phi), np.sin(phi)], -1)
    pts = np.concatenate([np.column_stack([rr * ring, np.full(n_around, zz)]) for rr, zz in zip(r, z)])
    pts = np.vstack([pts, [0, 0, -half - radius], [0, 0, half + radius]])
    k, faces = len(z), []
    for i in range(k - 1):
        for j in range(n_around):
            a, b = i * n_around + j, i * n_around + (j + 1) % n_around
            faces += [(a, b, b + n_around), (a, b + n_around, a + n_around)]
    lo, hi = k * n_around, k * n_around + 1
    top = (k - 1) * n_around
    for j in range(n_around):
        faces += [(lo, (j + 1) % n_around, j), (hi, top + j, top + (j + 1) % n_around)]
    return pts, np.array(faces)


def edge_lengths(verts, faces):
    """Length of every edge of a triangle mesh, each edge once."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1)


# ---------------------------------------------------------------------------------------------------------
# Posed hands with known joints: the rigging tests' family (tests/test_rigging.py, tools/eval_rigging.py)
# ---------------------------------------------------------------------------------------------------------

# MakeHuman bone whose head is the joint centre of each of our bones (its README: finger1 is the thumb and
# finger1-1 its metacarpal)
MAKEHUMAN_JOINTS = {"metacarpal1": "finger1-1.R", "proximal1": "finger1-2.R", "distal1": "finger1-3.R",
                    **{naming.proximal(d): f"finger{d}-1.R" for d in (2, 3, 4, 5)},
                    **{naming.middle(d): f"finger{d}-2.R" for d in (2, 3, 4, 5)},
                    **{naming.distal(d): f"finger{d}-3.R" for d in (2, 3, 4, 5)}}
# the MakeHuman phalanges of each digit (the thumb's finger1-1 is its metacarpal)
MAKEHUMAN_PHALANGES = {1: ("finger1-2.R", "finger1-3.R"),
                       **{d: tuple(f"finger{d}-{k}.R" for k in (1, 2, 3)) for d in (2, 3, 4, 5)}}
MAKEHUMAN_METACARPALS = {1: "finger1-1.R", **{d: f"metacarpal{d - 1}.R" for d in (2, 3, 4, 5)}}

# Poses of the family, degrees. Fingers: (MCP, PIP, DIP) flexion and MCP abduction (+ away from the middle
# finger); thumb: (CMC flexion, MCP, IP) and CMC abduction (+ away from the index). The reference family is
# posed by its own skeleton (fist and spread: backend/controls.py's presets), the MakeHuman hand by its own
# weights with these angles about axes from its skeleton (modelling choices: poses an artist would model).
FAMILY_POSES = ("rest", "fist", "spread", "claw")
MAKEHUMAN_POSE_DEG = {
    "rest": {"finger": (0, 0, 0, 0), "thumb": (0, 0, 0, 0)},
    "fist": {"finger": (80, 95, 55, 0), "thumb": (25, 35, 40, -10)},
    "spread": {"finger": (0, 0, 0, 12), "thumb": (0, 0, 0, 25)},
    "claw": {"finger": (-10, 90, 60, 0), "thumb": (10, 15, 45, 0)},
}
REFERENCE_CLAW_DEG = {"proximal": -10, "middle": 90, "distal": 60, "thumb_proximal": 15, "thumb_distal": 45}


@dataclass(frozen=True, eq=False)
class PosedHand:
    """A hand mesh with its truth: ``joints`` our bone base name -> the true centre of the joint at its head
    (mm), ``digit (n,)`` the digit (1-5) of each vertex on a phalanx (0 elsewhere), its ``side``, and
    ``closed``: ``(vertices, faces)`` of a closed skin for inside tests (the mesh itself, or its cut capped)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    side: str
    joints: dict
    digit: np.ndarray
    closed: tuple

    def with_mesh(self, name, vertices, faces, digit, closed=None, joints=None, side=None):
        return replace(self, name=name, vertices=vertices, faces=faces, digit=digit,
                       closed=closed if closed is not None else (vertices, faces),
                       joints=self.joints if joints is None else joints, side=side or self.side)


def reference_hand(ref, pose="rest", seed=5) -> PosedHand:
    """A synthetic person (backend/synth.py, reference topology, so its joints are known) in a family pose."""
    from anatomic_hand.backend import controls, synth

    skel = ref.skeleton
    person = synth.make_subject(ref, np.random.default_rng(seed), pose="rest")
    if pose == "claw":
        angles = np.zeros(skel.n_dofs)
        for d in naming.DIGITS:
            for b in naming.phalanges(d):
                kind = b.rstrip("0123456789")
                deg = REFERENCE_CLAW_DEG[("thumb_" if d == 1 else "") + kind]
                k = skel.dof(b, "flexion")
                angles[k] = np.clip(np.radians(deg), skel.dof_min[k], skel.dof_max[k])
    else:
        angles = controls.pose_angles(skel, pose)
    posed = synth.repose(ref, person, angles)
    joints = {skel.base_names[b]: posed.joints[k] for k, b in ref.joint_bones().items() if k != "elbow"}
    joints.update(_wrist=posed.joints["wrist"], _elbow=posed.joints["elbow"])
    dom = ref.dominant_bones()
    digit = np.array([naming.digit_of(skel.base_names[b]) or 0 if skel.base_names[b].startswith(
        ("proximal", "middle", "distal")) else 0 for b in dom])
    v, f = posed.posed_vertices, np.asarray(posed.faces, np.int64)
    return PosedHand(f"reference {pose}", v, f, ref.side, joints, digit, (v, f))


def makehuman_hand(folder, pose="rest") -> PosedHand:
    """The shared MakeHuman hand in ``folder`` posed by its own skeleton and skin weights (its README)."""
    from anatomic_hand.backend import io, photo

    v, f = io.read_mesh(folder / "right_hand_mm.ply")
    names, parents, heads, tails = io.read_skeleton_segments(folder / "right_arm_skeleton.json")
    W = photo.weights_from_groups(io.read_json(folder / "right_hand_weights.json")["weights"], names, len(v))
    index = {n: i for i, n in enumerate(names)}
    chains = {d: (index[MAKEHUMAN_METACARPALS[d]],) + tuple(index[b] for b in MAKEHUMAN_PHALANGES[d])
              for d in naming.DIGITS}
    joints = photo.hand_joints(heads, tails, chains, index["wrist.R"])
    dorsal = photo.palm_normal(joints)
    radial = joints.mcp(2) - joints.mcp(5)
    table = MAKEHUMAN_POSE_DEG[pose]
    turns = {}

    def unit(x):
        return x / np.linalg.norm(x)

    for d, chain in chains.items():
        carried = np.eye(3)
        first = chain[0] if d == 1 else chain[1]            # the bone whose head is the digit's first joint
        u = unit(tails[first] - heads[first])
        if d == 1:
            cmc, mcp, ip, abd = table["thumb"]
            flex_dir = unit(-0.5 * dorsal - radial / np.linalg.norm(radial))     # toward the palm, ulnar
            bends = {chain[0]: cmc, chain[1]: mcp, chain[2]: ip}
        else:
            mcp, pip, dip, abd = table["finger"]
            flex_dir = -dorsal
            bends = dict(zip(chain[1:], (mcp, pip, dip)))
            abd = 0.0 if d == 3 else (abd if d == 2 else -abd)   # away from the middle finger
        flex_dir = unit(flex_dir - (flex_dir @ u) * u)
        axis = unit(np.cross(u, flex_dir))               # a positive turn about it carries u toward flex_dir
        toward_radial = np.sign(np.cross(dorsal, u) @ radial)
        for b in chain:
            if b not in bends:
                continue
            turn = axis_angle(carried @ axis, np.radians(bends[b]))
            if b == first and abd:
                turn = turn @ axis_angle(dorsal, np.radians(abd) * toward_radial)
            turns[b] = turn
            carried = turn @ carried
    pv, ph, _ = photo.pose_bones(v, W, heads, tails, parents, turns)
    truth = {ours: ph[index[theirs]] for ours, theirs in MAKEHUMAN_JOINTS.items()}
    dom = np.argmax(W, axis=1)
    digit = np.zeros(len(v), int)
    for d, bones in MAKEHUMAN_PHALANGES.items():
        digit[np.isin(dom, [index[b] for b in bones])] = d
    f = np.asarray(f, np.int64)
    # the wrist and the elbow end (for cuts): the wrist bone's head and the forearm's first bone's
    return PosedHand(f"makehuman {pose}", pv, f, "right", {**truth, "_wrist": ph[index["wrist.R"]],
                                                          "_elbow": ph[index["lowerarm01.R"]]}, digit, (pv, f))


def cut_at_wrist(hand: PosedHand, capped=True, proximal_mm=10.0) -> PosedHand:
    """The hand cut by the plane square to the forearm ``proximal_mm`` on the elbow's side of the wrist's
    centre (a negative one cuts across the palm), the forearm dropped; the cut's rim laid into the plane
    and, ``capped``, closed by a fan. (Joint names starting with ``_`` are the cut's helpers, not joints
    to compare.)"""
    wrist = hand.joints["_wrist"]
    elbow = hand.joints["_elbow"]
    n = (elbow - wrist) / np.linalg.norm(elbow - wrist)
    v, f = hand.vertices, hand.faces
    keep = (v - wrist) @ n < proximal_mm
    fk = f[np.all(keep[f], axis=1)]
    comp = geometry.connected_components(fk, len(v))
    used = np.unique(fk)
    main = np.bincount(comp[used]).argmax()
    fk = fk[comp[fk[:, 0]] == main]
    closed_v, closed_f = _cap(v, fk, wrist + proximal_mm * n, n)
    digit = np.concatenate([hand.digit, [0]])
    mesh_v, mesh_f = (closed_v, closed_f) if capped else (closed_v[:len(v)], fk)
    used = np.unique(mesh_f)
    cv, cf = _compact(mesh_v, mesh_f)
    where = "at the wrist" if proximal_mm >= 0 else "across the palm"
    return hand.with_mesh(f"{hand.name}, cut {where}{' (capped)' if capped else ' (open)'}", cv, cf,
                          digit[used], closed=_compact(closed_v, closed_f))


def _compact(v, f):
    used = np.unique(f)
    remap = -np.ones(len(v), np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[f]


def _cap(v, f, point, normal):
    """``(vertices, faces)``: the boundary of ``f`` laid into the plane (point, normal) and closed by a fan
    from its centroid (one new vertex at the end), each fan triangle wound against its rim edge's face."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    rim = e[counts[inv.ravel()] == 1]
    v = v.copy()
    ids = np.unique(rim)
    v[ids] -= np.outer((v[ids] - point) @ normal, normal)
    centre = len(v)
    v = np.vstack([v, v[ids].mean(axis=0)])
    return v, np.vstack([f, np.column_stack([rim[:, 1], rim[:, 0], np.full(len(rim), centre)])])


def turned(hand: PosedHand, seed) -> PosedHand:
    """The hand turned by a random rotation (any orientation in the file) and moved."""
    from anatomic_hand.backend.rotations import rotvec_to_matrix

    rng = np.random.default_rng(seed)
    R = rotvec_to_matrix(rng.normal(size=3) * 1.5)
    t = rng.normal(0, 100, 3)
    go = lambda p: np.asarray(p) @ R.T + t  # noqa: E731
    return replace(hand, name=f"{hand.name}, turned", vertices=go(hand.vertices),
                   joints={k: go(p) for k, p in hand.joints.items()},
                   closed=(go(hand.closed[0]), hand.closed[1]))


def mirrored(hand: PosedHand) -> PosedHand:
    """The hand mirrored into the other side's (x negated, faces rewound)."""
    m = np.array([-1.0, 1.0, 1.0])
    return replace(hand, name=f"{hand.name}, mirrored", vertices=hand.vertices * m, faces=hand.faces[:, ::-1],
                   side="left" if hand.side == "right" else "right",
                   joints={k: p * m for k, p in hand.joints.items()},
                   closed=(hand.closed[0] * m, hand.closed[1][:, ::-1]))


def with_loose_shells(hand: PosedHand) -> PosedHand:
    """The hand wearing loose shells: a ring on the ring finger and a small ball (a nail, an eye) floating
    over each fingertip."""
    v, f = hand.vertices, hand.faces
    ring = v[hand.digit == 4]
    c = ring.mean(axis=0)
    axis = np.linalg.svd(ring - c, full_matrices=False)[2][0]
    radius = np.percentile(np.linalg.norm(np.cross(ring - c, axis), axis=1), 90) + 1.5
    parts = [(v, f), torus(c, axis, radius, 1.2)]
    import trimesh

    ball = trimesh.creation.icosphere(2, 2.5)
    for d in naming.DIGITS:
        pts = v[hand.digit == d]
        tip = pts[np.argmax(np.linalg.norm(pts - v.mean(axis=0), axis=1))]
        parts.append((np.asarray(ball.vertices) + tip + 4.0 * (tip - v.mean(axis=0)) / np.linalg.norm(
            tip - v.mean(axis=0)), np.asarray(ball.faces)))
    out_v, out_f, k = [], [], 0
    for pv, pf in parts:
        out_v.append(pv)
        out_f.append(pf + k)
        k += len(pv)
    n_extra = k - len(v)
    return hand.with_mesh(f"{hand.name}, loose shells", np.vstack(out_v), np.vstack(out_f),
                          np.concatenate([hand.digit, np.zeros(n_extra, int)]), closed=hand.closed)


def subdivided(hand: PosedHand, times=1) -> PosedHand:
    """The hand with every triangle split in four ``times`` times (a dense mesh: the digits of new vertices
    are their first end's)."""
    v, f, digit = hand.vertices, hand.faces, hand.digit
    for _ in range(times):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq = np.unique(e, axis=0)
        v, f = geometry.subdivide_triangles(v, f)
        digit = np.concatenate([digit, digit[uniq[:, 0]]])
    return hand.with_mesh(f"{hand.name}, {len(v) // 1000}k vertices", v, f, digit)


def coarse(hand: PosedHand, target=1000) -> PosedHand:
    """The hand with about ``target`` vertices: vertices clustered on a grid whose cell is grown until the
    count is reached (each cluster's mean; degenerate and repeated triangles dropped; the largest part kept)."""
    v, f = hand.vertices, hand.faces
    cell = 1.0
    while True:
        q = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
        _, cid = np.unique(q, axis=0, return_inverse=True)
        cid = cid.ravel()
        if cid.max() + 1 <= target:
            break
        cell *= 1.1
    n = cid.max() + 1
    nv = np.zeros((n, 3))
    np.add.at(nv, cid, v)
    nv /= np.bincount(cid, minlength=n)[:, None]
    nf = cid[f]
    nf = nf[(nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])]
    _, first = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
    nf = nf[np.sort(first)]
    comp = geometry.connected_components(nf, n)
    main = np.bincount(comp[nf[:, 0]]).argmax()
    nf = nf[comp[nf[:, 0]] == main]
    digit = np.zeros(n, int)
    digit[cid] = hand.digit                      # (a cluster's digit: one of its vertices')
    used = np.unique(nf)
    cv, cf = _compact(nv, nf)
    return hand.with_mesh(f"{hand.name}, coarse", cv, cf, digit[used], closed=hand.closed)
