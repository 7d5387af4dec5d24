"""The built-in shape model (the Blender sliders' model, ``--shape-model builtin``): PCA of the synthetic
population's pose-normalised shapes, kept in the disk cache. It sits above :mod:`.shape_model` (the PCA),
:mod:`.synth` (the population) and :mod:`.io` (the cache's file format), so none of those imports another."""
from __future__ import annotations

from . import cache, io, shape_model, synth
from .anatomy.reference import reference

POPULATION = 50     # subjects of the synthetic population behind the built-in model
SEED = 2026
CACHE_NAME = "model-right"      # its entry in the disk cache and in the shipped data (:mod:`.cache`)


def model(side="right") -> shape_model.ShapeModel:
    """The built-in model of ``side`` (the left one is the right one mirrored)."""
    if side != "right":
        return shape_model.mirrored(model("right"))

    def build():
        ref = reference(side)
        shapes = synth.population(ref, POPULATION, SEED)
        return shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=side,
                                 sources=[f"synthetic subject {k}" for k in range(len(shapes))])

    return cache.cached(CACHE_NAME, build, io.read_model, io.write_model)


def ship(folder) -> list:
    """Write this code's reference hand and built-in model into ``folder`` as cache entries (what the
    extension zip and the wheel carry in ``backend/data``, :data:`.cache.SHIPPED`); returns their paths.
    The writers write under a temporary name and rename, so a half-written entry is never shipped."""
    from pathlib import Path

    from .anatomy import reference as R

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name in (R.CACHE_NAME, CACHE_NAME):      # its entries of other code versions would never be read
        for old in folder.glob(f"{name}-*.npz"):
            if old != cache.entry(folder, name):
                old.unlink()
    out = []
    for name, value, write in ((R.CACHE_NAME, R.reference("right"), R.write_entry),
                               (CACHE_NAME, model("right"), io.write_model)):
        path = cache.entry(folder, name)
        write(path, value)
        out.append(path)
    return out
