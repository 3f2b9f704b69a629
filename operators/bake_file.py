"""A collage baked into a new .blend file: the command line's ``bake`` and the batch's jobs on an input file.

:func:`bake_input` is their one bake path: the input read (:func:`read_input`: a scene file through
Blender's importers, anything else as the core reads it), the pipeline
(:func:`animcollage.cli.run_pipeline`), and :func:`bake_to_blend`, which writes the file with the
input beside its collage, framed and ready to render, and its optional renders and exports.
"""

import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from .. import animcollage
from . import bake, collage_export, collages, names, pov_export, render, scene_io

Y_UP = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], float)
"""Turns Y-up data (OBJ files, the horse, the demo creature) Z-up, as Blender's OBJ importer does."""


def save_blend(path, copy: bool = False):
    """Save the open file as ``path`` atomically (``copy``: keep the open file's own path)."""
    with animcollage.io.atomic_output(path) as tmp:
        tmp.unlink()  # Blender would keep an existing file as a .blend1 backup
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), check_existing=False, copy=copy, compress=True)


def read_input(path, object_name=None, base=None, fps=None):
    """The animation of a bake's input file or folder ``path``, and whether it is Y-up.

    A scene file (:data:`animcollage.io.SCENE_FILES`) is read through Blender's importers
    (:func:`scene_io.read_scene_file`: the mesh ``object_name``, or its only animated mesh) in world
    space, Z-up; anything else as the core reads it (:func:`animcollage.cli.read_input`, with
    ``base`` and ``fps``), Y-up as OBJ files are.
    """
    if Path(path).suffix.lower() in animcollage.io.SCENE_FILES:
        return scene_io.read_scene_file(path, object_name), False
    return animcollage.cli.read_input(str(path), base, fps), True


def bake_input(path, output, settings, object_name=None, base=None, fps=None, z_up=False, segmentation=None,
               assignments=None, render_png=None, render_frame: int = 1, render_folder=None, pov_folder=None,
               alembic=None, usd=None, progress=None):
    """Bake the animation of input ``path`` into the new .blend ``output``; returns the core's Collage, its
    ``timings`` (seconds per stage) with ``bake`` added.

    Parameters
    ----------
    path : str or Path
        The input (:func:`read_input`, with ``object_name``, ``base`` and ``fps``); ``z_up``: a file
        the core reads is Z-up already.
    output : str or Path
        The .blend to write (:func:`bake_to_blend`, with ``render_png``, ``render_frame`` (1-based in
        the animation), ``render_folder``, ``pov_folder``, ``alembic`` and ``usd``).
    settings : animcollage.Settings
        The pipeline's settings, MeshDeform precision and viewport budget included.
    segmentation, assignments, progress
        As :func:`animcollage.cli.run_pipeline` takes them; ``progress`` is told the bake's stages too.

    Raises InputError, before anything is written, when the input cannot be read or ``render_frame``
    is not one of its frames.
    """
    anim, y_up = read_input(path, object_name, base, fps)
    if not 1 <= render_frame <= anim.n_frames:
        raise animcollage.InputError(f"frame {render_frame} to render is outside the animation's frames "
                                     f"1..{anim.n_frames}")
    collage, shapes = animcollage.cli.run_pipeline(anim, settings, segmentation, assignments, progress)
    start = time.perf_counter()
    bake_to_blend(anim, collage, shapes, output, precision=settings.precision,
                  viewport_vertices=settings.viewport_vertices, y_up=y_up and not z_up, render_png=render_png,
                  render_frame=render_frame, render_folder=render_folder, pov_folder=pov_folder, alembic=alembic,
                  usd=usd, progress=progress)
    collage.timings["bake"] = time.perf_counter() - start
    return collage


def bake_to_blend(anim, collage, shapes, path, precision: int = bake.DEFAULT_PRECISION,
                  viewport_vertices: int = bake.VIEWPORT_VERTICES, y_up: bool = True, render_png=None,
                  render_frame: int = 1, render_folder=None, pov_folder=None, alembic=None, usd=None, progress=None):
    """Write a new .blend holding the collage and the input animation; optionally render and export it.

    The file starts from an empty scene: the input plays as a shape-keyed object (collection
    :data:`names.SOURCE_ANIMATION`, hidden in renders and the viewport) in its original size and place,
    beside its baked collage ("<input> Collage"). The frame range is the input's, ``anim.frame_start`` …
    ``frame_start + N - 1``, at its fps. With ``y_up`` every object is turned so that the data's +Y is
    Blender's +Z. A camera and lights frame the collage on every frame (:func:`render.frame_subject`), and
    the scene is saved ready to render (:func:`render.ready_to_render`). Every file is written atomically.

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
        The viewport's vertex budget of a part (see :func:`bake.bake_collage`).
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
    inputs = bpy.data.collections.new(names.SOURCE_ANIMATION)
    scene.collection.children.link(inputs)
    obj = scene_io.animation_to_object(anim, inputs, anim.name, anim.frame_start)
    obj.matrix_world = Matrix(matrix.tolist())
    inputs.hide_render = True
    bake.bake_collage(scene, collage, shapes, precision=precision, matrix=matrix, viewport_vertices=viewport_vertices,
                      progress=lambda fraction: report("bake", fraction), source=obj)
    for layer in scene.view_layers:  # shown with its eye icon, to compare with the collage
        layer.layer_collection.children[inputs.name].hide_viewport = True
    render.frame_subject(scene, collages.collage_points(scene, obj))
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
        report("pov", 0.0)
        pov_export.export_pov(scene, pov_folder, source=obj)
    for stage, out in (("alembic", alembic), ("usd", usd)):
        if out is not None:
            report(stage, 0.0)
            collage_export.export_collage(scene, out, obj)
