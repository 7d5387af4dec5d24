"""Stop a writer at random moments and count what it leaves behind: SIGTERM, timed at random within a few
milliseconds, interrupts a loop that writes PLY files through ``io.write_ply`` (the path where numpy's
``npy_ctypes_check`` wrapper can swallow the stop's exception, backend/stops.py). Prints how many stops
there were, how many temporary files were left, and how many files were published after their stop arrived.

usage: .venv/bin/python tools/stop_probe.py [--seconds 60]
"""
import argparse
import os
import random
import signal
import tempfile
import time

import numpy as np


def main(argv=None):
    from anatomic_hand.backend import io, stops

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    v, f = rng.random((8000, 3)) * 100, rng.integers(0, 8000, (16000, 3))
    folder = tempfile.mkdtemp(prefix="stop_probe.")
    io.write_ply(os.path.join(folder, "warm.ply"), v, f)     # trimesh imported before any stop (see stops.py)
    stops.install()
    arrived = []

    def alarm(_signum, _frame):       # the stop, at a random moment, as SIGTERM from outside would come
        arrived.append(time.time_ns())
        os.kill(os.getpid(), signal.SIGTERM)

    signal.signal(signal.SIGALRM, alarm)
    trials = left = late = 0
    end = time.time() + args.seconds
    while time.time() < end:
        trials += 1
        stops._received.clear()       # each trial a command of its own
        arrived.clear()
        for name in os.listdir(folder):
            os.unlink(os.path.join(folder, name))
        try:
            signal.setitimer(signal.ITIMER_REAL, random.uniform(0.00005, 0.004))
            for k in range(3):
                io.write_ply(os.path.join(folder, f"h{k}.ply"), v, f)
            time.sleep(0.01)          # the stop lands by now
        except KeyboardInterrupt:
            pass
        signal.setitimer(signal.ITIMER_REAL, 0)
        names = os.listdir(folder)
        left += sum(n.startswith(".") for n in names)
        if arrived:
            late += sum(os.stat(os.path.join(folder, n)).st_mtime_ns > arrived[0] + 1_000_000
                        for n in names if not n.startswith("."))
    print(f"{trials} stopped writes: {left} temporary files left, {late} files published after their stop")


if __name__ == "__main__":
    main()
