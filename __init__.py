"""Animation Collage, the Blender extension: registers the operators and panels.

Blender imports this folder as a package (e.g. ``bl_ext.user_default.animcollage``); its
subpackages are ``animcollage`` (the Blender-free core), ``operators`` and ``panels``.
The extension's metadata and bundled wheels are in ``blender_manifest.toml``.
"""

from . import operators, panels


def register():
    operators.register()
    panels.register()


def unregister():
    panels.unregister()
    operators.unregister()
