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
bpy.ops.anatomic_hand.add_hand(side="left", with_bones=True, with_landmarks=False)
arm = bpy.data.objects.get("AnatomicHand.L")
skin = bpy.data.objects.get("HandSkin.L")
print("RESULT " + json.dumps({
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


def test_install_in_fresh_blender_and_run_the_operator(linux_zip, tmp_path):
    from anatomic_hand.backend.anatomy.reference import reference

    script = tmp_path / "install.py"
    script.write_text(INSTALL)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    r = subprocess.run([sys.executable, str(script), str(linux_zip)], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=600)
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
    assert line, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(line[0][7:])
    assert res["enabled"] == ["bl_ext.user_default.anatomic_hand"]
    assert set(reference("left").skeleton.names) <= set(res["bones"])
    assert res["groups"] > 20 and res["modifier"] and res["bone_meshes"] == 30
    site = tmp_path / "user" / "extensions" / ".local" / "lib" / "python3.11" / "site-packages"
    assert (site / "scipy").is_dir() and (site / "trimesh").is_dir() and (site / "fast_simplification").is_dir()
