"""The layer rule: the backend never imports bpy or mathutils, and importing the package needs no Blender."""
import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_backend_never_imports_blender_modules():
    offenders = []
    for path in (ROOT / "backend").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in ("bpy", "mathutils")]
    assert offenders == []


def test_import_needs_no_blender():
    code = ("import sys, anatomic_hand, anatomic_hand.backend.cli, anatomic_hand.cli, anatomic_hand.addon.headless; "
            "assert 'bpy' not in sys.modules; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
