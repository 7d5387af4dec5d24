"""Pose-space corrective shapes that keep the skin's volume at the joints (issue 19).

Linear blend skinning (:mod:`.skinning`, paper 1 eq. 5) averages the bones' maps at a bent joint, which
shrinks the skin there: the built-in hand loses 6.8 cm3 with its index MCP flexed 90 degrees, and the concave
side folds through itself. A corrective is a rest-space offset per vertex that a joint angle fades in, as a
shape key, so that linear blend skinning of the offset rest shape is the corrected skin.

Target. The reference skin is an implicit surface (:mod:`.anatomy.skin_shape`), so its posed version is
known: the same tissue primitives carried by the posed bones (``SkinShape(TissuePose.of(skel, state))``). A
tube bent about an axis through its centre keeps its volume (Pappus: the convex side gains the wedge the
concave side overlaps), so the posed field is the shape to aim for. Each sample pose is corrected as implicit
skinning does (Vaillant et al. 2013, "Implicit skinning: real-time skin deformation with contact
modeling"):

1. every skin vertex is posed by linear blend skinning; those whose posed field value differs from their rest
   value (the surface polygonisation's own offset, which so cancels) form the region, grown by
   :data:`RINGS` rings of neighbours; nothing else moves (there linear blend skinning is rigid and exact);
2. march and relaxation in one (:func:`_fit`): Gauss-Newton on the region's vertices, each pulled along the
   posed field's gradient to its rest value while keeping its rest offset from its neighbours' mean (carried
   by its own skinning map, so the rest pose and rigid parts are fixed points); the concave crease is bridged
   rather than clumped or folded; the region's border ring holds still;
3. the volume the posed field itself gains or loses (the blends between parts change as the parts turn,
   and contact loses the parts' overlap) is put back by a normal offset of the region, away from contact and
   tapered over its outer rings (:data:`VOLUME_RAMP_RINGS`), so the corrected skin keeps the rest volume;
4. faces that still cross (at the sharpest creases, 3.3 mm triangles cannot follow the fold) are smoothed
   apart (:func:`_untangle`); steps 3 and 4 run twice.

Contact. Where a joint brings two parts of the hand together (a finger abducted into its neighbour, the upper
arm onto the forearm), the union of the parts' fields has no surface between them, and marching the skin of
one into the other would wrap it around the other part. So every vertex belongs to a part (the one whose field
is lowest at its rest position: a digit, the palm, the forearm or the upper-arm stub) and may not go deeper
into the other parts' union than at rest nor closer than :data:`GAP_MM` to it:
``f_own - f_others <= max(rest value, -GAP_MM)``. Its target is the zero of
``g = max(F - F_rest_value, f_own - f_others - allowance)``: the posed surface, or a contact sheet on the
bisector between the parts, :data:`GAP_MM` from the other part's sheet.

Keys. For every DOF the samples lie at fractions :data:`SAMPLE_FRACTIONS` of each side of its range (by the
side's extent), and each sample's corrective (the correction mapped back to rest space by the inverse of each
vertex's blended linear map, so that LBS(rest + delta) = target) is a key whose value is a hat function of the
DOF's angle: 1 at its sample, 0 at the neighbouring samples (and at rest), the outermost one open (1 beyond
its sample). A single DOF's correction is then linear between its samples and exact at them; combined poses
sum the keys (the usual pose-space approximation). The figures, and what is weak, are in docs/correctives.md
(``tools/eval_correctives.py``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import geometry, kinematics, naming, skinning
from .errors import InputError, SkeletonError
from .skeleton import MIRROR, Skeleton

# Parameters of the method (all "design": chosen on the built-in hand by tools/eval_correctives.py)
# a side of a DOF's range is sampled at these fractions of it, by its extent in degrees (at most ...: fractions)
SAMPLE_FRACTIONS = ((20.0, (1.0,)), (60.0, (0.5, 1.0)), (100.0, (1.0 / 3.0, 2.0 / 3.0, 1.0)),
                    (180.0, tuple(k / 6.0 for k in range(1, 7))))
GAP_MM = 1.0              # two parts in contact keep their skins this far apart (field units, ~mm)
OFF_TARGET_MM = 1e-3      # a posed vertex this far off its rest field value (or inside contact) is corrected
RINGS = 3                 # the corrected region: off-target vertices and this many rings of neighbours
FIT_STEPS = 10            # Gauss-Newton steps of the fit (march and relaxation in one, :func:`_fit`) ...
FIT_STEPS_MARCHING = 40   # ... or up to this many while a vertex still moves the longest step allowed ...
SMOOTHNESS = 0.5          # ... the weight of keeping the rest spacing against reaching the target ...
FIT_DAMPING = 0.05        # ... a Levenberg-Marquardt damping (per mm^2 of step) ...
FIT_CG_RTOL = 1e-8        # ... each step's linear system solved by conjugate gradients to this residual ...
FIT_CG_ITERATIONS = 1000  # ... in at most this many iterations, ...
MAX_STEP_MM = 1.5         # ... and no vertex moves farther in one step
GRADIENT_H_MM = 0.05      # central differences of the fields
UNTANGLE_STEPS = 30       # smoothing sweeps at most where faces still cross after the fit
VOLUME_RAMP_RINGS = 3     # the volume offset grows from 0 at the region's border over this many rings
VOLUME_TOL_CM3 = 0.02     # the volume offset is refined until the volume is this close to the rest volume ...
VOLUME_STEPS = 3          # ... or for this many steps
CONTACT_FREE_MM = 3.0     # the volume offset fades out within this much (field units) of a contact
KEEP_MM = 1e-3            # a vertex's rest-space offset shorter than this is not stored
CACHE_NAME = "correctives"  # the built-in hand's entry in the disk cache and the shipped data (:mod:`.cache`)


@dataclass(frozen=True, eq=False)
class Correctives:
    """Corrective shape keys of one skin, ``K`` keys over ``n`` vertices.

    ``dofs (K,) int``: the skeleton DOF (index into ``skel.dof_names`` / the angles) that drives key k.
    ``knots (K, 3)`` radians ``(left, peak, right)``: key k's value is piecewise linear through (left, 0),
    (peak, 1), (right, 0) and constant outside; left / right may be -inf / inf (open: 1 beyond the peak).
    ``deltas (K, 3 n)`` CSR: row k holds key k's rest-space offsets of the skin vertices, x, y, z interleaved,
    only of the vertices it moves. ``names (K,)``: a shape-key name per key ("corrective middle2.R flexion
    +100"). ``drive (K, D)`` CSR, when some keys are combination keys (``dofs[k] = -1``, :func:`combined`):
    key k's argument is ``drive[k] @ angles``, the sum of several DOFs' angles (a single key's row holds one 1
    at its DOF); None when every key follows its own DOF.
    """

    dofs: np.ndarray
    knots: np.ndarray
    deltas: sp.csr_matrix
    names: tuple[str, ...]
    drive: sp.csr_matrix | None = None

    @property
    def n_vertices(self) -> int:
        return self.deltas.shape[1] // 3

    def arguments(self, angles) -> np.ndarray:
        """``(K,)`` what each key's value is a function of: its DOF's angle, or a combination key's sum of
        angles (:attr:`drive`), for a pose's DOF angles ``(D,)`` (radians, skeleton order)."""
        a = np.asarray(angles, float)
        need = self.drive.shape[1] if self.drive is not None else int(self.dofs.max()) + 1 if len(self.dofs) else 0
        if a.ndim != 1 or a.shape[0] < need:
            raise SkeletonError(f"expected the skeleton's DOF angles (a 1-d array of at least {need}), got shape "
                                f"{a.shape}")
        return a[self.dofs] if self.drive is None else self.drive @ a[:need]

    def values(self, angles) -> np.ndarray:
        """``(K,)`` the keys' values for a pose's DOF angles ``(D,)`` (radians, skeleton order)."""
        x = self.arguments(angles)
        left, peak, right = self.knots.T
        with np.errstate(invalid="ignore", divide="ignore"):
            rise = np.where(np.isinf(left), 1.0, np.clip((x - left) / (peak - left), 0.0, 1.0))
            fall = np.where(np.isinf(right), 1.0, np.clip((right - x) / (right - peak), 0.0, 1.0))
        return np.where(x <= peak, rise, fall)

    def offsets(self, angles) -> np.ndarray:
        """``(n, 3)`` the rest-space offset of every vertex, ``sum_k values_k delta_k``."""
        return np.asarray(self.deltas.T @ self.values(angles)).reshape(-1, 3)

    def only(self, names) -> "Correctives":
        """The keys among ``names``, in this set's order (a skin whose artist deleted some keys deforms by the
        rest); a name this set does not have is an error."""
        wanted = set(names)
        unknown = sorted(wanted - set(self.names))
        if unknown:
            raise InputError(f"no corrective key named {unknown[0]!r} among these {len(self.names)} keys")
        keep = np.array([k for k, n in enumerate(self.names) if n in wanted], int)
        return Correctives(self.dofs[keep], self.knots[keep], self.deltas[keep], tuple(self.names[k] for k in keep),
                           None if self.drive is None else self.drive[keep])

    def driving(self, n_dofs: int) -> sp.csr_matrix:
        """``(K, n_dofs)``: :attr:`drive`, or the single keys' rows (one 1 at each key's DOF)."""
        if self.drive is not None:
            return self.drive
        K = len(self.dofs)
        return sp.csr_matrix((np.ones(K), (np.arange(K), self.dofs)), shape=(K, n_dofs))


def pose_corrected(state, binding: skinning.SkinBinding, rest_vertices, corr: Correctives | None,
                   angles) -> np.ndarray:
    """Posed skin ``(n, 3)``: linear blend skinning of the rest vertices plus the correctives' offsets at
    ``angles`` (the DOF angles ``state`` was made from), what Blender's shape keys under an armature give
    (:func:`.skinning.pose_vertices` with ``offsets``); with no correctives, or none active, plain LBS."""
    if corr is None:
        return skinning.pose_vertices(state, binding, rest_vertices)
    if corr.n_vertices != len(rest_vertices):
        raise InputError(f"the correctives are for a skin of {corr.n_vertices} vertices, not {len(rest_vertices)}")
    vals = corr.values(angles)
    active = np.flatnonzero(vals)
    if not len(active):
        return skinning.pose_vertices(state, binding, rest_vertices)
    rows = corr.deltas if len(active) == len(vals) else corr.deltas[active]
    off = np.asarray(rows.T @ vals[active]).reshape(-1, 3)
    if rows.nnz > 3 * len(off):              # much of the skin moves: pose every vertex's offset
        return skinning.pose_vertices(state, binding, rest_vertices, offsets=off)
    moved = np.zeros(len(off), bool)
    moved[rows.indices // 3] = True
    return skinning.pose_vertices(state, binding, rest_vertices, offsets=off, moved=np.flatnonzero(moved))


# ---------------------------------------------------------------------------------------------------------
# Samples: the corrected skin of one pose
# ---------------------------------------------------------------------------------------------------------
# the parts a vertex may belong to for contact (each the keys of its pieces in SkinShape.parts): each digit
# (its segments blend into one another at a bent joint: a crease, not a contact), the palm, the forearm and the
# upper-arm stub
PIECES = (*(tuple(("digit", d, k) for k in range(3)) for d in naming.DIGITS), (("palm", 0),), (("forearm", 0),),
          (("upper_arm", 0),))


@dataclass(frozen=True, eq=False)
class Skin:
    """What every sample of one skin needs: the skeleton and binding, rest ``vertices (n, 3)`` and ``faces``,
    the rest field value ``iso (n,)`` at each vertex, its part ``piece (n,)`` (index into :data:`PIECES`),
    its contact ``allowance (n,)``, its rest offset ``umbrella (n, 3)`` from its neighbours' mean, the
    neighbour matrix ``adjacency`` (CSR, 0/1) and the rest volume (mm3)."""

    skel: Skeleton
    binding: skinning.SkinBinding
    vertices: np.ndarray
    faces: np.ndarray
    iso: np.ndarray
    piece: np.ndarray
    allowance: np.ndarray
    umbrella: np.ndarray
    adjacency: sp.csr_matrix
    volume: float


def skin_of(ref) -> Skin:
    """The :class:`Skin` of a right reference hand (its skin is the polygonised :class:`SkinShape`)."""
    from .anatomy.skin_shape import SkinShape, TissuePose

    skel, v, f = ref.skeleton, ref.skin_vertices, ref.skin_faces
    zero = SkinShape(TissuePose.of(skel, kinematics.forward(skel, kinematics.Pose.rest(skel))))
    part = zero.parts(v)
    values = np.stack([_own(part, group) for group in PIECES], axis=1)
    piece = np.argmin(values, axis=1)
    # at rest the forearm's and the upper arm's copies agree around the elbow: a tie goes by the elbow's height
    lower, upper = PIECES.index((("forearm", 0),)), PIECES.index((("upper_arm", 0),))
    arm = np.isin(piece, (lower, upper))
    elbow = skel.heads[skel.bone(naming.HUMERUS)][1]
    piece[arm] = np.where(v[arm, 1] > elbow, upper, lower)
    allowance = np.maximum(_contact(part, piece), -GAP_MM)
    A = geometry.adjacency(f, len(v))
    deg = np.asarray(A.sum(axis=1)).ravel()
    umbrella = v - (A @ v) / deg[:, None]
    return Skin(skel, ref.binding, v, f, SkinShape()(v), piece, allowance, umbrella, A,
                geometry.mesh_volume(v, f))


def _contact(part: dict, piece) -> np.ndarray:
    """``f_own - f_others`` at points with parts' distances ``part`` and owners ``piece``: how far into the
    union of the other parts each point lies (positive: inside it)."""
    from .anatomy.skin_shape import SkinShape

    out = np.empty(len(piece))
    for j, group in enumerate(PIECES):
        sel = piece == j
        if sel.any():
            sub = {k: val[sel] for k, val in part.items()}
            out[sel] = _own(sub, group) - SkinShape.combine(sub, without=group)
    return out


def _own(part: dict, group) -> np.ndarray:
    """The distance of one part of :data:`PIECES` (a digit: its segments and creases blended)."""
    from .anatomy.skin_shape import SkinShape

    if len(group) == 1:
        return part[group[0]]
    d = group[0][1]
    return SkinShape.digit_union([part[key] for key in group], [part[("crease", d, k)] for k in (1, 2)])


def _target_and_gradient(shape, skin: Skin, idx, x):
    """``g (m,)`` at points ``x (m, 3)`` of vertices ``idx`` (module docstring), the gradient ``(m, 3)`` of its
    active term, and the contact slack ``allowance - (f_own - f_others) (m,)``."""
    from .anatomy.skin_shape import SkinShape

    h = GRADIENT_H_MM
    m = len(idx)
    offsets = np.concatenate([np.zeros((1, 3)), h * np.eye(3), -h * np.eye(3)])
    pts = (x[None, :, :] + offsets[:, None, :]).reshape(-1, 3)
    part = shape.parts(pts)
    own = np.tile(skin.piece[idx], 7)
    F = SkinShape.combine(part).reshape(7, m)
    C = _contact(part, own).reshape(7, m)
    surface = F - skin.iso[idx]
    contact = C - skin.allowance[idx]
    use_contact = contact[0] > surface[0]
    term = np.where(use_contact, contact, surface)
    grad = (term[1:4] - term[4:7]).T / (2 * h)
    return term[0], grad, -contact[0]


def _rings(adjacency, seed, rings):
    """Ring distance of every vertex from the ``seed`` mask, up to ``rings`` (beyond: ``rings + 1``)."""
    n = adjacency.shape[0]
    depth = np.full(n, rings + 1)
    depth[seed] = 0
    front = seed.copy()
    for r in range(1, rings + 1):
        front = (adjacency @ front.astype(float) > 0) & (depth > r)
        depth[front] = r
        front = depth <= r
    return depth


def _fit(shape, skin: Skin, state, region, free, start):
    """Positions ``(len(region), 3)`` of the region's vertices on their targets and as smooth as their rest
    shape, and their contact slack: Gauss-Newton on ``sum_i g_i(x_i)^2 + SMOOTHNESS sum_i |x_i - mean_j x_j -
    M_i u_i|^2`` over the ``free`` vertices (the region's border ring holds still), with ``u_i`` vertex i's
    rest offset from its neighbours' mean and ``M_i`` its blended linear map. The field term pulls each vertex
    along the field's gradient onto its target (the march), the second keeps the rest spacing in the tangent
    plane and bridges a crease the vertices cannot all reach without folding (the relaxation)."""
    x = start.copy()
    M = skinning.blended_transforms(state, skinning.subset(skin.binding, region))[:, :, :3]
    carried = np.einsum("nij,nj->ni", M, skin.umbrella[region])
    A = skin.adjacency[region][:, region]
    deg = np.asarray(skin.adjacency[region].sum(axis=1)).ravel()
    outside = skin.adjacency[region] @ x - A @ x[region]          # the neighbours outside the region (fixed)
    m = len(region)
    f_idx = np.flatnonzero(free)
    L = (sp.identity(m, format="csr") - sp.diags(1.0 / deg) @ A).tocsr()
    L_free, L_fixed = L[:, f_idx], L[:, np.flatnonzero(~free)]
    rhs_smooth = carried + outside / deg[:, None]
    LtL = (L_free.T @ L_free).tocsc()
    # what no step changes (only the free vertices move): the smoothness's normal matrix and right-hand side,
    # the damping; unknown (k, c) at c * len(f_idx) + k, coordinates blocked
    k = len(f_idx)
    smooth = SMOOTHNESS * sp.block_diag([LtL] * 3)
    D = sp.identity(3 * k) * FIT_DAMPING
    b_smooth = L_free.T @ (rhs_smooth - L_fixed @ x[region][~free])     # L_free x_free should equal the ( )
    for k_step in range(1, FIT_STEPS_MARCHING + 1):
        g, grad, slack = _target_and_gradient(shape, skin, region, x[region])
        gf, nf, xf = g[f_idx], grad[f_idx], x[region][f_idx]
        N = sp.bmat([[sp.diags(nf[:, a] * nf[:, b]) for b in range(3)] for a in range(3)])
        lhs = (N + smooth + D).tocsr()
        b_field = (np.einsum("ij,ij->i", nf, xf) - gf)[:, None] * nf              # N x0 - g n
        rhs = (b_field + SMOOTHNESS * b_smooth + FIT_DAMPING * xf).T.ravel()
        # symmetric positive definite, well conditioned by the damping: conjugate gradients from the current
        # positions, Jacobi-preconditioned
        jacobi = sp.diags(1.0 / lhs.diagonal())
        sol, _ = spla.cg(lhs, rhs, x0=xf.T.ravel(), rtol=FIT_CG_RTOL, maxiter=FIT_CG_ITERATIONS, M=jacobi)
        sol = sol.reshape(3, k).T
        step = sol - xf
        length = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, MAX_STEP_MM / np.maximum(length, 1e-300))[:, None]
        new = x[region]
        new[f_idx] += step
        x[region] = new
        if k_step >= FIT_STEPS and length.max() < MAX_STEP_MM:
            break
    _, _, slack = _target_and_gradient(shape, skin, region, x[region])
    return x[region], slack


def _untangle(skin: Skin, x, region, depth):
    """``x`` with the folds left in the region smoothed out: where faces near the region cross, their
    vertices and a ring around them (not the region's border) move halfway to their neighbours' mean, until
    no faces cross (:data:`UNTANGLE_STEPS` at most). At a sharp crease the field term pulls the squeezed
    vertices past each other; smoothing bridges the crease instead."""
    A = skin.adjacency
    deg = np.asarray(A.sum(axis=1)).ravel()
    near = np.zeros(len(x), bool)
    near[region] = True
    faces = skin.faces[near[skin.faces].any(axis=1)]
    movable = np.zeros(len(x), bool)
    movable[region[depth[region] < RINGS]] = True
    x = x.copy()
    for _ in range(UNTANGLE_STEPS):
        pairs = geometry.self_intersections(x, faces)
        if not len(pairs):
            break
        bad = np.zeros(len(x), bool)
        bad[faces[pairs.ravel()].ravel()] = True
        bad |= (A @ bad.astype(float)) > 0
        idx = np.flatnonzero(bad & movable)
        if not len(idx):
            break
        x[idx] += 0.5 * ((A[idx] @ x) / deg[idx, None] - x[idx])
    return x


def _restore_volume(skin: Skin, x, region, weight):
    """``x`` with the region's vertices moved along their normals, by ``weight (len(region),)`` times one
    common length, until the skin's volume is the rest volume (Newton on that length)."""
    x = x.copy()
    for _ in range(VOLUME_STEPS):
        lost = skin.volume - geometry.mesh_volume(x, skin.faces)
        if abs(lost) <= VOLUME_TOL_CM3 * 1000.0 or not weight.any():
            break
        normals = geometry.vertex_normals(x, skin.faces)[region]
        area = geometry.vertex_areas(x, skin.faces)[region]
        x[region] += (lost / np.dot(weight, area)) * weight[:, None] * normals
    return x


def corrected_sample(skin: Skin, angles) -> tuple[np.ndarray, np.ndarray]:
    """The corrected posed skin ``(n, 3)`` of a pose's DOF angles ``(D,)`` (reference proportions) and the
    indices of the vertices it moves (the module docstring's steps 1 to 4)."""
    from .anatomy.skin_shape import SkinShape, TissuePose

    skel = skin.skel
    state = kinematics.forward(skel, kinematics.Pose.rest(skel).with_(angles=np.asarray(angles, float)))
    shape = SkinShape(TissuePose.of(skel, state))
    lbs = skinning.pose_vertices(state, skin.binding, skin.vertices)
    part = shape.parts(lbs)
    surface = SkinShape.combine(part) - skin.iso
    contact = _contact(part, skin.piece) - skin.allowance
    off = np.maximum(surface, contact)
    seed = np.abs(off) > OFF_TARGET_MM
    if not seed.any():
        return lbs, np.zeros(0, np.int64)
    depth = _rings(skin.adjacency, seed, RINGS + 1)
    region = np.flatnonzero(depth <= RINGS)
    x = lbs.copy()
    x[region], slack = _fit(shape, skin, state, region, depth[region] < RINGS, lbs)
    # volume: a normal offset of the region, away from contact, tapered toward its border; then the folds
    # left smoothed out, twice (the second offset makes up for what the smoothing changed)
    ramp = np.clip((RINGS + 1 - depth[region]) / VOLUME_RAMP_RINGS, 0.0, 1.0)
    weight = ramp * np.clip(slack / CONTACT_FREE_MM, 0.0, 1.0)
    for _ in range(2):
        x = _restore_volume(skin, x, region, weight)
        x = _untangle(skin, x, region, depth)
    return x, region


def _rest_offsets(skin: Skin, angles, target, region) -> np.ndarray:
    """Rest-space offsets ``(len(region), 3)`` that LBS carries onto ``target`` at the region's vertices."""
    state = kinematics.forward(skin.skel, kinematics.Pose.rest(skin.skel).with_(angles=np.asarray(angles, float)))
    sub = skinning.subset(skin.binding, region)
    M = skinning.blended_transforms(state, sub)
    lbs = skinning.pose_vertices(state, sub, skin.vertices[region])
    return np.linalg.solve(M[:, :, :3], (target[region] - lbs)[:, :, None])[:, :, 0]


def pip_section(ref, vertices, state, d: int) -> float:
    """Area (mm2) of finger ``d``'s cross-section at its PIP in the skin ``vertices (n, 3)`` posed by ``state``:
    the section of the finger's own skin (the faces whose corners its phalanges dominate) by the plane halfway
    between the proximal and middle phalanx directions through the PIP centre (the issue's measure of a
    flexed joint's collapse)."""
    skel = ref.skeleton
    dom = np.asarray(ref.weights.argmax(axis=1)).ravel()
    own = np.isin(dom, [skel.bone(b) for b in naming.phalanges(d)])
    faces = ref.skin_faces[own[ref.skin_faces].all(axis=1)]
    p, m = skel.bone(naming.proximal(d)), skel.bone(naming.middle(d))
    normal = state.frames[p][:, 1] + state.frames[m][:, 1]
    return geometry.section_area(vertices, faces, state.heads[m], normal)


# ---------------------------------------------------------------------------------------------------------
# Keys
# ---------------------------------------------------------------------------------------------------------
def sample_angles(skel: Skeleton, dof: int) -> list[tuple[float, float, float]]:
    """The knots ``(left, peak, right)`` of DOF ``dof``'s keys, radians: each side of its range sampled at
    :data:`SAMPLE_FRACTIONS` of it; hats between neighbouring samples (rest is the inner neighbour of the
    first), the outermost open."""
    out = []
    for limit in (skel.dof_min[dof], skel.dof_max[dof]):
        extent = abs(np.degrees(limit))
        if extent < 1e-9:
            continue
        fractions = next(f for top, f in SAMPLE_FRACTIONS if extent <= top + 1e-9)
        peaks = [0.0] + [frac * limit for frac in fractions]
        sign = 1.0 if limit > 0 else -1.0
        for k in range(1, len(peaks)):
            inner = peaks[k - 1]
            outer = peaks[k + 1] if k + 1 < len(peaks) else sign * np.inf
            left, right = (inner, outer) if sign > 0 else (outer, inner)
            out.append((left, peaks[k], right))
    return out


def key_name(skel: Skeleton, dof: int, angle: float) -> str:
    """The shape-key name of DOF ``dof``'s corrective at ``angle`` (radians): :func:`..naming.corrective_key`."""
    bone = naming.full_name(skel.base_names[skel.dof_bone[dof]], skel.side)
    return naming.corrective_key(bone, skel.dof_labels[dof], float(np.degrees(angle)))


def build(ref, dofs=None, log=None) -> Correctives:
    """The correctives of a right reference hand (:func:`skin_of`) for ``dofs`` (default every DOF), one key
    per sample of :func:`sample_angles`. ``log(message)`` hears of each DOF's progress."""
    if ref.side != "right":
        raise InputError("correctives are built on the right hand; the left one is its mirror (of_reference)")
    skin = skin_of(ref)
    skel = skin.skel
    dofs = range(skel.n_dofs) if dofs is None else dofs
    rows, cols, vals, key_dofs, knots, names = [], [], [], [], [], []
    for dof in dofs:
        t0 = time.perf_counter()
        for left, peak, right in sample_angles(skel, dof):
            angles = np.zeros(skel.n_dofs)
            angles[dof] = peak
            target, region = corrected_sample(skin, angles)
            if not len(region):
                continue
            delta = _rest_offsets(skin, angles, target, region)
            keep = np.linalg.norm(delta, axis=1) > KEEP_MM
            if not keep.any():
                continue
            k = len(key_dofs)
            ids = region[keep]
            rows.append(np.full(3 * len(ids), k))
            cols.append((3 * ids[:, None] + np.arange(3)).ravel())
            vals.append(delta[keep].ravel())
            key_dofs.append(dof)
            knots.append((left, peak, right))
            names.append(key_name(skel, dof, peak))
        if log:
            log(f"{skel.dof_names[dof]}: {time.perf_counter() - t0:.1f} s")
    n = len(skin.vertices)
    K = len(key_dofs)
    deltas = sp.csr_matrix((np.concatenate(vals) if vals else np.zeros(0),
                            (np.concatenate(rows) if rows else np.zeros(0, int),
                             np.concatenate(cols) if cols else np.zeros(0, int))), shape=(K, 3 * n))
    return Correctives(np.array(key_dofs, np.int64), np.array(knots, float).reshape(K, 3), deltas, tuple(names))


# ---------------------------------------------------------------------------------------------------------
# Combination keys: the whole-hand presets
# ---------------------------------------------------------------------------------------------------------
# Single-DOF keys summed do not add up in a whole-hand pose: the Fist with them folds in 306 face pairs, the
# Point in 211, while the same corrector applied to the whole pose at once folds nowhere and keeps the volume
# (-0.03 cm3 for both; keys per joint row only halve the folds: docs/correctives.md). So each of these poses
# gets keys of its own along its way from rest, driven by the sum of its curled digits' flexion angles (the
# digits' phalanx flexions: a plain SUM driver in Blender, every one of those channels turning the same way):
# (pose, its curled digits). The Point's digits are a subset of the Fist's, so each fires on the other's way:
# the keys are solved together, exact at every sample.
COMBINATIONS = (("point", (1, 3, 4, 5)), ("fist", (1, 2, 3, 4, 5)))
# samples along each pose from rest, hats between them (the last open), the first rising from COMBINATION_START
# of the pose: below half a Fist or Point no combination key moves anything. Measured (session 18, 20 poses:
# 12 random ordinary ones, 8 curled near the Fist): 0.5 / (0.7, 0.85, 1.0) leaves the ordinary poses as the
# single keys do and folds least on the curled ones (1,152 face pairs against the single keys' 1,557; with
# (0.6, 1.0) from 0.3 the ordinary poses folded more, 588 against 567, and the Pinch 24 against 4)
COMBINATION_FRACTIONS = (0.7, 0.85, 1.0)
COMBINATION_START = 0.5


def flexion_dofs(skel: Skeleton, digits) -> list[int]:
    """The phalanx flexion DOFs of ``digits`` (the thumb's MCP and IP, a finger's MCP, PIP and DIP)."""
    return [skel.dof(bone, "flexion") for d in digits for bone in naming.phalanges(d)]


def combined(ref, singles: Correctives, log=None) -> Correctives:
    """The combination keys of :data:`COMBINATIONS` for the right reference hand: for each pose and each of
    :data:`COMBINATION_FRACTIONS` t, a key whose argument is the sum of the pose's curled digits' flexion
    angles (:func:`flexion_dofs`), a hat of it peaking where t times the pose has it. At every sample (t times
    the pose's angles) the keys together add what the sample's corrected skin (:func:`corrected_sample` of the
    whole pose) needs beyond ``singles``'s keys (built for every DOF the poses move): one small linear system
    for all the samples' residuals."""
    from . import controls

    skin = skin_of(ref)
    skel, n = skin.skel, len(skin.vertices)
    poses, rows, knots, names = [], [], [], []
    for pose, digits in COMBINATIONS:
        full = controls.pose_angles(skel, pose)
        row = np.zeros(skel.n_dofs)
        row[flexion_dofs(skel, digits)] = 1.0
        total = float(row @ full)
        for k, t in enumerate(COMBINATION_FRACTIONS):
            before = COMBINATION_FRACTIONS[k - 1] if k else COMBINATION_START
            after = COMBINATION_FRACTIONS[k + 1] if k + 1 < len(COMBINATION_FRACTIONS) else np.inf
            poses.append(t * full)
            rows.append(row)
            knots.append((before * total, t * total, after * total))
            names.append(naming.combination_key(pose, skel.side, t))
    drive = sp.csr_matrix(np.array(rows))
    keys = Correctives(np.full(len(names), -1, np.int64), np.array(knots), sp.csr_matrix((len(names), 3 * n)),
                       tuple(names), drive)
    residual = np.zeros((len(poses), n, 3))
    for j, angles in enumerate(poses):
        t0 = time.perf_counter()
        target, region = corrected_sample(skin, angles)
        if len(region):
            residual[j, region] = _rest_offsets(skin, angles, target, region)
        residual[j] -= singles.offsets(angles)
        if log:
            log(f"{names[j]}: {time.perf_counter() - t0:.1f} s")
    V = np.array([keys.values(angles) for angles in poses])              # (samples, keys): each key 1 at its own
    deltas = np.linalg.solve(V, residual.reshape(len(poses), -1)).reshape(len(poses), n, 3)
    deltas[np.linalg.norm(deltas, axis=2) <= KEEP_MM] = 0.0
    return replace(keys, deltas=sp.csr_matrix(deltas.reshape(len(poses), -1)))


def joined(first: Correctives, second: Correctives) -> Correctives:
    """The keys of both sets, ``first``'s then ``second``'s (of one skin and skeleton)."""
    if first.n_vertices != second.n_vertices:
        raise InputError(f"correctives of {first.n_vertices} and {second.n_vertices} vertices cannot be joined")
    drive = None
    if first.drive is not None or second.drive is not None:
        n_dofs = (first.drive if first.drive is not None else second.drive).shape[1]
        drive = sp.vstack([first.driving(n_dofs), second.driving(n_dofs)]).tocsr()
    return Correctives(np.concatenate([first.dofs, second.dofs]), np.vstack([first.knots, second.knots]),
                       sp.vstack([first.deltas, second.deltas]).tocsr(), first.names + second.names, drive)


def mirrored(corr: Correctives, skel: Skeleton) -> Correctives:
    """The correctives of the mirror-image skin (:meth:`.anatomy.reference.Reference.mirrored`: vertices
    mirrored across z = 0 in the same order) for its skeleton ``skel``: the offsets mirrored, the same knots
    (a mirrored skeleton keeps its angle conventions), the names of ``skel``'s side."""
    flip = np.tile(np.diag(MIRROR), corr.n_vertices)
    deltas = (corr.deltas @ sp.diags(flip)).tocsr()
    names = tuple(key_name(skel, int(d), float(k[1])) if d >= 0 else _named_for(n, skel.side)
                  for d, k, n in zip(corr.dofs, corr.knots, corr.names))
    return Correctives(corr.dofs.copy(), corr.knots.copy(), deltas, names,
                       None if corr.drive is None else corr.drive.copy())


def _named_for(name: str, side: str) -> str:
    """A combination key's name (:func:`..naming.combination_key`) for the hand of ``side``."""
    head, pose, rest = name.split(" ", 2)
    return f"{head} {naming.full_name(naming.split_name(pose)[0], side)} {rest}"


# ---------------------------------------------------------------------------------------------------------
# The built-in hand's, memoised
# ---------------------------------------------------------------------------------------------------------
def write_entry(path, corr: Correctives):
    """The correctives as one cache entry (:mod:`.cache`, atomic through :func:`.io.write_npz`)."""
    from . import io

    drive = {} if corr.drive is None else io.sparse_arrays(corr.drive, prefix="s_")
    io.write_npz(path, dofs=corr.dofs, knots=corr.knots, names=np.array(corr.names, dtype=str),
                 **io.sparse_arrays(corr.deltas, prefix="d_"), **drive)


def read_entry(path) -> Correctives:
    """Inverse of :func:`write_entry`."""
    from . import io

    z = io.read_npz(path, "correctives entry", ("dofs", "knots", "names", "d_data"))
    return Correctives(z["dofs"].astype(np.int64), z["knots"].astype(float), io.sparse_matrix(z, prefix="d_"),
                       tuple(str(s) for s in z["names"]), io.sparse_matrix(z, prefix="s_") if "s_data" in z else None)


def of_reference(ref) -> Correctives:
    """The built-in hand's correctives for ``ref`` = :func:`.anatomy.reference.reference` of either side (the
    left hand's are the right's mirrored), built once per code version and kept in the disk cache
    (:func:`.cache.cached`; shipped with the extension). Any other skin is refused: the correctives are
    offsets of the built-in skin's vertices."""
    from . import cache
    from .anatomy.reference import reference

    builtin = reference(ref.side)
    if ref is not builtin and not (ref.skin_vertices.shape == builtin.skin_vertices.shape
                                   and np.array_equal(ref.skin_vertices, builtin.skin_vertices)):
        raise InputError("the correctives exist for the built-in reference hand only (its skin, unchanged)")
    def everything():
        right = reference("right")
        singles = build(right)
        return joined(singles, combined(right, singles))

    right = cache.cached(CACHE_NAME, everything, read_entry, write_entry)
    return right if ref.side == "right" else mirrored(right, builtin.skeleton)


# ---------------------------------------------------------------------------------------------------------
# Other skins of the reference topology: a personal hand (photo, measurements)
# ---------------------------------------------------------------------------------------------------------
def local_maps(source_vertices, target_vertices, faces) -> np.ndarray:
    """``(n, 3, 3)``: at every vertex the linear map that best carries the source skin's neighbourhood onto the
    target's (same topology): least squares over the vertex's edges, with the unit normal carried to the
    target's normal scaled by the local change of size (the edges' root-mean-square length ratio), so that a
    thicker or thinner finger scales an offset along its normal as it does across."""
    src = np.asarray(source_vertices, float)
    dst = np.asarray(target_vertices, float)
    f = np.asarray(faces, np.int64)
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    i, j = np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])
    es, ed = src[j] - src[i], dst[j] - dst[i]
    n = len(src)
    A = np.zeros((n, 3, 3))
    B = np.zeros((n, 3, 3))
    np.add.at(A, i, es[:, :, None] * es[:, None, :])
    np.add.at(B, i, ed[:, :, None] * es[:, None, :])
    ls = np.sqrt(np.bincount(i, np.einsum("ei,ei->e", es, es), minlength=n))
    ld = np.sqrt(np.bincount(i, np.einsum("ei,ei->e", ed, ed), minlength=n))
    scale = ld / np.maximum(ls, 1e-12)
    count = np.maximum(np.bincount(i, minlength=n), 1)
    h2 = (ls ** 2 / count)[:, None, None]                 # the normal weighs as one mean edge
    ns, nd = geometry.vertex_normals(src, f), geometry.vertex_normals(dst, f)
    A += h2 * ns[:, :, None] * ns[:, None, :]
    B += h2 * scale[:, None, None] * nd[:, :, None] * ns[:, None, :]
    return B @ np.linalg.inv(A)


def transferred(corr: Correctives, source_vertices, target_vertices, faces) -> Correctives:
    """The correctives of one skin carried onto another skin of the same topology (a personal hand warped from
    the reference): each vertex's offsets mapped by :func:`local_maps`."""
    from dataclasses import replace

    J = local_maps(source_vertices, target_vertices, faces)
    n = len(J)
    rows = np.repeat(np.arange(3 * n), 3)
    cols = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1).ravel()
    block = sp.csr_matrix((J.ravel(), (rows, cols)), shape=(3 * n, 3 * n))
    return replace(corr, deltas=(corr.deltas @ block.T).tocsr())


def for_hand(ref, built: Correctives | None = None) -> Correctives | None:
    """The correctives of a hand in the reference topology: the built-in hand's own (:func:`of_reference`), or
    theirs carried onto a personal hand (a warped or measured reference, :func:`transferred`); None for a
    skin of another topology (a rigged artist's mesh: its weights are its own, so the built-in skin's
    corrections of linear blend skinning are not its corrections). ``built``: the built-in hand's correctives
    of ``ref``'s side to carry, when not all of them (:func:`build` of some DOFs)."""
    from .anatomy.reference import reference

    builtin = reference(ref.side)
    if ref.skin_vertices.shape != builtin.skin_vertices.shape or not np.array_equal(ref.skin_faces,
                                                                                    builtin.skin_faces):
        return None
    if built is not None and any(naming.split_name(n.split()[1])[1] != ref.side for n in built.names):
        raise InputError(f"the correctives given are not the {ref.side} hand's (their keys: {built.names[0]}, ...)")
    corr = of_reference(builtin) if built is None else built
    if ref is builtin or np.array_equal(ref.skin_vertices, builtin.skin_vertices):
        return corr
    return transferred(corr, builtin.skin_vertices, ref.skin_vertices, ref.skin_faces)
