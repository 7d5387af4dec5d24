"""The skeleton datatype: bones, parents, ISB rest frames, joint centres, degrees of freedom (below
kinematics and skinning, which take it; the reference's own bone table is :mod:`.anatomy.skeleton`).

Frames: ``frames[b]`` is the world-to-bone rotation ``C_b`` of paper 1; its rows are the bone's x, y, z axes
in world coordinates. y runs along the shaft toward the root side of the bone (proximal for hand bones,
toward the elbow for arm bones), x is volar (ab/adduction axis), z = x cross y is the flexion axis.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import naming
from .naming import across, along, thick
from .anatomy import tables     # data only: the sources of the ranges of motion

# the bone axes (x palm to back, y along the bone, z across) each kind of scaling group scales
GROUP_AXES = {"perp": (0, 2), "par": (1,), "thick": (0,)}

# Mirroring a right-hand skeleton across the world z = 0 plane: world points get MIRROR, bone axes x and y
# are mirrored and z = x cross y is recomputed, so in bone coordinates a DOF axis becomes DOF_AXIS_MIRROR *
# axis and the same anatomical angle (same range) gives the mirror-image pose.
MIRROR = np.diag([1.0, 1.0, -1.0])
DOF_AXIS_MIRROR = np.array([-1.0, -1.0, 1.0])


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Bones in topological order (every parent before its children).

    Arrays: ``parents (B,) int64`` (-1 at the root), ``heads (B, 3)`` joint centres ``h_b`` (the point the
    bone rotates about), ``tails (B, 3)`` (the next joint or the tip), ``frames (B, 3, 3)`` world-to-bone
    ``C_b``. DOFs are flat: ``dof_bone (D,)``, ``dof_axis (D, 3)`` (unit, bone coordinates),
    ``dof_min``/``dof_max (D,)`` in radians, ``dof_names`` like ``"proximal2.R:flexion"``.
    """

    side: str
    base_names: tuple[str, ...]
    parents: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    frames: np.ndarray
    deform: np.ndarray
    dof_bone: np.ndarray
    dof_axis: np.ndarray
    dof_min: np.ndarray
    dof_max: np.ndarray
    dof_labels: tuple[str, ...]
    dof_sources: tuple[str, ...]

    # Derived tables, computed once per skeleton (a frozen dataclass: ``dataclasses.replace`` makes a new
    # skeleton, whose tables are computed afresh)
    @cached_property
    def bone_index(self) -> dict:
        """Base name -> bone index."""
        return {n: i for i, n in enumerate(self.base_names)}

    @cached_property
    def digit_dofs(self) -> np.ndarray:
        """``(D,) bool``: the DOFs of the digits' bones (CMC joints of metacarpals I, IV, V and every phalanx;
        not the third metacarpal, the hand's root, whose DOFs are the wrist's): what the finger controls move."""
        bases = [self.base_names[b] for b in self.dof_bone]
        return np.array([naming.digit_of(b) is not None and b != naming.HAND_ROOT for b in bases], bool)

    @cached_property
    def neutral_rotations(self) -> np.ndarray:
        """``N_b (B, 3, 3)``: each bone's rest rotation in its parent's frame (the root's is its world frame)."""
        Q = np.transpose(self.frames, (0, 2, 1))
        N = np.empty_like(Q)
        for b, p in enumerate(self.parents):
            N[b] = Q[b] if p < 0 else Q[p].T @ Q[b]
        return N

    @cached_property
    def depth_levels(self) -> tuple[np.ndarray, ...]:
        """Bone indices by depth in the tree (the roots, their children, ...): every bone of a level has its
        parent in an earlier one, so forward kinematics can treat a level at once."""
        depth = np.zeros(self.n_bones, np.int64)
        for b, p in enumerate(self.parents):
            depth[b] = 0 if p < 0 else depth[p] + 1
        return tuple(np.flatnonzero(depth == d) for d in range(depth.max() + 1))

    @cached_property
    def dof_ranks(self) -> tuple[np.ndarray, ...]:
        """DOF indices by their place in their bone's sequence (every bone's first DOF, then every second ...)."""
        rank = np.zeros(self.n_dofs, np.int64)
        for i in range(1, self.n_dofs):
            if self.dof_bone[i] == self.dof_bone[i - 1]:
                rank[i] = rank[i - 1] + 1
        return tuple(np.flatnonzero(rank == r) for r in range(rank.max() + 1)) if self.n_dofs else ()

    @cached_property
    def scale_groups(self) -> dict[str, tuple[np.ndarray, tuple[int, ...]]]:
        """Scaling parameters (paper 1 sec. 2.1): name -> (bone indices, the bone axes it scales: x and z for
        ``:perp``, y, along the bone, for ``:par``, x, palm to back, for ``:thick``; :data:`GROUP_AXES`).

        Groups of paper 1: lower arm, palm, each digit (phalanges together), metacarpals apart from the
        phalanges. Because the golden-ratio rule is not supported by data (ANATOMY.md), every phalanx also has
        a longitudinal factor of its own. The palm also has a thickness of its own, along x: the carpals,
        metacarpals II-V and the fingers' proximal phalanges, whose skin the knuckles' circumference shares.
        Hands of one breadth differ in their circumference (ANSUR II, all 6,068 people: hand circumference
        2.40 times the breadth, the ratio's SD 2.1%). A uniform width cannot express that; without the
        thickness, the survey's people were solved with fingers 0.6-1.3 times the reference's width (docs/
        population.md). Factors multiply: a bone's scaling along an axis is the product of its groups'."""
        ix = self.bone
        groups: dict[str, tuple[np.ndarray, tuple[int, ...]]] = {}
        perp, par = GROUP_AXES["perp"], GROUP_AXES["par"]
        arm = np.array([ix(naming.RADIUS), ix(naming.ULNA)])
        groups[across(naming.FOREARM)] = (arm, perp)
        groups[along(naming.FOREARM)] = (arm, par)
        groups[across(naming.UPPER_ARM)] = (np.array([ix(naming.HUMERUS)]), perp)
        palm = np.array([ix(naming.HAND_ROOT)] + [ix(c) for c in naming.CARPALS])
        groups[across(naming.PALM)] = (palm, perp)
        knuckles = [ix(b) for d in naming.FINGERS for b in (naming.metacarpal(d), naming.proximal(d))
                    if b != naming.HAND_ROOT]
        groups[thick(naming.PALM)] = (np.concatenate([palm, knuckles]), GROUP_AXES["thick"])
        for d in naming.DIGITS:
            groups[along(naming.metacarpal(d))] = (np.array([ix(naming.metacarpal(d))]), par)
            phal = np.array([ix(p) for p in naming.phalanges(d)])
            groups[along(naming.digit(d))] = (phal, par)
            width = np.concatenate([[ix(naming.metacarpal(d))], phal]) if d != 3 else phal
            groups[across(naming.digit(d))] = (width, perp)
            for p in naming.phalanges(d):
                groups[along(p)] = (np.array([ix(p)]), par)
        return groups

    @cached_property
    def scale_slots(self) -> dict[str, np.ndarray]:
        """Per scaling group, the flat indices into a ``(B, 3)`` per-axis scale array that its factor
        multiplies (bone ``b``'s axis ``a`` at ``3 b + a``)."""
        return {name: (3 * bones[:, None] + np.array(axes)[None, :]).ravel()
                for name, (bones, axes) in self.scale_groups.items()}

    @property
    def n_bones(self) -> int:
        return len(self.base_names)

    @property
    def n_dofs(self) -> int:
        return len(self.dof_bone)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(naming.full_name(b, self.side) for b in self.base_names)

    @property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(f"{naming.full_name(self.base_names[b], self.side)}:{label}"
                     for b, label in zip(self.dof_bone, self.dof_labels))

    def bone(self, base: str) -> int:
        """Index of a bone by base name (``"proximal2"``) or full name (``"proximal2.R"``)."""
        base = naming.split_name(base)[0]
        try:
            return self.bone_index[base]
        except KeyError:
            raise KeyError(f"no bone {base!r} in the skeleton") from None

    def dof(self, bone: str, label: str) -> int:
        b = self.bone(bone)
        for i, (db, lab) in enumerate(zip(self.dof_bone, self.dof_labels)):
            if db == b and lab == label:
                return i
        raise KeyError(f"bone {bone!r} has no DOF {label!r}")

    def dofs_of(self, b: int) -> np.ndarray:
        return np.flatnonzero(self.dof_bone == b)

    def children(self, b: int) -> np.ndarray:
        return np.flatnonzero(self.parents == b)

    def mirrored(self) -> "Skeleton":
        """The mirror-image skeleton (right <-> left), same angle conventions and ranges."""
        frames = self.frames @ MIRROR  # rows of C are axes: mirror each axis ...
        frames[:, 2, :] *= -1.0        # ... and keep the frame right-handed (z = x cross y)
        return Skeleton(
            side="left" if self.side == "right" else "right",
            base_names=self.base_names,
            parents=self.parents.copy(),
            heads=self.heads @ MIRROR,
            tails=self.tails @ MIRROR,
            frames=frames,
            deform=self.deform.copy(),
            dof_bone=self.dof_bone.copy(),
            dof_axis=self.dof_axis * DOF_AXIS_MIRROR,
            dof_min=self.dof_min.copy(),
            dof_max=self.dof_max.copy(),
            dof_labels=self.dof_labels,
            dof_sources=self.dof_sources,
        )

    def to_dict(self) -> dict:
        """The ``skeleton.json`` schema of issue 2 (units mm, frames world-to-bone, rows = bone axes)."""
        bones = {}
        names = self.names
        for b, name in enumerate(names):
            p = self.parents[b]
            bones[name] = {
                "parent": names[p] if p >= 0 else None,
                "head": self.heads[b].round(6).tolist(),
                "tail": self.tails[b].round(6).tolist(),
                "frame": self.frames[b].round(9).tolist(),
                "deform": bool(self.deform[b]),
                "collection": naming.collection_of(self.base_names[b]),
                "dofs": [
                    {"name": self.dof_labels[i], "axis": self.dof_axis[i].round(9).tolist(),
                     "min_deg": round(float(np.degrees(self.dof_min[i])), 6),
                     "max_deg": round(float(np.degrees(self.dof_max[i])), 6),
                     "source": tables.SOURCES[self.dof_sources[i]]}
                    for i in self.dofs_of(b)
                ],
            }
        return {"units": "mm", "side": self.side,
                "conventions": "frame = world-to-bone rotation C_b (rows: bone x volar, y along the shaft "
                               "toward the root, z = flexion axis); angles zero at the rest pose",
                "bones": bones}

    @classmethod
    def from_dict(cls, data: dict, where=None) -> "Skeleton":
        """Read a skeleton written by :meth:`to_dict` (the full schema, with frames and DOFs), checked: bones
        of one side, each parent before its children, finite points, rotation frames, DOF ranges with
        min <= max. ``where``: a :class:`~.schema.Where` naming the file in messages."""
        from . import schema

        where = where or schema.Where("skeleton")
        schema.mapping(data, where, ["bones"])
        bones = schema.mapping(data["bones"], where["bones"])
        names = list(bones)
        split = [naming.split_name(n) for n in names]
        base = tuple(b for b, _ in split)
        sides = {sd for _, sd in split}
        if len(sides) != 1:
            where["bones"].fail("expected the bones of one side (names ending in .R, or all in .L)")
        side = sides.pop() or "right"
        rows = [schema.mapping(bones[n], where["bones"][n], ["parent", "head", "tail", "frame"]) for n in names]
        parents = schema.tree(names, [r["parent"] for r in rows], where["bones"])
        if any(parents[b] >= b for b in range(len(names)) if parents[b] >= 0):
            where["bones"].fail("bones must come after their parents")
        frames = []
        for n, r in zip(names, rows):
            w = where["bones"][n]["frame"]
            if len(schema.listing(r["frame"], w)) != 3:
                w.fail("expected 3 rows of 3 numbers")
            F = np.array([schema.vector(x, w[i]) for i, x in enumerate(r["frame"])])
            if np.abs(F @ F.T - np.eye(3)).max() > 1e-4 or np.linalg.det(F) < 0:
                w.fail("is not a rotation (rows must be orthonormal, right-handed)")
            frames.append(F)
        dof_bone, axis, lo, hi, labels, sources = [], [], [], [], [], []
        inverse_sources = {v: k for k, v in tables.SOURCES.items()}
        for b, (n, row) in enumerate(zip(names, rows)):
            for k, dof in enumerate(schema.listing(row.get("dofs", []), where["bones"][n]["dofs"])):
                w = where["bones"][n]["dofs"][k]
                schema.mapping(dof, w, ["name", "axis", "min_deg", "max_deg"])
                a = schema.vector(dof["axis"], w["axis"])
                if abs(np.linalg.norm(a) - 1) > 1e-4:
                    w["axis"].fail("must be a unit vector")
                dof_bone.append(b)
                axis.append(a)
                lo.append(np.radians(schema.number(dof["min_deg"], w["min_deg"], -360, 360)))
                hi.append(np.radians(schema.number(dof["max_deg"], w["max_deg"], np.degrees(lo[-1]), 360)))
                labels.append(schema.string(dof["name"], w["name"]))
                sources.append(inverse_sources.get(dof.get("source"), "estimate"))
        return cls(
            side=side, base_names=base, parents=parents,
            heads=np.array([schema.vector(r["head"], where["bones"][n]["head"]) for n, r in zip(names, rows)]),
            tails=np.array([schema.vector(r["tail"], where["bones"][n]["tail"]) for n, r in zip(names, rows)]),
            frames=np.array(frames),
            deform=np.array([bool(r.get("deform", True)) for r in rows]),
            dof_bone=np.array(dof_bone, dtype=np.int64), dof_axis=np.array(axis, dtype=float).reshape(-1, 3),
            dof_min=np.array(lo, dtype=float), dof_max=np.array(hi, dtype=float),
            dof_labels=tuple(labels), dof_sources=tuple(sources),
        )
