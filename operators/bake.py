"""Bake a core :class:`animcollage.animate.collage.Collage` into the scene (design card, paper Sect. 7).

Per part: a shape object (the library shape placed at its fit, with its material) driven by a
MeshDeform modifier bound to an offset cage, or, for a sheet (a feather: ``Part.binding``
"surface"), by a Surface Deform modifier bound to the cell itself, which then stands as its cage;
the cage plays its animation through one absolute shape key per frame, so the .blend plays on its
own. The modifier costs per vertex and per cage vertex, so a shape of more than
``Settings.viewport_vertices`` vertices plays in the viewport as its *viewport mesh*, a
decimated copy bound to the same cage (a precision lower: :func:`viewport_precision`); renders (and
the exports) show the whole shape. Where the parts live and how they are found again is
:mod:`.collages`. A file holds a collage per source; re-baking replaces only that source's (what of it
is unchanged is kept: :mod:`.reuse`), and nothing the artist made is touched.
"""

import warnings

import bpy
import numpy as np
from mathutils import Matrix

from . import collages, compat, materials, names, scene_io
from .. import animcollage
from ..animcollage.errors import InputWarning
from .collages import cage_of, deform_modifier, viewport_mesh

DEFAULT_PRECISION = animcollage.settings.DEFAULTS.precision
"""MeshDeform precision of new parts (the core's ``Settings.precision``)."""
VIEWPORT_VERTICES = animcollage.settings.DEFAULTS.viewport_vertices
"""Vertex budget of a part in the viewport (the core's ``Settings.viewport_vertices``)."""
def viewport_precision(precision: int) -> int:
    """The MeshDeform precision of a viewport mesh whose part binds at ``precision``: one lower, down to the lowest.

    A bind costs about as much for the few vertices of a viewport mesh as for its whole part (the
    cage's grid is the cost), and one precision lower costs a third to a quarter; the viewport mesh, a
    decimated stand-in the viewport shows while renders and exports show the part, then follows its
    cage about as closely as the decimation follows the shape.
    """
    return max(precision - 1, animcollage.settings.OPTIONS["precision"].metadata["low"])


BIND_OPERATORS = {'MESH_DEFORM': "meshdeform_bind", 'SURFACE_DEFORM': "surfacedeform_bind"}
"""Per type of a :data:`collages.DEFORMS` modifier: the operator that binds it (and, called again, unbinds it)."""


def _set_cage(modifier, cage):
    if modifier.type == 'MESH_DEFORM':
        modifier.object = cage
    else:
        modifier.target = cage


def _bind_modifier(target, modifier) -> bool:
    """Bind ``modifier`` of object ``target`` to its cage as the cage is now; whether it is bound (a MeshDeform also
    has to :func:`_follow` its cage)."""
    operator = getattr(bpy.ops.object, BIND_OPERATORS[modifier.type])
    shown, modifier.show_viewport = modifier.show_viewport, True  # binding happens in the viewport's evaluation
    with bpy.context.temp_override(object=target, active_object=target, selected_objects=[target]):
        if modifier.is_bound:  # the operator toggles: a bound modifier is unbound first
            operator(modifier=modifier.name)
        operator(modifier=modifier.name)
        if not modifier.is_bound:  # a failed Surface Deform bind leaves the toggle on: this call turns it off
            operator(modifier=modifier.name)
    bound = modifier.is_bound and (modifier.type != 'MESH_DEFORM' or _follow(target, modifier))
    modifier.show_viewport = shown
    return bound


FOLLOW_SHIFT = 0.1
"""The test shift of :func:`_follow`, a share of the cage's largest side."""


def _follow(target, modifier) -> bool:
    """Whether ``target`` follows its bound MeshDeform ``modifier`` (shown in the viewport) when the cage moves.
    Blender leaves the vertices its grid (2^precision cells across the cage) sees outside the cage without
    weights, and reports the bind a success: where the grid is too coarse for a thin cage, the part stays still
    however the cage moves. The cage is shifted by :data:`FOLLOW_SHIFT` of its size for the test, and back; the
    part follows when some vertex moves with it (a few vertices the grid sees outside stay still at any
    precision, so they are no reason to bind finer)."""
    cage = cage_of(modifier)
    later = [m for m in list(target.modifiers)[list(target.modifiers).index(modifier) + 1:] if m.show_viewport]
    for m in later:  # the viewport mesh's node modifier would show another mesh
        m.show_viewport = False
    depsgraph = bpy.context.evaluated_depsgraph_get()
    size = FOLLOW_SHIFT * float(np.ptp(np.array(cage.bound_box), axis=0).max())
    before = scene_io.evaluated_mesh(target, depsgraph)[0]
    shift = cage.modifiers.new("Follow test", 'DISPLACE')  # no texture: every vertex moves by strength
    shift.direction, shift.space, shift.mid_level, shift.strength = 'X', 'LOCAL', 0.0, size
    depsgraph.update()
    after = scene_io.evaluated_mesh(target, depsgraph)[0]
    cage.modifiers.remove(shift)  # the next evaluation (a bind, a frame change) sees the cage back in place
    for m in later:
        m.show_viewport = True
    expected = np.array(cage.matrix_world)[:3, 0] * size  # in world space, as evaluated_mesh gives
    return bool((((after - before) @ expected) > 0.5 * (expected @ expected)).any())


def _targets(obj):
    """(object, deform modifier) of part ``obj`` and of its viewport mesh."""
    return [(target, deform_modifier(target)) for target in filter(None, (obj, viewport_mesh(obj)))]


def _bound(obj) -> bool:
    """Bind part ``obj`` and its viewport mesh; whether both are bound. A viewport mesh that does not bind a
    precision lower (:func:`viewport_precision`) binds at its part's."""
    (part, modifier), *light = _targets(obj)
    if not _bind_modifier(part, modifier):
        return False
    for target, low in light:
        if not _bind_modifier(target, low):
            if low.type != 'MESH_DEFORM' or low.precision == modifier.precision:
                return False
            low.precision = modifier.precision
            if not _bind_modifier(target, low):
                return False
    return True


def _new_cage(obj, faces, positions):
    """Give part ``obj`` (and its viewport mesh) a new cage playing ``positions`` (N, k, 3) with ``faces``, in the
    old cage's place and collection; the old cage is deleted."""
    old = cage_of(deform_modifier(obj))
    anim = animcollage.MeshAnimation(faces, positions, name=old.name)
    cage = scene_io.animation_to_object(anim, old.users_collection[0], old.name, obj[names.FRAME_START])
    cage.matrix_world, cage.display_type = old.matrix_world.copy(), old.display_type
    for _, modifier in _targets(obj):
        _set_cage(modifier, cage)
    collages.remove_objects([old])
    cage.name = cage.data.name = names.cage_name(obj.name)


def resolving_precision(cage) -> int:
    """The MeshDeform precision whose grid (2^precision cells across the cage's largest side) has cells half as
    wide as the ``cage`` object is thick (:func:`animcollage.geometry.thickness`: a slab's thickness, a tube's
    radius): a finer grid sees no more of the cage's inside."""
    vertices = scene_io.vertex_positions(cage.data)
    thick = float(animcollage.geometry.thickness(scene_io.loop_triangles(cage.data), vertices))
    return int(np.ceil(np.log2(2 * float(np.ptp(vertices, axis=0).max()) / max(thick, 1e-300))))


def _mesh_deform_fallbacks(obj):
    """Changes to a MeshDeform part that may let it bind, each yielding what it did: a finer precision, up to the
    one its cage needs (:func:`resolving_precision`; at least one step, at most the highest), then a coarser cage
    (the convex hull of its cage) at the part's own precision. Each step up costs about 8 times the bind's time
    and memory: a part the grid is not the reason for goes on to the coarser cage instead."""
    modifiers = [modifier for _, modifier in _targets(obj)]
    first = [modifier.precision for modifier in modifiers]
    top = min(max(first[0] + 1, resolving_precision(cage_of(modifiers[0]))),
              animcollage.settings.OPTIONS["precision"].metadata["high"])
    for precision in range(first[0] + 1, top + 1):
        for modifier in modifiers:
            modifier.precision = precision
        yield f"bound at precision {precision}"
    frames = scene_io.played_frames(cage_of(modifiers[0]))
    faces, vertices = animcollage.animate.cage.hull_cage(frames, obj[names.REFERENCE_FRAME])
    _new_cage(obj, faces, frames[:, vertices])
    for modifier, precision in zip(modifiers, first):
        modifier.precision = precision
    yield "bound to a coarser cage (the convex hull of its cage)"


SLIVER = 1e-6
"""A cell triangle whose area is below this share of its longest side squared is degenerate to Surface Deform."""


def _surface_deform_fallbacks(obj):
    """Changes to a Surface Deform part that may let it bind, each yielding what it did: its cell without its
    degenerate triangles (:data:`SLIVER`), then a remeshed copy of the cell."""
    cage = cage_of(deform_modifier(obj))
    frames, reference = scene_io.played_frames(cage), obj[names.REFERENCE_FRAME]
    faces = scene_io.loop_triangles(cage.data)
    corners = frames[reference].astype(float)[faces]
    area = 0.5 * animcollage.geometry.norm(animcollage.geometry.cross(corners[:, 1] - corners[:, 0],
                                                                      corners[:, 2] - corners[:, 0]))
    longest = np.max([animcollage.geometry.norm(corners[:, i] - corners[:, i - 1]) for i in range(3)], axis=0)
    sound = area > SLIVER * longest ** 2
    if not sound.all():
        _new_cage(obj, faces[sound], frames)
        yield "bound to its cell without its degenerate triangles"
    _new_cage(obj, *animcollage.animate.cage.remeshed_cell(faces, frames, reference))
    yield "bound to a remeshed copy of its cell"


_FALLBACKS = {'MESH_DEFORM': _mesh_deform_fallbacks, 'SURFACE_DEFORM': _surface_deform_fallbacks}


def _play_own_frames(obj):
    """The last resort: part ``obj`` plays frames of its own, carried by its cage as the core carries them
    (:func:`animcollage.animate.collage.follow`); its modifiers, viewport mesh and cage are deleted."""
    modifier = deform_modifier(obj)
    cage = cage_of(modifier)
    binding = "cage" if modifier.type == 'MESH_DEFORM' else "surface"
    into_cage = np.array(cage.matrix_world.inverted() @ obj.matrix_world)  # the part's coordinates into the cage's
    frames = animcollage.animate.collage.follow(scene_io.vertex_positions(obj.data, into_cage),
                                        scene_io.loop_triangles(cage.data), scene_io.played_frames(cage),
                                        obj[names.REFERENCE_FRAME], binding)
    back = np.linalg.inv(into_cage)
    light = viewport_mesh(obj)
    for name in (names.VIEWPORT_MESH, modifier.name):
        if name in obj.modifiers:
            obj.modifiers.remove(obj.modifiers[name])
    collages.remove_objects([o for o in (light, cage) if o is not None])
    scene_io.play_frames(obj, frames @ back[:3, :3].T + back[:3, 3], obj[names.FRAME_START])


def bind(obj):
    """(Re)bind the :func:`deform_modifier` of part ``obj`` and of its viewport mesh to its cage as the cage is now
    (call at its reference frame).

    A bind that fails falls back until the part moves with its cell: MeshDeform at the next precision up to
    the highest, then on a coarser cage; Surface Deform on the cell without its degenerate triangles, then on
    a remeshed copy of it; last, the part plays frames of its own (:func:`_play_own_frames`). A fallback is
    one ``warning:`` line (an :class:`~animcollage.errors.InputWarning`) naming the part. A part that plays
    frames of its own has nothing to bind.
    """
    modifier = deform_modifier(obj)
    if modifier is None or _bound(obj):
        return
    name = modifier.name
    for done in _FALLBACKS[modifier.type](obj):
        if _bound(obj):
            warnings.warn(f"{obj.name}: {name} could not bind to its cage; {done}", InputWarning)
            return
    _play_own_frames(obj)
    warnings.warn(f"{obj.name}: {name} could not bind to its cage; it plays frames of its own instead", InputWarning)


def _viewport_group():
    """The geometry-nodes group :data:`names.VIEWPORT_MESH` (made once): its geometry is that of its input
    "Object" as evaluated, placed relative to the modified object."""
    group = collages.owned(bpy.data.node_groups, names.VIEWPORT_GROUP)
    if group is None:
        group = bpy.data.node_groups.new(names.VIEWPORT_MESH, 'GeometryNodeTree')
        group[names.OWNER] = names.VIEWPORT_GROUP
        group.interface.new_socket("Object", in_out='INPUT', socket_type='NodeSocketObject')
        group.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
        given, info, output = (group.nodes.new(kind) for kind in
                               ("NodeGroupInput", "GeometryNodeObjectInfo", "NodeGroupOutput"))
        info.transform_space = 'RELATIVE'
        group.links.new(given.outputs["Object"], info.inputs["Object"])
        group.links.new(info.outputs["Geometry"], output.inputs["Geometry"])
    return group


def _viewport_object(obj, mesh, collection):
    """The viewport mesh object of part ``obj`` with ``mesh``, in ``collection``, as a child of ``obj`` in its place."""
    light = bpy.data.objects.new(names.viewport_copy_name(obj.name), mesh)
    light.data.name = light.name
    collection.objects.link(light)
    light.parent = obj  # it follows the part when the artist moves it
    return light


def _viewport_copy(obj, budget, collection):
    """A copy of part ``obj`` (its mesh and looks) decimated by edge collapse to about ``budget`` vertices, in
    ``collection``, as a child of ``obj`` in its place."""
    light = _viewport_object(obj, obj.data.copy(), collection)
    decimate = light.modifiers.new("Decimate", 'DECIMATE')
    decimate.ratio = budget / len(obj.data.vertices)
    decimate.use_collapse_triangulate = True
    with bpy.context.temp_override(object=light, active_object=light, selected_objects=[light]):
        bpy.ops.object.modifier_apply(modifier=decimate.name)
    # the collapsed edges cut inside curved surfaces: the copy is pushed out to the shape's volume
    mesh = light.data
    normals = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("normal", normals)
    volume = animcollage.geometry.signed_volume(scene_io.loop_triangles(obj.data), scene_io.vertex_positions(obj.data))
    moved = animcollage.geometry.inflate(scene_io.loop_triangles(mesh), scene_io.vertex_positions(mesh),
                                         normals.reshape(-1, 3), volume)
    mesh.vertices.foreach_set("co", moved.astype(np.float32).ravel())
    mesh.update()
    mesh.set_sharp_from_angle(angle=materials.SHARP_ANGLE)
    return light


def _show_in_viewport(obj, light):
    """Make the viewport show ``light`` in place of part ``obj``: ``obj``'s :func:`deform_modifier` works in renders
    only, its modifier :data:`names.VIEWPORT_MESH` (after it) in the viewport only."""
    modifier = obj.modifiers.new(names.VIEWPORT_MESH, 'NODES')
    modifier.node_group = _viewport_group()
    compat.set_modifier_input(modifier, "Object", light)
    modifier.show_render = False
    deform_modifier(obj).show_viewport = False


def add_part(part, shape, root, cages, precision: int = DEFAULT_PRECISION, matrix=None, frame_start: int = 1,
             viewport_vertices: int = VIEWPORT_VERTICES, bounds=None, like=None):
    """The objects of one part, named ``<cell>_<shape>``: returns its shape object (in ``root``), not yet bound.

    The shape object holds ``part.vertices`` (the shape at its reference frame), the looks of ``shape``
    (:func:`materials.assign`) and the custom properties :data:`names.CELL`, :data:`names.SHAPE`,
    :data:`names.REFERENCE_FRAME` (0-based in the animation), :data:`names.FRAME_START`, :data:`names.BOUNDS` and
    :data:`names.IOU`; its modifier of :data:`collages.DEFORMS` for ``part.binding`` targets the new cage object
    ``<name>_cage`` (in ``cages``; for a "surface" binding, the cell), which
    plays ``part.cage_positions`` on scene frames ``frame_start`` … ``frame_start + N - 1``.
    ``matrix`` (4, 4), optional, is the world matrix of both. A shape of more than
    ``viewport_vertices`` vertices gets a viewport mesh ``<name>_viewport`` (in ``cages``) of about
    that many (:func:`_viewport_copy`; bound at :func:`viewport_precision`), which the viewport shows
    instead (:func:`_show_in_viewport`).

    ``bounds`` (N, 2, 3), optional, are ``part.bounds()`` when known. ``like``, optional, is an earlier
    part object (set aside, no longer in ``root``) of the same placed shape, made for the same
    ``viewport_vertices``: the new part shares its mesh, looks included, and its viewport mesh's
    mesh, which are not made again.
    """
    name = names.part_name(part.cell, part.shape)
    cage = scene_io.animation_to_object(
        animcollage.MeshAnimation(part.cage_faces, part.cage_positions, name=names.cage_name(name)), cages,
        names.cage_name(name), frame_start)
    cage.display_type = 'WIRE'
    if like is None:
        obj = scene_io.mesh_object(part.vertices, part.faces, root, name)
    else:
        obj = bpy.data.objects.new(name, like.data)
        obj.data.name = name
        root.objects.link(obj)
    if matrix is not None:
        cage.matrix_world = obj.matrix_world = Matrix(np.asarray(matrix).tolist())
    light = None
    if like is None:
        materials.assign(obj, shape)
        if len(part.vertices) > viewport_vertices:
            light = _viewport_copy(obj, viewport_vertices, cages)
    elif viewport_mesh(like) is not None:
        light = _viewport_object(obj, viewport_mesh(like).data, cages)
    obj[names.CELL] = part.cell
    obj[names.SHAPE] = part.shape
    obj[names.REFERENCE_FRAME] = part.reference_frame
    obj[names.FRAME_START] = frame_start
    obj[names.VIEWPORT_BUDGET] = viewport_vertices
    obj[names.BOUNDS] = (part.bounds() if bounds is None else np.asarray(bounds)).ravel().tolist()
    if part.iou is not None:
        obj[names.IOU] = [float(v) for v in part.iou]
    modifier_name, kind = collages.DEFORMS[part.binding]
    for target in filter(None, (obj, light)):
        modifier = target.modifiers.new(modifier_name, kind)
        if kind == 'MESH_DEFORM':
            modifier.object = cage
            modifier.precision = precision if target is obj else viewport_precision(precision)
        else:
            modifier.target = cage
    if light is not None:
        _show_in_viewport(obj, light)
    return obj


def bind_parts(scene, objects):
    """Bind every part object at its reference frame (scene frame start + t_m), one frame change per t_m.

    A generator: yields the fraction done after each part. The current frame is restored at
    the end, and also when the generator is closed early.
    """
    frame = scene.frame_current
    try:
        def bind_frame(obj):
            return obj[names.FRAME_START] + obj[names.REFERENCE_FRAME]

        ordered = sorted(objects, key=bind_frame)
        for done, obj in enumerate(ordered):
            if scene.frame_current != bind_frame(obj):
                scene.frame_set(bind_frame(obj))
            bind(obj)
            yield (done + 1) / len(ordered)
    finally:
        scene.frame_set(frame)


def iter_bake(scene, collage, shapes, precision: int = DEFAULT_PRECISION, matrix=None,
              viewport_vertices: int = VIEWPORT_VERTICES, source=None, bounds=None):
    """:func:`bake_collage` as a generator yielding the fraction of parts bound; see there. ``bounds``, optional:
    each part's ``bounds()`` (N, 2, 3), when known."""
    low, high = (animcollage.settings.OPTIONS["precision"].metadata[k] for k in ("low", "high"))
    if not low <= precision <= high:
        raise animcollage.InputError(f"MeshDeform precision must be {low}..{high}, got {precision}")
    collages.remove_collage(scene, source)
    name = names.collage_name(source)
    root = collages.new_collection(name, names.COLLAGE, scene.collection)
    if source is not None:
        root[names.SOURCE] = source
    cages = collages.new_collection(names.cages_name(name), names.CAGES, root)
    cages.hide_render = True
    start = scene.frame_start  # the animation's first frame, as it was read from the scene
    scene.frame_end = start + collage.parts[0].cage_positions.shape[0] - 1
    objects = [add_part(part, shapes[part.shape], root, cages, precision, matrix, start, viewport_vertices, box)
               for part, box in zip(collage.parts, bounds or [None] * len(collage.parts))]
    yield from bind_parts(scene, objects)
    for layer in scene.view_layers:
        layer.layer_collection.children[root.name].children[cages.name].hide_viewport = True


def bake_collage(scene, collage, shapes, precision: int = DEFAULT_PRECISION, matrix=None, progress=None,
                 viewport_vertices: int = VIEWPORT_VERTICES, source=None):
    """Build the collage's objects in ``scene`` and bind them; returns the collage's collection.

    Parameters
    ----------
    scene : bpy.types.Scene
    collage : animcollage.animate.collage.Collage
        Parts with faces, positions (N, n, 3), cage faces and cage positions (N, c, 3).
    shapes : dict[str, animcollage.library.model.Shape]
        The library shapes by name, for materials and pattern coordinates.
    precision : int
        MeshDeform precision (the range of ``Settings.precision``); see :data:`DEFAULT_PRECISION`.
    matrix : (4, 4) float, optional
        World matrix of every new object (e.g. Y-up data turned Z-up); identity by default.
    progress : callable(fraction: float), optional
    viewport_vertices : int
        A part of more vertices plays in the viewport as a decimated copy of about that many; see
        :data:`VIEWPORT_VERTICES`.
    source : bpy.types.Object, optional
        The object the collage rebuilds: it owns the collage (its collection "<source> Collage"), and
        only its previous collage is replaced (without one, the collage of no object is).

    The collage plays from the scene's start frame (where the source animation was read from)
    for N frames, and the scene's end frame is set to match; its current frame is kept. Each part is made by
    :func:`add_part` and bound by :func:`bind_parts`.
    """
    for fraction in iter_bake(scene, collage, shapes, precision, matrix, viewport_vertices, source):
        if progress:
            progress(fraction)
    return collages.collage_of(scene, source)
