"""Elastic registration for dense correspondence (paper 1 sec. 2.3 and its ref. 23).

A non-rigid ICP in the spirit of Amberg, Romdhani and Vetter (2007, "Optimal step nonrigid ICP"): the
model's vertices X minimise

    sum_i c_i |X_i - q_i|^2  +  lambda |L (X - X0)|^2  +  mu sum_l |X_l - p_l|^2

with q_i the closest scan-surface points (on the faces of the nearest centroids, :func:`.correspond.surface_match`;
normal-compatible, not on a hole's border, not far; c_i = 0 otherwise, so vertices over holes follow the
smoothness term), L the graph Laplacian of the reference
topology acting on the displacement from the articulated fit X0, and p_l the scan's landmarks. The
stiffness lambda follows a decreasing schedule, correspondences are refreshed at every step, and each
step is one sparse linear solve with three right-hand sides.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .. import geometry
from .correspond import ScanIndex, surface_match

SCHEDULE = (60.0, 25.0, 10.0, 4.0, 2.0)
ITERATIONS_PER_STEP = 2
LANDMARK_WEIGHT = 2.0
# A step that would turn a face over is solved again with that face's vertices and their neighbours held where
# the last step left them, at this weight against a match's 1 (firmly: at 10 a landmark, at 2, still pulled one
# across): a triangle the articulated fit's skinning squeezed small in a flexion crease flips at a
# sub-millimetre move, and redoing the whole step stiffer (the rule before) kept one such face of the MakeHuman
# hand's ring PIP at four times the schedule's stiffness for the rest of the stage (docs/registration.md)
HOLD_WEIGHT = 1000.0
# The system matrix is symmetric positive definite: a symmetric fill-reducing ordering and no pivoting
# (SuperLU's symmetric mode) factor it in half the time of the general LU
SPD_FACTOR = {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}


class StiffnessSolver:
    """Solves the stage's systems ``(diag(c) + lambda L^T L) x = b``, SPD and all of one sparsity pattern: the
    first is factored with SuperLU's fill-reducing ordering (:data:`SPD_FACTOR`); the others are assembled
    already in that order (``lambda`` times the permuted ``L^T L``, ``c`` added on its diagonal) and factored
    as they are, which skips the ordering's search and the matrix's conversions (a third of each
    factorisation's time). The same factors, so the same answers to rounding."""

    def __init__(self, LtL):
        self.LtL = LtL.tocsc()
        self.order = None

    def solve(self, c, lam, b):
        if self.order is None:
            lu = splu((sp.diags(c) + lam * self.LtL).tocsc(), **SPD_FACTOR)
            o = self.order = np.argsort(lu.perm_c)
            P = self.LtL[o][:, o].tocsc()
            P.sort_indices()
            columns = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
            self.permuted, self.diagonal = P, np.flatnonzero(P.indices == columns)
            assert len(self.diagonal) == P.shape[0], "L^T L stores every diagonal entry"
            return lu.solve(b)
        o, P = self.order, self.permuted
        data = lam * P.data
        data[self.diagonal] += c[o]
        lu = splu(sp.csc_matrix((data, P.indices, P.indptr), shape=P.shape),
                  **dict(SPD_FACTOR, permc_spec="NATURAL"))
        x = np.empty_like(b)
        x[o] = lu.solve(b[o])
        return x


def graph_laplacian(faces, n):
    A = geometry.adjacency(faces, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    return (sp.eye(n) - sp.diags(1.0 / np.maximum(deg, 1)) @ A).tocsr()


def elastic(X0, faces, index: ScanIndex, landmark_ids=None, landmark_targets=None, schedule=SCHEDULE,
            iterations=ITERATIONS_PER_STEP, max_dist=8.0):
    """Returns the registered vertices ``(n, 3)`` and a report (with ``observed``: the vertices matched to
    the scan in the last step, where the scan saw the surface)."""
    t0 = time.perf_counter()
    X0 = np.asarray(X0, float)
    n = len(X0)
    L = graph_laplacian(faces, n)
    LtL = (L.T @ L).tocsr()
    lm_c = np.zeros(n)
    lm_rhs = np.zeros((n, 3))
    if landmark_ids is not None and len(landmark_ids):
        np.add.at(lm_c, landmark_ids, LANDMARK_WEIGHT)
        np.add.at(lm_rhs, landmark_ids, LANDMARK_WEIGHT * np.asarray(landmark_targets, float))
    X = X0.copy()
    steps = []
    n0 = geometry.face_normals(X0, faces)
    floor = 0.0
    solver = StiffnessSolver(LtL)
    smooth_rhs = LtL @ X0
    adjacency = geometry.adjacency(faces, n).tocsr()
    for lam in schedule:
        lam = max(lam, floor)
        for _ in range(iterations):
            normals = geometry.vertex_normals(X, faces)
            rows, q, _ = surface_match(index, X, normals, max_angle_deg=60.0, max_dist=max_dist)
            if len(rows):
                d = np.linalg.norm(X[rows] - q, axis=1)
                keep = d <= max(3.0 * np.median(d), 1.0)
                rows, q = rows[keep], q[keep]
            c = np.zeros(n)
            c[rows] = 1.0
            rhs = np.zeros((n, 3))
            rhs[rows] = q
            hold = np.zeros(n, bool)
            for _attempt in range(4):   # never fold: where a step flips faces, their vertices hold this step
                held = HOLD_WEIGHT * hold
                X_new = solver.solve(c + lm_c + held, lam, rhs + lm_rhs + held[:, None] * X + lam * smooth_rhs)
                flipped = np.einsum("ij,ij->i", geometry.face_normals(X_new, faces), n0) <= 0
                if not flipped.any():
                    break
                more = np.zeros(n, bool)
                more[faces[flipped].ravel()] = True
                more[adjacency[more].indices] = True
                if not (more & ~hold).any():   # held already and still folding: stiffer, for the rest of it
                    lam *= 2.0
                    floor = lam
                hold |= more
            X = X_new
            steps.append({"stiffness": lam, "matches": int(len(rows)),
                          "rms_mm": round(float(np.sqrt(np.mean(np.sum((X[rows] - q) ** 2, axis=1)))), 4)
                          if len(rows) else None})
    observed = np.zeros(n, bool)
    observed[rows] = True
    flipped = int((np.einsum("ij,ij->i", geometry.face_normals(X, faces), geometry.face_normals(X0, faces)) < 0).sum())
    return X, {"steps": steps, "iterations": len(steps), "flipped_faces": flipped,
               "seconds": round(time.perf_counter() - t0, 3), "observed": observed}
