"""File > Import > OBJ Sequence as Shape Keys: a folder of OBJ frames becomes one animated object."""

from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from .. import animcollage
from .scene_io import animation_to_object


class ANIMCOLLAGE_OT_import_obj_sequence(bpy.types.Operator, ImportHelper):
    """Import a folder of OBJ files, one per frame (natural order), as one object with a shape key per frame"""

    bl_idname = "animcollage.import_obj_sequence"
    bl_label = "Import OBJ Sequence"
    bl_options = {'REGISTER', 'UNDO'}

    directory: StringProperty(name="Folder", subtype='DIR_PATH', description="Folder of OBJ frames")
    filter_glob: StringProperty(default="*.obj", options={'HIDDEN'})
    filter_folder: BoolProperty(default=True, options={'HIDDEN'})
    set_frame_range: BoolProperty(
        name="Set Frame Range", default=True,
        description="Make the scene's frame range 1..N, the frames of the sequence",
    )

    def execute(self, context):
        path = Path(bpy.path.abspath(self.directory or self.filepath))
        folder = path if path.is_dir() or not path.suffix else path.parent
        if not folder.is_dir():
            self.report({'ERROR'}, f"{folder}: no such folder")
            return {'CANCELLED'}
        scene = context.scene
        try:
            anim = animcollage.io.read_obj_sequence(folder, fps=scene.render.fps / scene.render.fps_base)
        except (animcollage.InputError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        obj = animation_to_object(anim, context.collection, anim.name)
        if self.set_frame_range:
            scene.frame_start, scene.frame_end = 1, anim.n_frames
        for other in context.selected_objects:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        self.report({'INFO'}, f"{obj.name}: {anim.n_frames} frames, {anim.n_vertices} vertices, "
                              f"{anim.n_faces} triangles")
        return {'FINISHED'}


def menu_func_import(self, context):
    self.layout.operator(ANIMCOLLAGE_OT_import_obj_sequence.bl_idname, text="OBJ Sequence as Shape Keys (.obj)")
