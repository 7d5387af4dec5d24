"""The procedural reference hand: skin (high resolution and ~3,000-triangle mechanical mesh with an
embedding), 29 bone meshes plus a humerus stub, skeleton, skin weights, landmarks, feature points and
bone-plus-tissue masses. Paper 1 sec. 2.1 and paper 2 sec. 3 start from an MRI or a plaster cast; we build
the same ingredients deterministically from the anatomical description in this package.

``build_reference(side)`` is pure and deterministic; ``reference(side)`` memoises it (in memory and in a
small on-disk cache keyed by the source code that defines it).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .. import geometry, naming
from ..skinning import SkinBinding, bind
from ..weights import heat_weights
from . import tables
from .bones import reference_bones
from ..skeleton import MIRROR, Skeleton
from .skeleton import build_reference_skeleton
from .skin_shape import SkinShape

SKIN_SPACING_MM = 3.3
# grid shifts tried in order until the surface comes out as one closed 2-manifold (surface nets can pinch
# where two sheets pass through one cell; a shifted grid samples the same surface differently)
GRID_OFFSETS = ((0.5, 0.5, 0.5), (0.25, 0.5, 0.75), (0.5, 0.0, 0.5), (0.0, 0.0, 0.0), (0.75, 0.25, 0.5))
LOW_RES_TRIANGLES = 3000


@dataclass(frozen=True, eq=False)
class Reference:
    """Everything about the reference hand, in millimetres, world ISB frame (see :mod:`.layout`)."""

    side: str
    skeleton: Skeleton
    skin_vertices: np.ndarray          # (n, 3)
    skin_faces: np.ndarray             # (m, 3)
    low_vertices: np.ndarray           # (n_low, 3) mechanical skin
    low_faces: np.ndarray
    embedding_faces: np.ndarray        # (n,) low-res triangle of each high-res vertex
    embedding_coords: np.ndarray       # (n, 3) see geometry.embed
    bones: dict                        # base name -> (vertices, faces)
    weights: sp.csr_matrix             # (n, B) over skeleton bones
    landmarks: dict                    # name -> (3,) on the skin
    landmark_vertices: dict            # name -> nearest skin vertex id
    feature_points: dict               # name -> (3,)
    masses_kg: np.ndarray              # (B,) bone-plus-tissue mass (0 for bones that carry no tissue)

    @property
    def binding(self) -> SkinBinding:
        return bind(self.skeleton, self.skin_vertices, self.weights)

    def dominant_bones(self) -> np.ndarray:
        """``(n,)`` the bone with the largest skinning weight at each skin vertex (read-only, kept: a fit asks
        for it a dozen times, 0.05-0.1 s each on the sparse weights)."""
        return self._dominant_bones

    @functools.cached_property
    def _dominant_bones(self) -> np.ndarray:
        dom = np.asarray(self.weights.argmax(axis=1)).ravel()
        dom.flags.writeable = False
        return dom

    def skin_coordinates(self, points) -> tuple[np.ndarray, np.ndarray]:
        """``(face ids (k,), barycentric coordinates (k, 3))`` of points (their closest points) on the skin,
        which carry them onto any skin in this topology (:func:`~..geometry.points_on`)."""
        _, _, fid, bary = geometry.MeshQuery(self.skin_vertices, self.skin_faces).closest(np.asarray(points, float))
        return fid, bary

    @functools.cached_property
    def _landmark_coordinates(self):
        return self.skin_coordinates(list(self.landmarks.values()))

    def landmarks_on(self, skin_vertices) -> dict:
        """The landmarks carried onto a skin in this topology (a fit's registered skin, a synthetic person)."""
        fid, bary = self._landmark_coordinates
        return dict(zip(self.landmarks, geometry.points_on(np.asarray(skin_vertices, float), self.skin_faces, fid,
                                                           bary)))

    def feature_points_on(self, skin_vertices) -> dict:
        """The photo feature points carried onto a skin in this topology."""
        fid, bary = self.skin_coordinates(list(self.feature_points.values()))
        return dict(zip(self.feature_points, geometry.points_on(np.asarray(skin_vertices, float), self.skin_faces,
                                                                fid, bary)))

    def joint_bones(self) -> dict[str, int]:
        """``joints.json`` names -> the bone whose head is that joint centre."""
        ix = self.skeleton.bone
        out = {naming.WRIST: ix(naming.WRIST)}
        for d in naming.DIGITS:
            out[naming.mcp(d)] = ix(naming.proximal(d))
        out[naming.THUMB_IP] = ix(naming.distal(1))
        for d in (2, 3, 4, 5):
            out[naming.pip(d)] = ix(naming.middle(d))
            out[naming.dip(d)] = ix(naming.distal(d))
        out["elbow"] = ix(naming.HUMERUS)
        return out

    def joints_at(self, heads) -> dict:
        """The named joint centres of a posed skeleton's ``heads (B, 3)``."""
        return {k: heads[b] for k, b in self.joint_bones().items()}

    def high_from_low(self, low_vertices) -> np.ndarray:
        """High-res skin positions carried by a deformed mechanical mesh (the embedding)."""
        return geometry.unembed(low_vertices, self.low_faces, self.embedding_faces, self.embedding_coords)

    def mirrored(self) -> "Reference":
        flip = lambda v: np.asarray(v) @ MIRROR  # noqa: E731 - one-line mirror of points
        return Reference(
            side="left" if self.side == "right" else "right",
            skeleton=self.skeleton.mirrored(),
            skin_vertices=flip(self.skin_vertices), skin_faces=self.skin_faces[:, ::-1].copy(),
            low_vertices=flip(self.low_vertices), low_faces=self.low_faces[:, ::-1].copy(),
            embedding_faces=self.embedding_faces,
            # reversing a triangle's winding swaps its 2nd and 3rd corner and flips the normal
            embedding_coords=_mirror_embedding(self.embedding_coords),
            bones={k: (flip(v), f[:, ::-1].copy()) for k, (v, f) in self.bones.items()},
            weights=self.weights,
            landmarks={k: flip(v) for k, v in self.landmarks.items()},
            landmark_vertices=dict(self.landmark_vertices),
            feature_points={k: flip(v) for k, v in self.feature_points.items()},
            masses_kg=self.masses_kg,
        )


def _mirror_embedding(coords):
    # faces (a, b, c) -> (c, b, a): barycentrics (b0, b1, b2) -> (b2, b1, b0); the normal flips but so does
    # its mirror image, so the offset h keeps its sign
    b1, b2, h = coords.T
    b0 = 1 - b1 - b2
    return np.column_stack([b1, b0, h])


# ---------------------------------------------------------------------------------------------------------
def build_skin(shape: SkinShape | None = None):
    """High-res skin ``(vertices, faces)``: the first grid offset that yields a closed 2-manifold."""
    shape = shape or SkinShape()
    last = None
    for offset in GRID_OFFSETS:
        v, f = geometry.polygonise(shape, *shape.bounds, SKIN_SPACING_MM, offset)
        rep = geometry.mesh_topology_report(v, f)
        last = rep
        if rep["watertight"] and rep["winding_consistent"] and rep["euler"] == 2 and rep["components"] == 1:
            return v, f
    raise RuntimeError(f"could not polygonise the reference skin as a closed manifold: {last}")


def build_low_res(shape, verts, faces, target=LOW_RES_TRIANGLES):
    """Mechanical skin by quadric decimation, vertices projected back onto the implicit surface."""
    import fast_simplification

    lv, lf = fast_simplification.simplify(verts.astype(np.float32), faces.astype(np.int32),
                                          target_count=target)
    lv = geometry.project_to_surface(shape, lv.astype(float), 0.05 * SKIN_SPACING_MM, iterations=3)
    return lv, lf.astype(np.int64)


def _joint_landmark_rays(skel: Skeleton):
    """name -> (origin, direction, mode) for the 22 landmarks; mode 'exit' = the ray leaves the skin."""
    ix = skel.bone
    rays = {}
    elbow = skel.heads[ix(naming.HUMERUS)]
    rays["elbow_pit"] = (elbow, skel.frames[ix(naming.HUMERUS)][0])
    wrist = skel.heads[ix(naming.WRIST)]
    z = skel.frames[ix(naming.WRIST)][2]     # radial for the right hand
    rays["wrist_radial"] = (wrist, z)
    rays["wrist_ulnar"] = (wrist, -z)
    for d in naming.DIGITS:
        dist = ix(naming.distal(d))
        rays[naming.tip(d)] = (skel.heads[dist], -skel.frames[dist][1])
        joints = [("mcp", naming.proximal(d))]
        joints += [("ip", naming.distal(1))] if d == 1 else [("pip", naming.middle(d)), ("dip", naming.distal(d))]
        for label, bone in joints:
            b = ix(bone)
            rays[f"{label}{d}"] = (skel.heads[b], -skel.frames[b][0])   # dorsal = -x
    return rays


def place_landmarks(skel, verts, faces):
    out = {}
    for name, (origin, direction) in _joint_landmark_rays(skel).items():
        hit = geometry.last_hit(origin, direction, verts, faces) if name.startswith("tip") else \
            geometry.first_hit(origin, direction, verts, faces)
        if hit is None:
            raise RuntimeError(f"landmark {name}: its ray does not meet the skin")
        out[name] = hit
    return {k: out[k] for k in tables.LANDMARKS}


def place_feature_points(skel, verts, faces):
    """The 26 photo feature points of paper 2 sec. 5.1 on the rest skin, where a person clicks them in a
    photograph of the back of the hand (:mod:`..photo`: the skin's silhouette in the dorsal view, its
    gaps between digits and its knuckles), each where the camera's ray through the click meets the skin."""
    from .. import photo

    return photo.feature_points(verts, faces, photo.skeleton_joints(skel))


def segment_masses(skel: Skeleton, shape: SkinShape, spacing=3.0) -> np.ndarray:
    """Bone-plus-tissue mass of each deforming bone: the skin's volume split by nearest bone, times the
    segment density of Winter (2009) / Dempster (1955)."""
    from ..weights import segment_distances

    lo, hi = shape.bounds
    g, _, _ = geometry.grid_points(lo, hi, spacing)
    inside = g[shape(g) < 0]
    deform = np.flatnonzero(skel.deform)
    d, _ = segment_distances(inside, skel.heads[deform], skel.tails[deform])
    owner = deform[np.argmin(d, axis=1)]
    volume_cm3 = np.bincount(owner, minlength=skel.n_bones) * spacing ** 3 / 1000.0
    density = np.array([tables.density_g_per_cm3(n) for n in skel.base_names])
    return volume_cm3 * density / 1000.0


def build_reference(side: str = "right") -> Reference:
    """Build the reference hand from scratch (deterministic, a few seconds)."""
    naming.check_side(side)
    skel = build_reference_skeleton("right")
    shape = SkinShape()
    verts, faces = build_skin(shape)
    low_v, low_f = build_low_res(shape, verts, faces)
    emb_f, emb_c = geometry.embed(verts, low_v, low_f)
    bones = reference_bones(skel)
    weights = heat_weights(verts, faces, skel.heads, skel.tails, deform=skel.deform, parents=skel.parents)
    landmarks = place_landmarks(skel, verts, faces)
    lm_vid = {k: int(np.argmin(np.linalg.norm(verts - p, axis=1))) for k, p in landmarks.items()}
    features = place_feature_points(skel, verts, faces)
    ref = Reference(
        side="right", skeleton=skel, skin_vertices=verts, skin_faces=faces, low_vertices=low_v,
        low_faces=low_f, embedding_faces=emb_f, embedding_coords=emb_c, bones=bones, weights=weights,
        landmarks=landmarks, landmark_vertices=lm_vid, feature_points=features,
        masses_kg=segment_masses(skel, shape),
    )
    return ref if side == "right" else ref.mirrored()


# ---------------------------------------------------------------------------------------------------------
# Memoisation
# ---------------------------------------------------------------------------------------------------------


def write_entry(path: Path, ref: Reference):
    """The reference as one cache entry (:mod:`..cache`): every array, the skeleton rebuilt on reading."""
    from .. import io

    arrays = {
        "skin_vertices": ref.skin_vertices, "skin_faces": ref.skin_faces, "low_vertices": ref.low_vertices,
        "low_faces": ref.low_faces, "embedding_faces": ref.embedding_faces,
        "embedding_coords": ref.embedding_coords, "masses_kg": ref.masses_kg,
        **io.sparse_arrays(ref.weights, prefix="w_"),
        "lm_names": np.array(list(ref.landmarks)), "lm_pos": np.array(list(ref.landmarks.values())),
        "lm_vid": np.array([ref.landmark_vertices[k] for k in ref.landmarks]),
        "fp_names": np.array(list(ref.feature_points)), "fp_pos": np.array(list(ref.feature_points.values())),
        "bone_names": np.array(list(ref.bones)),
    }
    for k, (v, f) in ref.bones.items():
        arrays[f"bv_{k}"], arrays[f"bf_{k}"] = v, f
    io.write_npz(path, **arrays)


def read_entry(path: Path) -> Reference:
    """Inverse of :func:`write_entry`."""
    from .. import io

    z = np.load(path, allow_pickle=False)
    skel = build_reference_skeleton("right")
    return Reference(
        side="right", skeleton=skel, skin_vertices=z["skin_vertices"], skin_faces=z["skin_faces"],
        low_vertices=z["low_vertices"], low_faces=z["low_faces"], embedding_faces=z["embedding_faces"],
        embedding_coords=z["embedding_coords"],
        bones={str(k): (z[f"bv_{k}"], z[f"bf_{k}"]) for k in z["bone_names"]},
        weights=io.sparse_matrix(z, prefix="w_"),
        landmarks={str(k): p for k, p in zip(z["lm_names"], z["lm_pos"])},
        landmark_vertices={str(k): int(i) for k, i in zip(z["lm_names"], z["lm_vid"])},
        feature_points={str(k): p for k, p in zip(z["fp_names"], z["fp_pos"])},
        masses_kg=z["masses_kg"],
    )


CACHE_NAME = "reference"        # its entry in the disk cache and in the shipped data (:mod:`..cache`)


@functools.lru_cache(maxsize=2)
def reference(side: str = "right") -> Reference:
    """The reference hand, memoised and kept in the disk cache (:mod:`..cache`; ``ANATOMIC_HAND_CACHE=off``
    skips it)."""
    from .. import cache

    naming.check_side(side)
    right = cache.cached(CACHE_NAME, lambda: build_reference("right"), read_entry, write_entry)
    return right if side == "right" else right.mirrored()
