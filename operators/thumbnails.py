"""Preview icons of library shapes for the shape picker, rendered once and cached.

Each shape's picture is drawn by :func:`animcollage.thumbnail.render_thumbnail` into
``<cache>/thumbnails/<name>-<digest>.png`` (the digest covers the geometry, colours and texture,
so an edited user shape gets a new picture) and loaded into a ``bpy.utils.previews`` collection.
"""

import hashlib

import bpy.utils.previews
import numpy as np

from .. import animcollage

SIZE = 128
_VERSION = b"2"  # bump when the pictures change
_previews = None  # the preview collection, between register() and unregister()
_digests = {}  # (name, id(vertices)) -> digest, for the read-only built-in shapes only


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


def icon(shape, cache_dir) -> int:
    """The icon id of ``shape``'s preview, drawing and caching its picture the first time.

    Returns 0 (no icon) when the collection is not registered or the cache cannot be written.
    """
    if _previews is None:
        return 0
    key = f"{shape.name}-{_digest(shape)}"
    if key not in _previews:
        file = path(shape, cache_dir)
        if not file.is_file():
            try:
                color = shape.material.base_color if shape.face_colors is None else shape.face_colors
                picture = animcollage.thumbnail.render_thumbnail(shape.vertices, shape.faces, color, SIZE,
                                                                 uv=shape.uv, texture=shape.texture)
                animcollage.thumbnail.save_png(file, picture)
            except OSError:
                return 0
        _previews.load(key, str(file), 'IMAGE')
    return _previews[key].icon_id


def register():
    global _previews
    _previews = bpy.utils.previews.new()


def unregister():
    global _previews
    if _previews is not None:
        bpy.utils.previews.remove(_previews)
    _previews = None
