"""Bake a core :class:`animcollage.animate.collage.Collage` into the scene (design card, paper Sect. 7).

Per part: a shape object (the library shape placed at its fit, with its material) driven by a
MeshDeform modifier bound to an offset cage, or, for a sheet (a feather: ``Part.binding``
"surface"), by a Surface Deform modifier bound to the cell itself, which then stands as its cage;
the cage plays its animation through one absolute shape key per frame, so the .blend plays on its
own. The modifier costs per vertex and per cage vertex, so a shape of more than
``Settings.viewport_vertices`` vertices plays in the viewport as its *viewport mesh*, a
decimated copy bound to the same cage; renders (and the exports) show
the whole shape. A collage belongs to its source object: everything lives in its own collection
("<source> Collage", found by :data:`SOURCE`, never by its name), cages and viewport meshes in its
child "<source> Cages" (hidden in renders and in the viewport). A file holds a collage per source;
re-baking replaces only that source's, and nothing the artist made is touched (:data:`OWNER`).
"""

import contextlib
import warnings

import bpy
import numpy as np
from mathutils import Matrix

from . import compat, materials, render, scene_io
from .. import animcollage
from ..animcollage.errors import InputWarning

OWNER = "animcollage"
"""Custom property of every collection, material and node group the extension makes: its kind (:data:`COLLAGE`,
:data:`CAGES`, …). The extension finds its own data by it (:func:`owned`), never by a name an artist may also use."""
COLLAGE, CAGES = "collage", "cages"
"""The kinds of a collage's collection and of its child collection of cages and viewport meshes."""
SOURCE = "animcollage_source"
"""Custom property of a collage's collection: the object whose animation it rebuilds (none for a collage of none)."""
DEFAULT_PRECISION = animcollage.settings.DEFAULTS.precision
"""MeshDeform precision of new parts (the core's ``Settings.precision``)."""
VIEWPORT_VERTICES = animcollage.settings.DEFAULTS.viewport_vertices
"""Vertex budget of a part in the viewport (the core's ``Settings.viewport_vertices``)."""
DEFORMS = {"cage": ("MeshDeform", 'MESH_DEFORM', "meshdeform_bind"),
           "surface": ("SurfaceDeform", 'SURFACE_DEFORM', "surfacedeform_bind")}
"""Per ``Part.binding``: the name and type of the modifier that moves a part with its cage, and its bind operator."""
_BIND_OPERATORS = {kind: operator for _, kind, operator in DEFORMS.values()}
VIEWPORT_MESH = "Viewport Mesh"
"""Name of a part's geometry-nodes modifier that shows its viewport mesh, and of its node group (kind "viewport")."""


def owned(datablocks, kind):
    """The first of ``datablocks`` (e.g. ``bpy.data.node_groups``) the extension made as ``kind`` (:data:`OWNER`)."""
    return next((d for d in datablocks if d.get(OWNER) == kind), None)


def new_collection(name, kind, parent):
    """A new collection of ``kind`` (:data:`OWNER`), linked into the collection ``parent``."""
    collection = bpy.data.collections.new(name)
    collection[OWNER] = kind
    parent.children.link(collection)
    return collection


def collages(scene):
    """The collages' collections in ``scene``."""
    return [c for c in scene.collection.children_recursive if c.get(OWNER) == COLLAGE]


def collage_of(scene, source):
    """The collage of object ``source`` in ``scene`` (``source`` None: the collage of no object), or None."""
    return next((c for c in collages(scene) if c.get(SOURCE) == source), None)


def collage_root(scene, source=None):
    """The collage to show, pick parts of or export: ``source``'s, or with no ``source`` the scene's only one; None
    when there is none (or, with no ``source``, several)."""
    if source is not None:
        return collage_of(scene, source)
    found = collages(scene)
    return found[0] if len(found) == 1 else None


def cages_of(root):
    """The child collection of cages and viewport meshes of the collage ``root``."""
    return owned(root.children, CAGES)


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


def viewport_mesh(obj):
    """The viewport mesh of part ``obj`` (see the module docstring), None when it plays whole."""
    modifier = obj.modifiers.get(VIEWPORT_MESH)
    return compat.modifier_input(modifier, "Object") if modifier else None


def deform_modifier(obj):
    """The modifier of :data:`DEFORMS` that moves part ``obj`` (or its viewport mesh) with its cage, None if none
    (a part that plays frames of its own: :func:`bind`'s last resort)."""
    return next((m for m in obj.modifiers if m.type in _BIND_OPERATORS), None)


def _cage(modifier):
    """The object a :func:`deform_modifier` follows."""
    return modifier.object if modifier.type == 'MESH_DEFORM' else modifier.target


def _set_cage(modifier, cage):
    if modifier.type == 'MESH_DEFORM':
        modifier.object = cage
    else:
        modifier.target = cage


def helpers(obj):
    """The objects part ``obj`` needs, those it has: its cage and its viewport mesh."""
    deform = deform_modifier(obj)
    return [o for o in (_cage(deform) if deform else None, viewport_mesh(obj)) if o is not None]


def _bind_modifier(target, modifier) -> bool:
    """Bind ``modifier`` of object ``target`` to its cage as the cage is now; whether it is bound."""
    operator = getattr(bpy.ops.object, _BIND_OPERATORS[modifier.type])
    shown, modifier.show_viewport = modifier.show_viewport, True  # binding happens in the viewport's evaluation
    with bpy.context.temp_override(object=target, active_object=target, selected_objects=[target]):
        if modifier.is_bound:  # the operator toggles: a bound modifier is unbound first
            operator(modifier=modifier.name)
        operator(modifier=modifier.name)
        if not modifier.is_bound:  # a failed Surface Deform bind leaves the toggle on: this call turns it off
            operator(modifier=modifier.name)
    modifier.show_viewport = shown
    return modifier.is_bound


def _targets(obj):
    """(object, deform modifier) of part ``obj`` and of its viewport mesh."""
    return [(target, deform_modifier(target)) for target in filter(None, (obj, viewport_mesh(obj)))]


def _bound(obj) -> bool:
    """Bind part ``obj`` and its viewport mesh; whether both are bound."""
    return all(_bind_modifier(target, modifier) for target, modifier in _targets(obj))


def _new_cage(obj, faces, positions):
    """Give part ``obj`` (and its viewport mesh) a new cage playing ``positions`` (N, k, 3) with ``faces``, in the
    old cage's place and collection; the old cage is deleted."""
    old = _cage(deform_modifier(obj))
    anim = animcollage.MeshAnimation(faces, positions, name=old.name)
    cage = scene_io.animation_to_object(anim, old.users_collection[0], old.name, obj["animcollage_frame_start"])
    cage.matrix_world, cage.display_type = old.matrix_world.copy(), old.display_type
    for _, modifier in _targets(obj):
        _set_cage(modifier, cage)
    remove_objects([old])
    cage.name = cage.data.name = f"{obj.name}_cage"


def _mesh_deform_fallbacks(obj):
    """Changes to a MeshDeform part that may let it bind, each yielding what it did: a finer precision, up to the
    highest, then a coarser cage (the convex hull of its cage) at the part's own precision."""
    modifiers = [modifier for _, modifier in _targets(obj)]
    first = modifiers[0].precision
    for precision in range(first + 1, animcollage.settings.OPTIONS["precision"].metadata["high"] + 1):
        for modifier in modifiers:
            modifier.precision = precision
        yield f"bound at precision {precision}"
    frames = scene_io.played_frames(_cage(modifiers[0]))
    faces, vertices = animcollage.animate.cage.hull_cage(frames, obj["animcollage_reference_frame"])
    _new_cage(obj, faces, frames[:, vertices])
    for modifier in modifiers:
        modifier.precision = first
    yield "bound to a coarser cage (the convex hull of its cage)"


SLIVER = 1e-6
"""A cell triangle whose area is below this share of its longest side squared is degenerate to Surface Deform."""


def _surface_deform_fallbacks(obj):
    """Changes to a Surface Deform part that may let it bind, each yielding what it did: its cell without its
    degenerate triangles (:data:`SLIVER`), then a remeshed copy of the cell."""
    cage = _cage(deform_modifier(obj))
    frames, reference = scene_io.played_frames(cage), obj["animcollage_reference_frame"]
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
    cage = _cage(modifier)
    binding = "cage" if modifier.type == 'MESH_DEFORM' else "surface"
    into_cage = np.array(cage.matrix_world.inverted() @ obj.matrix_world)  # the part's coordinates into the cage's
    frames = animcollage.animate.collage.follow(scene_io.vertex_positions(obj.data, into_cage),
                                        scene_io.loop_triangles(cage.data), scene_io.played_frames(cage),
                                        obj["animcollage_reference_frame"], binding)
    back = np.linalg.inv(into_cage)
    light = viewport_mesh(obj)
    for name in (VIEWPORT_MESH, modifier.name):
        if name in obj.modifiers:
            obj.modifiers.remove(obj.modifiers[name])
    remove_objects([o for o in (light, cage) if o is not None])
    scene_io.play_frames(obj, frames @ back[:3, :3].T + back[:3, 3], obj["animcollage_frame_start"])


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
    """The geometry-nodes group :data:`VIEWPORT_MESH` (made once): its geometry is that of its input "Object"
    as evaluated, placed relative to the modified object."""
    group = owned(bpy.data.node_groups, "viewport")
    if group is None:
        group = bpy.data.node_groups.new(VIEWPORT_MESH, 'GeometryNodeTree')
        group[OWNER] = "viewport"
        group.interface.new_socket("Object", in_out='INPUT', socket_type='NodeSocketObject')
        group.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
        given, info, output = (group.nodes.new(kind) for kind in
                               ("NodeGroupInput", "GeometryNodeObjectInfo", "NodeGroupOutput"))
        info.transform_space = 'RELATIVE'
        group.links.new(given.outputs["Object"], info.inputs["Object"])
        group.links.new(info.outputs["Geometry"], output.inputs["Geometry"])
    return group


def _viewport_copy(obj, budget, collection):
    """A copy of part ``obj`` (its mesh and looks) decimated by edge collapse to about ``budget`` vertices, in
    ``collection``, as a child of ``obj`` in its place."""
    light = bpy.data.objects.new(f"{obj.name}_viewport", obj.data.copy())
    light.data.name = light.name
    collection.objects.link(light)
    light.parent = obj  # it follows the part when the artist moves it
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
    only, its modifier :data:`VIEWPORT_MESH` (after it) in the viewport only."""
    modifier = obj.modifiers.new(VIEWPORT_MESH, 'NODES')
    modifier.node_group = _viewport_group()
    compat.set_modifier_input(modifier, "Object", light)
    modifier.show_render = False
    deform_modifier(obj).show_viewport = False


@contextlib.contextmanager
def whole_in_viewport(parts):
    """Meanwhile the viewport evaluates ``parts`` as renders do: whole shapes, not viewport meshes (for readers of
    the viewport's evaluated meshes, such as the POV-Ray export)."""
    light = [obj for obj in parts if VIEWPORT_MESH in obj.modifiers]

    def show(whole):
        for obj in light:
            deform_modifier(obj).show_viewport, obj.modifiers[VIEWPORT_MESH].show_viewport = whole, not whole

    show(True)
    try:
        yield
    finally:
        show(False)


def add_part(part, shape, root, cages, precision: int = DEFAULT_PRECISION, matrix=None, frame_start: int = 1,
             viewport_vertices: int = VIEWPORT_VERTICES):
    """The objects of one part, named ``<cell>_<shape>``: returns its shape object (in ``root``), not yet bound.

    The shape object holds ``part.vertices`` (the shape at its reference frame), the looks of ``shape``
    (:func:`materials.assign`) and custom properties ``animcollage_cell``, ``animcollage_shape``,
    ``animcollage_reference_frame`` (0-based in the animation), ``animcollage_frame_start`` and
    :data:`BOUNDS`; its modifier of :data:`DEFORMS` for ``part.binding`` targets the new cage object
    ``<name>_cage`` (in ``cages``; for a "surface" binding, the cell), which
    plays ``part.cage_positions`` on scene frames ``frame_start`` … ``frame_start + N - 1``.
    ``matrix`` (4, 4), optional, is the world matrix of both. A shape of more than
    ``viewport_vertices`` vertices gets a viewport mesh ``<name>_viewport`` (in ``cages``) of about
    that many (:func:`_viewport_copy`), which the viewport shows instead (:func:`_show_in_viewport`).
    """
    name = f"{part.cell:02d}_{part.shape}"
    cage = scene_io.animation_to_object(
        animcollage.MeshAnimation(part.cage_faces, part.cage_positions, name=f"{name}_cage"), cages, f"{name}_cage",
        frame_start)
    cage.display_type = 'WIRE'
    obj = scene_io.mesh_object(part.vertices, part.faces, root, name)
    if matrix is not None:
        cage.matrix_world = obj.matrix_world = Matrix(np.asarray(matrix).tolist())
    materials.assign(obj, shape)
    light = _viewport_copy(obj, viewport_vertices, cages) if len(part.vertices) > viewport_vertices else None
    obj["animcollage_cell"] = part.cell
    obj["animcollage_shape"] = part.shape
    obj["animcollage_reference_frame"] = part.reference_frame
    obj["animcollage_frame_start"] = frame_start
    obj[BOUNDS] = part.bounds().ravel().tolist()
    if part.iou is not None:
        obj["animcollage_iou"] = [float(v) for v in part.iou]  # IoU with its cell at every frame
    modifier_name, kind, _ = DEFORMS[part.binding]
    for target in filter(None, (obj, light)):
        modifier = target.modifiers.new(modifier_name, kind)
        if kind == 'MESH_DEFORM':
            modifier.object, modifier.precision = cage, precision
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
            return obj["animcollage_frame_start"] + obj["animcollage_reference_frame"]

        ordered = sorted(objects, key=bind_frame)
        for done, obj in enumerate(ordered):
            if scene.frame_current != bind_frame(obj):
                scene.frame_set(bind_frame(obj))
            bind(obj)
            yield (done + 1) / len(ordered)
    finally:
        scene.frame_set(frame)


def iter_bake(scene, collage, shapes, precision: int = DEFAULT_PRECISION, matrix=None,
              viewport_vertices: int = VIEWPORT_VERTICES, source=None):
    """:func:`bake_collage` as a generator yielding the fraction of parts bound; see there."""
    low, high = (animcollage.settings.OPTIONS["precision"].metadata[k] for k in ("low", "high"))
    if not low <= precision <= high:
        raise animcollage.InputError(f"MeshDeform precision must be {low}..{high}, got {precision}")
    remove_collage(scene, source)
    name = "Collage" if source is None else f"{source.name} Collage"
    root = new_collection(name, COLLAGE, scene.collection)
    if source is not None:
        root[SOURCE] = source
    cages = new_collection(f"{name} Cages", CAGES, root)
    cages.hide_render = True
    start = scene.frame_start  # the animation's first frame, as it was read from the scene
    scene.frame_end = start + collage.parts[0].cage_positions.shape[0] - 1
    objects = [add_part(part, shapes[part.shape], root, cages, precision, matrix, start, viewport_vertices)
               for part in collage.parts]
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
    return collage_of(scene, source)


def collage_parts(scene, source=None):
    """The render-visible part objects of the collage of ``source`` in ``scene`` (:func:`collage_root`); InputError
    when there are none."""
    root = collage_root(scene, source)
    parts = [o for o in root.objects if o.type == 'MESH' and not o.hide_render] if root else []
    if not parts:
        raise animcollage.InputError(f"scene {scene.name!r} has no collage parts: bake a collage first")
    return parts


BOUNDS = "animcollage_bounds"
"""Custom property of a part object: its vertices' bounding box at every frame, (N, 2, 3) in its own
coordinates, flattened (what :func:`collage_points` frames the collage by)."""


def collage_points(scene, source=None):
    """(N, 8 P, 3) float: the corners of each of the P parts' bounding boxes at each of the N frames, world space.

    The boxes are those :func:`add_part` stored (:data:`BOUNDS`) on the parts of the collage of
    ``source`` (:func:`collage_root`), through each part's world matrix, so they bound what the
    collage shows (for framing it). Raises InputError when there is no such collage.
    """
    root = collage_root(scene, source)
    parts = [o for o in root.objects if BOUNDS in o] if root is not None else []
    if not parts:
        raise animcollage.InputError(f"scene {scene.name!r} has no baked collage: bake it first")
    corners = []
    for obj in parts:
        lo, hi = np.moveaxis(np.array(obj[BOUNDS].to_list()).reshape(-1, 2, 3), 1, 0)
        box = np.stack([np.where([i & 1, i & 2, i & 4], hi, lo) for i in range(8)], axis=1)  # (N, 8, 3)
        matrix = np.array(obj.matrix_world, float)
        corners.append(box @ matrix[:3, :3].T + matrix[:3, 3])
    return np.concatenate(corners, axis=1)


def save_blend(path, copy: bool = False):
    """Save the open file as ``path`` atomically (``copy``: keep the open file's own path)."""
    with animcollage.io.atomic_output(path) as tmp:
        tmp.unlink()  # Blender would keep an existing file as a .blend1 backup
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), check_existing=False, copy=copy, compress=True)


Y_UP = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], float)
"""Turns Y-up data (OBJ files, the horse, the demo creature) Z-up, as Blender's OBJ importer does."""


def bake_to_blend(anim, collage, shapes, path, precision: int = DEFAULT_PRECISION,
                  viewport_vertices: int = VIEWPORT_VERTICES, y_up: bool = True, render_png=None,
                  render_frame: int = 1, render_folder=None, pov_folder=None, alembic=None, usd=None, progress=None):
    """Write a new .blend holding the collage and the input animation; optionally render and export it.

    The file starts from an empty scene: the input plays as a shape-keyed object (collection
    "Source Animation", hidden in renders and the viewport) in its original size and place,
    beside its baked collage ("<input> Collage"). The frame range is the input's, ``anim.frame_start`` … ``frame_start + N - 1``,
    at its fps. With ``y_up`` every
    object is turned so that the data's +Y is Blender's +Z. A camera and lights frame the
    collage on every frame (:func:`render.frame_subject`), and the scene is saved ready to
    render (:func:`render.ready_to_render`). Every file is written atomically.

    Parameters
    ----------
    anim : MeshAnimation
    collage : animcollage.animate.collage.Collage
    shapes : dict[str, animcollage.library.model.Shape]
    path : str or Path
        The .blend to write.
    precision : int
        MeshDeform precision.
    viewport_vertices : int
        The viewport's vertex budget of a part (see :func:`bake_collage`).
    y_up : bool
    render_png : str or Path, optional
        Render ``render_frame`` (1-based in the animation: scene frame ``frame_start + render_frame - 1``)
        with Cycles to this PNG.
    render_folder : str or Path, optional
        Render every frame with Cycles to ``frame_0001.png`` … in this folder.
    pov_folder : str or Path, optional
        Export every frame as a POV-Ray scene, with ``collage.ini`` to render them.
    alembic, usd : str or Path, optional
        Export the collage's parts, deformed on every frame, to this ``.abc`` / ``.usd(c|a)``
        (:func:`collage_export.export_collage`).
    progress : callable(stage: str, fraction: float), optional
        Told ``"bake"`` (the fraction of parts bound), then ``"render"``, ``"pov"``, ``"alembic"``, ``"usd"`` as each starts.
    """
    report = progress or (lambda stage, fraction: None)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = max(1, round(anim.fps)), max(1, round(anim.fps)) / anim.fps
    scene.frame_start = anim.frame_start
    matrix = Y_UP if y_up else np.eye(4)
    inputs = bpy.data.collections.new("Source Animation")
    scene.collection.children.link(inputs)
    obj = scene_io.animation_to_object(anim, inputs, anim.name, anim.frame_start)
    obj.matrix_world = Matrix(matrix.tolist())
    inputs.hide_render = True
    bake_collage(scene, collage, shapes, precision=precision, matrix=matrix, viewport_vertices=viewport_vertices,
                 progress=lambda fraction: report("bake", fraction), source=obj)
    for layer in scene.view_layers:  # shown with its eye icon, to compare with the collage
        layer.layer_collection.children[inputs.name].hide_viewport = True
    render.frame_subject(scene, collage_points(scene, obj))
    render.ready_to_render(scene, path)
    frame = anim.frame_start + render_frame - 1
    scene.frame_set(frame)
    save_blend(path)
    if render_png is not None:
        report("render", 0.0)
        with animcollage.io.atomic_output(render_png) as tmp:
            render.render_still(scene, tmp, frame)
    if render_folder is not None:
        report("render", 0.0)
        render.render_animation(scene, render_folder)
    if pov_folder is not None:
        from .pov_export import export_pov

        report("pov", 0.0)
        export_pov(scene, pov_folder, source=obj)
    for stage, out in (("alembic", alembic), ("usd", usd)):
        if out is not None:
            from .collage_export import export_collage

            report(stage, 0.0)
            export_collage(scene, out, obj)
