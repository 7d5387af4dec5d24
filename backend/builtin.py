"""The built-in shape model (the Blender sliders' model, ``--shape-model builtin``): PCA of the synthetic
population's pose-normalised shapes, kept in the disk cache. It sits above :mod:`.shape_model` (the PCA),
:mod:`.synth` (the population) and :mod:`.io` (the cache's file format), so none of those imports another."""
from __future__ import annotations

from . import cache, io, shape_model, synth
from .anatomy.reference import reference

POPULATION = 50     # subjects of the synthetic population behind the built-in model
SEED = 2026


def model(side="right") -> shape_model.ShapeModel:
    """The built-in model of ``side`` (the left one is the right one mirrored)."""
    if side != "right":
        return shape_model.mirrored(model("right"))

    def build():
        ref = reference(side)
        shapes = synth.population(ref, POPULATION, SEED)
        return shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=side,
                                 sources=[f"synthetic subject {k}" for k in range(len(shapes))])

    return cache.cached(f"model-{side}", build, io.read_model, io.write_model)
