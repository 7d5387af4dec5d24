"""The mass-spring skin (paper 2 sec. 3.1, after Kahler et al. 2001) on the mechanical skin mesh.

Nodes are the mechanical skin's vertices (about 1,500), with the mass of their share of a 2 mm skin layer.
Springs: every mesh edge (about 4,500) keeps its rest length, so the skin spreads the deformation instead of
collapsing where linear blend skinning would; and every node hangs on an attachment spring to where bones
and muscles put it: its skinned position (the bones) lifted along the normal by the bulge of the geometric
muscles beneath. Integration is Verlet leapfrog (``v += dt a``, ``x += dt v``) with viscous damping; the
number of substeps per frame follows from the stiffness so that ``dt`` stays within the stability limit
``2 / omega_max`` (with a safety factor), which is what makes any stiffness in the range of :data:`ATTACH_RANGE_HZ` and
:data:`EDGE_RANGE_HZ` run at any frame rate.

Stiffness is given as natural frequencies (Hz) of a node on its attachment spring and on its edges, which is
independent of the mesh's resolution and units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .. import geometry

SKIN_AREAL_DENSITY = 2.2          # kg/m^2: a 2 mm layer of tissue of density ~1,100 kg/m^3 (estimate)
ATTACH_HZ = 40.0                  # node on its attachment spring
EDGE_HZ = 12.0                    # node on one edge spring
DAMPING = 0.7                     # fraction of critical damping of the attachment spring
# Tested range (tests/test_muscles.py): attachment 40-200 Hz with the edge frequency from 2 Hz up to 0.3 of the
# attachment's. Inside it the integration is stable and the skin keeps up with the bones without an inverted
# triangle through a fist made in half a second; softer attachments or stiffer edges let the skin buckle in
# the folds of the fist.
ATTACH_RANGE_HZ = (40.0, 200.0)
EDGE_RANGE_HZ = (2.0, 0.3)        # (lowest in Hz, highest as a fraction of the attachment frequency)
SAFETY = 0.5                      # dt <= SAFETY * 2 / omega_max


@dataclass(frozen=True, eq=False)
class SpringSkin:
    """``edges (S, 2)``, ``rest (S,)`` m, node ``mass (n,)`` kg, stiffness ``k_edge (S,)`` and ``k_attach (n,)``
    N/m, damping ``c (n,)`` N s/m, and ``omega_max`` (rad/s) bounding the system's fastest mode."""

    edges: np.ndarray
    rest: np.ndarray
    mass: np.ndarray
    k_edge: np.ndarray
    k_attach: np.ndarray
    c: np.ndarray
    omega_max: float
    incidence: object = None      # (n, S) sparse: +1 at each edge's first node, -1 at its second

    def substeps(self, dt_frame: float) -> int:
        return max(1, int(np.ceil(dt_frame * self.omega_max / (2.0 * SAFETY))))


def build(rest_vertices_mm, faces, attach_hz=ATTACH_HZ, edge_hz=EDGE_HZ, damping=DAMPING) -> SpringSkin:
    v = np.asarray(rest_vertices_mm, float) * 0.001
    f = np.asarray(faces, np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    edges = np.unique(e, axis=0)
    rest = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    mass = geometry.vertex_areas(v, f) * SKIN_AREAL_DENSITY
    w_a, w_e = 2 * np.pi * attach_hz, 2 * np.pi * edge_hz
    k_attach = mass * w_a ** 2
    # an edge between two nodes gets the stiffness that gives the lighter one the edge frequency
    k_edge = np.minimum(mass[edges[:, 0]], mass[edges[:, 1]]) * w_e ** 2
    # Gershgorin bound of the stiffness matrix scaled by the masses: attachment + 2 x summed edge stiffness
    k_sum = np.bincount(edges.ravel(), weights=np.repeat(k_edge, 2), minlength=len(v))
    omega_max = float(np.sqrt(((k_attach + 2 * k_sum) / mass).max()))
    c = 2 * damping * np.sqrt(k_attach * mass)
    S = len(edges)
    incidence = sp.csr_matrix((np.r_[np.ones(S), -np.ones(S)], (edges.T.ravel(), np.r_[np.arange(S), np.arange(S)])),
                              shape=(len(v), S))
    return SpringSkin(edges=edges, rest=rest, mass=mass, k_edge=k_edge, k_attach=k_attach, c=c, omega_max=omega_max,
                      incidence=incidence)


@dataclass(frozen=True, eq=False)
class SkinState:
    x: np.ndarray       # (n, 3) m
    v: np.ndarray       # (n, 3) m/s


def forces(skin: SpringSkin, x, v, anchors) -> np.ndarray:
    d = x[skin.edges[:, 1]] - x[skin.edges[:, 0]]
    length = np.linalg.norm(d, axis=1)
    f_edge = (skin.k_edge * (length - skin.rest) / np.maximum(length, 1e-12))[:, None] * d
    return skin.incidence @ f_edge - skin.k_attach[:, None] * (x - anchors) - skin.c[:, None] * v


def advance(skin: SpringSkin, state: SkinState, anchors_start, anchors_end, dt_frame: float) -> SkinState:
    """Integrate one frame, the attachments moving linearly from ``anchors_start`` to ``anchors_end`` (m)."""
    n_sub = skin.substeps(dt_frame)
    dt = dt_frame / n_sub
    x, v = state.x.copy(), state.v.copy()
    inv_m = (1.0 / skin.mass)[:, None]
    for s in range(n_sub):
        a = (s + 1) / n_sub
        anchors = (1 - a) * anchors_start + a * anchors_end
        v += dt * forces(skin, x, v, anchors) * inv_m
        x += dt * v
    return SkinState(x=x, v=v)


def max_strain(skin: SpringSkin, x) -> float:
    """Largest relative change of an edge's length (0 = every edge at its rest length)."""
    length = np.linalg.norm(x[skin.edges[:, 1]] - x[skin.edges[:, 0]], axis=1)
    return float(np.abs(length / skin.rest - 1.0).max())
