"""Preview icons of library shapes for the shape picker, drawn once, away from the panel's draw, and cached.

Each shape's picture is drawn by :func:`animcollage.output.thumbnail.render_thumbnail` into
``<cache>/thumbnails/<name>-<digest>.png`` (the digest covers the geometry, colours and texture,
so an edited user shape gets a new picture) and loaded into a ``bpy.utils.previews`` collection.
A picture not drawn yet is drawn in a thread of its own: meanwhile its icon is :data:`WAITING`,
and a timer (:func:`show_drawn`) loads the pictures as they are done and redraws the sidebars.
"""

import hashlib
from concurrent.futures import ThreadPoolExecutor

import bpy
import bpy.utils.previews
import numpy as np

from .. import animcollage

SIZE = 128
_VERSION = b"2"  # bump when the pictures change
WAITING = bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items["TIME"].value
"""The icon of a picture still being drawn."""
_previews = None  # the preview collection, between register() and unregister()
_digests = {}  # (name, id(vertices)) -> digest, for the read-only built-in shapes only
_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="animcollage-thumbnails")
_drawing = {}  # preview key -> Future of the picture's file being drawn
_failed = set()  # preview keys whose picture could not be drawn or written (no icon)


def _digest(shape) -> str:
    key = (shape.name, id(shape.vertices))
    if key in _digests:
        return _digests[key]
    h = hashlib.sha1(_VERSION)
    for array in (shape.vertices, shape.faces, shape.material.base_color, shape.uv, shape.texture, shape.face_colors):
        if array is not None:
            h.update(np.ascontiguousarray(array).tobytes())
    digest = h.hexdigest()[:12]
    if not shape.vertices.flags.writeable:  # shared constant: its id stays its own
        _digests[key] = digest
    return digest


def path(shape, cache_dir):
    """Where the picture of ``shape`` is cached under ``cache_dir``."""
    return cache_dir / "thumbnails" / f"{shape.name}-{_digest(shape)}.png"


def draw(shape, file):
    """Draw the picture of ``shape`` into the PNG ``file`` (no bpy: it runs in the drawing thread); returns ``file``."""
    color = shape.material.base_color if shape.face_colors is None else shape.face_colors
    picture = animcollage.output.thumbnail.render_thumbnail(shape.vertices, shape.faces, color, SIZE, uv=shape.uv,
                                                     texture=shape.texture)
    animcollage.output.thumbnail.save_png(file, picture)
    return file


def icon(shape, cache_dir) -> int:
    """The icon id of ``shape``'s preview; :data:`WAITING` while its picture is first drawn (:func:`show_drawn`
    loads it when done).

    Returns 0 (no icon) when the collection is not registered or the cache cannot be written.
    """
    if _previews is None:
        return 0
    key = f"{shape.name}-{_digest(shape)}"
    if key in _previews:
        return _previews[key].icon_id
    if key in _failed:
        return 0
    if key in _drawing:
        return WAITING
    file = path(shape, cache_dir)
    if file.is_file():
        _previews.load(key, str(file), 'IMAGE')
        return _previews[key].icon_id
    _drawing[key] = _pool.submit(draw, shape, file)
    if not bpy.app.timers.is_registered(show_drawn):
        bpy.app.timers.register(show_drawn, first_interval=0.1)
    return WAITING


def show_drawn():
    """Load the pictures drawn since into the previews and redraw the 3D views' sidebars (a timer): returns when
    to look again, None once nothing is left to draw."""
    for key, future in list(_drawing.items()):
        if future.done():
            del _drawing[key]
            if future.exception() is not None:
                _failed.add(key)
            elif _previews is not None and key not in _previews:
                _previews.load(key, str(future.result()), 'IMAGE')
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()
    return 0.2 if _drawing else None


def register():
    global _previews
    _previews = bpy.utils.previews.new()


def unregister():
    global _previews
    if bpy.app.timers.is_registered(show_drawn):
        bpy.app.timers.unregister(show_drawn)
    if _previews is not None:
        bpy.utils.previews.remove(_previews)
    _previews = None
