"""Benchmarks (`make bench`): prints figures, asserts nothing about speed.

* reference hand build (cold, no cache) - target under 10 s
* one pose of the high-res skin (forward kinematics + LBS + twist) - target at most 1 ms; with the pose
  correctives at most twice that
* the muscle animation's frames per second at 1,500 nodes / 4,500 springs (target >= 200) and at 4 and 16
  times the nodes (target >= 30 at 16 times), and a 250-frame bake on the reference hand (target < 2 s)
* heat-diffusion weights on the MakeHuman hand subdivided once (10,993 vertices), against Blender's own
  automatic weights on the same mesh when bpy is installed (timed alternately, the ratio printed, target
  <= 0.1), and on the hand
  subdivided to 263,209 vertices (target under 3 s and 2 GB, in a process of its own for its peak memory; the
  targets are for 200,000 vertices, which no sequence of the two subdivisions gives: the nearest are 175,513
  and 263,209, and the larger stands in)
* the rest-skeleton rebuild of the add-on after a shape slider moves, in bpy (target under 50 ms)

Timings are best-of-N wall times of this machine: compare figures only from one machine and one run.
``--weights`` prints the heat-weights figures alone, ``--muscles`` the muscle animation's.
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
    print(f"pose high-res skin ({len(ref.skin_vertices)} v):     {t * 1e3:7.2f} ms  (target <= 1 ms)")
    # the same pose with the pose correctives (every DOF off rest, so most keys are active)
    from anatomic_hand.backend import correctives as C

    corr = C.of_reference(ref)

    def corrected():
        C.pose_corrected(K.forward(skel, pose), binding, ref.skin_vertices, corr, pose.angles)

    tc = best_of(corrected, repeat=50)
    active = int(np.count_nonzero(corr.values(pose.angles)))
    print(f"  with the pose correctives ({active} of {len(corr.names)} keys active): {tc * 1e3:7.2f} ms, "
          f"{tc / t:4.2f} x linear blend skinning  (target <= 2 x)")


def makehuman_subdivided(large=False):
    """The MakeHuman hand subdivided once (10,993 vertices), or with ``large`` to over 200,000 (twice into
    quads, then once at the edge midpoints: 263,209 vertices)."""
    from anatomic_hand.backend import io
    from anatomic_hand.backend.geometry import subdivide_to_quads, subdivide_triangles

    v, f = io.read_mesh(MAKEHUMAN / "right_hand_mm.ply")
    names, parents, heads, tails = io.read_skeleton_segments(MAKEHUMAN / "right_arm_skeleton.json")
    sv, sf = subdivide_to_quads(v, f)
    if large:
        sv, sf = subdivide_triangles(*subdivide_to_quads(sv, sf))
    return sv, sf, names, parents, heads, tails


def ours_weights():
    """A callable that computes our heat weights on the once-subdivided MakeHuman hand, and its size."""
    from anatomic_hand.backend.weights import heat_weights

    sv, sf, names, parents, heads, tails = makehuman_subdivided()
    return (lambda: heat_weights(sv, sf, heads, tails, parents=parents)), len(sv), len(names)


def large_weights_run():
    """Heat weights on the large MakeHuman hand; prints ``vertices seconds``: :func:`bench_large_weights` runs
    it in a process of its own, whose peak memory is then all this solve's."""
    from anatomic_hand.backend.weights import heat_weights

    sv, sf, names, parents, heads, tails = makehuman_subdivided(large=True)
    t0 = time.perf_counter()
    heat_weights(sv, sf, heads, tails, parents=parents)
    print(len(sv), time.perf_counter() - t0)


def bench_large_weights():
    import resource
    import subprocess

    if not MAKEHUMAN.is_dir():
        print("weights, large mesh: skipped (shared MakeHuman hand not found)")
        return
    best, n = None, 0
    for _ in range(2):
        out = subprocess.run([sys.executable, __file__, "--large-weights"], capture_output=True, text=True,
                             check=True).stdout.split()
        n, t = int(out[0]), float(out[1])
        best = t if best is None else min(best, t)
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024      # the largest child's peak
    print(f"heat weights, MakeHuman subdivided to {n} v: {best:6.2f} s, peak memory {peak_mb:5.0f} MB  "
          f"(targets < 3 s, < 2 GB, set for 200,000 v: this mesh is larger)")


def blender_weights():
    """A callable that runs Blender's automatic weights (Armature deform with automatic weights) on the same
    hand, 22 bones (the vertex groups cleared first, so every call does the whole job), and the mesh object;
    None without bpy."""
    try:
        import bpy
    except ImportError:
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

    def run():
        ob.vertex_groups.clear()
        for m in list(ob.modifiers):
            ob.modifiers.remove(m)
        ob.parent = None
        bpy.ops.object.select_all(action="DESELECT")
        ob.select_set(True)
        arm.select_set(True)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.parent_set(type="ARMATURE_AUTO")

    return run, ob, len(keep)


def bench_all_weights(rounds=5):
    """The heat-weights figures: ours and Blender's on the once-subdivided hand, timed alternately (one of
    ours, one of Blender's, ``rounds`` times, after one warm-up each) so that both see the same machine, the
    ratio of the two best times and the median of the per-round ratios; then the large mesh."""
    if not MAKEHUMAN.is_dir():
        print("weights: skipped (shared MakeHuman hand not found)")
        return
    ours, n, n_bones = ours_weights()
    theirs = blender_weights()
    ours()
    if theirs is not None:
        theirs[0]()
    t_ours, t_theirs = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        ours()
        t_ours.append(time.perf_counter() - t0)
        if theirs is not None:
            t0 = time.perf_counter()
            theirs[0]()
            t_theirs.append(time.perf_counter() - t0)
    print(f"heat weights, MakeHuman x1 subdiv ({n} v, {n_bones} bones): best {min(t_ours):6.3f} s, "
          f"median {sorted(t_ours)[rounds // 2]:6.3f} s")
    if theirs is None:
        print("blender automatic weights: skipped (bpy not installed)")
    else:
        run, ob, n_kept = theirs
        weighted = sum(1 for vx in ob.data.vertices if any(g.weight > 0 for g in vx.groups))
        print(f"blender automatic weights ({len(ob.data.vertices)} v, {n_kept} bones): best {min(t_theirs):6.3f} s, "
              f"median {sorted(t_theirs)[rounds // 2]:6.3f} s, {len(ob.data.vertices) - weighted} vertices unweighted")
        ratios = sorted(a / b for a, b in zip(t_ours, t_theirs))
        print(f"ours / blender time ratio: best-to-best {min(t_ours) / min(t_theirs):5.3f}, median of the rounds "
              f"{ratios[rounds // 2]:5.3f}  (target <= 0.1)")
    bench_large_weights()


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
    # a bake: the whole Simulator run on the reference hand (mechanical and high-res skin), set-up included
    frames = 250
    best = None
    for _ in range(2):
        t0 = time.perf_counter()
        sim = animate.Simulator(ref, k, frames=frames)
        for _ in sim:
            pass
        t = time.perf_counter() - t0
        best = t if best is None else min(best, t)
    print(f"muscle bake, {frames} frames with the 13,792-vertex skin: {best:6.2f} s  (target < 2 s)")


def bench_blender_shape():
    """The add-on's rest-skeleton rebuild (``addon.shape.sync_rig``) after one shape slider moves: factory
    settings, the built-in hand with bone meshes and landmarks, the built-in shape model through the add-on's
    operator; timed from after Blender has evaluated the slider (as the add-on's handler finds it) to the
    evaluated new rest."""
    try:
        import bpy
    except ImportError:
        print("blender shape slider rebuild: skipped (bpy not installed)")
        return None
    from anatomic_hand import addon
    from anatomic_hand.addon import shape
    from anatomic_hand.backend import naming

    addon.register()
    try:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.anatomic_hand.add_hand(side="right", with_bones=True, with_landmarks=True)
        arm = bpy.data.objects[naming.full_name("AnatomicHand", "right")]
        bpy.context.view_layer.objects.active = arm
        bpy.ops.anatomic_hand.add_shape_model(builtin=True)
        times = []
        for k in range(12):
            values = shape.shape_values(arm)
            values[k % 3] += 0.5 if k % 2 == 0 else -0.5
            shape.set_shape_values(arm, values)
            bpy.context.view_layer.update()
            t0 = time.perf_counter()
            shape.sync_rig(bpy.context, arm)
            bpy.context.view_layer.update()
            times.append(time.perf_counter() - t0)
    finally:
        addon.unregister()
    median = sorted(times)[len(times) // 2]
    print(f"blender rest-skeleton rebuild after a slider: best {min(times) * 1e3:6.1f} ms, "
          f"median {median * 1e3:6.1f} ms  (target < 50 ms)")
    return min(times)


def main():
    os.environ.setdefault("ANATOMIC_HAND_CACHE", str(ROOT / ".venv" / "cache"))
    if "--large-weights" in sys.argv:
        large_weights_run()
        return 0
    if "--weights" in sys.argv:         # the heat-weights figures alone
        bench_all_weights()
        return 0
    if "--muscles" in sys.argv:         # the muscle animation's alone
        bench_muscles()
        return 0
    bench_reference()
    bench_pose()
    bench_muscles()
    bench_all_weights()
    bench_blender_shape()
    return 0


if __name__ == "__main__":
    sys.exit(main())
