"""The extension zip, built with Blender's own builder, installed with Blender's own extension operator
into a fresh bpy process with an isolated user-resource folder; then the scene is checked (the install
operator returns FINISHED even when nothing was installed, so its return value proves nothing)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("bpy")
ROOT = Path(__file__).resolve().parents[1]

INSTALL = r'''
import json, sys
import bpy
zip_path = sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
enabled = [a for a in bpy.context.preferences.addons.keys() if a.endswith("anatomic_hand")]
import time
t0 = time.perf_counter()
bpy.ops.anatomic_hand.add_hand(side="left", with_bones=True, with_landmarks=False)
t_add = time.perf_counter() - t0
arm = bpy.data.objects.get("AnatomicHand.L")
skin = bpy.data.objects.get("HandSkin.L")
t0 = time.perf_counter()
model = bpy.ops.anatomic_hand.add_shape_model(builtin=True)
t_model = time.perf_counter() - t0
print(f"first Add {t_add:.2f} s, first Built-in Model {t_model:.2f} s (shipped data)")
print("RESULT " + json.dumps({
    "model": sorted(model), "keys": len(skin.data.shape_keys.key_blocks) if skin and skin.data.shape_keys else 0,
    "enabled": enabled,
    "bones": sorted(b.name for b in arm.data.bones) if arm else [],
    "groups": len(skin.vertex_groups) if skin else 0,
    "modifier": bool(skin and skin.modifiers.get("Armature") and skin.modifiers["Armature"].object == arm),
    "bone_meshes": len([o for o in bpy.data.objects if o.parent_type == "BONE"]),
}))
'''


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "extension.py"), "--platforms", "linux-x64",
                        "--output-dir", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    zips = list(out.glob("anatomic_hand-*-linux_x64.zip"))
    assert len(zips) == 1
    return zips[0]


def test_zip_holds_the_package_and_no_dev_files(linux_zip):
    import zipfile

    names = zipfile.ZipFile(linux_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "backend/weights.py" in names
    assert any(n.startswith("wheels/scipy-") and "cp311" in n for n in names)
    assert any(n.startswith("wheels/scipy-") and "cp313" in n for n in names)
    assert not any(n.startswith(("tests/", "tools/", ".git", ".venv", ".ci/")) for n in names)
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
    assert not any("win_amd64" in n or "macosx" in n for n in names)


def test_zip_ships_the_reference_and_the_built_in_model(linux_zip, tmp_path):
    """The deterministic data travels in the zip (backend/data), for the zip's own code, and equals what the
    generator makes: the reference, the built-in model and both built-in hands' finger-control drivers."""
    import zipfile

    import numpy as np

    from anatomic_hand.backend import builtin, cache, control_drivers, io
    from anatomic_hand.backend.anatomy import reference as R

    z = zipfile.ZipFile(linux_zip)
    key = cache.code_key()
    ref_entry, model_entry = (f"backend/data/{name}-{key}.npz" for name in (R.CACHE_NAME, builtin.CACHE_NAME))
    skeletons = [R.reference(side).skeleton for side in ("right", "left")]
    driver_entries = [f"backend/data/{control_drivers.cache_name(s)}-{key}.npz" for s in skeletons]
    assert (sorted(n for n in z.namelist() if n.startswith("backend/data/"))
            == sorted([ref_entry, model_entry, *driver_entries]))
    z.extractall(tmp_path, members=[ref_entry, model_entry, *driver_entries])
    for skel, entry in zip(skeletons, driver_entries):
        shipped, fresh = control_drivers.read_channels(tmp_path / entry), control_drivers.fit(skel)
        assert [ch.expression() for ch in shipped] == [ch.expression() for ch in fresh]
        assert all(np.array_equal(a.coeffs, b.coeffs) and a.limits == b.limits for a, b in zip(shipped, fresh))
    shipped = R.read_entry(tmp_path / ref_entry)
    fresh = R.build_reference("right")                         # the generator, now, without any cache
    for name in ("skin_vertices", "skin_faces", "low_vertices", "low_faces", "embedding_faces",
                 "embedding_coords", "masses_kg"):
        assert np.array_equal(getattr(shipped, name), getattr(fresh, name)), name
    assert (shipped.weights != fresh.weights).nnz == 0 and shipped.landmarks.keys() == fresh.landmarks.keys()
    model, mine = io.read_model(tmp_path / model_entry), builtin.model("right")
    assert np.array_equal(model.mean, mine.mean) and np.array_equal(model.modes, mine.modes)


def test_install_in_fresh_blender_and_run_the_operator(linux_zip, tmp_path):
    from anatomic_hand.backend.anatomy.reference import reference

    script = tmp_path / "install.py"
    script.write_text(INSTALL)
    cache_dir = tmp_path / "empty_cache"
    cache_dir.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"), ANATOMIC_HAND_CACHE=str(cache_dir))
    r = subprocess.run([sys.executable, str(script), str(linux_zip)], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=600)
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
    assert line, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(line[0][7:])
    assert res["enabled"] == ["bl_ext.user_default.anatomic_hand"]
    assert set(reference("left").skeleton.names) <= set(res["bones"])
    assert res["groups"] > 20 and res["modifier"] and res["bone_meshes"] == 30
    assert res["model"] == ["FINISHED"] and res["keys"] > 10
    # the first Add and the first Built-in Model read the shipped data: nothing was built into the cache
    assert list(cache_dir.iterdir()) == []
    print(next(x for x in r.stdout.splitlines() if x.startswith("first Add")))
    site = tmp_path / "user" / "extensions" / ".local" / "lib" / "python3.11" / "site-packages"
    assert (site / "scipy").is_dir() and (site / "trimesh").is_dir() and (site / "fast_simplification").is_dir()
