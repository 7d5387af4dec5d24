"""The rig plan: everything the Blender add-on writes, computed here (STYLE.md item 5: compute a plan, then
apply it). The add-on only copies these numbers into Blender data.

World map (one place, tested): backend millimetres in the ISB world frame (x anterior, y up, z right) ->
Blender metres with Z up, the figure facing -Y: ``X_bl = -z, Y_bl = -x, Z_bl = y``, times 0.001.

Bone map (one place, :func:`bone_axis_map`, tested): a Blender bone's Y axis points head -> tail, so the
Blender bone axes are a signed permutation of the ISB bone axes chosen by where the tail lies. A rotation
about an ISB axis is then a rotation about the corresponding Blender axis with the sign of that map, and the
ISB Cardan sequence Z-X-Y of the hand and arm joints is Blender's ``YXZ`` Euler mode.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import io, naming
from .anatomy.reference import Reference
from .errors import SkeletonError
from .skeleton import Skeleton
from .kinematics import Pose
from .rotations import rotvec_to_matrix

WORLD_TO_BLENDER = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
MM_TO_M = 0.001
TWIST_SEGMENTS = 8          # forearm twist: radius, 7 twist bones, ulna (error well under 1 mm)
EULER_MODE = "YXZ"


def to_blender(points_mm) -> np.ndarray:
    """Backend points (mm, ISB world) -> Blender points (m)."""
    return np.asarray(points_mm, float) @ WORLD_TO_BLENDER.T * MM_TO_M


def from_blender(points_m) -> np.ndarray:
    return np.asarray(points_m, float) @ WORLD_TO_BLENDER / MM_TO_M


def bone_axis_map(skel: Skeleton, b: int) -> np.ndarray:
    """Signed permutation ``P (3, 3)``: columns are the Blender bone axes in ISB bone coordinates.

    Chosen by where the tail lies in the bone frame: along -y (hand bones) the Blender axes are
    ``(x, -y, -z)``; along +y (radius, ulna, humerus) ``(x, y, z)``; along -x (the root, which points
    dorsally) ``(y, -x, z)``.
    """
    d = skel.frames[b] @ (skel.tails[b] - skel.heads[b])
    d = d / np.linalg.norm(d)
    maps = {(1, -1): np.diag([1.0, -1.0, -1.0]), (1, 1): np.eye(3),
            (0, -1): np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])}
    k = int(np.argmax(np.abs(d)))
    key = (k, int(np.sign(d[k])))
    if key not in maps or abs(d[k]) < 1 - 1e-9:
        raise ValueError(f"bone {skel.names[b]}: its tail is not along the frame's -y, +y or -x axis")
    return maps[key]


def blender_rest_matrix(skel: Skeleton, b: int) -> np.ndarray:
    """4x4 rest matrix of bone b in Blender armature space (columns: bone X, Y, Z, head)."""
    axes_isb = skel.frames[b].T @ bone_axis_map(skel, b)    # columns: Blender bone axes in ISB world
    M = np.eye(4)
    M[:3, :3] = WORLD_TO_BLENDER @ axes_isb
    M[:3, 3] = to_blender(skel.heads[b])
    return M


@dataclass(frozen=True)
class BonePlan:
    name: str
    parent: str | None
    head: tuple
    tail: tuple
    matrix: tuple            # 4x4 rest matrix, armature space
    collection: str
    deform: bool
    channels: tuple          # ((dof index, euler axis 0/1/2, sign), ...)
    limits: tuple            # per euler axis (min, max) in radians, or None when that axis is locked
    copy_rotation_from: str | None = None   # twist bones follow the ulna ...
    copy_rotation_influence: float = 0.0    # ... by this fraction
    tail_inverse: tuple = ()                # inverse of the rest matrix moved to the tail (for children)


@dataclass(frozen=True, eq=False)
class RigPlan:
    side: str
    armature_name: str
    skin_name: str
    skin_vertices: np.ndarray        # (n, 3) metres, Blender world
    skin_faces: np.ndarray
    bones: tuple                      # BonePlan, parents first
    vertex_groups: dict               # bone name -> (vertex ids, weights)
    bone_meshes: dict = field(default_factory=dict)   # bone name -> (vertices m, faces)
    landmarks: dict = field(default_factory=dict)     # landmark name -> (position m, bone name)
    skeleton_record: str = ""         # the hand's own skeleton (:func:`..io.skeleton_record`), kept on the armature
    preset_tuning: dict = field(default_factory=dict)   # the presets fitted to its skin (control_drivers.Tuning)
    correctives: "CorrectiveKeyPlan | None" = None      # pose-space corrective shape keys (:func:`corrective_key_plan`)


def channels(skel: Skeleton, b: int):
    """Euler channels of bone b's DOFs: (dof index, Blender axis, sign)."""
    P = bone_axis_map(skel, b)
    out = []
    for i in skel.dofs_of(b):
        a = P.T @ skel.dof_axis[i]              # the DOF axis in Blender bone coordinates
        k = int(np.argmax(np.abs(a)))
        if not np.isclose(abs(a[k]), 1.0, atol=1e-9):
            raise ValueError(f"DOF {skel.dof_names[i]} is not along a bone axis")
        out.append((int(i), k, float(np.sign(a[k]))))
    return tuple(out)


def euler_from_angles(skel: Skeleton, angles) -> dict[str, tuple]:
    """Blender ``rotation_euler`` (YXZ mode) of every bone with DOFs for joint angles (D,)."""
    out = {}
    names = skel.names
    for b in range(skel.n_bones):
        ch = channels(skel, b)
        if ch:
            e = [0.0, 0.0, 0.0]
            for i, k, s in ch:
                e[k] = s * float(angles[i])
            out[names[b]] = tuple(e)
    return out


def root_basis(skel: Skeleton, pose: Pose) -> np.ndarray:
    """4x4 ``matrix_basis`` of the root bone in Blender for the pose's global rotation and translation
    (global scale is not part of a Blender pose)."""
    r = skel.bone(naming.WRIST)
    rest = blender_rest_matrix(skel, r)
    R = np.eye(4)
    R[:3, :3] = WORLD_TO_BLENDER @ rotvec_to_matrix(pose.root_rotation) @ WORLD_TO_BLENDER.T
    T = np.eye(4)
    T[:3, 3] = np.asarray(pose.root_translation) @ WORLD_TO_BLENDER.T * MM_TO_M
    # posed armature-space matrix = T * R * rest (rotation about the rest head) = rest * basis
    head = np.eye(4)
    head[:3, 3] = rest[:3, 3]
    posed = T @ head @ R @ np.linalg.inv(head) @ rest
    return np.linalg.inv(rest) @ posed


def _limits(skel, b, ch):
    limits = [None, None, None]
    for i, k, s in ch:
        lo, hi = s * skel.dof_min[i], s * skel.dof_max[i]
        limits[k] = (float(min(lo, hi)), float(max(lo, hi)))
    return tuple(limits)


@dataclass(frozen=True, eq=False)
class RestBones:
    """Rest bones in Blender armature space (metres), the skeleton's in its order and then the forearm twist
    bones: ``names``, ``heads``/``tails (N, 3)``, ``matrices (N, 4, 4)`` (columns: bone X, Y, Z, head) and
    ``tail_inverses (N, 4, 4)``, the inverse of each rest matrix moved to the bone's tail (the parent inverse
    of an object parented to the bone); ``twist_names`` from the radius through the twist bones to the ulna."""

    names: tuple
    heads: np.ndarray
    tails: np.ndarray
    matrices: np.ndarray
    tail_inverses: np.ndarray
    twist_names: tuple


def rest_bones(skel: Skeleton, side: str) -> RestBones:
    """The rest bones of a skeleton with the forearm twist chain (paper 1 eq. 6): twist bones along the ulna's
    kinematic bone (the pronation axis), children of the radius (:func:`bone_plans` gives them their
    channels and constraints)."""
    names = list(skel.names)
    heads = [to_blender(skel.heads[b]) for b in range(skel.n_bones)]
    tails = [to_blender(skel.tails[b]) for b in range(skel.n_bones)]
    matrices = [blender_rest_matrix(skel, b) for b in range(skel.n_bones)]
    u, r = skel.bone(naming.ULNA), skel.bone(naming.RADIUS)
    head, tail = skel.heads[u], skel.tails[u]
    step = (tail - head) / TWIST_SEGMENTS
    twist_names = [names[r]]
    for k in range(1, TWIST_SEGMENTS):
        name = naming.full_name(f"forearm_twist{k}", side)
        M = matrices[u].copy()
        M[:3, 3] = to_blender(head + k * step)
        names.append(name)
        heads.append(to_blender(head + k * step))
        tails.append(to_blender(head + (k + 0.5) * step))
        matrices.append(M)
        twist_names.append(name)
    twist_names.append(names[u])
    matrices, tails = np.array(matrices), np.array(tails)
    at_tail = matrices.copy()
    at_tail[:, :3, 3] = tails
    return RestBones(names=tuple(names), heads=np.array(heads), tails=tails, matrices=matrices,
                     tail_inverses=np.linalg.inv(at_tail), twist_names=tuple(twist_names))


def bone_plans(skel: Skeleton, side: str) -> tuple[list, list]:
    """Bone plans of a skeleton, parents first, with the forearm twist chain; returns ``(plans, twist chain
    names from the radius to the ulna)``."""
    rest = rest_bones(skel, side)
    names = skel.names
    u, r = skel.bone(naming.ULNA), skel.bone(naming.RADIUS)

    def rest_of(i):
        return dict(head=tuple(rest.heads[i]), tail=tuple(rest.tails[i]), matrix=tuple(map(tuple, rest.matrices[i])),
                    tail_inverse=tuple(map(tuple, rest.tail_inverses[i])))

    bones = []
    for b in range(skel.n_bones):
        ch = channels(skel, b)
        p = skel.parents[b]
        bones.append(BonePlan(
            name=names[b], parent=names[p] if p >= 0 else None,
            collection=naming.collection_of(skel.base_names[b]), deform=bool(skel.deform[b]),
            channels=ch, limits=_limits(skel, b, ch), **rest_of(b)))
    # the twist bones copy the ulna's local rotation with influence t
    for k in range(1, TWIST_SEGMENTS):
        i = skel.n_bones + k - 1
        bones.append(BonePlan(
            name=rest.names[i], parent=names[r], collection="Arm", deform=True, channels=(),
            limits=(None, None, None), copy_rotation_from=names[u], copy_rotation_influence=k / TWIST_SEGMENTS,
            **rest_of(i)))
    return bones, list(rest.twist_names)


def build_plan(ref: Reference, with_bones=True, with_landmarks=True, correctives=None, tuning=None) -> RigPlan:
    """The whole plan for "Add > Anatomic Hand"; ``correctives`` (a :class:`..correctives.Correctives` of the
    reference's skin) become shape keys driven by the bones (None: plain linear blend skinning); ``tuning``: the
    presets fitted to a personal hand's skin (:func:`.reference_files.read_presets`; None: as designed)."""
    skel = ref.skeleton
    names = skel.names
    bones, twist_names = bone_plans(skel, ref.side)
    groups = _vertex_groups(ref, twist_names)
    bone_meshes = {}
    if with_bones:
        for base, (v, f) in ref.bones.items():
            bone_meshes[naming.full_name(base, ref.side)] = (to_blender(v), f)
    landmarks = {}
    if with_landmarks:
        W = ref.weights
        for name, pos in ref.landmarks.items():
            row = W[ref.landmark_vertices[name]].toarray().ravel()
            landmarks[name] = (to_blender(pos), names[int(np.argmax(row))])
    return RigPlan(
        side=ref.side, armature_name=naming.full_name(naming.ARMATURE, ref.side),
        skin_name=naming.full_name(naming.SKIN, ref.side), skin_vertices=to_blender(ref.skin_vertices),
        skin_faces=ref.skin_faces, bones=tuple(bones), vertex_groups=groups, bone_meshes=bone_meshes,
        landmarks=landmarks, skeleton_record=io.skeleton_record(ref.skeleton),
        correctives=None if correctives is None else corrective_key_plan(skel, correctives),
        preset_tuning=tuning.record() if tuning is not None and tuning != type(tuning)() else {})


# ---------------------------------------------------------------------------------------------------------
# Pose-space correctives in Blender: shape keys driven by the bones' rotations (issue 19)
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CorrectiveKey:
    """One corrective shape key: ``deltas (n, 3)`` Blender metres (rest frame, added before the Armature
    modifier), driven by the sum of the Euler channels ``channels`` (``(bone, channel)`` pairs, channel 0, 1,
    2: x, y, z of the bone's local rotation after constraints; one pair for a single DOF's key, several for a
    combination key) through the piecewise-linear map ``points`` ((channel sum in radians, key value), sorted,
    constant beyond the ends): a plain SUM driver and an F-curve, so the rig works without the add-on."""

    name: str
    channels: tuple
    points: tuple
    deltas: np.ndarray


@dataclass(frozen=True, eq=False)
class CorrectiveKeyPlan:
    keys: tuple          # CorrectiveKey, in the order of the correctives' keys


def corrective_key_plan(skel: Skeleton, corr) -> CorrectiveKeyPlan:
    """Shape keys for correctives ``corr`` (:class:`..correctives.Correctives`): each DOF a key follows found on
    its bone's Euler channel (:func:`channels`, the sign folded into the map's angles: the DOFs a combination
    key sums must all turn their channels the same way), its knots as F-curve points."""
    where = {i: (b, k, s) for b in range(skel.n_bones) for i, k, s in channels(skel, b)}
    drive = corr.driving(skel.n_dofs)
    n = corr.n_vertices
    keys = []
    for j, name in enumerate(corr.names):
        row = drive[j]
        if not np.all(row.data == 1.0):
            raise SkeletonError(f"key {name!r}: a driver sums channels; it cannot weight them")
        found = [where[int(i)] for i in row.indices]
        signs = {s for _, _, s in found}
        if len(signs) != 1:
            raise SkeletonError(f"key {name!r} sums channels that turn opposite ways: a SUM driver cannot")
        s = signs.pop()
        left, peak, right = (float(x) for x in corr.knots[j])
        points = [(s * a, v) for a, v in ((left, 0.0), (peak, 1.0), (right, 0.0)) if np.isfinite(a)]
        deltas = to_blender(corr.deltas[j].toarray().reshape(n, 3))
        keys.append(CorrectiveKey(name, tuple((skel.names[b], k) for b, k, _ in found), tuple(sorted(points)),
                                  deltas))
    return CorrectiveKeyPlan(tuple(keys))


def _vertex_groups(ref: Reference, twist_names) -> dict:
    """Vertex groups from the reference's heat weights (see :func:`vertex_groups`)."""
    return vertex_groups(ref.skeleton, ref.weights, ref.binding, twist_names)


def vertex_groups(skel: Skeleton, weights, binding, twist_names) -> dict:
    """Vertex groups from skin weights; the forearm share is spread over the twist chain by t."""
    W = weights.tocsc()
    groups: dict[str, list] = {}
    r, u = skel.bone(naming.RADIUS), skel.bone(naming.ULNA)
    for b in range(skel.n_bones):
        if b in (r, u) or not skel.deform[b]:
            continue
        col = W[:, b]
        if col.nnz:
            groups[skel.names[b]] = [col.indices.astype(np.int64), col.data.astype(float)]
    idx, share = binding.forearm_idx, binding.forearm_w
    pos = binding.twist_t[idx] * TWIST_SEGMENTS
    k = np.minimum(np.floor(pos).astype(int), TWIST_SEGMENTS - 1)
    lam = pos - k
    for j, name in enumerate(twist_names):
        w = np.where(k == j, share * (1 - lam), 0.0) + np.where(k + 1 == j, share * lam, 0.0)
        sel = w > 0
        if sel.any():
            groups[name] = [idx[sel], w[sel]]
    return {k: (np.asarray(v[0]), np.asarray(v[1])) for k, v in groups.items()}


def mesh_rig_plan(skel: Skeleton, weights, rest_vertices_mm) -> tuple:
    """``(bone plans, vertex groups)`` for rigging an artist's mesh with a fitted skeleton (ISB world, mm)."""
    from .skinning import bind

    bones, twist = bone_plans(skel, skel.side)
    return bones, vertex_groups(skel, weights, bind(skel, rest_vertices_mm, weights), twist)


# ---------------------------------------------------------------------------------------------------------
# Shape model in Blender: shape keys, and the skeleton of every shape (issue "PCA shape-key sliders")
# ---------------------------------------------------------------------------------------------------------
SLIDER_RANGE = (-3.0, 3.0)     # standard deviations


@dataclass(frozen=True, eq=False)
class ShapeKeyPlan:
    """Shape keys of a shape model on the rigged hand, all in Blender metres in the hand's frame.

    ``basis (n, 3)`` the skin at the model's mean; ``deltas (K, n, 3)`` one standard deviation of each mode;
    the same for each bone mesh (``bone_mesh_basis``/``bone_mesh_deltas``, by bone name) and the landmark
    vertices. ``skeleton_mean (B, 18)`` and ``skeleton_modes (K, B, 18)`` (mm, per standard deviation; see
    :mod:`.shape_model`) give every shape its own skeleton through :func:`shaped_bone_plans`.
    """

    side: str
    key_names: tuple
    slider_range: tuple
    basis: np.ndarray
    deltas: np.ndarray
    bone_mesh_basis: dict
    bone_mesh_deltas: dict
    skeleton_mean: np.ndarray
    skeleton_modes: np.ndarray
    landmark_basis: dict
    landmark_deltas: dict


def shape_key_plan(model, ref: Reference) -> ShapeKeyPlan:
    """Plan for "Add Shape Model": the model moved into the reference's frame (its mean skeleton's wrist on
    the reference's wrist) and expressed per standard deviation."""
    from .errors import AnatomicHandError

    if model.side != ref.side:
        raise AnatomicHandError(f"the shape model is of a {model.side} hand and the rig of a {ref.side} one")
    if model.mean.shape != ref.skin_vertices.shape or tuple(model.bone_names) != ref.skeleton.names:
        raise AnatomicHandError("the shape model was built on another reference (vertex count or bones differ); "
                                "rebuild it from fits of this version's reference")
    skel = ref.skeleton
    root = skel.bone(naming.WRIST)
    offset = skel.heads[root] - model.skeleton_mean[root, 0:3]
    y_mean = model.skeleton_mean.copy()
    y_mean[:, 0:3] += offset
    y_mean[:, 3:6] += offset
    y_mean[:, [9, 13, 17]] += offset                 # translation column of each bone's 3x4 affine map
    y_modes = model.skeleton_modes * model.sd[:, None, None]
    deltas_mm = model.modes * model.sd[:, None, None]
    bone_basis, bone_deltas = {}, {}
    for base, (v, _) in ref.bones.items():
        b = skel.bone(base)
        A = y_mean[b, 6:18].reshape(3, 4)
        dA = y_modes[:, b, 6:18].reshape(-1, 3, 4)
        name = naming.full_name(base, ref.side)
        bone_basis[name] = to_blender(v @ A[:, :3].T + A[:, 3])
        bone_deltas[name] = to_blender(np.einsum("kij,nj->kni", dA[:, :, :3], v) + dA[:, None, :, 3])
    lm_ids = {k: int(i) for k, i in ref.landmark_vertices.items()}
    basis = to_blender(model.mean + offset)
    deltas = to_blender(deltas_mm)
    return ShapeKeyPlan(
        side=ref.side, key_names=tuple(naming.shape_key(k) for k in range(model.n_modes)), slider_range=SLIDER_RANGE,
        basis=basis, deltas=deltas, bone_mesh_basis=bone_basis, bone_mesh_deltas=bone_deltas,
        skeleton_mean=y_mean, skeleton_modes=y_modes,
        landmark_basis={k: basis[i] for k, i in lm_ids.items()},
        landmark_deltas={k: deltas[:, i] for k, i in lm_ids.items()})


def shaped_skeleton(skel: Skeleton, skeleton_mean, skeleton_modes, z) -> Skeleton:
    """The skeleton of the shape with coefficients ``z`` (standard deviations): joint centres and tails from
    the model, bone frames of the reference (scaling moves joints along fixed bone directions, so a linear
    combination of shapes keeps every bone's direction)."""
    from dataclasses import replace

    z = np.asarray(z, float).ravel()
    modes = np.asarray(skeleton_modes, float).reshape(-1, skel.n_bones, 18)
    y = np.asarray(skeleton_mean, float).reshape(skel.n_bones, 18) + np.tensordot(z, modes[:len(z)], axes=1)
    return replace(skel, heads=y[:, 0:3].copy(), tails=y[:, 3:6].copy())


def shaped_bone_plans(skel: Skeleton, skeleton_mean, skeleton_modes, z) -> list:
    """Bone plans (heads, tails, rest matrices, twist chain) for the shape with coefficients ``z``."""
    return bone_plans(shaped_skeleton(skel, skeleton_mean, skeleton_modes, z), skel.side)[0]


def shaped_rest_bones(skel: Skeleton, skeleton_mean, skeleton_modes, z) -> RestBones:
    """:func:`rest_bones` of the shape with coefficients ``z``: all a slider change moves (the add-on's sync)."""
    return rest_bones(shaped_skeleton(skel, skeleton_mean, skeleton_modes, z), skel.side)


def shaped_points(basis, deltas, z) -> np.ndarray:
    """``basis + sum_k z_k deltas_k`` for points carried by shape keys (the landmarks)."""
    z = np.asarray(z, float).ravel()
    return np.asarray(basis, float) + np.tensordot(z, np.asarray(deltas, float)[:len(z)], axes=1)


def key_positions(basis, deltas) -> np.ndarray:
    """Absolute positions ``(K, n, 3) float32`` of each shape key (Blender stores keys as positions)."""
    return (np.asarray(basis, float)[None] + np.asarray(deltas, float)).astype(np.float32)


def transform_points(points, matrix) -> np.ndarray:
    """Points ``(n, 3)`` under a 4x4 matrix (an object's world matrix)."""
    M = np.asarray(matrix, float)
    return np.asarray(points, float) @ M[:3, :3].T + M[:3, 3]


def undo_placement(root_rotation_rotvec, root_translation) -> np.ndarray:
    """4x4 matrix taking a fitted scan's frame back to the reference's (the inverse of the fit's rigid
    placement of the root), so renders see the hand as they see the reference."""
    R = rotvec_to_matrix(np.asarray(root_rotation_rotvec, float))
    M = np.eye(4)
    M[:3, :3] = R.T
    M[:3, 3] = -R.T @ np.asarray(root_translation, float)
    return M
