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
    """The built-in model of ``side`` (the left one is the right one mirrored), with its modes' labels
    (:func:`.from_measurements.with_labels`)."""
    if side != "right":
        return shape_model.mirrored(model("right"))

    def build():
        from .from_measurements import with_labels      # above this module: it loads the built-in model

        ref = reference(side)
        shapes = synth.population(ref, POPULATION, SEED)
        return with_presets(with_labels(shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, side=side,
                                        sources=[f"synthetic subject {k}" for k in range(len(shapes))])), ref)

    return cache.cached(CACHE_NAME, build, io.read_model, io.write_model)


def with_presets(model: shape_model.ShapeModel, ref) -> shape_model.ShapeModel:
    """``model`` with its hands' presets fitted (:func:`.preset_fit.for_model`, on ``ref``, its reference)."""
    from dataclasses import replace

    from .preset_fit import for_model             # above this module: it rigs and measures hands

    return replace(model, presets=for_model(model, ref)[0].record())


def load(source, side="right") -> shape_model.ShapeModel:
    """The shape model a command or an operator names: ``"builtin"`` (or None) the built-in model of ``side``,
    anything else a model file (:func:`.io.read_model`, of whatever side it was built for)."""
    if source is None or str(source) == "builtin":
        return model(side)
    return io.read_model(source)


def ship(folder) -> list:
    """Write this code's reference hand, built-in model and the finger-control drivers of both built-in hands
    (``control_drivers.fitted``) into ``folder`` as cache entries (what the extension zip and the wheel carry
    in ``backend/data``, :data:`.cache.SHIPPED`); returns their paths. The writers write under a temporary
    name and rename, so a half-written entry is never shipped."""
    from pathlib import Path

    from . import control_drivers as CD
    from .anatomy import reference as R

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # the finger-control drivers of the built-in hands of both sides (what every Add Hand installs)
    drivers = [(CD.cache_name(R.reference(side).skeleton), R.reference(side).skeleton) for side in ("right", "left")]
    names = [R.CACHE_NAME, CACHE_NAME] + [name for name, _ in drivers]
    keep = {cache.entry(folder, name) for name in names}
    for name in (R.CACHE_NAME, CACHE_NAME, CD.CACHE_NAME):    # entries of other code versions are never read
        for old in folder.glob(f"{name}-*.npz"):
            if old not in keep:
                old.unlink()
    out = []
    for name, value, write in ((R.CACHE_NAME, R.reference("right"), R.write_entry),
                               (CACHE_NAME, model("right"), io.write_model),
                               *((name, CD.fit(skel), CD.write_channels) for name, skel in drivers)):
        path = cache.entry(folder, name)
        write(path, value)
        out.append(path)
    return out
