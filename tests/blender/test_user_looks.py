"""User shapes keep their looks: a textured OBJ+MTL from a shapes folder, and a User Shapes object's own materials,
in the baked .blend, in its render, in their thumbnails and in the POV-Ray export."""

import bpy
import numpy as np
import pytest
from PIL import Image

from bl_ext.dev.animcollage.animcollage.animate.collage import Collage, Part
from bl_ext.dev.animcollage.animcollage.data.creature import make_creature
from bl_ext.dev.animcollage.animcollage.io import write_npz
from bl_ext.dev.animcollage.animcollage.library.load import load_shapes_dir
from bl_ext.dev.animcollage.operators import bake, collages, compat, materials, names, render, shapes, thumbnails
from bl_ext.dev.animcollage.operators.commands import main
from bl_ext.dev.animcollage.operators.pov_export import export_pov
from test_pov import render_pov
pytestmark = pytest.mark.usefixtures("addon")  # the thumbnails' preview collection


def red_and_blue(rgb):
    """Shares of (M, 3) RGB values that are clearly red and clearly blue."""
    rgb = np.asarray(rgb, float)
    return (rgb[:, 0] > 2 * rgb[:, 2]).mean(), (rgb[:, 2] > 2 * rgb[:, 0]).mean()


def one_part(shape, frames=3):
    """A collage of ``shape`` alone, rising 0.2 a frame, Z-up, its cage the shape grown by 30 %."""
    rise = np.array([0, 0, 0.2])[None, None] * np.arange(frames)[:, None, None]
    faces = shape.faces.astype(np.int32)
    return Collage([Part(0, shape.name, 0, faces, shape.vertices.astype(np.float32), faces,
                         (shape.vertices[None] * 1.3 + rise).astype(np.float32))], np.zeros(0, np.int64))


@pytest.mark.render
def test_textured_obj_keeps_its_image_in_the_blend_its_renders_and_thumbnail(textured_shapes, povray, tmp_path):
    folder, image, _ = textured_shapes
    out = tmp_path / "textured.blend"
    write_npz(tmp_path / "short.npz", make_creature(n_frames=6).animation)
    assert main(["bake", str(tmp_path / "short.npz"), "-k", "6", "--samples", "300", "--shapes-dir", str(folder),
                 "--shapes", "Checker", "-o", str(out), "--quiet"]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    parts = list(collages.collage_root(bpy.context.scene).objects)
    assert parts and all(o[names.SHAPE] == "Checker" for o in parts)
    for obj in parts:
        packed = materials.image_of(obj.material_slots[0].material)
        assert packed is not None and packed.packed_file is not None  # in the .blend, not beside it
        np.testing.assert_array_equal(materials.image_pixels(packed)[..., :3], image)
        assert obj.data.uv_layers.active is not None
        tree = obj.material_slots[0].material.node_tree
        assert tree.nodes["Principled BSDF"].inputs["Base Color"].links[0].from_node.image == packed
    render.render_still(scene, tmp_path / "still.png", 1, samples=4, resolution=(64, 48))
    rgb = np.asarray(Image.open(tmp_path / "still.png").convert("RGB")).reshape(-1, 3)
    red, blue = red_and_blue(rgb)
    assert red > 0.01 and blue > 0.01, (red, blue)  # both colours of the texture show on the collage
    export_pov(scene, tmp_path / "pov", frames=[1])
    assert (tmp_path / "pov" / "AC_Checker.png").is_file()  # the image map beside the scenes
    traced = render_pov(povray, tmp_path / "pov", "frame_0001.pov", (64, 48)).reshape(-1, 3)
    assert min(red_and_blue(traced)) > 0.01, red_and_blue(traced)
    (shape,) = load_shapes_dir(folder)
    picture = np.asarray(Image.open(thumbnails.draw(shape, thumbnails.path(shape, tmp_path))))
    assert min(red_and_blue(picture[picture[..., 3] == 255, :3])) > 0.3


def test_user_shapes_object_keeps_its_own_materials_in_the_bake_and_thumbnail(tmp_path):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    cube.name = "brick"
    for name, color in (("Brick Red", (0.8, 0.05, 0.05, 1)), ("Brick Blue", (0.05, 0.1, 0.8, 1))):
        mat = bpy.data.materials.new(name)
        compat.node_tree(mat).nodes["Principled BSDF"].inputs["Base Color"].default_value = color
        cube.data.materials.append(mat)
    cube.data.polygons.foreach_set("material_index", [0, 1, 0, 1, 0, 1])
    user = bpy.data.collections.new("User Shapes")
    scene.collection.children.link(user)
    user.objects.link(cube)
    scene.collection.objects.unlink(cube)
    scene.animcollage.user_collection = user
    library, problems = shapes.library(scene.animcollage)
    assert problems == []
    (brick,) = [s for s in library if s.name == "brick"]
    assert brick.material_names == ("Brick Red", "Brick Blue") and brick.uv.shape == (12, 3, 2)
    bake.bake_collage(scene, one_part(brick), {brick.name: brick})
    (part,) = collages.collage_root(bpy.context.scene).objects
    assert [m.name for m in part.data.materials] == ["Brick Red", "Brick Blue"]  # the object's own
    slots = np.empty(len(part.data.polygons), np.int32)
    part.data.polygons.foreach_get("material_index", slots)
    np.testing.assert_array_equal(slots, brick.slots)
    assert part.data.uv_layers.active is not None
    picture = np.asarray(Image.open(thumbnails.draw(brick, thumbnails.path(brick, tmp_path))))
    assert min(red_and_blue(picture[picture[..., 3] == 255, :3])) > 0.2
