import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
MAKEHUMAN = SHARED / "data" / "makehuman_hand"
MAKEHUMAN_ABSENT = f"the shared MakeHuman hand is absent ({MAKEHUMAN}); it comes with the shared/ folder"
# the tests never read or write the user's cache: the project's own, inside its virtual environment
# (the commands the tests start as processes inherit it)
os.environ["ANATOMIC_HAND_CACHE"] = str(Path(__file__).resolve().parents[1] / ".venv" / "cache")


@pytest.fixture(scope="session")
def ref():
    from anatomic_hand.backend.anatomy.reference import reference

    return reference("right")


@pytest.fixture(scope="session")
def ref_left():
    from anatomic_hand.backend.anatomy.reference import reference

    return reference("left")


@pytest.fixture(scope="session")
def makehuman():
    """(vertices, faces, names, heads, tails) of the shared MakeHuman hand, or skip with the reason."""
    if not (MAKEHUMAN / "right_hand_mm.ply").is_file():
        pytest.skip(MAKEHUMAN_ABSENT)
    from anatomic_hand.backend import io

    v, f = io.read_mesh(MAKEHUMAN / "right_hand_mm.ply")
    names, _p, heads, tails = io.read_skeleton_segments(MAKEHUMAN / "right_arm_skeleton.json")
    return v, f, names, heads, tails


@pytest.fixture(scope="session")
def makehuman_fit(makehuman):
    """The reference's skeleton fitted into the MakeHuman hand (``rigging.fit_skeleton``, 10-20 s), once
    for the modules that start from it (measure, rigging)."""
    from anatomic_hand.backend import rigging

    v, f, *_ = makehuman
    return rigging.fit_skeleton(v, f)


def makehuman_or_skip(loaded):
    """``loaded`` (what a loader of the shared MakeHuman hand returned), or skip when it is None (absent)."""
    if loaded is None:
        pytest.skip(MAKEHUMAN_ABSENT)
    return loaded


def in_blender_without_addon(blend, body, *args):
    """Run the Python statements ``body`` in a fresh process with ``bpy``, after it opened ``blend`` and
    checked that the add-on is not there (none of its properties, no driver functions); ``sys.argv[2:]`` are
    ``args``. What an artist without the add-on (or another tool reading the file) gets."""
    code = ("import bpy, sys, numpy as np; bpy.ops.wm.open_mainfile(filepath=sys.argv[1]); "
            "assert not hasattr(bpy.types.Object, 'anatomic_hand'); "
            "assert not hasattr(bpy.types.Object, 'anatomic_hand_muscles'); "
            "assert not bpy.app.driver_namespace.get('anatomic'); " + body)
    return subprocess.run([sys.executable, "-c", code, str(blend), *map(str, args)], capture_output=True, text=True)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


os.environ.setdefault("PYTHONHASHSEED", "0")


@pytest.fixture(scope="module")
def blender_addon():
    """The add-on registered in the bpy module for one test module (``pytestmark = usefixtures(...)``)."""
    pytest.importorskip("bpy")
    from anatomic_hand import addon

    addon.register()
    yield
    addon.unregister()


# Two tiers (``make test-fast`` runs neither marker; ``make test`` runs everything): ``blender`` needs the bpy
# module, ``slow`` fits scans, builds the extension or the built-in model. Whole modules are marked here, single
# tests with ``@pytest.mark.slow`` where they are.
BLENDER_MODULES = ("test_blender", "test_blender_context", "test_blender_controls", "test_blender_muscles",
                   "test_blender_photo", "test_blender_rig", "test_blender_shape", "test_render", "test_extension")
SLOW_MODULES = ("test_registration", "test_batch", "test_rigging", "test_extension", "test_correctives")


# `make test` spreads the suite over every core (pytest-xdist, ``--dist loadgroup``): one group per module, so that
# a module's fixtures are built once, and one for the modules that start from the MakeHuman fit (10-20 s each
# time a worker builds it).
MAKEHUMAN_FIT_MODULES = ("test_measure", "test_registration", "test_rigging")


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        item.add_marker(pytest.mark.xdist_group("makehuman_fit" if module in MAKEHUMAN_FIT_MODULES else module))
        if module in BLENDER_MODULES:
            item.add_marker(pytest.mark.blender)
        if module in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
