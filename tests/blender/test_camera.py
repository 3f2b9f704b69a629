"""The collage's camera in Blender: the subject framed on every frame (projected, and rendered on three),
followed when it travels, lights with it, and a camera the artist changed kept on re-bake."""

import bpy
import numpy as np
import pytest
import trimesh
from PIL import Image

from bl_ext.dev.animcollage.animcollage.output import framing
from bl_ext.dev.animcollage.animcollage.animate.collage import Collage, Part
from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes
from bl_ext.dev.animcollage.animcollage.errors import InputError
from bl_ext.dev.animcollage.operators import bake, collages, render

SIZE = (64, 48)
FRAMES = 40


def walker_collage(lengths=20.0):
    """Two parts, a body (a barrel 1 long, lying along y) and a leg (a can), walking ``lengths`` body lengths
    along +y over :data:`FRAMES` frames, bobbing; Z-up. Each cage is an icosphere (162 vertices) around its
    shape's centre, 10 % beyond the shape's farthest vertex."""
    shapes = {s.name: s for s in builtin_shapes() if s.name in ("barrel", "can")}
    t = np.arange(FRAMES) / 24
    walk = np.stack([np.zeros_like(t), lengths * t / t[-1], 0.05 * np.sin(4 * np.pi * t)], axis=1)
    lie = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # the barrel's axis along y
    sphere = trimesh.creation.icosphere(subdivisions=2)
    parts = []
    for i, (name, turn, offset, scale) in enumerate((("barrel", lie, (0, 0, 0.6), 1.0),
                                                    ("can", np.eye(3), (0, 0.2, 0.15), 0.3))):
        rest = shapes[name].vertices @ turn.T * scale + offset
        centre = rest.mean(axis=0)
        cage = sphere.vertices * 1.1 * np.linalg.norm(rest - centre, axis=1).max() + centre
        faces = shapes[name].faces.astype(np.int32)
        parts.append(Part(i, name, 0, faces, rest.astype(np.float32), sphere.faces.astype(np.int32),
                          (cage[None] + walk[:, None]).astype(np.float32)))
    return Collage(parts, np.zeros(0, np.int64)), shapes


def part_points(collage):
    """(N, M, 3): every part vertex at every frame."""
    return np.concatenate([p.positions for p in collage.parts], axis=1)


def render_silhouettes(scene, folder, frames):
    """Fill and margin of the rendered silhouette (film transparent, 64×48, 1 sample) at each scene frame."""
    scene.render.film_transparent = True
    out = []
    for frame in frames:
        render.render_still(scene, folder / f"{frame}.png", frame, samples=1, resolution=SIZE)
        out.append(framing.silhouette_fill(np.asarray(Image.open(folder / f"{frame}.png"))[..., 3] > 0))
    return np.array(out)


@pytest.fixture
def walker_scene():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    collage, shapes = walker_collage()
    bake.bake_collage(scene, collage, shapes)
    return scene, collage


@pytest.mark.render
def test_walker_crossing_twenty_body_lengths_is_followed_and_framed_on_every_frame(walker_scene, tmp_path):
    scene, collage = walker_scene
    camera = render.frame_subject(scene, collages.collage_points(scene))
    assert scene.camera == camera and camera.animation_data is not None
    fill, margin = framing.fill_and_margin(render.picture_coordinates(scene, part_points(collage)))
    assert fill.min() >= framing.FILL and margin.min() > 0.05, (fill.min(), margin.min())
    frames = (1, FRAMES // 2, FRAMES)
    rendered = render_silhouettes(scene, tmp_path, frames)
    assert (rendered[:, 0] >= framing.FILL).all() and (rendered[:, 1] > 0).all(), rendered
    np.testing.assert_allclose(rendered[:, 0], fill[[f - 1 for f in frames]], atol=2 / SIZE[1])
    rotations, locations = [], []
    for frame in frames:
        scene.frame_set(frame)
        rotations.append(np.array(camera.matrix_world)[:3, :3])
        locations.append(np.array(camera.matrix_world)[:3, 3])
    np.testing.assert_allclose(rotations[0], rotations[2], atol=1e-6)  # one orientation, one lens: a tracking shot
    assert locations[2][1] - locations[0][1] > 15
    lights = [o for o in scene.objects if o.type == 'LIGHT']
    assert len(lights) == 3 and all(o.parent == camera and o.data.type == 'SUN' for o in lights)


def test_a_camera_the_artist_changed_survives_a_rebake(walker_scene):
    scene, collage = walker_scene
    camera = render.frame_subject(scene, collages.collage_points(scene))
    assert render.frame_subject(scene, collages.collage_points(scene)) == camera  # untouched: framed again
    camera.data.lens = 35.0
    collage, shapes = walker_collage(lengths=5.0)
    bake.bake_collage(scene, collage, shapes)
    assert render.frame_subject(scene, collages.collage_points(scene)) is None and camera.data.lens == 35.0
    assert render.frame_subject(scene, collages.collage_points(scene), remake=True) == camera
    assert camera.data.lens == framing.LENS
    theirs = bpy.data.objects.new("Their Camera", bpy.data.cameras.new("Their Camera"))
    scene.collection.objects.link(theirs)
    scene.camera = theirs
    assert render.frame_subject(scene, collages.collage_points(scene)) is None and scene.camera == theirs
    assert render.frame_subject(scene, collages.collage_points(scene), remake=True) == camera == scene.camera
    assert theirs.name in scene.objects and len([o for o in scene.objects if o.type == 'LIGHT']) == 3


def test_a_scene_without_a_collage_cannot_be_framed():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    with pytest.raises(InputError):
        collages.collage_points(bpy.context.scene)
