"""Cycles renders of a baked collage: library materials and patterns, stills and animations (the camera: test_camera.py).

Pictures are tiny (96×64, a few samples, CPU) and checked against where the parts project.
"""

import bpy
import numpy as np
import pytest
from PIL import Image

from bl_ext.dev.animcollage.animcollage.library.model import PATTERNS
from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes
from bl_ext.dev.animcollage.operators import bake_file, materials, render, scene_io

SIZE = (96, 64)


def project(scene, points):
    """(M, 2) pixel (column, row) of scene points (M, 3) in the picture of the scene's camera, rows from the top."""
    bpy.context.view_layer.update()
    width, height = scene.render.resolution_x, scene.render.resolution_y
    projection = np.array(scene.camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=width, y=height))
    view = np.array(scene.camera.matrix_world.inverted())
    h = np.column_stack([points, np.ones(len(points))]) @ (projection @ view).T
    ndc = h[:, :2] / h[:, 3:]
    return np.column_stack([(ndc[:, 0] + 1) / 2 * width, (1 - ndc[:, 1]) / 2 * height])


def masks(scene, point_sets, shape=SIZE[::-1]):
    """One boolean (H, W) mask per (M, 3) point set: the pixels its points project into."""
    out = []
    for points in point_sets:
        pixels = np.floor(project(scene, points)).astype(int)
        inside = (pixels >= 0).all(1) & (pixels[:, 0] < shape[1]) & (pixels[:, 1] < shape[0])
        mask = np.zeros(shape, bool)
        mask[pixels[inside, 1], pixels[inside, 0]] = True
        out.append(mask)
    return out


def part_masks(scene, collage, frame):
    """The masks of the parts of a collage baked Z-up (``bake_file.Y_UP``), at 0-based ``frame``."""
    return masks(scene, [part.positions[frame] @ bake_file.Y_UP[:3, :3].T for part in collage.parts])


def grow(mask, steps=2):
    """``mask`` dilated by ``steps`` pixels along rows and columns."""
    out = mask.copy()
    for axis in (0, 1):
        for step in range(-steps, steps + 1):
            out |= np.roll(mask, step, axis=axis)
    return out


def read_png(path):
    """(H, W, 3) float RGB in 0..1."""
    return np.asarray(Image.open(path).convert("RGB"), float) / 255


def check_picture(image, part_masks):
    """The parts show where they project, the rest is background; returns each part's median colour (P, 3)."""
    grown = grow(np.any(part_masks, axis=0))  # the background lies two pixels or more from any part
    background = np.median(image[~grown], axis=0)
    assert np.abs(image[~grown] - background).max(axis=1).mean() < 0.01, "background is not uniform"
    differs = np.abs(image - background).max(axis=2) > 0.06
    inner = [m & ~grow(~m, 1) for m in part_masks]  # silhouette pixels may be mostly background
    assert min(differs[m].mean() for m in inner) > 0.9, "parts are missing where they project"
    assert differs[~grown].mean() < 0.01, "something is drawn where no part projects"
    assert 0.05 < differs.mean() < 0.6
    return np.array([np.median(image[m], axis=0) for m in part_masks])


def check_colours(colours):
    """Toy collage colours: strawberry red, watermelon green, banana yellow (red and green over blue)."""
    strawberry, watermelon, banana = colours
    assert strawberry.argmax() == 0 and strawberry[0] > 1.5 * strawberry[1:].max(), strawberry
    assert watermelon.argmax() == 1, watermelon
    assert min(banana[:2]) > 1.5 * banana[2], banana
    assert min(np.abs(a - b).max() for i, a in enumerate(colours) for b in colours[i + 1:]) > 0.1


@pytest.mark.render
def test_still_shows_the_collage(baked, toy_collage, tmp_path):
    render.render_still(baked, tmp_path / "still.png", 1, samples=8, resolution=SIZE)
    image = read_png(tmp_path / "still.png")
    assert image.shape == (SIZE[1], SIZE[0], 3)
    check_colours(check_picture(image, part_masks(baked, toy_collage[0], 0)))
    assert baked.frame_current == 1


@pytest.mark.render
def test_animation_plays_the_cages(baked, toy_collage, tmp_path):
    """Two frames: both written, and the parts are where their cages took them at each."""
    baked.frame_end = 2
    try:
        paths = render.render_animation(baked, tmp_path / "anim", samples=4, resolution=SIZE)
    finally:
        baked.frame_end = 4
    assert [p.name for p in paths] == ["frame_0001.png", "frame_0002.png"]
    assert sorted(p.name for p in (tmp_path / "anim").iterdir()) == ["frame_0001.png", "frame_0002.png"]
    first, second = (part_masks(baked, toy_collage[0], frame) for frame in (0, 1))
    for path, frame_masks in zip(paths, (first, second)):
        check_picture(read_png(path), frame_masks)
    moved = np.any(first, axis=0) & ~np.any(second, axis=0)
    assert moved.sum() > 0.2 * np.any(first, axis=0).sum()  # so the check above tells the frames apart


def test_library_materials_round_trip():
    """Every library material comes back from its Blender material; patterned ones have their mask wired."""
    for shape in builtin_shapes():
        mat = materials.library_material(shape.name, shape.material)
        assert materials.library_material_of(mat) == shape.material
        mix = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeMix"]
        assert len(mix) == (shape.material.pattern is not None)
        if mix:
            assert mix[0].inputs["Factor"].is_linked


SHARE = {"seeds": (0.01, 0.15), "speckles": (0.08, 0.4), "stripes": (0.35, 0.65), "staves": (0.015, 0.15),
         "rings": (0.35, 0.75)}
"""The range of the share of a shape's pixels that its pattern changes in Cycles: about the share of the surface
its marks cover (:data:`animcollage.output.pov.PATTERN_MARK`), widened for the few samples' noise."""


@pytest.mark.render
def test_every_pattern_shows(tmp_path):
    """One shape per pattern in a row: rendering them plain instead changes about the pattern's share of pixels."""
    by_pattern = {}
    for shape in builtin_shapes():
        by_pattern.setdefault(shape.material.pattern, shape)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    size = scene.render.resolution_x, scene.render.resolution_y = 320, 80
    row = [(by_pattern[p], by_pattern[p].vertices + (1.1 * i, 0, 0)) for i, p in enumerate(PATTERNS)]
    objects = []
    for shape, vertices in row:
        objects.append(scene_io.mesh_object(vertices, shape.faces, scene.collection, shape.name))
        materials.assign(objects[-1], shape)
    render.frame_subject(scene, np.concatenate([v for _, v in row])[None])
    render.render_still(scene, tmp_path / "patterned.png", 1, samples=8, resolution=size)
    for obj, (shape, _) in zip(objects, row):
        m = shape.material
        obj.data.materials[0] = materials.library_material(f"plain {shape.name}",
                                                           type(m)(m.base_color, m.roughness, m.metallic))
    render.render_still(scene, tmp_path / "plain.png", 1, samples=8, resolution=size)
    changed = np.abs(read_png(tmp_path / "patterned.png") - read_png(tmp_path / "plain.png")).max(axis=2) > 0.05
    shape_masks = masks(scene, [v for _, v in row], shape=changed.shape)
    for (shape, _), mask in zip(row, shape_masks):
        low, high = SHARE[shape.material.pattern]
        assert low < changed[mask].mean() < high, (shape.name, changed[mask].mean())
    assert not changed[~grow(np.any(shape_masks, axis=0))].any()
