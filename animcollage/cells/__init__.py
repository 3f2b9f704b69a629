"""Animation cells (paper Sect. 5): medial skeletons and one closed volume mesh per patch, every frame.

:mod:`.skeleton` (the medial skeleton of every frame), :mod:`.closure` (a patch's boundary loops closed
down to it: :func:`~.closure.build_cells`) and :mod:`.cell` (the cell, its binding, its file).
"""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["cell", "closure", "skeleton"],
                              {"Cell": "cell", "load_cells": "cell", "save_cells": "cell", "build_cells": "closure"})
