"""Cycles renders: a camera and three-point light framing the animation when the scene has none."""

import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from .. import animcollage
from . import compat

VIEW = (0.6, -1.0, 0.5)
"""Direction from the framed centre to a new camera for bounds longest along X: from the front (-Y),
30° to the right, a little above. For bounds longest along Y it turns to look at their long side (+X)."""
MARGIN = 0.9
"""Share of the picture's half-width and half-height that the framed bounds may fill."""
WORLD_COLOR = (0.05, 0.05, 0.06)
"""Linear RGB of a new world: the background and a faint ambient light."""


def _look_at(obj, target):
    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat('-Z', 'Y').to_euler()


def _frame_distance(points, forward, right, up, tan_x, tan_y):
    """Distance along ``-forward`` from the centre at which all ``points`` (relative to the centre) are in view."""
    x, y, z = points @ right, points @ up, points @ forward
    return float(np.max(np.maximum(np.abs(x) / tan_x, np.abs(y) / tan_y) - z))


def ensure_camera_and_lights(scene, bounds, collection=None, points=None):
    """Add a camera framing ``bounds`` and a key, fill and rim light, unless the scene has them.

    The camera (50 mm lens) looks along :data:`VIEW` (or its turn) at the box's centre and stands just far
    enough for the box's corners, or ``points`` when given (tighter: a body seldom fills its
    box), to fill at most :data:`MARGIN` of the picture at the scene's current aspect ratio;
    narrower landscape renders show more around them. The lights are suns; a new world
    gets :data:`WORLD_COLOR`. Existing cameras, lights and worlds are left as they are.

    Parameters
    ----------
    scene : bpy.types.Scene
    bounds : (2, 3) float
        Minimum and maximum corner of everything to be seen, scene units (Z up).
    collection : bpy.types.Collection, optional
        Where new objects go (default: the scene's master collection).
    points : (M, 3) float, optional
        A sample of everything to be seen over the animation (e.g. every few vertices of every
        few frames), scene units.
    """
    collection = collection or scene.collection
    lo, hi = np.asarray(bounds, float)
    center, size = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)), 1e-6)
    if scene.camera is None:
        cam = bpy.data.objects.new("Collage Camera", bpy.data.cameras.new("Collage Camera"))
        collection.objects.link(cam)
        cam.data.lens = 50
        render = scene.render
        aspect = (render.resolution_x * render.pixel_aspect_x) / (render.resolution_y * render.pixel_aspect_y)
        tan = math.tan(cam.data.angle / 2) * MARGIN  # the lens angle spans the longer side (sensor fit AUTO)
        tan_x, tan_y = (tan, tan / aspect) if aspect >= 1 else (tan * aspect, tan)
        view = np.asarray(VIEW) if hi[0] - lo[0] >= hi[1] - lo[1] else np.asarray(VIEW)[[1, 0, 2]] * (-1, -1, 1)
        forward = -view / np.linalg.norm(view)
        right = np.cross(forward, (0, 0, 1))
        right /= np.linalg.norm(right)
        if points is None:
            points = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), -1).reshape(-1, 3)
        points = np.asarray(points, float).reshape(-1, 3) - center
        distance = _frame_distance(points, forward, right, np.cross(right, forward), tan_x, tan_y)
        cam.location = Vector(center - forward * distance)
        _look_at(cam, center)
        cam.data.clip_start = max(distance - size, distance * 1e-3) * 0.5
        cam.data.clip_end = (distance + size) * 2
        scene.camera = cam
    if not any(o.type == 'LIGHT' for o in scene.objects):
        for name, offset, energy in (("Key", (1.0, -1.0, 1.2), 3.0), ("Fill", (-1.2, -0.8, 0.5), 1.0),
                                     ("Rim", (0.0, 1.4, 1.0), 2.0)):
            light = bpy.data.lights.new(f"Collage {name}", 'SUN')
            light.energy = energy
            light.angle = math.radians(10)
            obj = bpy.data.objects.new(f"Collage {name}", light)
            collection.objects.link(obj)
            obj.location = Vector(center) + Vector(offset) * size
            _look_at(obj, center)
    if scene.world is None:
        scene.world = bpy.data.worlds.new("Collage World")
        scene.world.color = WORLD_COLOR
        compat.node_tree(scene.world).nodes["Background"].inputs["Color"].default_value = (*WORLD_COLOR, 1.0)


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
        Needs a camera (see :func:`ensure_camera_and_lights`).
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
