"""Animation Collage core: turn a mesh animation into a moving assembly of library shapes.

Blender-free (numpy, scipy, scikit-learn, trimesh). One module per stage; see README.md.
Submodules load on first use (``animcollage.segment``, ``animcollage.fit``, …), so importing
the package is cheap.
"""

import importlib

from .animation import MeshAnimation
from .errors import InputError
from .settings import Settings

__all__ = ["MeshAnimation", "InputError", "Settings"]
__version__ = "0.1.0"

_SUBMODULES = {"animation", "cage", "cells", "cli", "collage", "creature", "descriptor", "errors", "fit", "framing",
               "geometry", "intake", "io", "library", "mesh", "metrics", "mvc", "pipeline", "pov", "segment", "settings", "skeleton",
               "thumbnail", "voxel"}


def __getattr__(name):
    """``animcollage.<submodule>`` imports that submodule the first time it is asked for (PEP 562)."""
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
