"""Animation Collage core: turn a mesh animation into a moving assembly of library shapes.

Blender-free (numpy, scipy, scikit-learn, trimesh). One module per stage; see README.md.
"""

from .animation import MeshAnimation
from .errors import InputError
from .io import load_animation

__all__ = ["MeshAnimation", "InputError", "load_animation"]
__version__ = "0.1.0"
