"""Animation (paper Sect. 7): offset cages, mean value coordinates, and the collage of parts they move.

:mod:`.cage` (offset cages), :mod:`.mvc` (mean value coordinates, winding numbers, surface attachment) and
:mod:`.collage` (a part per cell following it: :func:`~.collage.animate_parts`; the collage and its file).
"""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["cage", "collage", "mvc"],
                              {"Collage": "collage", "Part": "collage", "animate_parts": "collage"})
