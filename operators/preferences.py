"""Add-on preferences: the cache folder and the default MeshDeform precision.

Inside the installed extension they are Blender's add-on preferences of the extension's
package; from the source tree (tests, CLI) there is no add-on and :func:`get` gives the defaults.
"""

from pathlib import Path
from types import SimpleNamespace

import bpy
from bpy.props import IntProperty, StringProperty

from . import bake
from ._core import animcollage

ADDON = __package__.rpartition(".")[0]
"""The extension's package (e.g. ``bl_ext.user_default.animcollage``); empty in the source tree."""

DEFAULTS = SimpleNamespace(cache_folder="", precision=bake.DEFAULT_PRECISION)


class ANIMCOLLAGE_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    cache_folder: StringProperty(
        name="Cache Folder", subtype='DIR_PATH',
        description="Where shape descriptors and library thumbnails are kept "
                    "(empty: $ANIMCOLLAGE_CACHE or ~/.cache/animcollage)")
    precision: IntProperty(
        name="Default Precision", default=bake.DEFAULT_PRECISION, min=2, max=10,
        description="MeshDeform precision of new parts when the scene asks for the default; "
                    "binding time rises steeply with it (4: 0.2 s, 5: 9 s, 6: 10 min per part)")

    def draw(self, context):
        self.layout.prop(self, "cache_folder")
        self.layout.prop(self, "precision")


classes = (ANIMCOLLAGE_AP_preferences,) if ADDON else ()


def get():
    """The add-on preferences (``cache_folder``, ``precision``), or :data:`DEFAULTS` without the add-on."""
    addon = bpy.context.preferences.addons.get(ADDON) if ADDON else None
    return addon.preferences if addon is not None else DEFAULTS


def cache_dir() -> Path:
    """The cache folder of the preferences, or the core's default (:func:`animcollage.descriptor.default_cache_dir`)."""
    folder = get().cache_folder
    return Path(bpy.path.abspath(folder)) if folder else animcollage.descriptor.default_cache_dir()
