"""The mass-spring skin (paper 2 sec. 3.1, after Kahler et al. 2001) on the mechanical skin mesh.

Nodes are the mechanical skin's vertices (about 1,500), with the mass of their share of a 2 mm skin layer.
Springs: every mesh edge (about 4,500) keeps its rest length, so the skin spreads the deformation instead of
collapsing where linear blend skinning would; and every node hangs on a damped attachment spring to where
bones and muscles put it: its skinned position (the bones) lifted along the normal by the bulge of the
geometric muscles beneath.

Integration treats the two kinds of spring differently. A node on its damped attachment spring alone is a
linear oscillator driven by its anchor, which moves linearly through a frame: that motion is solved in closed
form (:func:`attachment_flow`), exactly for any stiffness and damping. The edge springs act on it as a force
held constant over a substep (evaluated at the substep's start), which only moves the oscillator's
equilibrium by ``f / k`` (an exponential Euler step): so a skin at rest is exactly at its force balance,
whatever the step. Only the edge springs limit the step; the number of substeps per frame keeps ``h`` within
``SAFETY * 2 / omega_max``, ``omega_max`` the fastest mode of the edge springs with every edge at its full
stiffness in every direction (which bounds every pose: :func:`fastest_edge_mode`), which is what makes any
stiffness in the range of :data:`ATTACH_RANGE_HZ` and :data:`EDGE_RANGE_HZ` run at any frame rate. The
scheme needs the attachment damping (:data:`MIN_DAMPING`): over the tested range, at that step, the
linearised substep contracts every mode (spectral radius at most 0.85 at ``MIN_DAMPING``, 0.55 at
:data:`DAMPING`; tests/test_muscles.py checks it).

Stiffness is given as natural frequencies (Hz) of a node on its attachment spring and on its edges, which is
independent of the mesh's resolution and units.

An edge spring pushes back against compression with :data:`COMPRESSION` of its stiffness in tension. Skin is
stiff when stretched and gives way when pushed together: it wrinkles (the J-shaped stress-strain curve of
skin; Fung, Biomechanics: Mechanical Properties of Living Tissues, 2nd ed. 1993). A spring as stiff in
compression as in tension turns the squeezed skin of a palmar crease out of its plane and over. Measured under
the full deep flexor of the index and adductor pollicis: one triangle at the index MCP's crease of the
built-in hand and one at the index PIP's of a photo-warped hand turned 100-127 degrees; at half, none. The
softer compression keeps every mode's bound (the tangent stiffness stays at most ``k_edge``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .. import geometry
from ..errors import AnatomicHandError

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
SAFETY = 0.9                      # h <= SAFETY * 2 / omega_max
MODE_TOLERANCE = 1e-6             # relative accuracy of the Lanczos estimate of the fastest mode ...
MODE_MARGIN = 1e-3                # ... and the share it is raised by, so that it stays above the true one
DENSE_MODES_BELOW = 400           # nodes: smaller skins take every eigenvalue (Lanczos needs more nodes)
MIN_DAMPING = 0.35                # below it the explicit edge forces can outrun the damping at the stiffest edges
COMPRESSION = 0.5                 # an edge spring's stiffness in compression, a share of its stiffness in tension
                                  # (modelling estimate: at 0.6 and below, in steps of 0.1, no triangle turned over
                                  # in either crease above; half leaves a margin)


@dataclass(frozen=True, eq=False)
class SpringSkin:
    """``edges (S, 2)``, ``rest (S,)`` m, node ``mass (n,)`` kg, stiffness ``k_edge (S,)`` and ``k_attach (n,)``
    N/m, damping ``c (n,)`` N s/m, and ``omega_max`` (rad/s) bounding the fastest mode of the edge springs
    (the attachment springs are integrated exactly and set no limit)."""

    edges: np.ndarray
    rest: np.ndarray
    mass: np.ndarray
    k_edge: np.ndarray
    k_attach: np.ndarray
    c: np.ndarray
    omega_max: float
    incidence: object = None      # (n, S) sparse: +1 at each edge's first node, -1 at its second
    compression: float = COMPRESSION   # share of ``k_edge`` an edge pushes back with when shorter than its rest

    def substeps(self, dt_frame: float) -> int:
        return max(1, int(np.ceil(dt_frame * self.omega_max / (2.0 * SAFETY))))


def build(rest_vertices_mm, faces, attach_hz=ATTACH_HZ, edge_hz=EDGE_HZ, damping=DAMPING,
          compression=COMPRESSION) -> SpringSkin:
    if not 0.0 <= compression <= 1.0:
        raise AnatomicHandError(f"skin compression {compression!r} must be a share of the edges' stiffness in "
                                f"tension, from 0 to 1; use {COMPRESSION} (the default)")
    if not damping >= MIN_DAMPING:
        raise AnatomicHandError(f"skin damping {damping!r} is below {MIN_DAMPING} of critical, where the skin's "
                                f"integration is no longer stable; use {DAMPING} (the default) or more")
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
    omega_max = fastest_edge_mode(edges, k_edge, mass)
    c = 2 * damping * np.sqrt(k_attach * mass)
    S = len(edges)
    incidence = sp.csr_matrix((np.r_[np.ones(S), -np.ones(S)], (edges.T.ravel(), np.r_[np.arange(S), np.arange(S)])),
                              shape=(len(v), S))
    return SpringSkin(edges=edges, rest=rest, mass=mass, k_edge=k_edge, k_attach=k_attach, c=c, omega_max=omega_max,
                      incidence=incidence, compression=float(compression))


def fastest_edge_mode(edges, k_edge, mass) -> float:
    """``omega_max`` (rad/s): the fastest mode of the edge springs, each at its full stiffness ``k_edge (S,)``
    in every direction, on nodes of ``mass (n,)``. A stretched or compressed spring's tangent stiffness is at
    most ``k_edge`` in every direction, so this bounds every pose, not only the rest. Per coordinate the
    stiffness is the graph Laplacian ``K`` of the edges; the mode is the square root of the largest eigenvalue
    of ``M^-1/2 K M^-1/2`` (Lanczos, ``MODE_TOLERANCE``, raised by ``MODE_MARGIN``), never more than its
    Gershgorin bound ``sqrt(max 2 k_sum / m)`` (``k_sum`` the summed edge stiffness at a node), which is
    15-30% above it on the hand's skins (as many more substeps)."""
    from scipy.sparse.linalg import eigsh

    n = len(mass)
    k_sum = np.bincount(edges.ravel(), weights=np.repeat(k_edge, 2), minlength=n)
    gershgorin = float(np.sqrt((2 * k_sum / mass).max()))
    scale = 1.0 / np.sqrt(mass)
    off = -k_edge * scale[edges[:, 0]] * scale[edges[:, 1]]
    nodes = np.arange(n)
    A = sp.csr_matrix((np.r_[off, off, k_sum * scale ** 2], (np.r_[edges[:, 0], edges[:, 1], nodes],
                                                              np.r_[edges[:, 1], edges[:, 0], nodes])), shape=(n, n))
    if n < DENSE_MODES_BELOW:
        largest = float(np.linalg.eigvalsh(A.toarray()).max())
    else:        # a fixed start: the same estimate, so the same substeps, at every build
        start = np.random.default_rng(0).standard_normal(n)
        largest = float(eigsh(A, k=1, which="LA", v0=start, tol=MODE_TOLERANCE, return_eigenvectors=False)[0])
    return min(gershgorin, float(np.sqrt(max(largest, 0.0) * (1.0 + MODE_MARGIN))))


@dataclass(frozen=True, eq=False)
class SkinState:
    x: np.ndarray       # (n, 3) m
    v: np.ndarray       # (n, 3) m/s


def forces(skin: SpringSkin, x, v, anchors) -> np.ndarray:
    """Net force ``(n, 3)`` N on every node: edge springs, attachment springs and damping (the plain statement
    of what :func:`advance` integrates; :func:`advance` evaluates the same sum in place)."""
    d = x[skin.edges[:, 1]] - x[skin.edges[:, 0]]
    length = np.linalg.norm(d, axis=1)
    tension = skin.k_edge * (length - skin.rest) / np.maximum(length, 1e-12)
    f_edge = np.where(tension < 0, skin.compression * tension, tension)[:, None] * d
    return skin.incidence @ f_edge - skin.k_attach[:, None] * (x - anchors) - skin.c[:, None] * v


def attachment_flow(skin: SpringSkin, h: float) -> tuple[np.ndarray, ...]:
    """``(a11, a12, a21, a22)``, each ``(n,)``: the exact motion over ``h`` seconds of a node on its damped
    attachment spring alone, ``m u'' + c u' + k u = 0``: ``u(h) = a11 u + a12 u'``, ``u'(h) = a21 u + a22 u'``.

    That is ``exp(h A)`` with ``A = [[0, 1], [-omega^2, -2 zeta omega]]``: with ``beta = omega sqrt(zeta^2 - 1)``
    (imaginary when underdamped), ``exp(h A) = e^(-zeta omega h) (cosh(beta h) I + sinh(beta h) / beta
    (A + zeta omega I))``, one formula for under-, over- and critical damping.
    """
    omega = np.sqrt(skin.k_attach / skin.mass)
    zeta_omega = 0.5 * skin.c / skin.mass
    beta = np.sqrt(zeta_omega ** 2 - omega ** 2 + 0j)
    small = np.abs(beta * h) < 1e-8
    safe = np.where(small, 1.0, beta)
    sinh_over = np.where(small, h, np.sinh(beta * h) / safe).real          # sinh(beta h) / beta, -> h
    cosh = np.cosh(beta * h).real
    decay = np.exp(-zeta_omega * h)
    return (decay * (cosh + zeta_omega * sinh_over), decay * sinh_over,
            -decay * omega ** 2 * sinh_over, decay * (cosh - zeta_omega * sinh_over))


@dataclass(frozen=True, eq=False)
class FramePlan:
    """What :func:`advance` needs for frames of one length: the number of ``substeps`` and their length ``h``
    (s), the :func:`attachment_flow` coefficients over ``h``, ``shift (n, S)`` sparse, how far each newton of
    each edge's force moves a node's equilibrium on its attachment spring (the incidence divided by the
    attachment stiffness), and ``edge_shifts``, the :class:`_EdgeShifts` of it with its buffers (made once:
    a plan serves one simulation at a time)."""

    substeps: int
    h: float
    flow: tuple
    shift: sp.csr_matrix
    edge_shifts: "_EdgeShifts"


def frame_plan(skin: SpringSkin, dt_frame: float) -> FramePlan:
    n_sub = skin.substeps(dt_frame)
    h = dt_frame / n_sub
    shift = (sp.diags(1.0 / skin.k_attach) @ skin.incidence).tocsr()
    return FramePlan(substeps=n_sub, h=h, flow=attachment_flow(skin, h), shift=shift,
                     edge_shifts=_EdgeShifts(skin, shift))


class _EdgeShifts:
    """The edge springs' net force on every node times ``shift`` of :class:`FramePlan`, ``(3, n)``, from
    positions ``(3, n)`` (coordinate rows: long contiguous rows instead of rows of three), in buffers kept for
    the frame: this is most of a frame's time."""

    def __init__(self, skin: SpringSkin, shift: sp.csr_matrix):
        self.k_edge, self.shift = skin.k_edge, shift
        self.first = np.ascontiguousarray(skin.edges[:, 0])
        self.second = np.ascontiguousarray(skin.edges[:, 1])
        self.k_rest = skin.k_edge * skin.rest
        self.softening = 1.0 - skin.compression
        S = len(self.first)
        self.d, self.d_first = np.empty((3, S)), np.empty((3, S))
        self.length, self.pushing = np.empty(S), np.empty(S)
        self.out = np.empty((3, shift.shape[0]))

    def __call__(self, x) -> np.ndarray:
        d, length = self.d, self.length
        # mode="clip" lets np.take write straight into ``out`` (the indices are valid, nothing is clipped)
        np.take(x, self.second, axis=1, out=d, mode="clip")
        np.take(x, self.first, axis=1, out=self.d_first, mode="clip")
        d -= self.d_first
        np.einsum("ij,ij->j", d, d, out=length)
        np.sqrt(length, out=length)
        # the edge force k (|d| - rest) d / |d| = (k - k rest / |d|) d
        np.maximum(length, 1e-12, out=length)
        np.divide(self.k_rest, length, out=length)
        np.subtract(self.k_edge, length, out=length)
        if self.softening:       # a compressed edge (negative coefficient) pushes back with its share only
            np.minimum(length, 0.0, out=self.pushing)
            self.pushing *= self.softening
            length -= self.pushing
        d *= length
        for k in range(3):
            self.out[k] = self.shift @ d[k]
        return self.out


def advance(skin: SpringSkin, state: SkinState, anchors_start, anchors_end, dt_frame: float,
            plan: FramePlan | None = None) -> SkinState:
    """Integrate one frame, the attachments moving linearly from ``anchors_start`` to ``anchors_end`` (m), as
    the module docstring says; ``plan`` is :func:`frame_plan` of ``dt_frame`` (made when not given).

    With the anchors moving at the constant velocity ``w`` through the frame and the edge force ``f`` held
    over a substep, a node's equilibrium is its anchor plus the steady lag ``-(c / k) w`` plus ``f / k``;
    relative to it the node moves as a free damped oscillator over the substep.
    """
    plan = plan or frame_plan(skin, dt_frame)
    x, v = np.array(state.x.T, order="C"), np.array(state.v.T, order="C")           # (3, n)
    start = np.asarray(anchors_start, float).T
    w = (np.asarray(anchors_end, float).T - start) / dt_frame                       # anchor velocity
    centre = start - (skin.c / skin.k_attach) * w         # anchor plus steady lag, at the frame's start
    step = plan.h * w                                     # ... moves by this per substep
    a11, a12, a21, a22 = plan.flow
    edge_shifts = plan.edge_shifts
    u, tmp = np.empty_like(x), np.empty_like(x)
    v -= w                                                # velocity relative to the anchors' through the frame
    for _ in range(plan.substeps):
        shift = edge_shifts(x)                            # f / k: the edges' move of the equilibrium
        np.subtract(x, centre, out=u)                     # the node relative to its equilibrium
        u -= shift
        centre += step
        np.multiply(a11, u, out=x)                        # exact motion over h about the new equilibrium
        np.multiply(a12, v, out=tmp)
        x += tmp
        x += centre
        x += shift
        np.multiply(a21, u, out=tmp)
        v *= a22
        v += tmp
    v += w
    return SkinState(x=np.ascontiguousarray(x.T), v=np.ascontiguousarray(v.T))


def max_strain(skin: SpringSkin, x) -> float:
    """Largest relative change of an edge's length (0 = every edge at its rest length)."""
    rows = np.ascontiguousarray(np.asarray(x, float).T)
    d = np.take(rows, skin.edges[:, 1], axis=1)
    d -= np.take(rows, skin.edges[:, 0], axis=1)
    d *= d
    length = np.sqrt(d[0] + d[1] + d[2])
    return float(np.abs(length / skin.rest - 1.0).max())
