"""Keyframed contractions (paper 2 sec. 3.1): values in [0, 1] keyed at arbitrary frames, interpolated by a
smooth spline and evaluated at the frame rate.

The spline is the monotone piecewise-cubic Hermite interpolant (PCHIP, Fritsch-Carlson) of each muscle's
keys: C1-smooth, it never overshoots its keys, so contractions keyed in [0, 1] stay in [0, 1]. Before the
first key and after the last a muscle holds its value; a muscle never keyed stays at 0.

File: ``{"fps": 24, "keys": [{"frame": 1, "muscles": {"<muscle_id>": 0.8, ...}}, ...]}``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import schema

# the longest simulation at a time (frames), for `animate` and Blender's Bake Muscles: about 5 minutes of
# simulation and, at 12 bytes a vertex a frame, 3.3 GB of the 13,792-vertex skin's point cache
MAX_FRAMES = 20000

MAX_FRAME = 1e6         # keys beyond this frame are refused (a typo, not an animation)


@dataclass(frozen=True, eq=False)
class ContractionKeys:
    """``fps``; per keyed muscle id, its key ``frames`` and ``values`` (ascending frames)."""

    fps: float
    muscles: dict            # id -> (frames (k,), values (k,))

    @property
    def first_frame(self) -> int:
        return int(min(f[0] for f, _ in self.muscles.values())) if self.muscles else 1

    @property
    def last_frame(self) -> int:
        return int(max(f[-1] for f, _ in self.muscles.values())) if self.muscles else 1

    def evaluate(self, muscle_ids, frames) -> np.ndarray:
        """Contractions ``(len(frames), M)`` at (possibly fractional) frames, in ``muscle_ids`` order."""
        from scipy.interpolate import PchipInterpolator

        frames = np.atleast_1d(np.asarray(frames, float))
        out = np.zeros((len(frames), len(muscle_ids)))
        for j, mid in enumerate(muscle_ids):
            if mid not in self.muscles:
                continue
            f, v = self.muscles[mid]
            if len(f) == 1:
                out[:, j] = v[0]
                continue
            out[:, j] = PchipInterpolator(f, v, extrapolate=False)(np.clip(frames, f[0], f[-1]))
        return np.clip(out, 0.0, 1.0)


def parse_keys(data, known_ids, file="keyframe file") -> ContractionKeys:
    """Validate a keyframe document (see the module docstring) against the known muscle ids; a muscle keyed
    twice at one frame is refused (which value was meant?)."""
    where = schema.Where(file)
    if not isinstance(data, dict) or not isinstance(data.get("keys"), list):
        where.fail('a keyframe file is {"fps": 24, "keys": [{"frame": 1, "muscles": {id: value}}]}')
    fps = schema.number(data.get("fps", 24), where["fps"], 1, 1000)
    known = set(known_ids)
    per: dict[str, dict[float, tuple]] = {}
    for k, key in enumerate(data["keys"]):
        w = where["keys"][k]
        schema.mapping(key, w, ["frame", "muscles"])
        frame = schema.number(key["frame"], w["frame"], -MAX_FRAME, MAX_FRAME)
        for mid, value in schema.mapping(key["muscles"], w["muscles"]).items():
            if mid not in known:
                close = [m for m in known if mid.split("_")[0] in m][:3]
                w["muscles"].fail(f"unknown muscle {mid!r}" + (f" (did you mean {', '.join(close)}?)" if close else ""))
            value = schema.number(value, w["muscles"][mid], 0.0, 1.0)
            keyed = per.setdefault(mid, {})
            if frame in keyed:
                first, was = keyed[frame]
                w["muscles"][mid].fail(f"frame {frame:g} is keyed twice ({was:g} in keys[{first}], {value:g} here); "
                                       f"keep one key per muscle and frame")
            keyed[frame] = (k, value)
    if not per:
        where.fail("no key names a muscle")
    muscles = {}
    for mid, fv in per.items():
        f = np.array(sorted(fv))
        muscles[mid] = (f, np.array([fv[x][1] for x in f]))
    return ContractionKeys(fps=float(fps), muscles=muscles)


def held_from_rest(ids, contraction, reached: int, held: int, fps=24, least=1e-3) -> dict:
    """The keyframe document of contractions ``(M,)`` (of the muscles ``ids``) keyed from rest at frame 1, reached
    at frame ``reached`` and held to frame ``held``: how a pose's solved contractions are baked and measured.
    Muscles under ``least`` are left out."""
    pairs = {m: [(1, 0.0), (reached, float(c)), (held, float(c))] for m, c in zip(ids, contraction) if c > least}
    return keys_document(fps, pairs)


def keys_document(fps, frames_values: dict) -> dict:
    """The keyframe document for ``{muscle id: [(frame, value), ...]}``."""
    by_frame: dict[float, dict] = {}
    for mid, pairs in frames_values.items():
        for f, v in pairs:
            by_frame.setdefault(float(f), {})[mid] = round(float(v), 6)
    return {"fps": fps, "keys": [{"frame": f, "muscles": m} for f, m in sorted(by_frame.items())]}
