"""The muscle-driven animation loop (paper 2 sec. 3.1 and 4): for each frame, the pseudo muscles move the bones,
the bones and the geometric muscles move the skin's attachments, the mass-spring skin follows, and the
high-resolution skin follows the mechanical one through the embedding.

:class:`Simulator` runs frame by frame (so the add-on can show progress and cancel); :func:`simulate` runs it
to the end and returns an :class:`Animation`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .. import geometry, kinematics, skinning
from ..anatomy.reference import Reference
from ..correctives import pose_corrected
from . import collide, geometric, pseudo
from . import skin as spring_skin
from .keys import ContractionKeys

PSEUDO_SUBSTEPS_PER_SECOND = 240     # pseudo-muscle time step (s^-1); a frame takes whole substeps
CONTACT_FRAMES = 12                  # frames of a bake whose skin is measured for interpenetration (0.3-0.5 s each)


@dataclass(frozen=True, eq=False)
class MechanicalSkin:
    """The mesh the mass-spring system runs on: rest ``vertices`` (mm), ``faces`` and its skin ``weights``."""

    vertices: np.ndarray
    faces: np.ndarray
    weights: sp.csr_matrix


def _closest_rows(ref: Reference, points) -> sp.csr_matrix:
    """``(len(points), n_skin)``: the barycentric coordinates of each point's closest point on the reference
    skin, as a row over the skin's vertices (what interpolates per-vertex values there)."""
    _, _, fid, bary = geometry.MeshQuery(ref.skin_vertices, ref.skin_faces).closest(points)
    tri = ref.skin_faces[fid]
    n = len(points)
    return sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(n), 3), tri.ravel())), shape=(n, len(ref.skin_vertices)))


def transfer_weights(ref: Reference, points) -> sp.csr_matrix:
    """Skin weights at points on (or near) the reference skin: the high-res weights blended barycentrically at
    each point's closest point."""
    out = (_closest_rows(ref, points) @ ref.weights.tocsr()).tocsr()
    out.data[out.data < 1e-6] = 0.0
    out.eliminate_zeros()
    return sp.diags(1.0 / np.asarray(out.sum(axis=1)).ravel()) @ out


def mechanical_skin(ref: Reference) -> MechanicalSkin:
    return MechanicalSkin(ref.low_vertices, ref.low_faces, transfer_weights(ref, ref.low_vertices))


def transfer_correctives(ref: Reference, corr, points):
    """The pose correctives of the reference skin (:class:`..correctives.Correctives`) at points on (or near)
    it, the mechanical skin's nodes: each key's rest-space offsets interpolated barycentrically at each point's
    closest point, so that the simulated skin's anchors follow the corrected skin."""
    from dataclasses import replace

    rows = sp.kron(_closest_rows(ref, points), sp.identity(3), format="csr")     # xyz interleaved, as the keys
    deltas = (corr.deltas @ rows.T).tocsr()
    deltas.eliminate_zeros()
    return replace(corr, deltas=deltas)


class _SurfaceMeasures:
    """What every frame measures on the mechanical skin, from coordinate rows ``(3, n)``: face normals,
    area-weighted vertex normals, the largest edge strain. The sums of ``geometry.face_normal_rows``,
    ``geometry.vertex_normals`` and ``skin.max_strain`` in the same order (so the same to the bit), with the
    mesh's index arrays made once, the corner sums one sparse product per coordinate and buffers kept (those
    functions take any mesh and rebuild them at every call: a twentieth of a frame at 24,000 nodes)."""

    def __init__(self, faces, springs: spring_skin.SpringSkin):
        f = np.asarray(faces, np.int64)
        n, m = len(springs.mass), len(f)
        self.corners = [np.ascontiguousarray(f[:, j]) for j in range(3)]
        # vertex i sums the normals of its faces in geometry.vertex_normals' order: as a first corner, then
        # second, third (faces ascending in each), over the normals written three times end to end
        self.corner_sum = sp.csr_matrix((np.ones(3 * m), (f.T.ravel(), np.arange(3 * m))), shape=(n, 3 * m))
        self.first = np.ascontiguousarray(springs.edges[:, 0])
        self.second = np.ascontiguousarray(springs.edges[:, 1])
        self.rest = springs.rest
        self.a, self.e1, self.e2, self.reference_normals = (np.empty((3, m)) for _ in range(4))
        self.tripled = np.empty((3, 3, m))       # each coordinate's face normals, three times
        self.d = np.empty((3, len(self.first)))

    def face_normals(self, rows, out) -> np.ndarray:
        """Unnormalised face normals ``(3, m)`` into ``out`` (geometry.face_normal_rows)."""
        a, e1, e2 = self.a, self.e1, self.e2
        np.take(rows, self.corners[0], axis=1, out=a, mode="clip")
        np.take(rows, self.corners[1], axis=1, out=e1, mode="clip")
        e1 -= a
        np.take(rows, self.corners[2], axis=1, out=e2, mode="clip")
        e2 -= a
        for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.multiply(e1[j], e2[k], out=out[i])
            np.multiply(e1[k], e2[j], out=a[i])
            out[i] -= a[i]
        return out

    def vertex_normals(self, rows) -> np.ndarray:
        """Unit vertex normals ``(3, n)`` (geometry.vertex_normals)."""
        fn = self.face_normals(rows, self.tripled[:, 0])
        self.tripled[:, 1] = fn
        self.tripled[:, 2] = fn
        vn = np.stack([self.corner_sum @ self.tripled[k].ravel() for k in range(3)])
        return vn / np.maximum(np.sqrt(vn[0] * vn[0] + vn[1] * vn[1] + vn[2] * vn[2]), 1e-300)

    def max_strain(self, rows) -> float:
        """Largest relative change of an edge's length (skin.max_strain)."""
        d = self.d
        np.take(rows, self.second, axis=1, out=d, mode="clip")
        d -= np.take(rows, self.first, axis=1)
        d *= d
        length = np.sqrt(d[0] + d[1] + d[2])
        return float(np.abs(length / self.rest - 1.0).max())

    def inverted(self, reference_rows, rows) -> int:
        """How many triangles face against their own in ``reference_rows`` (unit length changes no sign)."""
        n_ref = self.face_normals(reference_rows, self.reference_normals)
        n_now = self.face_normals(rows, self.tripled[:, 0])
        return int((np.einsum("ij,ij->j", n_now, n_ref) < 0).sum())


@dataclass(frozen=True, eq=False)
class Frame:
    frame: float
    angles: np.ndarray          # (D,) radians
    contraction: np.ndarray     # (M,)
    low: np.ndarray             # (n_low, 3) mm, the mechanical skin after the mass-spring step
    high: np.ndarray | None     # (n_high, 3) mm, or None when the mechanical skin is not the reference's
    strain: float
    inverted: int


@dataclass(frozen=True, eq=False)
class Animation:
    fps: float
    frames: np.ndarray          # (F,) frame numbers
    muscle_ids: tuple
    contraction: np.ndarray     # (F, M)
    angles: np.ndarray          # (F, D)
    skin: np.ndarray            # (F, n_high, 3) mm
    report: dict


class Simulator:
    """Frame-by-frame simulation of contraction keys on a reference hand (see the module docstring)."""

    def __init__(self, ref: Reference, keys: ContractionKeys, frames=None, mech: MechanicalSkin | None = None,
                 grids=None, attach_hz=spring_skin.ATTACH_HZ, edge_hz=spring_skin.EDGE_HZ, start=None,
                 collisions=True, correctives=None, compression=spring_skin.COMPRESSION):
        """Frames run from ``start`` (default: the first key) for ``frames`` frames (default: to the last key);
        the hand is at rest at the first frame. ``collisions``: the digits meet instead of passing through
        each other (:mod:`.collide`; False: paper 2's model). ``correctives``: the pose correctives of the
        reference's skin (:class:`..correctives.Correctives`), which the mechanical skin's anchors then follow
        (None: linear blend skinning, paper 2's model). ``attach_hz``, ``edge_hz``, ``compression``: the
        mass-spring skin's (:func:`.skin.build`)."""
        self.ref = ref
        self.skel = ref.skeleton
        self.keys = keys
        self.system = pseudo.build_system(self.skel, ref.masses_kg)
        self.mech = mech or mechanical_skin(ref)
        self.is_reference_mesh = mech is None
        # the high-res skin rides on the mechanical one (Reference.high_from_low), as sparse products
        self.embedding = (geometry.Embedding.of(len(ref.low_vertices), ref.low_faces, ref.embedding_faces,
                                                ref.embedding_coords) if self.is_reference_mesh else None)
        self.binding = skinning.bind(self.skel, self.mech.vertices, self.mech.weights)
        self.correctives = (None if correctives is None
                            else transfer_correctives(ref, correctives, self.mech.vertices))
        grids = grids if grids else geometric.reference_grids(self.skel, self.mech.vertices,
                                                                          self.mech.faces)
        self.muscles = geometric.fit_muscles(grids, self.skel, self.mech.vertices, self.mech.faces, self.mech.weights,
                                             ref.bones)
        self.geo_index = np.array([self.system.index(m) if m in self.system.ids else -1 for m in self.muscles.ids])
        self.springs = spring_skin.build(self.mech.vertices, self.mech.faces, attach_hz, edge_hz,
                                        compression=compression)
        self.measures = _SurfaceMeasures(self.mech.faces, self.springs)
        first = keys.first_frame if start is None else int(start)
        last = max(keys.last_frame, first)
        self.frame_numbers = np.arange(first, last + 1) if frames is None else np.arange(first, first + int(frames))
        self.dt = 1.0 / keys.fps
        self.skin_plan = spring_skin.frame_plan(self.springs, self.dt)
        self.n_pseudo = max(1, int(np.ceil(PSEUDO_SUBSTEPS_PER_SECOND * self.dt)))
        # the contractions at every pseudo-muscle substep, evaluated once (the spline is built per call):
        # frame k > 0 takes the substeps from frame k - 1 to frame k, the first frame its own value
        sub = (self.frame_numbers[1:, None] - 1.0) + np.arange(1, self.n_pseudo + 1) / self.n_pseudo
        ids = self.system.ids
        self.first_contraction = keys.evaluate(ids, [float(self.frame_numbers[0])])[0]
        self.substep_contractions = keys.evaluate(ids, sub.ravel()).reshape(len(sub), self.n_pseudo, len(ids))
        self.state = pseudo.PseudoState.rest(self.skel)
        self.capsules = collide.capsules(ref) if collisions else None
        self.moving_dofs = collide.moving_dofs(self.skel) if collisions else None
        self.max_capsule_overlap = 0.0
        self.posed = None               # the skeleton at the last frame's angles (_anchors)
        self._k = 0                     # the next frame to simulate
        self.skin_state = None
        self.anchors = None
        self.max_violation = 0.0
        self.max_strain = 0.0
        self.max_anchor_strain = 0.0
        self.max_inverted = 0

    def _anchors(self, angles, contraction):
        pose = kinematics.Pose.rest(self.skel).with_(angles=angles)
        self.posed = kinematics.forward(self.skel, pose)      # the next frame's contacts start from it
        lbs = pose_corrected(self.posed, self.binding, self.mech.vertices, self.correctives, angles)
        lbs = np.ascontiguousarray(lbs.T)
        geo_c = np.where(self.geo_index >= 0, contraction[np.maximum(self.geo_index, 0)], 0.0)
        push = self.muscles.push(geo_c)
        normals = self.measures.vertex_normals(lbs)
        lbs += push * normals
        lbs *= 0.001
        return lbs.T                                    # (n, 3), a view of coordinate rows

    def _contacts(self):
        """The digits' contacts linearised about the current angles (:class:`.collide.Contacts`), which every
        substep of the frame follows, or None without collisions. Taken once a frame for the pairs already
        touching alone, and followed along their diagonal stiffness, a finger flexed hard into the thumb
        chattered: pushed out of the contact over one frame, pulled 25 degrees into it over the next (the index
        PIP 73 <-> 100 degrees from frame to frame under the full deep flexor and adductor pollicis)."""
        if self.capsules is None:
            return None
        found = collide.contacts(self.skel, self.capsules, self.state.angles, self.moving_dofs, self.posed)
        self.max_capsule_overlap = max(self.max_capsule_overlap, found.deepest)
        return found

    def _high(self, low) -> np.ndarray:
        """The high-res skin ``(n_high, 3)`` on the mechanical one ``low (n, 3)``: ``Embedding.positions`` with
        the mechanical skin's normals from :class:`_SurfaceMeasures` (the same values)."""
        normals = np.ascontiguousarray(self.measures.vertex_normals(np.ascontiguousarray(low.T)).T)
        return self.embedding.positions(low, normals)

    def __iter__(self):
        return self

    def __len__(self):
        return len(self.frame_numbers)

    def __next__(self) -> Frame:
        k = self._k
        if k >= len(self.frame_numbers):
            raise StopIteration
        self._k = k + 1
        f = float(self.frame_numbers[k])
        if k == 0:
            c_now = self.first_contraction
        else:
            cs = self.substep_contractions[k - 1]
            h = self.dt / self.n_pseudo
            J = pseudo.frame_inertias(self.system, self.state.angles)
            contacts = self._contacts()
            for c in cs:
                self.state = pseudo.step(self.system, self.state, c, h, J, contacts and contacts.at(self.state.angles))
            c_now = cs[-1]
        skel = self.skel
        viol = np.maximum(np.maximum(self.state.angles - skel.dof_max, skel.dof_min - self.state.angles), 0.0)
        self.max_violation = max(self.max_violation, float(np.degrees(viol.max())))
        anchors = self._anchors(self.state.angles, c_now)
        if self.skin_state is None:
            self.skin_state = spring_skin.SkinState(anchors.copy(), np.zeros_like(anchors))
        else:
            self.skin_state = spring_skin.advance(self.springs, self.skin_state, self.anchors, anchors, self.dt,
                                                  self.skin_plan)
        self.anchors = anchors
        low = self.skin_state.x * 1000.0
        rows, anchor_rows = np.ascontiguousarray(self.skin_state.x.T), anchors.T
        strain = self.measures.max_strain(rows)
        # a triangle is inverted when it faces against its skinned self
        inverted = self.measures.inverted(anchor_rows, rows)
        self.max_strain = max(self.max_strain, strain)
        self.max_anchor_strain = max(self.max_anchor_strain, self.measures.max_strain(anchor_rows))
        self.max_inverted = max(self.max_inverted, inverted)
        high = self._high(low) if self.is_reference_mesh else None
        return Frame(frame=f, angles=self.state.angles.copy(), contraction=c_now, low=low, high=high, strain=strain,
                     inverted=inverted)

    def report(self, seconds) -> dict:
        n = len(self.frame_numbers)
        return {"fps": self.keys.fps, "frames": n, "seconds": round(seconds, 3),
                "fps_simulated": round(n / max(seconds, 1e-9), 2),
                "max_range_violation_deg": self.max_violation, "max_spring_strain": round(self.max_strain, 6),
                "max_strain_of_skinning_alone": round(self.max_anchor_strain, 6),
                "max_inverted_triangles": self.max_inverted, "nodes": len(self.mech.vertices),
                "springs": int(len(self.springs.edges)), "skin_substeps_per_frame": self.springs.substeps(self.dt),
                "pseudo_substeps_per_frame": self.n_pseudo, "geometric_muscles": list(self.muscles.ids),
                "collisions": self.capsules is not None,
                "max_capsule_overlap_mm": round(self.max_capsule_overlap, 3)}


def contact_frames(n: int, most=CONTACT_FRAMES) -> np.ndarray:
    """The indices of the frames :func:`interpenetration` measures out of ``n``: ``most`` evenly spread and
    the last (all when there are fewer)."""
    return np.unique(np.r_[np.linspace(0, n - 1, min(n, most)).round().astype(int), n - 1])


def interpenetration(ref: Reference, frame_numbers, skins, most=CONTACT_FRAMES) -> dict:
    """How deep any digit's skin lies inside another digit or the palm (:mod:`..contact`, the presets' measure)
    over a bake: ``skins (F, n, 3)`` mm in the reference's topology, measured on ``most`` frames evenly spread
    over it (all of them when there are fewer) and the last."""
    from .. import contact

    n = len(skins)
    if not n:
        return {"deepest_mm": 0.0, "frame": None, "frames_measured": 0}
    pick = contact_frames(n, most)
    parts = contact.parts(ref.skeleton, ref.skin_vertices, ref.skin_faces, ref.weights)
    depth = np.array([contact.depths(parts.surfaces, skins[i])[0].max() for i in pick])
    k = int(np.argmax(depth))
    return {"deepest_mm": round(float(depth[k]), 3), "frame": float(frame_numbers[pick[k]]),
            "frames_measured": len(pick), "over_1mm_frames": [float(frame_numbers[i]) for i in pick[depth > 1.0]]}


def simulate(ref: Reference, keys: ContractionKeys, frames=None, progress=None, grids=None,
             collisions=True, correctives=None) -> Animation:
    """Run every frame; ``progress(k, n)`` is called after each (``collisions``, ``correctives``: see
    :class:`Simulator`)."""
    sim = Simulator(ref, keys, frames, grids=grids, collisions=collisions, correctives=correctives)
    t0 = time.perf_counter()
    out = []
    for k, fr in enumerate(sim, 1):
        out.append(fr)
        if progress:
            progress(k, len(sim))
    seconds = time.perf_counter() - t0
    return Animation(fps=keys.fps, frames=np.array([f.frame for f in out]), muscle_ids=sim.system.ids,
                     contraction=np.stack([f.contraction for f in out]), angles=np.stack([f.angles for f in out]),
                     skin=np.stack([f.high for f in out]), report=sim.report(seconds))
