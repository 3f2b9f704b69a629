"""Add-on preferences: the cache folder and the default MeshDeform precision.

They are Blender's add-on preferences of the extension's package; where the extension is
loaded without being enabled (the command-line scripts) :func:`get` gives the defaults.
The cache (shape descriptors, library thumbnails) is kept, unless the preferences name a
folder, where Blender keeps the extension's own files (:func:`cache_dir`).
"""

from pathlib import Path
from types import SimpleNamespace

import bpy
from bpy.props import IntProperty, StringProperty

from .. import animcollage

ADDON = __package__.rpartition(".")[0]
"""The extension's package (e.g. ``bl_ext.user_default.animcollage``)."""

PRECISION = animcollage.settings.OPTIONS["precision"]
DEFAULTS = SimpleNamespace(cache_folder="", precision=PRECISION.default)
"""The preferences where the extension is not enabled (:func:`get`)."""


class ANIMCOLLAGE_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    cache_folder: StringProperty(
        name="Cache Folder", subtype='DIR_PATH',
        description="Where shape descriptors and library thumbnails are kept (empty: the extension's own "
                    "folder among Blender's user extensions, removed with it)")
    precision: IntProperty(
        name="Default Precision", default=PRECISION.default, min=PRECISION.metadata["low"],
        max=PRECISION.metadata["high"],
        description=f"Default of new parts when the scene asks for none: {PRECISION.metadata['help']}")

    def draw(self, context):
        self.layout.prop(self, "cache_folder")
        if not self.cache_folder:
            self.layout.label(text=f"In use: {cache_dir()}", icon='FILE_FOLDER')
        self.layout.prop(self, "precision")


classes = (ANIMCOLLAGE_AP_preferences,)


def get():
    """The add-on preferences (``cache_folder``, ``precision``), or :data:`DEFAULTS` without the add-on."""
    addon = bpy.context.preferences.addons.get(ADDON)
    return addon.preferences if addon is not None else DEFAULTS


def cache_dir() -> Path:
    """The panel's cache folder: the preferences' Cache Folder, else the extension's own user folder
    (``bpy.utils.extension_path_user``: ``<user extensions>/.user/<repository>/animcollage/cache``, which Blender
    removes with the extension); where the package is no extension (the command-line scripts), the command line's
    (:func:`animcollage.fit.descriptor.user_cache_dir`: $ANIMCOLLAGE_CACHE or ~/.cache/animcollage)."""
    folder = get().cache_folder
    if folder:
        return Path(bpy.path.abspath(folder))
    if ADDON.startswith("bl_ext."):
        return Path(bpy.utils.extension_path_user(ADDON, path="cache"))
    return animcollage.fit.descriptor.user_cache_dir()
