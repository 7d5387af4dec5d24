"""Running the ``anatomic-hand`` commands from the evaluation scripts (``make eval``, ``make eval-model``)."""
from __future__ import annotations

import subprocess
import sys


def run(*args):
    """One command; a batch whose scans partly failed (exit 2) goes on with the fits it has (its
    failures.json says which failed and why)."""
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", *map(str, args)])
    if r.returncode != 0 and not (args[0] == "fit-batch" and r.returncode == 2):
        raise SystemExit(f"{args[0]} failed with exit status {r.returncode}")
