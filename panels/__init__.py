"""The extension's user interface: the "Collage" tab of the 3D View sidebar (N panel).

Panels only lay out operators (from ``operators``) and properties; they hold no logic.
"""

import bpy


class ANIMCOLLAGE_PT_main(bpy.types.Panel):
    bl_label = "Animation Collage"
    bl_idname = "ANIMCOLLAGE_PT_main"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Collage"

    def draw(self, context):
        layout = self.layout
        layout.operator("animcollage.import_obj_sequence", icon='IMPORT')
        obj = context.active_object
        if obj is not None and obj.type == 'MESH':
            mesh = obj.data
            keys = mesh.shape_keys.key_blocks if mesh.shape_keys else ()
            layout.label(text=f"{obj.name}: {len(mesh.vertices)} vertices, {max(len(keys) - 1, 0)} shape keys")


classes = (ANIMCOLLAGE_PT_main,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
