"""POV-Ray export of a baked collage: one scene per frame from the evaluated meshes, plus an animation .ini.

File > Export > Animation Collage (POV-Ray). The writing itself is :mod:`animcollage.output.pov`;
this module reads Blender's evaluated parts (MeshDeform applied, corner normals, the
``shape_co`` pattern coordinates), its camera, lights and world colour.
"""

from pathlib import Path

import bpy
import numpy as np
from bpy.props import IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from . import materials, names, scene_io
from .. import animcollage
from .collages import collage_parts, whole_in_viewport
from .needs import Needs

SCENES = "frame_####.pov"
"""File names of the per-frame scenes, ``#`` standing for the zero-padded frame number."""


def _image_file(image, folder):
    """The PNG of a Blender image in ``folder`` (written once, named after the image); its file name."""
    from PIL import Image

    name = f"{bpy.path.clean_name(image.name)}.png"
    if not (Path(folder) / name).is_file():
        with animcollage.io.atomic_output(Path(folder) / name) as tmp:
            Image.fromarray(materials.image_pixels(image)).save(tmp, format="PNG")
    return name


def _part(obj, depsgraph, folder):
    """The evaluated mesh of one part in world space (its image map in ``folder``).

    Returns
    -------
    mesh : animcollage.output.pov.PovMesh
        Vertices split where the shading normals are (:func:`animcollage.output.pov.split_corners`).
    index : (n,) int
        The mesh vertex each POV-Ray vertex copies (the same on every frame: MeshDeform keeps the topology).
    """
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        world = scene_io.vertex_positions(mesh, evaluated.matrix_world)
        loops = np.empty(3 * len(mesh.loop_triangles), np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        corner_vertex = np.empty(len(mesh.loops), np.int32)
        mesh.loops.foreach_get("vertex_index", corner_vertex)
        corner_normals = np.empty(3 * len(mesh.loops), np.float32)
        mesh.corner_normals.foreach_get("vector", corner_normals)
        shape_co = None
        if names.SHAPE_COORDINATES in mesh.attributes:
            shape_co = np.empty(3 * len(mesh.vertices), np.float32)
            mesh.attributes[names.SHAPE_COORDINATES].data.foreach_get("vector", shape_co)
            shape_co = shape_co.reshape(-1, 3)
        first = mesh.materials[0] if len(mesh.materials) else None
        material = materials.library_material_of(first)
        image, uv = materials.image_of(first), None
        if image is not None and mesh.uv_layers.active is not None:
            uv = np.empty(2 * len(mesh.loops), np.float32)
            mesh.uv_layers.active.data.foreach_get("uv", uv)
            uv = uv.reshape(-1, 2)[loops].reshape(-1, 3, 2)
            image = _image_file(image, folder)
        matrix = np.array(evaluated.matrix_world, float)
    finally:
        evaluated.to_mesh_clear()
    index, normals, faces = animcollage.output.pov.split_corners(corner_vertex[loops].reshape(-1, 3),
                                                          corner_normals.reshape(-1, 3)[loops].reshape(-1, 3, 3))
    vertices = world[index]
    normals = normals @ np.linalg.inv(matrix[:3, :3])  # normals transform by the inverse transpose
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return animcollage.output.pov.PovMesh(obj.name, vertices, faces, normals, material,
                                   None if shape_co is None else shape_co[index], uv,
                                   image if uv is not None else None), index


def _camera(scene, depsgraph):
    camera = scene.camera
    if camera is None or camera.type != 'CAMERA':
        raise animcollage.InputError(f"scene {scene.name!r} has no camera to export")
    if camera.data.type != 'PERSP':
        raise animcollage.InputError(f"camera {camera.name!r}: only perspective cameras are exported")
    width, height = _size(scene)
    projection = np.array(camera.calc_matrix_camera(depsgraph, x=width, y=height))
    matrix = np.array(camera.matrix_world, float)
    return {"location": matrix[:3, 3], "look_at": matrix[:3, 3] - matrix[:3, 2], "up": matrix[:3, 1],
            "angle_deg": float(np.degrees(2 * np.arctan(1 / projection[0, 0]))),
            "aspect": float(projection[1, 1] / projection[0, 0])}


def _lights(scene):
    lights = []
    for obj in scene.objects:
        if obj.type != 'LIGHT' or obj.hide_render:
            continue
        matrix = np.array(obj.matrix_world, float)
        lights.append({"location": matrix[:3, 3], "color": tuple(obj.data.color), "energy": obj.data.energy,
                       "direction": -matrix[:3, 2] if obj.data.type == 'SUN' else None})
    return lights


def _background(scene):
    world = scene.world
    if world is None:
        return (0.0, 0.0, 0.0)
    node = world.node_tree.nodes.get("Background") if world.node_tree else None
    if node is not None and node.type == 'BACKGROUND':
        return tuple(np.array(node.inputs["Color"].default_value[:3]) * node.inputs["Strength"].default_value)
    return tuple(world.color)


def _size(scene):
    percent = scene.render.resolution_percentage / 100
    return max(1, round(scene.render.resolution_x * percent)), max(1, round(scene.render.resolution_y * percent))


def export_pov(scene, folder, frames=None, name: str = "collage", source=None):
    """Write the baked collage of ``source`` in ``scene`` as POV-Ray 3.7 scenes, one per frame, and ``NAME.ini``.

    Each ``frame_NNNN.pov`` holds every render-visible part of the collage (:func:`collages.collage_root`) as a
    ``mesh2`` (its evaluated mesh as renders see it, the whole shape, with Blender's shading
    normals and the colours of its first material: library texture, or an image map written
    beside as PNG through its UV map), the
    scene camera (perspective; lens shift is ignored) and the render-visible lights. The parts are
    written compactly: faces and UVs once per part in ``part_<name>.inc``, the vertex positions
    per frame; POV-Ray computes the normals (see :mod:`animcollage.output.pov`). Render
    all frames with ``cd FOLDER && povray NAME.ini``, one with ``povray frame_0001.pov``.

    Parameters
    ----------
    scene : bpy.types.Scene
    folder : str or Path
        Created if missing.
    frames : sequence of int, optional
        Consecutive scene frames; the scene's frame range by default.
    name : str
        Stem of the .ini (and of its driver .pov and of the rendered images).
    source : bpy.types.Object, optional
        Whose collage; by default the scene's only one.

    Returns
    -------
    Path
        The .ini written. The scene's current frame is kept.
    """
    parts = collage_parts(scene, source)
    frames = list(range(scene.frame_start, scene.frame_end + 1) if frames is None else frames)
    _camera(scene, scene_io._depsgraph(scene, parts[0])[1])  # a missing or orthographic camera fails first
    ini = Path(folder) / f"{name}.ini"
    animcollage.output.pov.write_pov_ini(ini, SCENES, frames, *_size(scene))  # checks the frames
    current = scene.frame_current
    first, includes = None, []
    with whole_in_viewport(parts):  # the shapes as renders show them
        try:
            for frame in frames:
                scene.frame_set(frame)
                _, depsgraph = scene_io._depsgraph(scene, parts[0])
                if first is None:
                    first = [_part(obj, depsgraph, ini.parent) for obj in parts]
                    for mesh, _ in first:
                        includes.append(f"part_{bpy.path.clean_name(mesh.name)}.inc")
                        animcollage.output.pov.write_pov_include(ini.parent / includes[-1], mesh)
                meshes = [mesh._replace(vertices=scene_io.evaluated_mesh(obj, depsgraph)[0][index])
                          for obj, (mesh, index) in zip(parts, first)]
                animcollage.output.pov.write_pov_scene(ini.parent / SCENES.replace("####", f"{frame:04d}"), meshes,
                                                _camera(scene, depsgraph), _lights(scene), _background(scene), includes)
        finally:
            scene.frame_set(current)
    return ini


class ANIMCOLLAGE_OT_export_pov(bpy.types.Operator, Needs, ExportHelper):
    """Export the baked collage as POV-Ray scenes, one per frame, and an .ini that renders the animation"""

    bl_idname = "animcollage.export_pov"
    bl_label = "Export Collage to POV-Ray"
    needs = ("idle", "collage")

    filename_ext = ".ini"
    filter_glob: StringProperty(default="*.ini", options={'HIDDEN'})
    frame_start: IntProperty(name="Start", default=0, min=0,
                             description="First frame to export (0: the scene's start)")
    frame_end: IntProperty(name="End", default=0, min=0, description="Last frame to export (0: the scene's end)")

    def execute(self, context):
        scene = context.scene
        path = Path(bpy.path.abspath(self.filepath))
        start = self.frame_start or scene.frame_start
        end = self.frame_end or scene.frame_end
        if end < start:
            self.report({'ERROR'}, f"frame range {start}..{end} is empty")
            return {'CANCELLED'}
        try:
            ini = export_pov(scene, path.parent, range(start, end + 1), name=path.stem,
                             source=scene.animcollage.source)
        except (animcollage.InputError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"{ini}: {end - start + 1} frames; render with: cd {ini.parent} && povray {ini.name}")
        return {'FINISHED'}


def menu_func_export(self, context):
    self.layout.operator(ANIMCOLLAGE_OT_export_pov.bl_idname, text="Animation Collage (POV-Ray .ini/.pov)")
