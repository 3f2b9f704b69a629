"""Animation Collage core: turn a mesh animation into a moving assembly of library shapes.

Blender-free (numpy, scipy, scikit-learn, trimesh). A package per stage of the paper: ``segment``
(Sect. 4), ``cells`` (Sect. 5), ``fit`` (Sect. 6), ``animate`` (Sect. 7), and the shape ``library``;
``output`` (POV-Ray, thumbnails, framing, colours) and ``data`` (the demo creature); shared modules
at the top (``animation``, ``settings``, ``errors``, ``geometry``, ``mesh``, ``voxel``, ``io``,
``intake``, ``metrics``, ``parallel``, ``pipeline``, ``cli``). See README.md. Subpackages and modules
load on first use (``animcollage.segment``, ``animcollage.fit``, …), so importing the package is cheap.
"""

from .animation import MeshAnimation
from .errors import InputError
from .lazy import lazy_attributes
from .settings import Settings

__all__ = ["MeshAnimation", "InputError", "Settings"]
__version__ = "0.1.0"

__getattr__ = lazy_attributes(__name__, {"animate", "animation", "cells", "cli", "data", "errors", "fit", "geometry", "intake",
                                         "io", "library", "lazy", "mesh", "metrics", "output", "parallel", "pipeline",
                                         "segment", "settings", "voxel"})
