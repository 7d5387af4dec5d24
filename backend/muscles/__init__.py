"""Muscle-driven animation (paper 2 sec. 3.1 and 4): pseudo muscles turn contraction values into joint
rotations (:mod:`.pseudo`), geometric muscles bulge the skin (:mod:`.geometric`), a mass-spring system on the
mechanical skin links skin, muscles and bones (:mod:`.skin`), keyframed contractions drive it all
(:mod:`.keys`), :mod:`.animate` runs the frames and :mod:`.solve` finds contractions for a target pose."""
