"""The baked collages of a scene: finding them, what a part is made of, and deleting them.

A collage belongs to its source object: everything lives in its own collection ("<source> Collage", found by
:data:`names.SOURCE`, never by its name), cages and viewport meshes in its child "<source> Collage Cages".
A part is a shape object moved by one modifier of :data:`DEFORMS` bound to its cage (for a sheet, the cell
itself), and, when its shape has more vertices than the viewport's budget, a decimated viewport mesh that
the viewport shows instead (:mod:`.bake` makes them).
"""

import contextlib

import bpy
import numpy as np

from .. import animcollage
from . import compat, names

DEFORMS = {"cage": (names.MESH_DEFORM, 'MESH_DEFORM'), "surface": (names.SURFACE_DEFORM, 'SURFACE_DEFORM')}
"""Per ``Part.binding``: the name and type of the modifier that moves a part with its cage."""


def owned(datablocks, kind):
    """The first of ``datablocks`` (e.g. ``bpy.data.node_groups``) the extension made as ``kind`` (:data:`names.OWNER`)."""
    return next((d for d in datablocks if d.get(names.OWNER) == kind), None)


def new_collection(name, kind, parent):
    """A new collection of ``kind`` (:data:`names.OWNER`), linked into the collection ``parent``."""
    collection = bpy.data.collections.new(name)
    collection[names.OWNER] = kind
    parent.children.link(collection)
    return collection


def collages(scene):
    """The collages' collections in ``scene``."""
    return [c for c in scene.collection.children_recursive if c.get(names.OWNER) == names.COLLAGE]


def collage_of(scene, source):
    """The collage of object ``source`` in ``scene`` (``source`` None: the collage of no object), or None."""
    return next((c for c in collages(scene) if c.get(names.SOURCE) == source), None)


def collage_root(scene, source=None):
    """The collage to show, pick parts of or export: ``source``'s, or with no ``source`` the scene's only one; None
    when there is none (or, with no ``source``, several)."""
    if source is not None:
        return collage_of(scene, source)
    found = collages(scene)
    return found[0] if len(found) == 1 else None


def cages_of(root):
    """The child collection of cages and viewport meshes of the collage ``root``."""
    return owned(root.children, names.CAGES)


def collage_parts(scene, source=None):
    """The render-visible part objects of the collage of ``source`` in ``scene`` (:func:`collage_root`); InputError
    when there are none."""
    root = collage_root(scene, source)
    parts = [o for o in root.objects if o.type == 'MESH' and not o.hide_render] if root else []
    if not parts:
        raise animcollage.InputError(f"scene {scene.name!r} has no collage parts: bake a collage first")
    return parts


def collage_points(scene, source=None):
    """(N, 8 P, 3) float: the corners of each of the P parts' bounding boxes at each of the N frames, world space.

    The boxes are those the bake stored (:data:`names.BOUNDS`) on the parts of the collage of
    ``source`` (:func:`collage_root`), through each part's world matrix, so they bound what the
    collage shows (for framing it). Raises InputError when there is no such collage.
    """
    root = collage_root(scene, source)
    parts = [o for o in root.objects if names.BOUNDS in o] if root is not None else []
    if not parts:
        raise animcollage.InputError(f"scene {scene.name!r} has no baked collage: bake it first")
    corners = []
    for obj in parts:
        lo, hi = np.moveaxis(np.array(obj[names.BOUNDS].to_list()).reshape(-1, 2, 3), 1, 0)
        box = np.stack([np.where([i & 1, i & 2, i & 4], hi, lo) for i in range(8)], axis=1)  # (N, 8, 3)
        matrix = np.array(obj.matrix_world, float)
        corners.append(box @ matrix[:3, :3].T + matrix[:3, 3])
    return np.concatenate(corners, axis=1)


def viewport_mesh(obj):
    """The viewport mesh of part ``obj``, None when it plays whole."""
    modifier = obj.modifiers.get(names.VIEWPORT_MESH)
    return compat.modifier_input(modifier, "Object") if modifier else None


def deform_modifier(obj):
    """The modifier of :data:`DEFORMS` that moves part ``obj`` (or its viewport mesh) with its cage, None if none
    (a part that plays frames of its own: the bind's last resort)."""
    kinds = {kind for _, kind in DEFORMS.values()}
    return next((m for m in obj.modifiers if m.type in kinds), None)


def cage_of(modifier):
    """The object a :func:`deform_modifier` follows: the cage."""
    return modifier.object if modifier.type == 'MESH_DEFORM' else modifier.target


def helpers(obj):
    """The objects part ``obj`` needs, those it has: its cage and its viewport mesh."""
    deform = deform_modifier(obj)
    return [o for o in (cage_of(deform) if deform else None, viewport_mesh(obj)) if o is not None]


@contextlib.contextmanager
def whole_in_viewport(parts):
    """Meanwhile the viewport evaluates ``parts`` as renders do: whole shapes, not viewport meshes (for readers of
    the viewport's evaluated meshes, such as the POV-Ray export)."""
    light = [obj for obj in parts if names.VIEWPORT_MESH in obj.modifiers]

    def show(whole):
        for obj in light:
            deform_modifier(obj).show_viewport, obj.modifiers[names.VIEWPORT_MESH].show_viewport = whole, not whole

    show(True)
    try:
        yield
    finally:
        show(False)


def remove_objects(objects):
    """Delete ``objects`` with the meshes and shape-key actions nothing else uses."""
    for obj in list(objects):
        mesh = obj.data if obj.type == 'MESH' else None
        key = mesh.shape_keys if mesh is not None else None
        action = key.animation_data.action if key is not None and key.animation_data else None
        bpy.data.objects.remove(obj)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)
        if action is not None and action.users == 0:
            bpy.data.actions.remove(action)


def remove_tree(root):
    """Delete collection ``root``, its child collections and their objects (see :func:`remove_objects`)."""
    collections = [root] + list(root.children_recursive)
    for col in collections:
        remove_objects(col.objects)
    for col in reversed(collections):
        bpy.data.collections.remove(col)


def remove_collage(scene, source=None):
    """Delete the collage of ``source`` in ``scene`` (:func:`collage_of`) with its objects, meshes and shape-key
    actions."""
    root = collage_of(scene, source)
    if root is not None:
        remove_tree(root)
