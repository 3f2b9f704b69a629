"""Alembic and USD exports of a baked collage (issue 30): topology, UVs and materials once, positions per frame,
no normals, and what Blender's importers read back moves and shades as the collage does."""

import bpy
import numpy as np
import pytest
from scipy.spatial import cKDTree

from bl_ext.dev.animcollage.operators import bake, collage_export, collages

pytestmark = pytest.mark.usefixtures("addon")

FRAMES = (1, 2, 3, 4)


def _evaluated(objects):
    """Per frame of :data:`FRAMES`: {object name: (positions (V, 3), corner positions (L, 3), corner normals (L, 3),
    face centroids per corner (L, 3))}, world space, as renders evaluate them."""
    scene = bpy.context.scene
    out = []
    with collages.whole_in_viewport(objects):
        for frame in FRAMES:
            scene.frame_set(frame)
            depsgraph = bpy.context.evaluated_depsgraph_get()
            now = {}
            for obj in objects:
                evaluated = obj.evaluated_get(depsgraph)
                mesh = evaluated.to_mesh()
                matrix = np.array(evaluated.matrix_world)
                co = np.empty(3 * len(mesh.vertices))
                mesh.vertices.foreach_get("co", co)
                co = co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
                loops = np.empty(len(mesh.loops), np.int32)
                mesh.loops.foreach_get("vertex_index", loops)
                normals = np.array([n.vector[:] for n in mesh.corner_normals]) @ matrix[:3, :3].T
                starts = np.empty(len(mesh.polygons), np.int32)
                mesh.polygons.foreach_get("loop_start", starts)
                sizes = np.diff(np.append(starts, len(loops)))
                face = np.repeat(np.arange(len(starts)), sizes)
                centroid = np.zeros((len(starts), 3))
                np.add.at(centroid, face, co[loops])
                centroid /= sizes[:, None]
                now[obj.name] = (co, co[loops], normals / np.linalg.norm(normals, axis=1, keepdims=True),
                                 centroid[face], mesh.has_custom_normals)
                evaluated.to_mesh_clear()
            out.append(now)
    return out


@pytest.fixture(scope="module")
def exported(toy_collage, tmp_path_factory):
    """The toy collage baked (its strawberry and banana have sharp edges), its parts as renders show them on
    every frame, and the collage exported as Alembic and USD (text, to be read)."""
    collage, shapes = toy_collage
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    bake.bake_collage(scene, collage, shapes)
    parts = collages.collage_parts(scene)
    assert any(any(e.use_edge_sharp for e in obj.data.edges) for obj in parts)
    expected = _evaluated(parts)
    folder = tmp_path_factory.mktemp("exports")
    files = [collage_export.export_collage(scene, folder / name) for name in ("collage.abc", "collage.usda")]
    assert all(collage_export.EDGE_SPLIT not in obj.modifiers for obj in parts)  # the split was for the export only
    return expected, files


@pytest.mark.parametrize("which", [0, 1], ids=["alembic", "usd"])
def test_an_export_reads_back_with_the_collages_motion_and_shading(exported, which):
    expected, files = exported
    path = files[which]
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    if path.suffix == ".abc":
        assert bpy.ops.wm.alembic_import(filepath=str(path), as_background_job=False) == {'FINISHED'}
    else:
        assert bpy.ops.wm.usd_import(filepath=str(path)) == {'FINISHED'}
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = FRAMES[0], FRAMES[-1]
    meshes = [o for o in bpy.context.scene.objects if o.type == 'MESH']
    read = _evaluated(meshes)
    # a part "<cell>_<shape>" by its shape (the toy's are all different): USD names may not start with a digit
    names = {name: next(o.name for o in meshes if o.name.endswith("_" + name.split("_", 1)[1])) for name in expected[0]}
    everything = np.concatenate([v[0] for v in expected[0].values()])
    tolerance = 1e-4 * np.linalg.norm(np.ptp(everything, axis=0))
    for frame, (want, got) in enumerate(zip(expected, read)):
        for name, (co, corners, normals, centroids, _) in want.items():
            co_read, corners_read, normals_read, centroids_read, custom = got[names[name]]
            assert not custom  # no normals in the file: the importer's own smooth shading
            # the same points (a sharp edge's are written twice, once per side)
            assert cKDTree(co).query(co_read)[0].max() < tolerance, frame
            assert cKDTree(co_read).query(co)[0].max() < tolerance, frame
            assert len(co) <= len(co_read) < 2 * len(co)
            # every face corner shades as before: found by its face's centre and its point
            gap, match = cKDTree(np.hstack([centroids, corners])).query(np.hstack([centroids_read, corners_read]))
            assert len(corners_read) == len(corners) and gap.max() < 2 * tolerance
            assert np.einsum("ij,ij->i", normals_read, normals[match]).min() > 0.999, (name, frame)


def test_the_usd_file_holds_the_topology_once_and_the_points_per_frame(exported):
    text = exported[1][1].read_text()
    assert "normals" not in text
    assert text.count("faceVertexIndices") == len(exported[0][0]) and "faceVertexIndices.timeSamples" not in text
    assert text.count("points.timeSamples") == len(exported[0][0])
