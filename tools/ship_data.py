"""Write the deterministic data the package ships (the reference hand, the built-in shape model) into a
package's ``backend/data`` (`make extension` and the wheel's build run this; see backend/cache.py).

usage: python tools/ship_data.py FOLDER
"""
from __future__ import annotations

import sys
import time
from pathlib import Path


def main(argv=None):
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    from anatomic_hand.backend import builtin

    t0 = time.perf_counter()
    paths = builtin.ship(Path(args[0]))
    size = sum(p.stat().st_size for p in paths) / 2 ** 20
    print(f"shipped data: {', '.join(p.name for p in paths)} ({size:.1f} MB) in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
