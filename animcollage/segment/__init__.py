"""Rigid segmentation (paper Sect. 4): spectral clustering of motion into exactly k connected, near-rigid patches.

:mod:`.spectral` (samples, their motion affinity, the spectrum), :mod:`.patches` (triangles to patches, merges
to k, refinement) and :mod:`.rigid` (rigid motions of patches) make up :func:`~.stage.segment`.
"""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["patches", "rigid", "spectral", "stage"],
                              {"MotionAnalysis": "stage", "Segmentation": "stage", "segment": "stage"})
