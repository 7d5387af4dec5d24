"""The statistical shape model (paper 1 sec. 2.5): PCA of pose-normalised skins in reference topology, the
skeleton carried along, and the quality measures statistical shape models are judged by.

A shape is ``x = mean + sum_k a_k phi_k`` (eq. 8) with orthonormal modes ``phi_k`` (flattened ``3n``
vectors) ordered by their variance ``lambda_k``; the coefficient ``a_k`` (mm) has standard deviation
``sd_k = sqrt(lambda_k)``. Sliders, samples and projections speak in standard deviations ``z_k = a_k / sd_k``.

The skeleton of a shape (joint centres, bone tails and each bone's affine map from the reference's rest,
:meth:`~.skinning.RestShape.skeleton_vector`) is not part of the PCA, so the modes describe the skin alone.
It is carried along by regression on the training coefficients: ``y(a) = y_mean + sum_k a_k Y_k`` with
``Y_k = U_k^T Y_c / s_k`` (U, s from the SVD of the centred skins). With every mode kept this reproduces each
training skeleton exactly, and any other shape gets the skeleton its skin implies.

Quality (``quality`` of :func:`build`):
- compactness ``C(m) = sum_{i<=m} lambda_i`` (eq. 9), normalised by the total variance (paper 1 fig. 3);
- generalisation: leave-one-out, the mean vertex distance (mm) between a left-out shape and its
  reconstruction from ``m`` modes of a model of the others;
- specificity: random model instances with ``m`` modes against the nearest training shape, as the mean
  distance (mm) of the instance's surface to the training surface;
- pose leakage (:func:`pose_leakage`): the variance of one subject's normalised scans in different poses as a
  fraction of the population's variance.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import geometry
from .errors import AnatomicHandError

ALIGN_ITERATIONS = 50      # rigid alignment + projection rounds of project()
SAMPLE_LIMIT_SD = 3.0      # random hands and sliders stay within +-3 standard deviations
RANK_TOLERANCE = 1e-10     # modes with variance below this fraction of the first carry no shape


@dataclass(frozen=True, eq=False)
class ShapeModel:
    """``mean (n, 3)``, ``modes (K, n, 3)`` orthonormal, ``variances (K,)`` in mm^2, descending; ``faces``
    the reference topology; ``skeleton_mean (B, 18)`` and ``skeleton_modes (K, B, 18)`` per unit of ``a_k``;
    ``scores (N, K)`` the training shapes' coefficients ``a`` (mm); ``total_variance`` the sum of all the
    training variances (also those of modes left out); ``quality`` the figures named in the module doc;
    ``presets`` how the presets follow its hands' shape (:class:`.preset_fit.ModelPresets`, recorded)."""

    side: str
    mean: np.ndarray
    modes: np.ndarray
    variances: np.ndarray
    faces: np.ndarray
    skeleton_mean: np.ndarray
    skeleton_modes: np.ndarray
    scores: np.ndarray
    bone_names: tuple
    total_variance: float
    sources: tuple = ()
    quality: dict = field(default_factory=dict)
    presets: dict = field(default_factory=dict)     # {}: the presets as designed on every hand

    @property
    def n_modes(self) -> int:
        return len(self.variances)

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(self.variances)

    def _coefficients(self, z) -> np.ndarray:
        z = np.zeros(0) if z is None else np.asarray(z, float).ravel()
        if len(z) > self.n_modes:
            raise AnatomicHandError(f"{len(z)} coefficients given, but the model has {self.n_modes} modes")
        if not np.isfinite(z).all():
            raise AnatomicHandError("shape coefficients must be finite numbers")
        a = np.zeros(self.n_modes)
        a[:len(z)] = z * self.sd[:len(z)]
        return a

    def instance(self, z=None) -> np.ndarray:
        """Skin vertices ``(n, 3)`` for coefficients ``z`` in standard deviations (missing ones are 0)."""
        return self.mean + np.tensordot(self._coefficients(z), self.modes, axes=1)

    def skeleton(self, z=None):
        """``(heads (B, 3), tails (B, 3), affine (B, 3, 4))`` of the shape with coefficients ``z``."""
        y = self.skeleton_mean + np.tensordot(self._coefficients(z), self.skeleton_modes, axes=1)
        return y[:, 0:3], y[:, 3:6], y[:, 6:18].reshape(-1, 3, 4)

    def compactness(self) -> np.ndarray:
        """Normalised compactness ``C(m) / total`` for m = 1..K (eq. 9)."""
        return np.cumsum(self.variances) / self.total_variance


def _svd(X):
    """Thin SVD of the centred rows of ``X (N, D)``, without the null directions."""
    mean = X.mean(axis=0)
    U, s, Vt = np.linalg.svd(X - mean, full_matrices=False)
    keep = s ** 2 > RANK_TOLERANCE * max(s[0] ** 2, 1e-300) if len(s) else np.zeros(0, bool)
    return mean, U[:, keep], s[keep], Vt[keep]


def _n_kept(variances, total, n_modes=None, variance=None) -> int:
    K = len(variances)
    if n_modes is not None:
        if n_modes < 1:
            raise AnatomicHandError("--modes must be at least 1")
        return min(int(n_modes), K)
    if variance is not None:
        if not 0.0 < variance <= 1.0:
            raise AnatomicHandError("--variance must be a fraction in (0, 1], such as 0.99")
        return int(min(np.searchsorted(np.cumsum(variances) / total, variance - 1e-12) + 1, K))
    return K


def build(shapes, faces, bone_names, side="right", n_modes=None, variance=None, sources=(), quality=True,
          seed=0) -> ShapeModel:
    """PCA shape model of pose-normalised shapes (a list of :class:`~.skinning.RestShape`, same topology).

    Keep ``n_modes`` modes, or as many as explain the fraction ``variance`` of the total, or all of them.
    """
    shapes = list(shapes)
    if len(shapes) < 3:
        raise AnatomicHandError(f"a shape model needs at least 3 shapes, got {len(shapes)}")
    n = len(shapes[0].vertices)
    for k, s in enumerate(shapes):
        if s.vertices.shape != (n, 3) or not np.isfinite(s.vertices).all():
            raise AnatomicHandError(f"shape {sources[k] if k < len(sources) else k} does not have the reference's "
                                    f"{n} finite vertices (is it a fit of another reference?)")
    X = np.stack([s.vertices.ravel() for s in shapes])
    Y = np.stack([s.skeleton_vector().ravel() for s in shapes])
    mean, U, s, Vt = _svd(X)
    if not len(s):
        raise AnatomicHandError("all shapes are identical: there is no variation to model")
    # sign convention: +1 along a mode moves the skin away from its centre on average (grows the hand)
    centred_mean = mean.reshape(n, 3) - mean.reshape(n, 3).mean(axis=0)
    outward = np.einsum("kni,ni->k", Vt.reshape(len(s), n, 3), centred_mean)
    sign = np.where(outward < 0, -1.0, 1.0)
    U, Vt = U * sign, Vt * sign[:, None]
    N = len(shapes)
    variances = s ** 2 / (N - 1)
    total = float(variances.sum())
    K = _n_kept(variances, total, n_modes, variance)
    y_mean = Y.mean(axis=0)
    Y_modes = (U[:, :K].T @ (Y - y_mean)) / s[:K, None]
    B = len(bone_names)
    model = ShapeModel(side=side, mean=mean.reshape(n, 3), modes=Vt[:K].reshape(K, n, 3), variances=variances[:K],
                       faces=np.asarray(faces, np.int64), skeleton_mean=y_mean.reshape(B, 18),
                       skeleton_modes=Y_modes.reshape(K, B, 18), scores=U[:, :K] * s[:K],
                       bone_names=tuple(bone_names), total_variance=total, sources=tuple(map(str, sources)))
    if not quality:
        return model
    q = {"n_training": N, "n_modes": K, "n_vertices": n,
         "variances_mm2": variances.tolist(),
         "compactness": (np.cumsum(variances) / total).tolist(),
         "generalisation_mm": generalisation(X, max_modes=K),
         "specificity_mm": specificity(model, X, rng=seed)}
    return replace(model, quality=q)


# Generalisation leaves out at most this many training shapes in turn (evenly spread over the training set;
# every one of the built-in model's 50): with a few hundred shapes the mean over 60 is within a few hundredths
# of a mm of the mean over all of them.
GENERALISATION_LEFT_OUT = 60


def generalisation(X, max_modes=None, left_out=GENERALISATION_LEFT_OUT) -> list:
    """Leave-one-out reconstruction error: entry m is the mean over left-out shapes (every one, or
    ``left_out`` of them evenly spread) of the mean vertex distance (mm) between the shape and its projection
    onto the first m modes of a model of the others (m = 0 is the distance to the others' mean), for m up to
    ``max_modes`` (N - 2 by default).

    Each model of the others comes from the training set's Gram matrix (computed once): its rows and
    columns of the others, centred, give the others' modes by a small eigenproblem, and only the first
    ``max_modes`` modes are formed (as combinations of the training shapes)."""
    X = np.asarray(X, float)
    X = X - X.mean(axis=0)              # centred once: the Gram matrix then holds no large common part
    N = len(X)
    M = N - 2 if max_modes is None else max(0, min(int(max_modes), N - 2))
    picks = np.unique(np.linspace(0, N - 1, min(N, int(left_out))).round().astype(int))
    G = X @ X.T
    err = np.zeros((len(picks), M + 1))
    for row, i in enumerate(picks):
        o = np.delete(np.arange(N), i)
        Go = G[np.ix_(o, o)]
        Gc = Go - Go.mean(axis=0) - Go.mean(axis=1)[:, None] + Go.mean()
        lam, U = np.linalg.eigh(Gc)
        lam, U = lam[::-1], U[:, ::-1]
        keep = lam > RANK_TOLERANCE * max(lam[0], 1e-300) if len(lam) else np.zeros(0, bool)
        m = min(M, int(keep.sum()))
        W = np.zeros((N, m))
        W[o] = U[:, :m] / np.sqrt(lam[:m])       # the others' centred modes: Vt = W.T @ X (U's columns sum to 0)
        Vt = W.T @ X
        r = X[i] - X[o].mean(axis=0)
        recon = np.cumsum((Vt @ r)[:, None] * Vt, axis=0)
        resid = np.vstack([r[None], r[None] - recon]).reshape(m + 1, -1, 3)
        err[row, :m + 1] = np.linalg.norm(resid, axis=2).mean(axis=1)
        err[row, m + 1:] = err[row, m]
    return err.mean(axis=0).tolist()


SPECIFICITY_VERTEX_STRIDE = 3   # specificity measures every third vertex of a sample against the surface
SPECIFICITY_CANDIDATES = 8      # training shapes nearest by those vertices, among which the nearest is found


def specificity(model: ShapeModel, X, n_samples=10, mode_counts=None, rng=0) -> dict:
    """Random instances with the first m modes against the nearest training shape (nearest by mean vertex
    distance): ``{"modes": [m...], "surface_mm": [...], "vertex_mm": [...]}``, means over the samples of the
    distance of the instance's vertices to the training shape's surface (closest points on its triangles)
    and to its corresponding vertices."""
    from .geometry import MeshQuery

    rng = np.random.default_rng(rng)
    X = np.asarray(X, float)
    K = model.n_modes
    counts = mode_counts or sorted({m for m in (1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 50, K) if m <= K})
    n = model.mean.shape[0]
    shapes = X.reshape(len(X), n, 3)
    queries: dict[int, MeshQuery] = {}
    sub = np.arange(0, n, SPECIFICITY_VERTEX_STRIDE)
    shapes_sub = shapes[:, sub]
    out = {"modes": [], "surface_mm": [], "vertex_mm": []}
    for m in counts:
        surf, vert = [], []
        for zi in sample(model, n_samples, rng, n_modes=m):
            x = model.instance(zi)
            # the nearest by every vertex among the few nearest by every third (the full distance to every
            # training shape was most of the time with a few hundred of them)
            rough = np.linalg.norm(shapes_sub - x[sub], axis=2).mean(axis=1)
            near = np.argsort(rough)[:SPECIFICITY_CANDIDATES]
            d = np.linalg.norm(shapes[near] - x, axis=2).mean(axis=1)
            j = int(near[np.argmin(d)])
            if j not in queries:
                queries[j] = MeshQuery(shapes[j], model.faces)
            vert.append(d.min())
            surf.append(queries[j].closest(x[sub])[1].mean())
        out["modes"].append(int(m))
        out["surface_mm"].append(float(np.mean(surf)))
        out["vertex_mm"].append(float(np.mean(vert)))
    return out


def truncated_normal(count, dims, rng=None, limit=SAMPLE_LIMIT_SD) -> np.ndarray:
    """``(count, dims)`` independent standard normals, each redrawn until it lies within ``limit``."""
    rng = np.random.default_rng(rng)
    z = rng.standard_normal((int(count), int(dims)))
    bad = np.abs(z) > limit
    while bad.any():
        z[bad] = rng.standard_normal(int(bad.sum()))
        bad = np.abs(z) > limit
    return z


def sample(model: ShapeModel, count, rng=None, n_modes=None, limit=SAMPLE_LIMIT_SD) -> np.ndarray:
    """``(count, K)`` random coefficients in standard deviations (truncated normals within ``limit``) for
    plausible random hands; modes beyond ``n_modes`` are 0."""
    K = model.n_modes if n_modes is None else min(n_modes, model.n_modes)
    out = np.zeros((int(count), model.n_modes))
    out[:, :K] = truncated_normal(count, K, rng, limit)
    return out


@dataclass(frozen=True, eq=False)
class Projection:
    """A mesh expressed in the model: ``z (K,)`` in standard deviations, the model ``instance``, the rigid
    ``rotation``/``translation`` that brought the mesh onto the model (identity without alignment), and the
    mean vertex distance ``residual_mm`` between the aligned mesh and its projection."""

    z: np.ndarray
    instance: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    residual_mm: float


def project(model: ShapeModel, vertices, n_modes=None, align=True) -> Projection:
    """Coefficients of a mesh in the reference topology (a registered or pose-normalised scan).

    With ``align`` the mesh is first placed rigidly, alternating a Kabsch alignment onto the current model
    instance (the mean at first) with the projection, so a mesh in any placement gets the coefficients it
    would have in the model's frame.
    """
    K = model.n_modes if n_modes is None else min(n_modes, model.n_modes)
    return project_onto(model.mean, model.modes[:K] * model.sd[:K, None, None], vertices, align, model.n_modes)


def project_onto(mean, sd_modes, vertices, align=True, n_total=None) -> Projection:
    """:func:`project` for any shape basis: ``mean (n, 3)`` and ``sd_modes (K, n, 3)`` orthogonal, each one
    standard deviation long (a model's modes, or its shape keys in Blender, in any units and frame)."""
    mean = np.asarray(mean, float)
    D = np.asarray(sd_modes, float)
    v0 = np.asarray(vertices, float)
    if v0.shape != mean.shape or not np.isfinite(v0).all():
        raise AnatomicHandError(f"the mesh has {len(v0)} vertices; the model needs the reference topology with "
                                f"{len(mean)} (a registered.ply or normalised.ply from anatomic-hand fit)")
    K = len(D)
    norms = np.einsum("kni,kni->k", D, D)
    R, t = np.eye(3), np.zeros(3)
    target = mean
    for _ in range(ALIGN_ITERATIONS if align else 1):
        if align:
            _, R, t = geometry.similarity(v0, target, scale=False)
        v = v0 @ R.T + t
        zk = np.tensordot(D, v - mean, axes=([1, 2], [0, 1])) / norms
        inst = mean + np.tensordot(zk, D, axes=1)
        moved = float(np.abs(inst - target).max())
        target = inst
        if moved < 1e-10:
            break
    z = np.zeros(n_total or K)
    z[:K] = zk
    return Projection(z=z, instance=inst, rotation=R, translation=t,
                      residual_mm=float(np.linalg.norm(v - inst, axis=1).mean()))


PROJECTION_MAX_RESIDUAL_MM = 8.0   # a mesh of the model's kind projects with a mean vertex residual of 1-3 mm


def check_projection(model: ShapeModel, vertices, projection: Projection, n_modes=None, align=True):
    """Refuse a projection whose residual says the mesh is not of this model: a hand of the other side (its
    mirror image projects far better) or a mesh the model cannot make."""
    if projection.residual_mm <= PROJECTION_MAX_RESIDUAL_MM:
        return
    from .skeleton import MIRROR

    mirror = project(model, np.asarray(vertices, float) @ MIRROR, n_modes=n_modes, align=align)
    if mirror.residual_mm < 0.5 * projection.residual_mm:
        other = "left" if model.side == "right" else "right"
        raise AnatomicHandError(f"the mesh is a {other} hand and the model is of {model.side} hands (residual "
                                f"{projection.residual_mm:.1f} mm, mirrored {mirror.residual_mm:.1f} mm): use a "
                                f"{other}-hand model")
    raise AnatomicHandError(f"the mesh lies {projection.residual_mm:.1f} mm on average from the nearest hand the model "
                            f"can make (a mesh of this model's kind: 1-3 mm); is it a fit in this model's topology"
                            + ("" if align else ", in the model's frame (try without --no-align)") + "?")


def pose_leakage(model: ShapeModel, shapes, vertices=None) -> float:
    """Variance of several pose-normalised shapes of one subject (in different poses) as a fraction of the
    population's total variance: 0 would be a perfect pose normalisation.

    With ``vertices`` (ids or a bool mask) only that part counts, each shape and each mode re-centred on
    it, against the population's variance of the same part: e.g. the hand without the forearm, whose
    unscanned part a fit can only extrapolate (and which moves every shape's centre of gravity)."""
    X = np.stack([np.asarray(s, float) for s in shapes])
    if len(X) < 2:
        raise AnatomicHandError("pose leakage needs at least two shapes of the subject")
    if vertices is None:
        return float(X.reshape(len(X), -1).var(axis=0, ddof=1).sum() / model.total_variance)
    X = X[:, vertices]
    X = X - X.mean(axis=1, keepdims=True)
    P = model.modes[:, vertices]
    P = P - P.mean(axis=1, keepdims=True)
    return float(X.reshape(len(X), -1).var(axis=0, ddof=1).sum() / (model.variances * (P ** 2).sum(axis=(1, 2))).sum())




def mirrored(model: ShapeModel) -> ShapeModel:
    """The model of the other side: every shape mirrored like the reference (``Reference.mirrored``), so the
    variances, coefficients and quality figures stay the same."""
    from . import naming
    from .skeleton import MIRROR

    def skeleton_vectors(y):
        y = np.array(y, float)
        lead = y.shape[:-1]
        A = y[..., 6:18].reshape(lead + (3, 4))
        A = np.concatenate([MIRROR @ A[..., :3] @ MIRROR, (A[..., 3:] * np.diag(MIRROR)[:, None])], axis=-1)
        return np.concatenate([y[..., 0:3] @ MIRROR, y[..., 3:6] @ MIRROR, A.reshape(lead + (12,))], axis=-1)

    side = "left" if model.side == "right" else "right"
    return replace(model, side=side, mean=model.mean @ MIRROR, modes=model.modes @ MIRROR,
                   faces=model.faces[:, ::-1].copy(), skeleton_mean=skeleton_vectors(model.skeleton_mean),
                   skeleton_modes=skeleton_vectors(model.skeleton_modes),
                   bone_names=tuple(naming.mirror_name(n) for n in model.bone_names))


def project_from_keys(basis, keys, local_vertices, matrix_world=None) -> Projection:
    """:func:`project_onto` with Blender's data: the Basis and mode shape keys as positions, and a mesh's
    local vertex positions with its 4x4 world matrix (its placement is undone by the alignment anyway)."""
    v = np.asarray(local_vertices, float)
    if matrix_world is not None:
        M = np.asarray(matrix_world, float)
        v = v @ M[:3, :3].T + M[:3, 3]
    basis = np.asarray(basis, float)
    if v.shape == basis.shape:
        def size(x):
            return np.linalg.norm(x - x.mean(axis=0), axis=1).mean()

        ratio = size(v) / size(basis)
        if not 1 / 3 < ratio < 3:
            raise AnatomicHandError(f"the mesh is {ratio:.3g} times the size of the hand: import it at the scene's "
                                    f"scale (a PLY in millimetres needs a scale of 0.001 in a metre scene)")
    return project_onto(basis, np.asarray(keys, float) - basis, v, align=True)


def vertex_variance(model: ShapeModel, k: int) -> np.ndarray:
    """Per-vertex variance ``(n,)`` mm^2 that mode k contributes (paper 1 fig. 4's colouring)."""
    return model.variances[k] * (model.modes[k] ** 2).sum(axis=1)
