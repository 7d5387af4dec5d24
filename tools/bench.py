"""Benchmarks (`make bench`): prints figures, asserts nothing about speed.

* reference hand build (cold, no cache) - target under 10 s
* one pose of the high-res skin (forward kinematics + LBS + twist) - target at most 2 ms
* the muscle animation's frames per second at 1,500 nodes / 4,500 springs (target >= 60) and at 4 and 16
  times the nodes
* heat-diffusion weights on the MakeHuman hand subdivided once (10,997 vertices), against Blender's own
  automatic weights on the same mesh when bpy is installed (ratio printed)
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman_hand"


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_reference():
    from anatomic_hand.backend.anatomy.reference import build_reference

    t = best_of(lambda: build_reference("right"), repeat=2)
    print(f"reference build (cold):            {t:7.2f} s   (target < 10 s)")


def bench_pose():
    from anatomic_hand.backend import kinematics as K
    from anatomic_hand.backend import skinning
    from anatomic_hand.backend.anatomy.reference import reference

    ref = reference("right")
    skel = ref.skeleton
    binding = ref.binding
    rng = np.random.default_rng(0)
    pose = K.Pose(angles=rng.uniform(skel.dof_min, skel.dof_max), scales=np.ones((skel.n_bones, 2)))

    def one():
        skinning.pose_vertices(K.forward(skel, pose), binding, ref.skin_vertices)

    t = best_of(one, repeat=50)
    print(f"pose high-res skin ({len(ref.skin_vertices)} v):     {t * 1e3:7.2f} ms  (target <= 2 ms)")


def makehuman_subdivided():
    from anatomic_hand.backend import io
    from anatomic_hand.backend.geometry import subdivide_to_quads

    v, f = io.read_mesh(MAKEHUMAN / "right_hand_mm.ply")
    names, parents, heads, tails = io.read_skeleton_segments(MAKEHUMAN / "right_arm_skeleton.json")
    sv, sf = subdivide_to_quads(v, f)
    return sv, sf, names, parents, heads, tails


def bench_weights():
    from anatomic_hand.backend.weights import heat_weights

    if not MAKEHUMAN.is_dir():
        print("weights: skipped (shared MakeHuman hand not found)")
        return None
    sv, sf, names, parents, heads, tails = makehuman_subdivided()
    t = best_of(lambda: heat_weights(sv, sf, heads, tails, parents=parents), repeat=3)
    print(f"heat weights, MakeHuman x1 subdiv ({len(sv)} v, {len(names)} bones): {t:6.3f} s")
    return t


def bench_blender_weights():
    """Blender's automatic weights (Armature deform with automatic weights) on the same hand, 22 bones."""
    try:
        import bpy
    except ImportError:
        print("blender automatic weights: skipped (bpy not installed)")
        return None
    from anatomic_hand.backend import io

    v, f = io.read_mesh(MAKEHUMAN / "right_hand_mm.ply")
    names, parents, heads, tails = io.read_skeleton_segments(MAKEHUMAN / "right_arm_skeleton.json")
    lo, hi = v.min(0) - 20, v.max(0) + 20
    keep = [i for i, n in enumerate(names) if ((heads[i] > lo) & (heads[i] < hi)).all()]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    me = bpy.data.meshes.new("hand")
    me.from_pydata((v * 0.001).tolist(), [], f.tolist())
    ob = bpy.data.objects.new("hand", me)
    bpy.context.scene.collection.objects.link(ob)
    mod = ob.modifiers.new("sub", "SUBSURF")
    mod.levels = 1
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.modifier_apply(modifier="sub")
    arm_data = bpy.data.armatures.new("arm")
    arm = bpy.data.objects.new("arm", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    ebones = {}
    for i in keep:
        eb = arm_data.edit_bones.new(names[i])
        eb.head, eb.tail = (heads[i] * 0.001).tolist(), (tails[i] * 0.001).tolist()
        ebones[names[i]] = eb
    for i in keep:
        if parents[i] >= 0 and names[parents[i]] in ebones:
            ebones[names[i]].parent = ebones[names[parents[i]]]
    bpy.ops.object.mode_set(mode="OBJECT")
    n_vertices = len(ob.data.vertices)
    bpy.ops.object.select_all(action="DESELECT")
    ob.select_set(True)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    t0 = time.perf_counter()
    bpy.ops.object.parent_set(type="ARMATURE_AUTO")
    t = time.perf_counter() - t0
    weighted = sum(1 for vx in ob.data.vertices if any(g.weight > 0 for g in vx.groups))
    print(f"blender automatic weights ({n_vertices} v, {len(keep)} bones): {t:6.3f} s, "
          f"{n_vertices - weighted} vertices unweighted")
    return t


def bench_muscles():
    """Frames per second of the muscle simulation (pseudo + geometric muscles + mass-spring skin) on the
    mechanical skin, and how the frame time grows with 4 and 16 times the nodes (midpoint subdivision)."""
    from anatomic_hand.backend import controls, geometry
    from anatomic_hand.backend.anatomy.reference import reference
    from anatomic_hand.backend.muscles import animate, keys, pseudo, solve

    ref = reference("right")
    system = pseudo.build_system(ref.skeleton, ref.masses_kg)
    sol = solve.solve(system, controls.pose_angles(ref.skeleton, "fist"))
    frames = 48
    pairs = {m: [(1, 0.0), (24, float(c)), (frames, 0.0)] for m, c in zip(system.ids, sol.contraction) if c > 1e-3}
    k = keys.parse_keys(keys.keys_document(24, pairs), system.ids)
    v, f = ref.low_vertices, ref.low_faces
    base = None
    for factor in (1, 4, 16):
        mech = animate.MechanicalSkin(v, f, animate.transfer_weights(ref, v))
        for with_high in ((True, False) if factor == 1 else (False,)):
            sim = animate.Simulator(ref, k, mech=None if with_high else mech)
            t0 = time.perf_counter()
            for _ in sim:
                pass
            per = (time.perf_counter() - t0) / len(sim)
            if not with_high and base is None:
                base = per
            what = ("with the 13,792-vertex skin" if with_high
                    else f"{len(v):6d} nodes, {len(sim.springs.edges):6d} springs")
            print(f"muscle animation, {what}: {1 / per:7.1f} frames/s ({per * 1000:6.2f} ms/frame"
                  + (f", {per / base:4.1f} x the 1,500-node frame)" if not with_high else ")"))
        v, f = geometry.subdivide_triangles(v, f)       # 4 x the nodes for the next round


def main():
    os.environ.setdefault("ANATOMIC_HAND_CACHE", str(ROOT / ".venv" / "cache"))
    bench_reference()
    bench_pose()
    bench_muscles()
    ours = bench_weights()
    theirs = bench_blender_weights() if MAKEHUMAN.is_dir() else None
    if ours and theirs:
        print(f"ours / blender time ratio:         {ours / theirs:7.2f}  (target <= 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
