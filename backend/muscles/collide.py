"""Digits that meet instead of passing through each other, in the muscle simulation (not in paper 2).

Paper 2's pseudo muscles turn joints with no notion of the other digits, so on its way into a fist the thumb,
whose muscles act sooner than the deep flexors' on the fingers' last joints, passes through the index (4.9 mm
of skin inside it, measured with :mod:`..contact`) and comes out again as the fingers close. Here each phalanx
is a capsule (its bone segment, the radius of the skin it carries) and two capsules of different digits that
overlap push each other apart with a penalty force; the force at the contact point becomes a torque on every
joint of both chains (``axis x (contact - joint centre)``, :func:`..kinematics.dof_world_axes`), which the
pseudo-muscle step adds to the muscles' torques, with its stiffness in the step's implicit part so that a stiff
contact stays stable at the animation's substeps.

The radii are the skin's (the median distance of the skin a phalanx carries from its bone, as
``synth.phalanx_radii``), less whatever two capsules already overlap at rest, so that the rest pose is free.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kinematics, naming
from ..synth import phalanx_radii, skin_radii

CONTACT_STIFFNESS_N_PER_MM = 3.0   # penalty force per mm of overlap (estimate: stiffer than the muscles' pull
                                   # at the fingertip, a few N, over 1-2 mm of soft tissue)
RADIUS_SHARE = 1.0                 # a phalanx capsule's radius, of the skin's median distance from the bone
# Pairs within this gap at a frame's start are followed through its substeps (:class:`Contacts`); farther ones
# first act at the frame after they meet. Under full contractions keyed over a quarter second a fingertip moves
# over 20 mm in a frame at 24 frames/s: with 10 mm the thumb went 10.6 mm into the curled index's capsule before
# the contact acted (the full index deep flexor and adductor pollicis; 2.2 mm with 30)
NEAR_MM = 30.0
PALM_PERCENTILE = 25               # a metacarpal's capsule reaches the palm skin nearest its axis (the volar side)


@dataclass(frozen=True, eq=False)
class Capsules:
    """``bones (K,)`` the phalanges' bone indices, ``radii (K,)`` mm, ``pairs (P, 2)`` capsules of different
    digits that can meet, with their ``reach (P,)`` mm (the sum of radii, less the pair's overlap at rest)."""

    bones: np.ndarray
    radii: np.ndarray
    pairs: np.ndarray
    reach: np.ndarray


def _segment_closest(a0, a1, b0, b1):
    """Closest points ``(P, 3), (P, 3)`` of segment pairs ``a0 a1`` and ``b0 b1`` (P, 3 each)."""
    u, v, w = a1 - a0, b1 - b0, a0 - b0
    a, b, c = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", u, v), np.einsum("ij,ij->i", v, v)
    d, e = np.einsum("ij,ij->i", u, w), np.einsum("ij,ij->i", v, w)
    den = np.maximum(a * c - b * b, 1e-12)
    s = np.clip((b * e - c * d) / den, 0.0, 1.0)
    t = np.clip((b * s + e) / np.maximum(c, 1e-12), 0.0, 1.0)
    s = np.clip((b * t - d) / np.maximum(a, 1e-12), 0.0, 1.0)
    return a0 + s[:, None] * u, b0 + t[:, None] * v


def _segments(skel, state, bones):
    heads, tails = state.heads[bones], kinematics.tails(skel, state)[bones]
    return heads, tails


def capsules(ref) -> Capsules:
    """The phalanges and the metacarpals (the palm, the thumb's: the thenar) of the reference ``ref`` as
    capsules, and the pairs that can meet: phalanges of different digits, and the palm with the middle and
    distal phalanges (a proximal phalanx always lies next to the palm); not the thumb's and the index's distal
    phalanges, whose pads meet in a pinch (a capsule, rounder than a pad, would keep them apart)."""
    skel = ref.skeleton
    radii = {b: RADIUS_SHARE * r for b, r in phalanx_radii(ref).items()}
    # the metacarpals' capsules reach the palm skin nearest their axes, the volar side (the thumb's: the thenar)
    palm = skin_radii(ref, [naming.metacarpal(d) for d in naming.DIGITS], PALM_PERCENTILE)
    radii.update(palm)
    bones = np.array(sorted(radii), int)
    # the palm is "digit 0", except the thumb's metacarpal (the thenar), which the thumb's CMC moves
    digit = np.array([0 if b in palm and skel.base_names[b] != naming.metacarpal(1)
                      else naming.digit_of(skel.base_names[b]) for b in bones])
    far = np.array([skel.base_names[b].startswith(("middle", "distal")) for b in bones])
    r = np.array([radii[b] for b in bones])
    i, j = np.triu_indices(len(bones), 1)
    palm_pair = np.isin(bones[i], list(palm)) | np.isin(bones[j], list(palm))
    both_palm = np.isin(bones[i], list(palm)) & np.isin(bones[j], list(palm))
    pads = {skel.bone(naming.distal(1)), skel.bone(naming.distal(2))}
    pinch = np.isin(bones[i], list(pads)) & np.isin(bones[j], list(pads))
    keep = (digit[i] != digit[j]) & (~palm_pair | far[i] | far[j]) & ~both_palm & ~pinch
    pairs = np.stack([i[keep], j[keep]], axis=1)
    rest = kinematics.forward(skel, kinematics.Pose.rest(skel))
    h, t = _segments(skel, rest, bones)
    pa, pb = _segment_closest(h[pairs[:, 0]], t[pairs[:, 0]], h[pairs[:, 1]], t[pairs[:, 1]])
    reach = np.minimum(r[pairs[:, 0]] + r[pairs[:, 1]], np.linalg.norm(pa - pb, axis=1))
    return Capsules(bones=bones, radii=r, pairs=pairs, reach=reach)


@dataclass(frozen=True, eq=False)
class Contacts:
    """The overlaps of the capsule pairs within :data:`NEAR_MM` of touching, linearised about the angles
    ``phi0 (D,)``: ``overlap0 (P,)`` mm (negative: apart) and ``G (P, D)`` mm / rad, each overlap's derivative
    in each angle. Within a frame the pseudo muscles' substeps follow every pair through it (:meth:`at`), so a
    contact that begins or ends between two frames acts from the substep it does; the model is taken again each
    frame."""

    phi0: np.ndarray
    overlap0: np.ndarray
    G: np.ndarray

    @property
    def deepest(self) -> float:
        """The deepest overlap at ``phi0`` (mm; 0 when nothing touches)."""
        return float(max(self.overlap0.max(initial=0.0), 0.0))

    def at(self, angles):
        """``(torques (D,) N m, their diagonal stiffness (D,) N m / rad)`` at ``angles``, or None where no pair
        overlaps: each overlapping pair pushes its capsules apart with a penalty force of
        :data:`CONTACT_STIFFNESS_N_PER_MM` per mm."""
        overlap = self.overlap0 + self.G @ (np.asarray(angles, float) - self.phi0)
        on = overlap > 0.0
        if not on.any():
            return None
        g = self.G[on] * 1e-3                                      # m / rad
        k = CONTACT_STIFFNESS_N_PER_MM * 1000.0                    # N / m
        return -k * (overlap[on] * 1e-3) @ g, -k * (g * g).sum(axis=0)


def contacts(skel, caps: Capsules, angles, moves, state=None) -> Contacts:
    """The contacts at ``angles`` (:class:`Contacts`). ``moves (D, B)``: whether DOF k turns bone b
    (:func:`moving_dofs`); ``state`` the skeleton posed at ``angles`` when the caller has it. A DOF turns a
    capsule's closest point ``p`` at ``axis x (p - joint centre)``; the pair's distance changes by that along
    the normal between the two points (a DOF that turns both digits, the wrist's, moves both points)."""
    phi0 = np.asarray(angles, float)
    pose = kinematics.Pose.rest(skel).with_(angles=phi0)
    state = state if state is not None else kinematics.forward(skel, pose)
    h, t = _segments(skel, state, caps.bones)
    a, b = caps.pairs[:, 0], caps.pairs[:, 1]
    pa, pb = _segment_closest(h[a], t[a], h[b], t[b])
    gap = pa - pb
    dist = np.linalg.norm(gap, axis=1)
    near = np.flatnonzero(caps.reach - dist > -NEAR_MM)
    if not len(near):
        return Contacts(phi0=phi0, overlap0=np.zeros(0), G=np.zeros((0, skel.n_dofs)))
    a, b, pa, pb, gap, dist = a[near], b[near], pa[near], pb[near], gap[near], dist[near]
    normal = gap / np.maximum(dist, 1e-9)[:, None]              # from b's capsule toward a's
    axes = kinematics.dof_world_axes(skel, pose, state)          # (D, 3)
    centres = state.heads[skel.dof_bone]                         # (D, 3) mm
    # d dist / d angle: the normal's component of each point's motion, a's less b's;
    # (axis x (p - c)) . n = (p x n) . axis - n . (axis x c), two small matrix products per side
    about = normal @ np.cross(axes, centres).T                   # (P, D)
    along_a = np.cross(pa, normal) @ axes.T - about
    along_b = np.cross(pb, normal) @ axes.T - about
    ddist = along_a * moves[:, caps.bones[a]].T - along_b * moves[:, caps.bones[b]].T
    return Contacts(phi0=phi0, overlap0=caps.reach[near] - dist, G=-ddist)


def moving_dofs(skel) -> np.ndarray:
    """``(D, B)`` bool: whether DOF k turns bone b (its own bone or an ancestor's)."""
    return kinematics.descendants(skel)[skel.dof_bone]
