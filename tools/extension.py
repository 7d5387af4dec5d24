"""Build the extension zips with Blender's own builder and validate them (`make extension`).

usage: python tools/extension.py [--platforms linux-x64 ...] [--output-dir dist]

Blender's builder (``blender_ext.py``, shipped in the bpy module's scripts) packs one zip per platform.
The source tree is staged in a temporary folder with a manifest limited to the requested platforms and
their wheels, so a single platform can be built without downloading every other platform's wheels, and
with the data the package ships (``backend/data``: the reference hand and the built-in model, see
backend/cache.py).
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import wheels  # noqa: E402

ROOT = wheels.ROOT
SKIP = {".git", ".venv", "dist", "wheels", "demo", "build", "__pycache__", ".pytest_cache", ".ruff_cache",
        ".benchmarks", "tests", "tools", ".ci", "docs", "eval", "eval_model"}
WHEEL_PLATFORM = {"linux-x64": "manylinux", "windows-x64": "win_amd64", "macos-x64": "x86_64",
                  "macos-arm64": "arm64"}


def blender_tools():
    import bpy

    scripts = Path(bpy.utils.system_resource("SCRIPTS"))
    return (scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py",
            scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py")


def wheel_for(name, platform):
    if name.endswith("-none-any.whl"):
        return True
    if platform == "macos-x64":
        return "macosx" in name and name.endswith("x86_64.whl")
    return WHEEL_PLATFORM[platform] in name


def stage(platforms, dest: Path):
    def ignore(folder, names):
        return [n for n in names if n in SKIP or n.endswith(".egg-info") or n.endswith(".zip")]

    shutil.copytree(ROOT, dest, ignore=ignore)
    from anatomic_hand.backend import builtin

    builtin.ship(dest / "backend" / "data")     # nothing deterministic is built on a user's first use
    needed = sorted({n for n in wheels.listed() for p in platforms if wheel_for(n, p)})
    missing = [n for n in needed if not (wheels.WHEELS_DIR / n).is_file()]
    if missing:
        wheels.download(platforms)
    (dest / "wheels").mkdir()
    for n in needed:
        (dest / "wheels" / n).symlink_to(wheels.WHEELS_DIR / n)
    text = (dest / "blender_manifest.toml").read_text()
    text = re.sub(r"wheels = \[.*?\]", wheels.manifest_block(needed), text, flags=re.S)
    text = re.sub(r"platforms = \[.*?\]", "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]", text)
    (dest / "blender_manifest.toml").write_text(text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", nargs="+", default=list(wheels.PLATFORM_TAGS), choices=list(wheels.PLATFORM_TAGS))
    ap.add_argument("--output-dir", default=str(ROOT / "dist"))
    args = ap.parse_args(argv)
    builder, tags = blender_tools()
    out = Path(args.output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "anatomic_hand"
        stage(args.platforms, src)
        subprocess.run([sys.executable, str(builder), "build", "--source-dir", str(src), "--output-dir", str(out),
                        "--split-platforms", "--valid-tags", str(tags)], check=True)
    zips = sorted(out.glob("anatomic_hand-*.zip"))
    for z in zips:
        subprocess.run([sys.executable, str(builder), "validate", "--valid-tags", str(tags), str(z)], check=True)
        print(f"built and validated {z}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
