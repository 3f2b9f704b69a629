"""Scene files straight into bake (FBX and glTF written by Blender's exporters, a .blend), and the collage out as
Alembic and USD."""

import hashlib
import json

import bpy
import pytest
import trimesh
from scipy.spatial import cKDTree

from bl_ext.dev.animcollage.operators import batch, collages, names, scene_io
from bl_ext.dev.animcollage.operators.commands import main
from test_extension import _rigged_tube

pytestmark = pytest.mark.usefixtures("addon")


def _rigged_scene():
    """An empty scene with the rigged 'Tube' (bent up to 60° over frames 1..8, see ``test_extension``) and a static
    cube 'Ground'."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    _rigged_tube(scene, 8, scene_io)
    _cube(scene, "Ground")
    scene.frame_start, scene.frame_end = 1, 8
    return scene


def _cube(scene, name):
    box = trimesh.creation.box(extents=(1, 1, 1))
    return scene_io.mesh_object(box.vertices + [3, 0, 0.5], box.faces, scene.collection, name)


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """rig.fbx and rig.glb (Blender's exporters; the files' scene range is the importers' default 1..250, the action
    1..8), two.blend (Tube and a second animated mesh 'Flag'), still.blend (nothing moves), bad.glb (not glTF)."""
    folder = tmp_path_factory.mktemp("scenes")
    scene = _rigged_scene()
    assert bpy.ops.export_scene.fbx(filepath=str(folder / "rig.fbx")) == {'FINISHED'}
    assert bpy.ops.export_scene.gltf(filepath=str(folder / "rig.glb"), export_format='GLB') == {'FINISHED'}
    flag = _cube(scene, "Flag")
    for frame, x in ((1, 0.0), (8, 2.0)):
        flag.location.x = x
        flag.keyframe_insert("location", frame=frame)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "two.blend"), copy=True)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    _cube(bpy.context.scene, "Box")
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "still.blend"), copy=True)
    (folder / "bad.glb").write_text("not glTF")
    return folder


@pytest.fixture(scope="module")
def baked(files):
    """rig.fbx baked once with --object Tube, also written as Alembic and USD."""
    out = files / "baked"
    before = digest(files / "rig.fbx")
    assert main(["bake", str(files / "rig.fbx"), "--object", "Tube", "-k", "2", "--samples", "150", "--quiet",
                 "-o", str(out / "rig.blend"), "--alembic", str(out / "rig.abc"), "--usd", str(out / "rig.usdc")]) == 0
    assert digest(files / "rig.fbx") == before
    return out


def _parts_at(frames):
    """{part name: (V, 3) world positions} of the open file's collage (whole shapes, as rendered) at each scene
    frame of ``frames``."""
    scene = bpy.context.scene
    parts = collages.collage_parts(scene)
    out = []
    with collages.whole_in_viewport(parts):
        for frame in frames:
            scene.frame_set(frame)
            dg = bpy.context.evaluated_depsgraph_get()
            out.append({o.name: scene_io.evaluated_mesh(o, dg)[0] for o in parts})
    return out


def test_fbx_bake_plays_the_rig_on_the_actions_frames(baked):
    bpy.ops.wm.open_mainfile(filepath=str(baked / "rig.blend"))
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 8)
    source = bpy.data.collections[names.SOURCE_ANIMATION].objects[0]
    assert source.name == "Tube" and len(source.data.shape_keys.key_blocks) == 8
    first, last = _parts_at((1, 8))
    top = [name for name in first if first[name][:, 2].mean() > 1.1]
    assert top and len(top) < len(first)  # a part on the upper half, which bends 60° about x
    for name in top:
        moved = last[name].mean(axis=0) - first[name].mean(axis=0)
        assert moved[1] < -0.2 and moved[2] < -0.1, moved  # Z-up world space as imported: toward -y, down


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
        for name, positions in parts.items():  # the same points; one on a sharp edge is written once per side
            assert cKDTree(positions).query(meshes[name])[0].max() < 1e-4
            assert cKDTree(meshes[name]).query(positions)[0].max() < 1e-4
    assert (baked / "rig.usdc").stat().st_size > 1000


def test_export_operators(baked, tmp_path):
    """File > Export (and the panel's Export row): USD and Alembic of the open collage; a scene without one is refused."""
    bpy.ops.wm.open_mainfile(filepath=str(baked / "rig.blend"))
    assert bpy.ops.animcollage.export_usd(filepath=str(tmp_path / "c.usda")) == {'FINISHED'}
    text = (tmp_path / "c.usda").read_text()
    assert "timeSamples" in text and all(o.name in text for o in collages.collage_parts(bpy.context.scene))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert not bpy.ops.animcollage.export_alembic.poll()  # greyed out, saying why:
    with pytest.raises(RuntimeError, match="Bake the collage first"):
        bpy.ops.animcollage.export_alembic(filepath=str(tmp_path / "none.abc"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.usda"]


def test_batch_jobs_take_scene_files(files):
    """A glTF job with no object (its only animated mesh), and a .blend whose two moving meshes make its job fail."""
    jobs = files / "jobs.json"
    jobs.write_text(json.dumps({"output": "batch", "inputs": [{"path": "rig.glb"}, {"path": "two.blend"}],
                                "styles": [{"name": "s", "k": 2, "samples": 150}]}))
    lines = []
    assert batch.run_jobs(jobs, log=lines.append) == 1
    assert lines[0].startswith("[1/2] rig-s: ok") and "2 animated meshes (Flag, Tube)" in lines[1], lines
    bpy.ops.wm.open_mainfile(filepath=str(files / "batch" / "rig-s.blend"))
    assert (bpy.context.scene.frame_start, bpy.context.scene.frame_end) == (1, 8)
    assert bpy.data.collections[names.SOURCE_ANIMATION].objects[0].name == "Tube"


def test_scene_file_errors(files, tmp_path, capsys):
    before = {p.name: digest(p) for p in files.glob("*.blend")}
    runs = [(["two.blend"], "2 animated meshes (Flag, Tube); choose one with --object NAME"),
            (["two.blend", "--object", "Nope"], "no mesh object named 'Nope' (meshes: Flag, Ground, Tube)"),
            (["still.blend"], "no animated mesh over frames 1..250 (meshes: Box)"),
            (["bad.glb"], "bad.glb: Blender cannot read it (")]
    for arguments, message in runs:
        assert main(["bake", str(files / arguments[0]), *arguments[1:], "-k", "2", "-o", str(tmp_path / "x.blend"),
                     "--alembic", str(tmp_path / "x.abc")]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert list(tmp_path.iterdir()) == [] and {p.name: digest(p) for p in files.glob("*.blend")} == before
