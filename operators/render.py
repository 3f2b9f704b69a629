"""Cycles renders: a camera and lights framing the collage on every frame, render settings, stills and animations."""

import hashlib
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from .. import animcollage
from . import compat, names

LIGHTS = (("Key", (1.0, 1.0, 1.2), 3.0), ("Fill", (-1.2, 0.8, 0.5), 1.0), ("Rim", (0.0, -1.4, 1.0), 2.0))
"""Sun lights: name, place (to the camera's right, towards it, up) in sizes of the subject, strength W/m²."""
WORLD_COLOR = (0.05, 0.05, 0.06)
"""Linear RGB of a new world: the background and a faint ambient light."""
SAMPLES = 128
"""Cycles samples per pixel of a saved scene (denoised with OpenImageDenoise)."""


def _aspect(scene):
    render = scene.render
    return (render.resolution_x * render.pixel_aspect_x) / (render.resolution_y * render.pixel_aspect_y)


def _state(camera) -> str:
    """A digest of what the artist may change on a camera: lens, sensor, shift, clipping, orientation, path."""
    data, curves = camera.data, compat.fcurves(camera)
    values = [data.type, data.lens, data.sensor_width, data.sensor_fit, data.shift_x, data.shift_y, data.clip_start,
              data.clip_end, camera.rotation_mode, *camera.rotation_euler, *camera.rotation_quaternion, *camera.scale,
              camera.parent.name if camera.parent else None]
    if not any(c.data_path == "location" for c in curves):
        values += list(camera.location)
    for curve in curves:
        keys = np.empty(2 * len(curve.keyframe_points), np.float32)
        curve.keyframe_points.foreach_get("co", keys)
        values += [curve.data_path, curve.array_index, keys.tobytes().hex()]
    return hashlib.sha1(repr(values).encode()).hexdigest()


def _our_camera(scene):
    """The camera the extension made in ``scene`` (the active one if it is ours), or None."""
    if scene.camera is not None and names.FRAMING in scene.camera:
        return scene.camera
    return next((o for o in scene.objects if o.type == 'CAMERA' and names.FRAMING in o), None)


def frame_subject(scene, points, remake: bool = False, track=None):
    """Make the scene's camera frame ``points`` on every frame (see :func:`animcollage.output.framing.frame_subject`).

    The camera :data:`names.CAMERA` (made if missing, in the scene's master collection) gets the
    shot's lens and orientation and, when it follows the subject, one location key per frame
    from ``scene.frame_start``; it becomes the scene's camera. A scene without lights gets a
    key, fill and rim sun parented to the camera (they travel with it and light what it sees);
    a scene without a world gets one of :data:`WORLD_COLOR`. Unless ``remake``, a scene camera
    the artist made or changed by hand (its :data:`names.FRAMING` digest no longer matches it) is
    kept and nothing changes.

    Parameters
    ----------
    scene : bpy.types.Scene
    points : (N, M, 3) float
        What must be seen at each scene frame ``frame_start + i``, scene units (e.g. :func:`bake.collage_points`).
    remake : bool
        Frame the subject with the extension's camera whatever the scene's camera is.
    track : callable(ID), optional
        Told of every data-block made (an operator's backup).

    Returns
    -------
    bpy.types.Object or None
        The camera framing the subject, None when the artist's camera was kept.
    """
    if not remake and scene.camera is not None and scene.camera.get(names.FRAMING) != _state(scene.camera):
        return None
    points = np.asarray(points, float)
    shot = animcollage.output.framing.frame_subject(points, _aspect(scene), scene.render.fps / scene.render.fps_base)
    track = track or (lambda idblock: None)
    camera = _our_camera(scene)
    if camera is None:
        camera = bpy.data.objects.new(names.CAMERA, bpy.data.cameras.new(names.CAMERA))
        scene.collection.objects.link(camera)
        track(camera)
    old = camera.animation_data.action if camera.animation_data else None
    camera.animation_data_clear()
    if old is not None and old.users == 0:
        bpy.data.actions.remove(old)
    data = camera.data
    data.type, data.sensor_fit, data.lens, data.sensor_width = 'PERSP', 'AUTO', shot.lens, shot.sensor
    data.shift_x = data.shift_y = 0.0
    data.clip_start, data.clip_end = shot.clip
    start = np.eye(4)
    start[:3, :3], start[:3, 3] = shot.rotation, shot.locations[0]
    camera.matrix_world = Matrix(start.tolist())
    if shot.follows:
        action = bpy.data.actions.new(f"{names.CAMERA} Path")
        camera.animation_data_create().action = action
        frames = scene.frame_start + np.arange(len(shot.locations))
        for axis in range(3):
            curve = compat.fcurve(action, camera, "location", axis)
            curve.keyframe_points.add(len(frames))
            curve.keyframe_points.foreach_set("co", np.column_stack([frames, shot.locations[:, axis]])
                                              .astype(np.float32).ravel())
            for point in curve.keyframe_points:
                point.interpolation = 'LINEAR'
            curve.update()
    scene.camera = camera
    if not any(o.type == 'LIGHT' for o in scene.objects):
        size = float(np.linalg.norm(points.max(axis=1) - points.min(axis=1), axis=1).max())
        _add_lights(scene, camera, start, shot.distance, size, track)
    if scene.world is None:
        scene.world = bpy.data.worlds.new("Collage World")
        track(scene.world)
        scene.world.color = WORLD_COLOR
        compat.node_tree(scene.world).nodes["Background"].inputs["Color"].default_value = (*WORLD_COLOR, 1.0)
    camera[names.FRAMING] = _state(camera)
    return camera


def _add_lights(scene, camera, start, distance, size, track):
    """The :data:`LIGHTS` around the framed target of the camera's first frame (matrix ``start``), parented to it."""
    right, back = start[:3, 0], start[:3, 2]
    target = start[:3, 3] - distance * back
    for name, (x, y, z), energy in LIGHTS:
        light = bpy.data.lights.new(f"Collage {name}", 'SUN')
        light.energy, light.angle = energy, np.radians(10)
        obj = bpy.data.objects.new(f"Collage {name}", light)
        scene.collection.objects.link(obj)
        track(obj)
        place = np.eye(4)
        place[:3, 3] = target + (x * right + y * back + z * np.array([0.0, 0.0, 1.0])) * size
        place[:3, :3] = np.array(Vector(target - place[:3, 3]).to_track_quat('-Z', 'Y').to_matrix())
        obj.parent = camera
        obj.matrix_basis = Matrix((np.linalg.inv(start) @ place).tolist())


def picture_coordinates(scene, points, frames=None):
    """Where ``points`` (N, M, 3) at scene ``frames`` (N,) land in the picture of the scene's camera.

    Blender's own camera projection at the scene's resolution, the camera evaluated at each
    frame; returns (N, M, 2): -1..1 from edge to edge across and up (see
    :func:`animcollage.output.framing.fill_and_margin`). ``frames`` defaults to ``frame_start + i``.
    The current frame is kept.
    """
    points = np.asarray(points, float)
    frames = scene.frame_start + np.arange(len(points)) if frames is None else frames
    current, out = scene.frame_current, []
    render = scene.render
    try:
        for frame, frame_points in zip(frames, points):
            scene.frame_set(int(frame))
            depsgraph = bpy.context.evaluated_depsgraph_get()
            camera = scene.camera.evaluated_get(depsgraph)
            projection = np.array(camera.calc_matrix_camera(depsgraph, x=render.resolution_x, y=render.resolution_y,
                                                            scale_x=render.pixel_aspect_x,
                                                            scale_y=render.pixel_aspect_y))
            h = np.column_stack([frame_points, np.ones(len(frame_points))]) @ (
                projection @ np.linalg.inv(np.array(camera.matrix_world))).T
            out.append(h[:, :2] / h[:, 3:])
    finally:
        scene.frame_set(current)
    return np.stack(out)


def render_defaults(scene):
    """The bake's render settings, ``[(struct, attribute, value), …]`` of ``scene``: Cycles on the CPU, :data:`SAMPLES`
    samples denoised with OpenImageDenoise (:func:`ready_to_render`, the panel's first bake)."""
    return [(scene.render, "engine", 'CYCLES'), (scene.cycles, "device", 'CPU'), (scene.cycles, "samples", SAMPLES),
            (scene.cycles, "use_denoising", True), (scene.cycles, "denoiser", 'OPENIMAGEDENOISE')]


def samples_setting(scene):
    """``(struct, property name)`` of the render samples of the scene's engine (Cycles or EEVEE), None for another."""
    engine = scene.render.engine
    if engine == 'CYCLES':
        return scene.cycles, "samples"
    return (scene.eevee, "taa_render_samples") if engine.startswith("BLENDER_EEVEE") else None


def ready_to_render(scene, blend_path):
    """Set ``scene`` to render as saved: :func:`render_defaults`, PNG frames ``<blend stem>_0001.png`` … beside the
    .blend ``blend_path`` (a relative ``//`` output path)."""
    for struct, attribute, value in render_defaults(scene):
        setattr(struct, attribute, value)
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = f"//{Path(blend_path).stem}_"


def _setup(scene, samples, resolution):
    if scene.camera is None:
        raise animcollage.InputError(f"scene {scene.name!r} has no camera to render with")
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'


def _render_frame(scene, path, frame):
    scene.frame_set(frame)
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True, scene=scene.name)


def render_still(scene, path, frame, samples: int = 16, resolution=(640, 400)):
    """Render ``frame`` of ``scene`` with Cycles on the CPU to the PNG ``path``; the current frame is kept.

    Parameters
    ----------
    scene : bpy.types.Scene
        Needs a camera (see :func:`frame_subject`).
    path : str or Path
        The PNG to write (as is: wrap in ``animcollage.io.atomic_output`` for an all-or-nothing file).
    frame : int
        Scene frame number.
    samples : int
        Cycles samples per pixel; no denoising.
    resolution : (int, int)
        Width and height in pixels.
    """
    _setup(scene, samples, resolution)
    current = scene.frame_current
    try:
        _render_frame(scene, path, frame)
    finally:
        scene.frame_set(current)


def render_animation(scene, folder, samples: int = 16, resolution=(640, 400), progress=None):
    """Render the scene's frame range with Cycles on the CPU to ``folder/frame_0001.png`` …

    Frame f is written as ``frame_{f:04d}.png``, each file atomically (a failed render leaves
    the frames done so far and no partial file). The current frame is kept.

    Parameters
    ----------
    scene : bpy.types.Scene
        Needs a camera; renders ``scene.frame_start`` .. ``scene.frame_end``.
    folder : str or Path
        Created if missing.
    samples, resolution
        As for :func:`render_still`.
    progress : callable(fraction: float), optional

    Returns
    -------
    list of Path
        The PNGs written, in frame order.
    """
    _setup(scene, samples, resolution)
    frames = range(scene.frame_start, scene.frame_end + 1)
    current, paths = scene.frame_current, []
    try:
        for i, frame in enumerate(frames):
            path = Path(folder) / f"frame_{frame:04d}.png"
            with animcollage.io.atomic_output(path) as tmp:
                _render_frame(scene, tmp, frame)
            paths.append(path)
            if progress:
                progress((i + 1) / len(frames))
    finally:
        scene.frame_set(current)
    return paths
