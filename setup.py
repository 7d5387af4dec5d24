"""The wheel's build also writes the data the package ships (``backend/data``: the reference hand and the
built-in shape model, see backend/cache.py), so that a pip-installed package builds nothing deterministic on
its first use. Editable installs skip it: they build once into the cache. Everything else is in
pyproject.toml."""
import os
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithData(build_py):
    def find_package_modules(self, package, package_dir):
        # the package's root is the repository's (pyproject: package-dir), where this file is no module of it
        found = super().find_package_modules(package, package_dir)
        return [m for m in found if not (package == "anatomic_hand" and m[1] == "setup")]

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        lib = Path(self.build_lib).resolve()
        env = dict(os.environ, PYTHONPATH=str(lib))      # the package as the wheel will hold it: same code key
        ship = "import sys; from anatomic_hand.backend import builtin; builtin.ship(sys.argv[1])"
        subprocess.run([sys.executable, "-c", ship, str(lib / "anatomic_hand" / "backend" / "data")], check=True,
                       env=env)


setup(cmdclass={"build_py": BuildPyWithData})
