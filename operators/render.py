"""Cycles stills: a camera and three-point light framing the animation when the scene has none."""

import math

import bpy
import numpy as np
from mathutils import Vector


def _look_at(obj, target):
    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat('-Z', 'Y').to_euler()


def ensure_camera_and_lights(scene, bounds, collection=None):
    """Add a camera framing ``bounds`` and a key, fill and rim light, unless the scene has them.

    Parameters
    ----------
    scene : bpy.types.Scene
    bounds : (2, 3) float
        Minimum and maximum corner of everything to be seen, scene units (Z up).
    collection : bpy.types.Collection, optional
        Where new objects go (default: the scene's master collection).
    """
    collection = collection or scene.collection
    lo, hi = np.asarray(bounds, float)
    center, size = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    objects = scene.objects
    if scene.camera is None:
        cam = bpy.data.objects.new("Collage Camera", bpy.data.cameras.new("Collage Camera"))
        collection.objects.link(cam)
        cam.data.lens = 50
        # three-quarter view from the front-left, slightly above; distance fits the diagonal in a 50 mm lens
        cam.location = Vector(center) + Vector((1.0, -1.6, 0.6)).normalized() * size * 1.35
        _look_at(cam, center)
        scene.camera = cam
    if not any(o.type == 'LIGHT' for o in objects):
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
    scene.world.color = (0.05, 0.05, 0.06)


def render_still(scene, path, frame, samples: int = 16, resolution=(640, 400)):
    """Render ``frame`` of ``scene`` with Cycles on the CPU to the PNG ``path``; the current frame is kept."""
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = str(path)
    current = scene.frame_current
    scene.frame_set(frame)
    try:
        bpy.ops.render.render(write_still=True, scene=scene.name)
    finally:
        scene.frame_set(current)
