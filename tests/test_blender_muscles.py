"""Muscles in the real bpy module: keyframeable sliders, Bake Muscles (Action + Mesh Cache), presets."""
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import controls, io, naming, rig  # noqa: E402
from anatomic_hand.backend.muscles import pseudo, solve, table  # noqa: E402
from anatomic_hand.addon.files import CACHE_MODIFIER, cache_folder  # noqa: E402
from anatomic_hand.addon.muscles import MUSCLE_PROP, MuscleBake, _fcurves  # noqa: E402

from test_blender import deformed, fresh_hand  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender_addon")


def keyed_hand(frames=12):
    arm, skin = fresh_hand(with_bones=False)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    props = getattr(arm, MUSCLE_PROP)
    for frame, value in ((1, 0.0), (frames, 1.0)):
        props.flexor_digitorum_superficialis_index = value
        props.adductor_pollicis = value
        arm.keyframe_insert(f"{MUSCLE_PROP}.flexor_digitorum_superficialis_index", frame=frame)
        arm.keyframe_insert(f"{MUSCLE_PROP}.adductor_pollicis", frame=frame)
    bpy.context.view_layer.objects.active = arm
    return arm, skin


def keys_of(arm) -> dict:
    """``{data path: [(frame, value), ...]}`` of the armature's F-curves."""
    action = arm.animation_data.action if arm.animation_data else None
    return {fc.data_path: [tuple(k.co) for k in fc.keyframe_points] for fc in (_fcurves(action) if action else [])}


def skin_co(skin):
    co = np.empty(3 * len(skin.data.vertices))
    skin.data.vertices.foreach_get("co", co)
    return co


def test_one_keyframeable_slider_per_muscle():
    arm, _ = fresh_hand(with_bones=False)
    props = getattr(arm, MUSCLE_PROP)
    for m in table.PSEUDO_MUSCLES:
        assert getattr(props, m.id) == 0.0
    assert {p.identifier for p in props.bl_rna.properties} - {"rna_type", "name"} == set(table.BY_ID)
    props.lumbrical_1 = 2.0
    assert props.lumbrical_1 == 1.0                     # clamped to [0, 1]
    assert arm.keyframe_insert(f"{MUSCLE_PROP}.lumbrical_1", frame=5)
    assert keys_of(arm) == {f"{MUSCLE_PROP}.lumbrical_1": [(5.0, 1.0)]}


def test_bake_writes_an_action_and_a_mesh_cache(ref, tmp_path):
    arm, skin = keyed_hand(12)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "bake.blend"))
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    from anatomic_hand.addon.properties import controls_on

    assert not controls_on(arm)             # the bake's keys pose the digits: the finger controls are off
    report = arm["anatomic_hand_bake"]     # the bake says how deep any digit went into another
    assert 0.0 <= report["deepest_digit_in_another_mm"] <= 1.0 and report["frames_measured_for_contact"] == 12
    mod = skin.modifiers[CACHE_MODIFIER]
    assert mod.type == "MESH_CACHE" and mod.cache_format == "PC2"
    path = bpy.path.abspath(mod.filepath)
    frames, start, _ = io.read_pc2(path)
    assert frames.shape == (12, len(ref.skin_vertices), 3) and start == 1.0
    assert str(tmp_path) in path                         # beside the .blend
    # the index PIP is keyed and flexes; the evaluated skin at the last frame is the cached one
    pip = arm.pose.bones[naming.full_name("middle2", "right")]
    bpy.context.scene.frame_set(12)
    assert max(map(abs, pip.rotation_euler)) > 0.5
    assert np.abs(deformed(skin) - rig.from_blender(frames[-1].astype(float))).max() < 1e-3
    bpy.context.scene.frame_set(1)
    assert max(map(abs, pip.rotation_euler)) < 1e-6
    assert arm["anatomic_hand_bake"]["max_range_violation_deg"] == 0.0
    # the cached skin starts at rest (0.000015 mm measured: float32); the index fingertip closes onto the palm's
    # skin (contact.measure's tip_palm, 85.6 -> 7.6 mm), never backing off by more than a millimetre (0.7 on the
    # first frame, where the straight finger's tip is nearest the palm's distal edge and swings past it); the
    # middle fingertip stays where it was on the hand (0.8 mm from the palm's skin over the middle metacarpal:
    # the superficial flexor flexes the wrist too, so the whole hand moves)
    from anatomic_hand.backend import contact

    mm = rig.from_blender(frames.astype(float))
    assert np.abs(mm[0] - ref.skin_vertices).max() < 1e-4
    parts = contact.parts(ref.skeleton, ref.skin_vertices, ref.skin_faces, ref.weights)
    index = np.array([contact.measure(parts, x).tip_palm[2] for x in mm])
    assert index[0] - index[-1] > 50.0 and np.diff(index).max() < 1.0 and index[-1] < 10.0, np.round(index, 1)
    skel, v = ref.skeleton, ref.skin_vertices
    m3 = skel.bone("metacarpal3")
    mid = 0.5 * (skel.heads[m3] + skel.tails[m3])
    palmar = np.flatnonzero((v - mid) @ skel.frames[m3][0] > 0)
    palm = palmar[np.argmin(np.linalg.norm(v[palmar] - mid, axis=1))]
    middle = np.linalg.norm(mm[:, ref.landmark_vertices["tip3"]] - mm[:, palm], axis=1)
    assert np.abs(middle - middle[0]).max() < 3.0, np.round(middle, 1)


def test_a_bake_under_a_subdivision_replaces_the_skin_before_it():
    """An artist's Subdivision on the skin: the bake's Mesh Cache goes right after the Armature modifier, so
    the subdivided skin is the baked one (after the Subdivision, the cache would miss every vertex and the bake
    would show nothing)."""
    arm, skin = keyed_hand(3)
    skin.modifiers.new("Subdivision", "SUBSURF")
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    kinds = [m.type for m in skin.modifiers]
    assert kinds.index("MESH_CACHE") == kinds.index("ARMATURE") + 1 and kinds[-1] == "SUBSURF"
    frames = io.read_pc2(bpy.path.abspath(skin.modifiers[CACHE_MODIFIER].filepath))[0]
    bpy.context.scene.frame_set(3)
    skin.modifiers["Subdivision"].show_viewport = False
    assert np.abs(deformed(skin) - rig.from_blender(frames[-1].astype(float))).max() < 1e-3


def test_a_cancelled_bake_changes_nothing():
    arm, skin = keyed_hand(6)
    keys, co = keys_of(arm), skin_co(skin)
    caches = {p: p.stat().st_mtime_ns for p in cache_folder().glob("*.pc2")}
    bake = MuscleBake(bpy.context, arm)
    bake.step()
    bake.step()
    bake.cancel()
    assert CACHE_MODIFIER not in skin.modifiers and "anatomic_hand_bake" not in arm
    assert keys_of(arm) == keys and len(keys) == 2                  # only the sliders' own keys, as they were
    assert {p: p.stat().st_mtime_ns for p in cache_folder().glob("*.pc2")} == caches     # no cache written
    # the skin's vertices as they were, and at the last frame it still lies at rest (no bone was keyed; the
    # armature deform at rest rounds to 0.00006 mm, float32)
    assert np.array_equal(skin_co(skin), co)
    bpy.context.scene.frame_set(6)
    assert np.abs(deformed(skin) - rig.from_blender(co.reshape(-1, 3))).max() < 1e-3


def test_each_bake_keeps_its_own_cache_beside_each_saved_file(ref, tmp_path):
    """A bake in an unsaved file, the file saved, baked again, saved as another file in another folder, that
    folder moved: every file keeps the bake it was saved with, beside it, and finds it after the move."""
    import shutil

    arm, skin = keyed_hand(3)
    mod = lambda: skin.modifiers[CACHE_MODIFIER]          # noqa: E731
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    first = bpy.path.abspath(mod().filepath)               # in the temporary folder while unsaved
    a, b = tmp_path / "one" / "a.blend", tmp_path / "two" / "b.blend"
    a.parent.mkdir()
    b.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(a))
    kept = a.parent / "anatomic_hand_cache" / (first.rsplit("/", 1)[-1])
    assert kept.is_file() and mod().filepath.startswith("//") and bpy.path.abspath(mod().filepath) == str(kept)
    # a copy saved elsewhere takes the cache along; the file in memory keeps pointing at its own
    (tmp_path / "copy").mkdir()
    held = mod().filepath
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "copy" / "c.blend"), copy=True)
    assert (tmp_path / "copy" / "anatomic_hand_cache" / kept.name).is_file() and mod().filepath == held
    frames_a = io.read_pc2(kept)[0]
    props = getattr(arm, MUSCLE_PROP)                      # another bake: the index flexes less
    fc = next(f for f in _fcurves(arm.animation_data.action) if f.data_path.endswith("superficialis_index"))
    fc.keyframe_points[-1].co[1] = 0.3
    props.flexor_digitorum_superficialis_index = 0.3
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    second = Path(bpy.path.abspath(mod().filepath))
    assert second != kept and kept.is_file()               # the first bake's cache is left as it was
    assert np.array_equal(io.read_pc2(kept)[0], frames_a)
    bpy.ops.wm.save_as_mainfile(filepath=str(b))
    assert (b.parent / "anatomic_hand_cache" / second.name).is_file()
    frames_b = io.read_pc2(second)[0]
    assert np.abs(frames_b - frames_a).max() > 1e-3
    moved = tmp_path / "moved"
    shutil.move(str(b.parent), str(moved))
    skin_name = skin.name
    for blend, frames in ((moved / "b.blend", frames_b), (a, frames_a)):
        bpy.ops.wm.open_mainfile(filepath=str(blend))
        skin = bpy.data.objects[skin_name]
        path = Path(bpy.path.abspath(skin.modifiers[CACHE_MODIFIER].filepath))
        assert path.parent == blend.parent / "anatomic_hand_cache" and np.array_equal(io.read_pc2(path)[0], frames)
        bpy.context.scene.frame_set(3)
        assert np.abs(deformed(skin) - rig.from_blender(frames[-1].astype(float))).max() < 1e-3


def test_save_as_into_another_folder_with_and_without_remap_relative(tmp_path):
    """Save As into another folder: with *Remap Relative* on (Blender's default) the saved file itself points at
    the bake's cache beside it, relative (read without load_post's repair, find_moved: portable, for a render
    farm without the add-on); with it off the saved path leads from the old folder, and the add-on finds the
    cache beside the file when it is opened."""
    from anatomic_hand.addon import files

    arm, skin = keyed_hand(3)
    a = tmp_path / "one" / "a.blend"
    a.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(a))
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    bpy.ops.wm.save_mainfile()
    name, skin_name = Path(skin.modifiers[CACHE_MODIFIER].filepath).name, skin.name
    for remap, b in ((True, tmp_path / "two" / "deeper" / "b.blend"), (False, tmp_path / "three" / "deep" / "c.blend")):
        b.parent.mkdir(parents=True)
        bpy.ops.wm.open_mainfile(filepath=str(a))
        bpy.ops.wm.save_as_mainfile(filepath=str(b), relative_remap=remap)
        assert (b.parent / "anatomic_hand_cache" / name).is_file()
        bpy.app.handlers.load_post.remove(files.find_moved)
        try:
            bpy.ops.wm.open_mainfile(filepath=str(b))
            stored = bpy.data.objects[skin_name].modifiers[CACHE_MODIFIER].filepath
        finally:
            bpy.app.handlers.load_post.append(files.find_moved)
        if remap:
            assert stored == f"//anatomic_hand_cache/{name}"
        else:
            bpy.ops.wm.open_mainfile(filepath=str(b))
            found = bpy.data.objects[skin_name].modifiers[CACHE_MODIFIER].filepath
            assert not Path(bpy.path.abspath(stored)).exists()          # as saved, it leads nowhere ...
            assert Path(bpy.path.abspath(found)).resolve() == b.parent / "anatomic_hand_cache" / name   # ... found


def test_a_personal_hand_keeps_its_reference_beside_the_saved_file(ref, tmp_path):
    """A personal hand's reference folder, written to the temporary folder while the file is unsaved, is
    copied beside the .blend when it is saved and found there after the project folder moved."""
    import shutil

    from anatomic_hand.addon.build import build_personal_hand
    from anatomic_hand.addon.record import REFERENCE_PROP, hand_reference

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm, _ = build_personal_hand(bpy.context, ref, with_bones=False)
    name, arm_name = Path(arm[REFERENCE_PROP]).name, arm.name
    blend = tmp_path / "project" / "p.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert arm[REFERENCE_PROP] == f"//anatomic_hand_cache/{name}"
    assert (blend.parent / "anatomic_hand_cache" / name).is_dir()
    shutil.move(str(blend.parent), str(tmp_path / "elsewhere"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "elsewhere" / "p.blend"))
    arm = bpy.data.objects[arm_name]
    back, _ = hand_reference(arm)
    assert np.abs(back.skin_vertices - ref.skin_vertices).max() < 1e-4       # (the layout's files: float32)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.muscle_preset(pose="FIST") == {"FINISHED"}


def test_preset_keys_the_solved_contractions(ref):
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.muscle_preset(pose="FIST") == {"FINISHED"}
    # the backend's minimal-effort contractions for a fist on the same reference, one key each at the current
    # frame (slider and key within 1e-6 of them: float32, 2.5e-8 measured)
    system = pseudo.build_system(ref.skeleton, ref.masses_kg)
    c = solve.solve(system, controls.pose_angles(ref.skeleton, "fist")).contraction
    assert c.max() > 0.2                                # a fist contracts the flexors: not all zero
    frame = float(bpy.context.scene.frame_current)
    keys = keys_of(arm)
    assert set(keys) == {f"{MUSCLE_PROP}.{m}" for m in system.ids}
    props = getattr(arm, MUSCLE_PROP)
    for m, value in zip(system.ids, c):
        ((f, key),) = keys[f"{MUSCLE_PROP}.{m}"]
        assert f == frame and abs(key - value) < 1e-6 and abs(getattr(props, m) - value) < 1e-6, m


def test_nothing_keyed_is_refused():
    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    with pytest.raises(RuntimeError, match="no muscle"):
        bpy.ops.anatomic_hand.bake_muscles()
    assert keys_of(arm) == {} and CACHE_MODIFIER not in skin.modifiers and "anatomic_hand_bake" not in arm


def test_a_muscle_painted_around_a_limb_is_refused_with_a_reason(ref):
    """A band of skin around the forearm, or the whole skin, faces every way: no side for the muscle's sheet.
    Muscle from Selection says so (it raised an IndexError traceback) and stores nothing."""
    from anatomic_hand.addon.muscles import GRIDS_PROP

    arm, skin = keyed_hand(4)
    v = ref.skin_vertices
    for sel in (np.abs(v[:, 1] - 120.0) < 4.0, np.ones(len(v), bool)):      # a band 120 mm up the forearm; all
        skin.data.vertices.foreach_set("select", sel)
        bpy.context.view_layer.objects.active = skin
        with pytest.raises(RuntimeError, match="face every way .* select a patch on that side") as refusal:
            bpy.ops.anatomic_hand.paint_muscle(muscle="dorsal_interosseus_2")
        assert "Traceback" not in str(refusal.value)
    assert not arm.get(GRIDS_PROP)


def test_a_painted_muscle_joins_the_bake(ref):
    from anatomic_hand.addon.muscles import GRIDS_PROP

    arm, skin = keyed_hand(4)
    # select the skin over the back of the hand (the dorsal side of the metacarpals of the index and middle)
    skel = ref.skeleton
    a, b = skel.heads[skel.bone("metacarpal2")], skel.tails[skel.bone("metacarpal2")]
    v = ref.skin_vertices
    dorsal = -skel.frames[skel.bone("metacarpal3")][0]
    mid = 0.5 * (a + b)
    sel = (np.linalg.norm(v - mid, axis=1) < 15.0) & ((v - mid) @ dorsal > 0)
    skin.data.vertices.foreach_set("select", sel)
    bpy.context.view_layer.objects.active = skin
    assert bpy.ops.anatomic_hand.paint_muscle(muscle="dorsal_interosseus_2", rows=4, columns=2) == {"FINISHED"}
    grid = arm[GRIDS_PROP]["dorsal_interosseus_2"]
    assert len(grid["grid"]) == 4 and len(grid["grid"][0]) == 2 and grid["bones"]
    # the grid lies on the back of the hand, on the bones between which the muscle runs
    ids = np.asarray(grid["grid"]).ravel()
    assert np.all((ref.low_vertices[ids] - mid) @ dorsal > 0)             # 1.1 mm or more dorsal, measured
    assert {"metacarpal2", "metacarpal3"} <= set(grid["bones"])
    bpy.context.view_layer.objects.active = arm
    bake = MuscleBake(bpy.context, arm)
    muscles = bake.sim.muscles
    assert "dorsal_interosseus_2" in muscles.ids and "adductor_pollicis" in muscles.ids
    # the bake simulates the painted grid (not the built-in one of that id), and contracting it bulges the skin
    # there: by more than 1 mm (1.8 mm measured), nowhere farther than 40 mm from the selection's centre (0 measured)
    k = muscles.ids.index("dorsal_interosseus_2")
    assert [list(r) for r in muscles.grids[k].grid] == [list(r) for r in grid["grid"]]
    push = muscles.push(np.eye(len(muscles.ids))[k])
    far = np.linalg.norm(ref.low_vertices - mid, axis=1) > 40.0
    assert push.max() > 1.0 and push[far].max() == 0.0


def test_measure_hand_after_a_bake_measures_the_rest_pose(ref):
    """A baked hand at a frame where its index is flexed measures as at rest (the bake's cache set aside while
    measuring, and on again after)."""
    from anatomic_hand.addon.record import MEASURED_PROP
    from anatomic_hand.backend import population

    arm, skin = keyed_hand(4)
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    bpy.context.scene.frame_set(4)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.measure_hand() == {"FINISHED"}
    want = population.solver_for(ref).measure(ref.skin_vertices)
    got = arm[MEASURED_PROP]["measure"]["values"]
    for c in ("handlength", "handbreadth", "handcircumference", "palmlength", "wristcircumference"):
        assert abs(got[c] - want[c]) < 0.05, c
    assert skin.modifiers[CACHE_MODIFIER].show_viewport


def test_two_hands_from_folders_of_one_name_keep_their_own_references(ref, tmp_path):
    """Two hands added from reference folders that are both called ``out`` (two ``warp --out`` runs): saved,
    each keeps its own copy beside the .blend (the second under a name of its own), not the first one's."""
    from anatomic_hand.addon.operators import make_hand
    from anatomic_hand.addon.record import REFERENCE_PROP, hand_reference
    from anatomic_hand.backend.reference_files import write_reference
    from dataclasses import replace

    bigger = replace(ref, skin_vertices=ref.skin_vertices * 1.1)
    for name, r in (("one", ref), ("two", bigger)):
        write_reference(r, tmp_path / name / "out")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arms = [make_hand(bpy.context, folder=str(tmp_path / name / "out"), with_bones=False, with_landmarks=False)
            for name in ("one", "two")]
    names = [a.name for a in arms]
    blend = tmp_path / "project" / "p.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    stored = [bpy.data.objects[n][REFERENCE_PROP] for n in names]
    assert stored[0] != stored[1] and all(s.startswith("//anatomic_hand_cache/out") for s in stored)
    for n, r in zip(names, (ref, bigger)):
        back, _ = hand_reference(bpy.data.objects[n])
        assert np.abs(back.skin_vertices - r.skin_vertices).max() < 1e-3


def test_a_long_bake_keeps_no_skins_in_memory_and_a_too_long_one_is_refused(tmp_path):
    """Each frame's skin goes straight to the point cache's file (a 20,000-frame scene held 6.6 GB of skins
    until the end); a cancelled bake leaves no file; a frame range beyond MAX_BAKE_FRAMES is refused before
    anything is simulated or written."""
    from anatomic_hand.addon.muscles import MAX_BAKE_FRAMES

    arm, skin = keyed_hand(30)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "long.blend"))
    bake = MuscleBake(bpy.context, arm)
    for _ in range(bake.total):
        bake.step()
    assert sum(fr.high is not None for fr in bake.frames) <= 13 < bake.total
    path = bake.finish()
    frames, _, _ = io.read_pc2(path)
    assert frames.shape[0] == 30 and arm["anatomic_hand_bake"]["frames_measured_for_contact"] == 12
    cancelled = MuscleBake(bpy.context, arm)
    cancelled.step()
    cancelled.cancel()
    assert not list(path.parent.glob(".*.tmp.pc2")) and not cancelled.writer.path.exists()
    scene = bpy.context.scene
    scene.frame_end = scene.frame_start + MAX_BAKE_FRAMES
    with pytest.raises(RuntimeError, match=f"holds {MAX_BAKE_FRAMES + 1} frames; a bake takes at most"):
        bpy.ops.anatomic_hand.bake_muscles()
    assert len(list(path.parent.glob("*.pc2"))) == 1


def test_a_shorter_bake_replaces_the_earlier_bake_s_keys():
    """Baked over frames 1-12, then again over 1-5: the bones have the bake's keys on 1-5 only (the first bake's
    keys on 6-12 stayed, so the bones moved on where the new skin cache had ended); an artist's keys on other
    frames stay, and so does an Action the artist assigned since."""
    arm, _ = keyed_hand(12)
    pip = naming.full_name("middle2", "right")
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    pb = arm.pose.bones[pip]
    pb.keyframe_insert("rotation_euler", frame=40)          # the artist's own keys, after the bake
    pb.keyframe_insert("rotation_euler", frame=8.5)         # (between two baked frames)
    bpy.context.scene.frame_end = 5
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    fc = next(f for f in _fcurves(arm.animation_data.action) if f.data_path == f'pose.bones["{pip}"].rotation_euler')
    assert sorted({k.co[0] for k in fc.keyframe_points}) == [1.0, 2.0, 3.0, 4.0, 5.0, 8.5, 40.0]
    # an Action of the artist's assigned since: the bake keys into it and removes none of its keys
    mine = arm.animation_data.action = bpy.data.actions.new("mine")
    getattr(arm, MUSCLE_PROP).flexor_digitorum_superficialis_index = 1.0     # contracted, unkeyed in this Action
    pb.keyframe_insert("rotation_euler", frame=3)
    pb.keyframe_insert("rotation_euler", frame=4)
    bpy.context.scene.frame_end = 3
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    fc = next(f for f in _fcurves(mine) if f.data_path == f'pose.bones["{pip}"].rotation_euler')
    assert sorted({k.co[0] for k in fc.keyframe_points}) == [1.0, 2.0, 3.0, 4.0]
