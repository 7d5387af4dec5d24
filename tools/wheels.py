"""Wheels bundled in the extension (Blender ships numpy only), and the manifest's ``wheels`` list.

usage:
  python tools/wheels.py download [PLATFORM ...]   # into wheels/ (default: every platform)
  python tools/wheels.py manifest                  # rewrite the wheels list in blender_manifest.toml
  python tools/wheels.py check                     # the manifest lists exactly the pinned wheels
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WHEELS_DIR = ROOT / "wheels"
MANIFEST = ROOT / "blender_manifest.toml"

# the backend's dependencies besides numpy; versions that run on numpy 1.26 and 2.x
PINNED = {"scipy": "1.15.3", "trimesh": "4.6.8", "fast_simplification": "0.1.11"}
# Python of current Blender releases: 3.11 (4.2 - 5.0), 3.13 (5.1+)
PYTHONS = ("311", "313")
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_17_x86_64", "manylinux2014_x86_64", "manylinux_2_28_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-x64": ["macosx_10_14_x86_64", "macosx_10_15_x86_64", "macosx_11_0_x86_64", "macosx_10_13_x86_64",
                  "macosx_12_0_x86_64", "macosx_10_9_x86_64"],
    "macos-arm64": ["macosx_12_0_arm64", "macosx_11_0_arm64", "macosx_14_0_arm64"],
}


def download(platforms):
    WHEELS_DIR.mkdir(exist_ok=True)
    for platform in platforms:
        for py in PYTHONS:
            cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
                   "--python-version", py, "--implementation", "cp", "--dest", str(WHEELS_DIR)]
            for tag in PLATFORM_TAGS[platform]:
                cmd += ["--platform", tag]
            cmd += [f"{name}=={version}" for name, version in PINNED.items()]
            subprocess.run(cmd, check=True)


def wheel_names():
    return sorted(p.name for p in WHEELS_DIR.glob("*.whl"))


def manifest_block(names):
    return "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in names) + "]"


def write_manifest():
    text = MANIFEST.read_text()
    text = re.sub(r"wheels = \[.*?\]", manifest_block(wheel_names()), text, flags=re.S)
    MANIFEST.write_text(text)


def listed():
    text = MANIFEST.read_text()
    return re.findall(r'"\./wheels/([^"]+\.whl)"', text)


def main(argv):
    if not argv:
        print(__doc__)
        return 2
    if argv[0] == "download":
        download(argv[1:] or list(PLATFORM_TAGS))
    elif argv[0] == "manifest":
        write_manifest()
    elif argv[0] == "check":
        names = listed()
        bad = [n for n in names if n.split("-")[0].lower() not in PINNED
               or n.split("-")[1] != PINNED[n.split("-")[0].lower()]]
        if bad:
            print("manifest lists wheels that are not pinned:", bad)
            return 1
        print(f"{len(names)} wheels listed, all pinned")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
