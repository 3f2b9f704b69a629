"""The shape library as the artist sees it: built-in shapes, the user collection's meshes, include toggles.

A user shape is a closed mesh object of the scene's user collection (``scene.animcollage.user_collection``),
named after the object and tagged ``user``; its mesh is taken as it is in world space, without
modifiers, with its own materials, their colours per triangle and its active UV map. Toggles are stored as the names of the excluded shapes, so a shape is included
unless switched off; a tag counts as on while none of its shapes is off. Named styles
(:data:`animcollage.library.model.STYLES`) switch on just their shapes.

The library is made once per user collection and remembered (the panel draws it on every
redraw) until Blender reports a change to a collection, or to an object, mesh, material or
image of a user collection (:func:`forget`).
"""

import dataclasses
import hashlib

import bpy
import numpy as np

from .. import animcollage
from . import materials, preferences, scene_io, thumbnails

_user_cache = {}  # content digest -> Shape, so a change elsewhere in the collection does not re-check a mesh
_libraries = {}  # user collection (its pointer and name; 0: none) -> (shapes, problems)
_members = set()  # pointers of the objects, meshes and materials the remembered libraries were made from
_enum_items = []  # Blender needs the items of a dynamic enum kept alive


@dataclasses.dataclass
class ObjectShape(animcollage.library.model.Shape):
    """The shape of a User Shapes object, which keeps the object's own materials.

    ``material_names``: its material slots' materials (names in ``bpy.data.materials``; "" for an
    empty slot); ``slots`` (T,) int: the slot of each triangle.
    """

    material_names: tuple = ()
    slots: np.ndarray | None = None


def _looks(obj):
    """Keyword arguments of ``user_shape`` and :class:`ObjectShape` for the materials and UV map of mesh object ``obj``.

    ``face_colors`` (T, 3) are each slot's colour (:func:`materials.library_material_of`); ``uv``
    (T, 3, 2) the active UV map's corners; ``texture`` the image of an only material that has one.
    """
    mesh = obj.data
    slots = np.zeros(len(mesh.loop_triangles), np.int32)
    mesh.loop_triangles.foreach_get("material_index", slots)
    mats = list(mesh.materials) or [None]
    slots = np.minimum(slots, len(mats) - 1)
    colors = np.array([materials.library_material_of(m).base_color for m in mats])
    looks = dict(face_colors=colors[slots], slots=slots, material_names=tuple(m.name if m else "" for m in mats))
    if mesh.uv_layers.active is not None:
        loops = np.empty(3 * len(mesh.loop_triangles), np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        uv = np.empty(2 * len(mesh.loops), np.float32)
        mesh.uv_layers.active.data.foreach_get("uv", uv)
        looks["uv"] = uv.reshape(-1, 2)[loops].reshape(-1, 3, 2)
        texture = materials.image_pixels(materials.image_of(mats[0])) if len(mats) == 1 else None
        if texture is not None:
            looks["texture"] = texture
    return looks


def user_shapes(collection, taken=()):
    """The closed mesh objects of ``collection`` (and its children) as shapes, sorted by name.

    Parameters
    ----------
    collection : bpy.types.Collection or None
    taken : set of str
        Names already in the library (lower case); an object of such a name is refused.

    Returns
    -------
    shapes : list of animcollage.library.model.Shape
    problems : list of str
        One line per refused object (not closed, no volume, name taken).
    """
    shapes, problems = [], []
    if collection is None:
        return shapes, problems
    for obj in sorted((o for o in collection.all_objects if o.type == 'MESH'), key=lambda o: o.name):
        if obj.name.lower() in taken:
            problems.append(f"{obj.name}: a library shape has this name; rename the object")
            continue
        vertices, faces = scene_io.vertex_positions(obj.data, obj.matrix_world), scene_io.loop_triangles(obj.data)
        looks = _looks(obj)
        digest = hashlib.sha1(repr((obj.name, looks["material_names"])).encode())
        for array in (vertices, faces, *(v for v in looks.values() if isinstance(v, np.ndarray))):
            digest.update(np.ascontiguousarray(array).tobytes())
        digest = digest.hexdigest()
        if digest not in _user_cache:
            if len(_user_cache) > 256:
                _user_cache.clear()
            try:
                own = {k: looks.pop(k) for k in ("slots", "material_names")}
                shape = animcollage.library.model.user_shape(obj.name, vertices, faces, where=f"object {obj.name}", **looks)
                _user_cache[digest] = ObjectShape(**vars(shape), **own)
            except animcollage.InputError as e:
                _user_cache[digest] = str(e)
        found = _user_cache[digest]
        (problems if isinstance(found, str) else shapes).append(found)
    return shapes, problems


def library(settings):
    """All shapes the scene can use, included or not: the built-in ones, then the user shapes.

    Returns ``(shapes, problems)`` as :func:`user_shapes` (new lists of remembered shapes).
    """
    collection = settings.user_collection
    key = (collection.as_pointer(), collection.name) if collection is not None else 0
    if key not in _libraries:
        builtin = animcollage.library.catalogue.builtin_shapes()
        user, problems = user_shapes(collection, {s.name.lower() for s in builtin})
        _libraries[key] = (builtin + user, problems)
        objects = list(collection.all_objects) if collection is not None else []
        _members.update(o.as_pointer() for o in objects)
        _members.update(o.data.as_pointer() for o in objects if o.data is not None)
        _members.update(m.as_pointer() for o in objects if o.type == 'MESH' for m in o.data.materials if m)
    shapes, problems = _libraries[key]
    return list(shapes), list(problems)


@bpy.app.handlers.persistent
def forget(*args):
    """Forget the remembered libraries (a ``load_post`` and ``depsgraph_update_post`` handler, told the updates in
    its second argument) when a new file is loaded, or a collection, image, or an object, mesh or material of
    a user collection changed."""
    depsgraph = args[1] if len(args) > 1 and isinstance(args[1], bpy.types.Depsgraph) else None
    if depsgraph is not None:
        changed = (u.id.original for u in depsgraph.updates)
        if not any(isinstance(i, (bpy.types.Collection, bpy.types.Image)) or i.as_pointer() in _members
                   for i in changed):
            return
    _libraries.clear()
    _members.clear()


def register():
    bpy.app.handlers.depsgraph_update_post.append(forget)
    bpy.app.handlers.load_post.append(forget)


def unregister():
    bpy.app.handlers.load_post.remove(forget)
    bpy.app.handlers.depsgraph_update_post.remove(forget)
    forget()


def is_included(settings, name) -> bool:
    return name not in settings.excluded_shapes


def included(settings, shapes):
    """The shapes whose toggle is on, in library order."""
    return [s for s in shapes if is_included(settings, s.name)]


def tags(shapes):
    """Every tag of ``shapes``, sorted."""
    return sorted({t for s in shapes for t in s.tags})


def style_names(shapes, style):
    """The names of those of ``shapes`` that the named style ``style`` chooses (:data:`animcollage.library.model.STYLES`)."""
    return [s.name for s in animcollage.library.model.select_shapes(shapes, animcollage.library.model.STYLES[style])]


def set_included(settings, names, include: bool):
    """Switch the toggles of ``names`` on or off."""
    excluded = settings.excluded_shapes
    for name in names:
        index = excluded.find(name)
        if include and index >= 0:
            excluded.remove(index)
        elif not include and index < 0:
            excluded.add().name = name


def enum_items(settings):
    """Items ``(name, name, tags, icon, number)`` of the included shapes, for the shape picker.

    The number is the shape's place in the whole library, so a choice survives toggling others.
    """
    shapes, _ = library(settings)
    cache = preferences.cache_dir()
    _enum_items[:] = [(s.name, s.name.replace("_", " ").title(), ", ".join(s.tags), thumbnails.icon(s, cache), i)
                      for i, s in enumerate(shapes) if is_included(settings, s.name)]
    return _enum_items
