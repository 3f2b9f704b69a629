"""The one place where Blender code imports the core package ``animcollage``.

Inside the installed extension the core is the sibling subpackage (``<extension>.animcollage``);
from the source tree (CLI, tests, with the repo root on ``sys.path``) ``operators`` is a
top-level package and so is ``animcollage``. Other modules use ``from ._core import animcollage``
and then ``animcollage.<stage>.<function>``.
"""

import importlib

try:
    from .. import animcollage            # inside the extension package
except ImportError:                        # source tree: operators is top-level
    import animcollage

# Core stage modules the operators use; after this, ``animcollage.<name>`` is loaded in both cases.
for _name in ("cells", "cli", "collage", "descriptor", "fit", "io", "library", "pov", "segment", "thumbnail"):
    importlib.import_module(f"{animcollage.__name__}.{_name}")
