"""Mesh animations in and out of a Blender scene, as :class:`animcollage.MeshAnimation`.

Reading goes through the evaluated depsgraph, so it sees whatever moves a mesh: shape keys,
MeshCache (MDD/PC2), MeshSequenceCache (Alembic), armatures, any modifier stack and object
transforms. Writing makes one absolute shape key per frame. Bulk data moves with ``foreach_get`` and
``foreach_set``; there is no per-vertex Python loop.
"""

import contextlib
import os
import sys
from pathlib import Path

import bpy
import numpy as np

from .. import animcollage
from . import compat


def _depsgraph(context_or_scene, obj):
    """(scene, depsgraph) for a Context, or for a Scene (its active view layer if it is the context's)."""
    if isinstance(context_or_scene, bpy.types.Scene):
        scene = context_or_scene
        layer = bpy.context.view_layer if bpy.context.scene == scene else scene.view_layers[0]
        layer.update()  # objects linked since the last update join the layer
        if obj.name not in layer.objects:
            raise animcollage.InputError(
                f"object {obj.name!r} is not in view layer {layer.name!r} of scene {scene.name!r}")
        return scene, layer.depsgraph
    return context_or_scene.scene, context_or_scene.evaluated_depsgraph_get()


def vertex_positions(mesh, matrix_world=None) -> np.ndarray:
    """(V, 3) float: the vertices of a ``bpy.types.Mesh``, through ``matrix_world`` (4x4) when given."""
    co = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", co)
    if matrix_world is None:
        return co.reshape(-1, 3)
    matrix = np.array(matrix_world, dtype=np.float64)
    return co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]


def loop_triangles(mesh) -> np.ndarray:
    """(T, 3) int32: the loop triangles of a ``bpy.types.Mesh`` (computed if not yet)."""
    mesh.calc_loop_triangles()
    tris = np.empty(3 * len(mesh.loop_triangles), np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    return tris.reshape(-1, 3)


def evaluated_mesh(obj, depsgraph):
    """The evaluated surface of a mesh object now, in world space.

    Returns
    -------
    vertices : (V, 3) float
        Scene units, world space.
    triangles : (T, 3) int
        The loop triangles.
    """
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        return vertex_positions(mesh, evaluated.matrix_world), loop_triangles(mesh)
    finally:
        evaluated.to_mesh_clear()


def read_object_animation(context_or_scene, obj, frame_start=None, frame_end=None):
    """The evaluated geometry of a mesh object over a frame range, in world space.

    Parameters
    ----------
    context_or_scene : bpy.types.Context or bpy.types.Scene
        Where to evaluate ``obj``.
    obj : bpy.types.Object
        A mesh object; shape keys, modifiers, constraints and drivers are applied.
    frame_start, frame_end : int, optional
        Inclusive frame range; the scene's range by default.

    Returns
    -------
    MeshAnimation
        faces (T, 3): the loop triangles of the first frame; positions (N, V, 3) float64 in scene
        units, N = frame_end - frame_start + 1; named after the object, fps of the scene.

    Raises
    ------
    InputError
        ``obj`` is not a mesh, the range has fewer than 2 frames, or the vertex or face count
        changes between frames. The scene's current frame is restored in every case.
    """
    steps = read_steps(context_or_scene, obj, frame_start, frame_end)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def read_steps(context_or_scene, obj, frame_start=None, frame_end=None):
    """:func:`read_object_animation` frame by frame: a generator yielding the fraction of frames read, returning
    the animation (``anim = yield from read_steps(…)``). Closing it early restores the current frame too."""
    if obj.type != 'MESH':
        raise animcollage.InputError(f"object {obj.name!r} is not a mesh (type {obj.type})")
    scene, depsgraph = _depsgraph(context_or_scene, obj)
    start = scene.frame_start if frame_start is None else int(frame_start)
    end = scene.frame_end if frame_end is None else int(frame_end)
    if end <= start:
        raise animcollage.InputError(f"{obj.name}: frame range {start}..{end} has fewer than 2 frames")
    frame, subframe = scene.frame_current, scene.frame_subframe
    positions, faces, counts = None, None, None
    try:
        for i, f in enumerate(range(start, end + 1)):
            scene.frame_set(f)
            evaluated = obj.evaluated_get(depsgraph)
            mesh = evaluated.to_mesh()
            try:
                n = (len(mesh.vertices), len(mesh.polygons))
                if positions is None:
                    counts = n
                    positions = np.empty((end - start + 1, n[0], 3))
                    faces = loop_triangles(mesh)
                elif n != counts:
                    raise animcollage.InputError(
                        f"{obj.name}: frame {f} has {n[0]} vertices and {n[1]} faces, "
                        f"frame {start} has {counts[0]} and {counts[1]}; topology must not change"
                    )
                positions[i] = vertex_positions(mesh, evaluated.matrix_world)
            finally:
                evaluated.to_mesh_clear()
            yield (i + 1) / (end - start + 1)
    finally:
        scene.frame_set(frame, subframe=subframe)
    fps = scene.render.fps / scene.render.fps_base
    return animcollage.MeshAnimation(faces, positions, name=obj.name, fps=fps)


def mesh_object(vertices, faces, collection, name):
    """A new mesh object from arrays, linked to ``collection``.

    Parameters
    ----------
    vertices : (V, 3) float
        Scene units; the object sits at the origin with no transform.
    faces : (T, 3) int
        Triangles with a repeated vertex, and repeated triangles, are dropped
        (Blender's ``Mesh.validate``); all vertices are kept.
    collection : bpy.types.Collection
    name : str
        Name of the object and its mesh (Blender may add a suffix).

    Returns
    -------
    bpy.types.Object
    """
    faces = np.asarray(faces, np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
    mesh.loops.add(3 * len(faces))
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(faces), 3, dtype=np.int32))
    mesh.validate()
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def animation_to_object(anim, collection, name, frame_start: int = 1):
    """A new mesh object that plays ``anim`` over N frames (:func:`play_frames`), linked to ``collection``.

    Parameters
    ----------
    anim : MeshAnimation
        faces (T, 3), positions (N, V, 3) in scene units.
    collection : bpy.types.Collection
        Where the object is linked.
    name : str
        Name of the new object and mesh (Blender may add a suffix).
    frame_start : int
        Scene frame that shows the animation's first frame.

    Returns
    -------
    bpy.types.Object
        Its mesh (made by :func:`mesh_object`) is frame 0.
    """
    obj = mesh_object(anim.positions[0], anim.faces, collection, name)
    play_frames(obj, anim.positions, frame_start)
    return obj


def play_frames(obj, positions, frame_start: int = 1):
    """Make mesh object ``obj`` play ``positions`` (N, V, 3) (its own coordinates) with one absolute shape key per frame.

    Key ``frame_<i>`` (i = 1..N, the first the reference key) holds frame i-1. The keys are absolute
    (``use_relative`` off, linear interpolation) and one F-curve moves the key's evaluation time from
    key to key, reaching key i on scene frame ``frame_start + i - 1``, so playback (and sub-frames)
    interpolate positions linearly between neighbouring frames. A frame change evaluates one F-curve
    and blends two keys, however long the animation (relative keys, one F-curve each, would evaluate
    them all: ``bench/RESULTS.md`` has the rates).
    """
    for i, frame in enumerate(positions):
        block = obj.shape_key_add(name=f"frame_{i + 1:04d}", from_mix=False)
        block.points.foreach_set("co", np.asarray(frame, np.float32).ravel())
        block.interpolation = 'KEY_LINEAR'
    key = obj.data.shape_keys
    key.use_relative = False
    action = bpy.data.actions.new(f"{obj.name}_frames")
    key.animation_data_create().action = action
    curve = compat.fcurve(action, key, "eval_time")
    curve.keyframe_points.add(len(positions))
    times = [(frame_start + i, block.frame) for i, block in enumerate(key.key_blocks)]  # block.frame: its time
    curve.keyframe_points.foreach_set("co", np.ravel(times))
    for point in curve.keyframe_points:
        point.interpolation = 'LINEAR'
    curve.update()


def played_frames(obj) -> np.ndarray:
    """(N, V, 3) float32: the frames mesh object ``obj`` plays by :func:`play_frames`, in its own coordinates."""
    blocks = obj.data.shape_keys.key_blocks
    out = np.empty((len(blocks), len(obj.data.vertices) * 3), np.float32)
    for row, block in zip(out, blocks):
        block.points.foreach_get("co", row)
    return out.reshape(len(blocks), -1, 3)


@contextlib.contextmanager
def _silenced():
    """Blender's readers print to the process's stdout and stderr from C code: send both to /dev/null meanwhile."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


def _import(path):
    """Bring the scene file ``path`` in as the open file's scene: a .blend is opened; FBX, glTF, Alembic and USD
    are imported into an empty scene by Blender's own importers. Nothing is written to ``path``."""
    suffix = path.suffix.lower()
    if suffix == ".blend":
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
        return
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    if suffix == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    elif suffix in (".glb", ".gltf"):
        bpy.ops.import_scene.gltf(filepath=str(path), loglevel=50)  # errors only: logging.CRITICAL
    elif suffix == ".abc":
        bpy.ops.wm.alembic_import(filepath=str(path), set_frame_range=True, as_background_job=False)
    else:
        bpy.ops.wm.usd_import(filepath=str(path), set_frame_range=True)


def _frame_range(scene, path):
    """(start, end): the range of the file's actions for FBX and glTF (their importers keep the empty scene's),
    else the scene's (a .blend's own; Alembic and USD importers set it from the file)."""
    if path.suffix.lower() in (".fbx", ".glb", ".gltf") and bpy.data.actions:
        ranges = np.array([tuple(a.frame_range) for a in bpy.data.actions])
        return int(np.floor(ranges[:, 0].min())), int(np.ceil(ranges[:, 1].max()))
    return scene.frame_start, scene.frame_end


def animated_meshes(scene, objects, frame_start, frame_end):
    """The mesh objects of ``objects`` whose evaluated world-space vertices change over the frame range.

    Every frame is evaluated once (an object found moving is not looked at again); a change of
    the vertex count counts as moving. The scene's current frame is restored.
    """
    depsgraph = _depsgraph(scene, objects[0])[1]
    first, moving = {}, set()
    frame = scene.frame_current
    try:
        for f in range(frame_start, frame_end + 1):
            scene.frame_set(f)
            for obj in objects:
                if obj.name in moving:
                    continue
                evaluated = obj.evaluated_get(depsgraph)
                mesh = evaluated.to_mesh()
                try:
                    now = vertex_positions(mesh, evaluated.matrix_world)
                finally:
                    evaluated.to_mesh_clear()
                before = first.setdefault(obj.name, now)
                if before.shape != now.shape or not np.array_equal(before, now):
                    moving.add(obj.name)
    finally:
        scene.frame_set(frame)
    return [obj for obj in objects if obj.name in moving]


def read_scene_file(path, name=None):
    """The animation of one mesh of a scene file (.blend, .fbx, .glb/.gltf, .abc, .usd/.usdc/.usda), in world space.

    The file is opened or imported (:func:`_import`, Blender's messages silenced; it replaces the
    open file and is never written) and the mesh read with :func:`read_object_animation` over the scene's frame range,
    or for FBX and glTF the range of the imported actions.

    Parameters
    ----------
    path : str or Path
    name : str, optional
        The mesh object to read; by default the only animated mesh of the scene.

    Returns
    -------
    MeshAnimation
        positions (N, V, 3) in scene units (Z-up, world space), ``frame_start`` the range's first frame.

    Raises
    ------
    InputError
        The file cannot be read; ``name`` is no mesh of it or does not move; no mesh moves; or,
        with no ``name``, two or more meshes move (their names are listed).
    """
    path = Path(path)
    if not path.is_file():
        raise animcollage.InputError(f"{path}: no such file")
    try:
        with _silenced():
            _import(path)
    except RuntimeError as e:
        reason = str(e).strip().splitlines()
        raise animcollage.InputError(f"{path}: Blender cannot read it ({reason[-1] if reason else 'no reason given'})") from None
    if not bpy.data.objects:
        raise animcollage.InputError(f"{path}: Blender read no objects from it (not a {path.suffix} scene?)")
    scene = bpy.context.scene
    layer = bpy.context.view_layer
    meshes = sorted((o for o in layer.objects if o.type == 'MESH'), key=lambda o: o.name)
    start, end = _frame_range(scene, path)
    if name is not None:
        chosen = [o for o in meshes if o.name == name]
        if not chosen:
            raise animcollage.InputError(f"{path}: no mesh object named {name!r} "
                                         f"(meshes: {', '.join(o.name for o in meshes) or 'none'})")
        anim = read_object_animation(scene, chosen[0], start, end)  # read once: whether it moves shows in it
        if (anim.positions == anim.positions[0]).all():
            raise animcollage.InputError(f"{path}: mesh {name!r} does not move over frames {start}..{end}")
    else:
        chosen = animated_meshes(scene, meshes, start, end) if meshes else []
        if not chosen:
            raise animcollage.InputError(f"{path}: no animated mesh over frames {start}..{end} "
                                         f"(meshes: {', '.join(o.name for o in meshes) or 'none'})")
        if len(chosen) > 1:
            raise animcollage.InputError(f"{path}: {len(chosen)} animated meshes ({', '.join(o.name for o in chosen)}); "
                                         "choose one with --object NAME")
        anim = read_object_animation(scene, chosen[0], start, end)
    anim.frame_start = start
    return anim
