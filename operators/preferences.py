"""Add-on preferences: the cache folder and the default MeshDeform precision.

They are Blender's add-on preferences of the extension's package; where the extension is
loaded without being enabled (the command-line scripts) :func:`get` gives the defaults.
"""

from pathlib import Path
from types import SimpleNamespace

import bpy
from bpy.props import IntProperty, StringProperty

from . import bake
from .. import animcollage

ADDON = __package__.rpartition(".")[0]
"""The extension's package (e.g. ``bl_ext.user_default.animcollage``)."""

DEFAULTS = SimpleNamespace(cache_folder="", precision=bake.DEFAULT_PRECISION)
PRECISION = animcollage.settings.OPTIONS["precision"]


class ANIMCOLLAGE_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    cache_folder: StringProperty(
        name="Cache Folder", subtype='DIR_PATH',
        description="Where shape descriptors and library thumbnails are kept "
                    "(empty: $ANIMCOLLAGE_CACHE or ~/.cache/animcollage)")
    precision: IntProperty(
        name="Default Precision", default=bake.DEFAULT_PRECISION, min=PRECISION.metadata["low"],
        max=PRECISION.metadata["high"],
        description=f"Default of new parts when the scene asks for none: {PRECISION.metadata['help']}")

    def draw(self, context):
        self.layout.prop(self, "cache_folder")
        self.layout.prop(self, "precision")


classes = (ANIMCOLLAGE_AP_preferences,)


def get():
    """The add-on preferences (``cache_folder``, ``precision``), or :data:`DEFAULTS` without the add-on."""
    addon = bpy.context.preferences.addons.get(ADDON)
    return addon.preferences if addon is not None else DEFAULTS


def cache_dir() -> Path:
    """The cache folder of the preferences, or the user's (:func:`animcollage.descriptor.user_cache_dir`)."""
    folder = get().cache_folder
    return Path(bpy.path.abspath(folder)) if folder else animcollage.descriptor.user_cache_dir()
