"""Registration of the reference onto 3D scans (paper 1 sec. 2.2-2.4): landmark initialisation,
hierarchical articulated LM, elastic registration, pose normalisation."""
from .fit import FitResult, fit  # noqa: F401
