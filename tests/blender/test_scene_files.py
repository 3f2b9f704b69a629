"""Scene files straight into bake (FBX and glTF written by Blender's exporters, a .blend), and the collage out as
Alembic and USD."""

import hashlib
import json
import math

import bpy
import numpy as np
import pytest

from bl_ext.dev.animcollage.operators import bake, batch, scene_io
from bl_ext.dev.animcollage.operators.commands import main

pytestmark = pytest.mark.usefixtures("addon")


def _cylinder(rings=13, sides=12, height=2.0, radius=0.3):
    """A closed z-aligned cylinder from z=0 to z=height: vertices (rings*sides + 2, 3), faces (T, 3)."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    z = np.linspace(0, height, rings)
    side = np.stack([np.tile(radius * np.cos(a), rings), np.tile(radius * np.sin(a), rings), np.repeat(z, sides)], 1)
    vertices = np.concatenate([side, [[0, 0, 0], [0, 0, height]]])
    r, s = np.meshgrid(np.arange(rings - 1), np.arange(sides), indexing="ij")
    v0, v1 = (r * sides + s).ravel(), (r * sides + (s + 1) % sides).ravel()
    s = np.arange(sides)
    bottom, top = len(side), len(side) + 1
    faces = np.concatenate([np.stack([v0, v1, v0 + sides], 1), np.stack([v1, v1 + sides, v0 + sides], 1),
                            np.stack([np.full(sides, bottom), (s + 1) % sides, s], 1),
                            np.stack([np.full(sides, top), (rings - 1) * sides + s,
                                      (rings - 1) * sides + (s + 1) % sides], 1)])
    return vertices, faces


def _mesh(scene, name, vertices, faces):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices).tolist(), [], np.asarray(faces).tolist())
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


def _rigged_scene():
    """An empty scene with 'Body', a cylinder bent a quarter turn at its middle by a two-bone armature 'Rig' over
    frames 1..8, and a static cube 'Ground'."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    vertices, faces = _cylinder()
    body = _mesh(scene, "Body", vertices, faces)
    rig = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    lower = rig.data.edit_bones.new("lower")
    lower.head, lower.tail = (0, 0, 0), (0, 0, 1)
    upper = rig.data.edit_bones.new("upper")
    upper.head, upper.tail, upper.parent, upper.use_connect = (0, 0, 1), (0, 0, 2), lower, True
    bpy.ops.object.mode_set(mode='OBJECT')
    top = vertices[:, 2] > 1.0
    for name, mask in (("lower", ~top), ("upper", top)):
        body.vertex_groups.new(name=name).add(np.flatnonzero(mask).tolist(), 1.0, 'REPLACE')
    body.parent = rig
    body.modifiers.new("Rig", 'ARMATURE').object = rig
    bone = rig.pose.bones["upper"]
    bone.rotation_mode = 'XYZ'
    for frame, angle in ((1, 0.0), (8, math.pi / 2)):
        bone.rotation_euler = (angle, 0.0, 0.0)
        bone.keyframe_insert("rotation_euler", frame=frame)
    cube_v = np.array([[x, y, z] for x in (3, 4) for y in (0, 1) for z in (0, 1)], float)
    cube_f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
              [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    _mesh(scene, "Ground", cube_v, cube_f)
    scene.frame_start, scene.frame_end = 1, 8
    return scene


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """rig.fbx and rig.glb (Blender's exporters; the files' scene range is the importers' default 1..250, the action
    1..8), two.blend (Body and a second animated mesh 'Flag'), still.blend (nothing moves)."""
    folder = tmp_path_factory.mktemp("scenes")
    scene = _rigged_scene()
    assert bpy.ops.export_scene.fbx(filepath=str(folder / "rig.fbx")) == {'FINISHED'}
    assert bpy.ops.export_scene.gltf(filepath=str(folder / "rig.glb"), export_format='GLB') == {'FINISHED'}
    flag = bpy.data.objects["Ground"].copy()
    flag.name = "Flag"
    scene.collection.objects.link(flag)
    for frame, x in ((1, 0.0), (8, 2.0)):
        flag.location.x = x
        flag.keyframe_insert("location", frame=frame)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "two.blend"), copy=True)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    vertices, faces = _cylinder()
    _mesh(bpy.context.scene, "Body", vertices, faces)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "still.blend"), copy=True)
    return folder


@pytest.fixture(scope="module")
def baked(files):
    """rig.fbx baked once with --object Body, also written as Alembic and USD."""
    out = files / "baked"
    before = digest(files / "rig.fbx")
    assert main(["bake", str(files / "rig.fbx"), "--object", "Body", "-k", "2", "--samples", "150", "--quiet",
                 "-o", str(out / "rig.blend"), "--alembic", str(out / "rig.abc"), "--usd", str(out / "rig.usdc")]) == 0
    assert digest(files / "rig.fbx") == before
    return out


def _parts_at(frames):
    """{part name: (V, 3) world positions} of the open file's collage at each scene frame of ``frames``."""
    scene = bpy.context.scene
    out = []
    for frame in frames:
        scene.frame_set(frame)
        dg = bpy.context.evaluated_depsgraph_get()
        out.append({o.name: scene_io.evaluated_mesh(o, dg)[0] for o in bake.collage_parts(scene)})
    return out


def test_fbx_bake_plays_the_rig_on_the_actions_frames(baked):
    bpy.ops.wm.open_mainfile(filepath=str(baked / "rig.blend"))
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 8)
    source = bpy.data.collections["Source Animation"].objects[0]
    assert source.name == "Body" and len(source.data.shape_keys.key_blocks) == 9
    first, last = _parts_at((1, 8))
    top = [name for name in first if first[name][:, 2].mean() > 1.2]
    assert top and len(top) < len(first)  # a part on the upper half, which bends a quarter turn about x
    for name in top:
        moved = last[name].mean(axis=0) - first[name].mean(axis=0)
        assert moved[1] < -0.3 and moved[2] < -0.2, moved  # Z-up world space as imported: toward -y, down


def test_alembic_round_trip_matches_the_bake(baked):
    bpy.ops.wm.open_mainfile(filepath=str(baked / "rig.blend"))
    expected = _parts_at((2, 7))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert bpy.ops.wm.alembic_import(filepath=str(baked / "rig.abc"), as_background_job=False) == {'FINISHED'}
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 8)
    for frame, parts in zip((2, 7), expected):
        scene.frame_set(frame)
        dg = bpy.context.evaluated_depsgraph_get()
        meshes = {o.name: scene_io.evaluated_mesh(o, dg)[0] for o in scene.objects if o.type == 'MESH'}
        assert sorted(meshes) == sorted(parts)
        for name, positions in parts.items():
            np.testing.assert_allclose(meshes[name], positions, atol=1e-4)
    assert (baked / "rig.usdc").stat().st_size > 1000


def test_export_operators(baked, tmp_path):
    """File > Export (and the panel's Export row): USD and Alembic of the open collage; a scene without one is refused."""
    bpy.ops.wm.open_mainfile(filepath=str(baked / "rig.blend"))
    assert bpy.ops.animcollage.export_usd(filepath=str(tmp_path / "c.usda")) == {'FINISHED'}
    text = (tmp_path / "c.usda").read_text()
    assert "timeSamples" in text and all(o.name in text for o in bake.collage_parts(bpy.context.scene))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    with pytest.raises(RuntimeError, match="no collage parts"):
        bpy.ops.animcollage.export_alembic(filepath=str(tmp_path / "none.abc"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.usda"]


def test_batch_jobs_take_scene_files(files):
    """A glTF job with no object (its only animated mesh), and a .blend whose two moving meshes make its job fail."""
    jobs = files / "jobs.json"
    jobs.write_text(json.dumps({"output": "batch", "inputs": [{"path": "rig.glb"}, {"path": "two.blend"}],
                                "styles": [{"name": "s", "k": 2, "samples": 150}]}))
    lines = []
    assert batch.run_jobs(jobs, log=lines.append) == 1
    assert lines[0].startswith("[1/2] rig-s: ok") and "2 animated meshes (Body, Flag)" in lines[1], lines
    bpy.ops.wm.open_mainfile(filepath=str(files / "batch" / "rig-s.blend"))
    assert (bpy.context.scene.frame_start, bpy.context.scene.frame_end) == (1, 8)
    assert bpy.data.collections["Source Animation"].objects[0].name == "Body"


def test_scene_file_errors(files, tmp_path, capsys):
    before = {p.name: digest(p) for p in files.glob("*.blend")}
    runs = [(["two.blend"], "2 animated meshes (Body, Flag); choose one with --object NAME"),
            (["two.blend", "--object", "Nope"], "no mesh object named 'Nope' (meshes: Body, Flag, Ground)"),
            (["still.blend"], "no animated mesh over frames 1..250 (meshes: Body)")]
    for arguments, message in runs:
        assert main(["bake", str(files / arguments[0]), *arguments[1:], "-k", "2", "-o", str(tmp_path / "x.blend"),
                     "--alembic", str(tmp_path / "x.abc")]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and err[0].endswith(message), err
    assert list(tmp_path.iterdir()) == [] and {p.name: digest(p) for p in files.glob("*.blend")} == before
