"""The shape library (the artist's database): the data model, the built-in catalogue, and user shapes from files.

:mod:`.model` (shapes, materials, tags and styles), :mod:`.catalogue` (the built-in shapes, modelled in numpy),
:mod:`.load` (shapes from files, and the whole library: :func:`~.load.library_shapes`), :mod:`.colour` (sRGB).
"""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["catalogue", "colour", "load", "model"],
                              {"builtin_shapes": "catalogue", "library_shapes": "load", "Material": "model", "Shape": "model", "select_shapes": "model"})
