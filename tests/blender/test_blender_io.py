"""Blender side of the I/O, in-process with bpy: reading evaluated animation, shape-keyed objects, the import operator."""

import math
import sys

import bpy
import numpy as np
import pytest

from bl_ext.dev.animcollage.animcollage.animation import MeshAnimation
from bl_ext.dev.animcollage.animcollage.errors import InputError
from bl_ext.dev.animcollage.animcollage.io import write_obj, write_pc2
from bl_ext.dev.animcollage.operators.bake_file import Y_UP
from bl_ext.dev.animcollage.operators.scene_io import animation_to_object, read_object_animation


pytestmark = pytest.mark.usefixtures("addon")


@pytest.fixture
def scene():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    return bpy.context.scene


def _mesh_object(scene, name, vertices, faces):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices).tolist(), [], np.asarray(faces).tolist())
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


def _grid(n=4):
    """A small (n×n vertices) open triangle grid in the z=0 plane: vertices (n*n, 3), faces (2(n-1)^2, 3)."""
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    faces = np.concatenate([np.stack([i, i + n, i + 1], 1), np.stack([i + 1, i + n, i + n + 1], 1)])
    return vertices, faces


def _cylinder(rings=9, sides=12, height=2.0, radius=0.3):
    """Side surface of a z-aligned cylinder from z=0 to z=height: vertices (rings*sides, 3), faces."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    z = np.linspace(0, height, rings)
    vertices = np.stack([np.tile(radius * np.cos(a), rings), np.tile(radius * np.sin(a), rings),
                         np.repeat(z, sides)], axis=1)
    r, s = np.meshgrid(np.arange(rings - 1), np.arange(sides), indexing="ij")
    v0 = (r * sides + s).ravel()
    v1 = (r * sides + (s + 1) % sides).ravel()
    faces = np.concatenate([np.stack([v0, v1, v0 + sides], 1), np.stack([v1, v1 + sides, v0 + sides], 1)])
    return vertices, faces


def _keyed_shape_object(scene, frames):
    """A grid object whose shape keys play ``frames`` (N, V, 3) on scene frames 1..N, keyed by hand."""
    vertices, faces = _grid()
    obj = _mesh_object(scene, "keyed", frames[0], faces)
    obj.shape_key_add(name="Basis")
    for i, frame in enumerate(frames):
        block = obj.shape_key_add(name=f"k{i}", from_mix=False)
        block.data.foreach_set("co", frame.astype(np.float32).ravel())
        for f in range(1, len(frames) + 1):
            block.value = float(f == i + 1)
            block.keyframe_insert("value", frame=f)
    scene.frame_start, scene.frame_end = 1, len(frames)
    return obj


def _wavy_frames(n_frames=5):
    vertices, _ = _grid()
    t = np.arange(n_frames)[:, None]
    frames = np.repeat(vertices[None], n_frames, axis=0)
    frames[:, :, 2] = np.sin(vertices[:, 0] + 0.7 * t) * np.cos(vertices[:, 1] - 0.3 * t)
    return frames


def test_reads_shape_key_animation_in_world_space(scene):
    frames = _wavy_frames()
    obj = _keyed_shape_object(scene, frames)
    obj.location = (1.0, -2.0, 0.5)
    obj.rotation_euler = (0.0, 0.0, math.pi / 2)
    obj.scale = (2.0, 2.0, 2.0)
    scene.frame_set(3)
    anim = read_object_animation(bpy.context, obj)
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    expected = 2.0 * frames @ rotation.T + np.array([1.0, -2.0, 0.5])
    assert anim.positions.shape == frames.shape
    np.testing.assert_allclose(anim.positions, expected, atol=1e-5)
    _, faces = _grid()
    np.testing.assert_array_equal(np.sort(anim.faces, axis=1), np.sort(faces, axis=1))
    assert anim.name == "keyed" and anim.fps == pytest.approx(24.0)
    assert scene.frame_current == 3, "the scene's frame must be restored"


def test_reads_a_sub_range_given_a_scene(scene):
    frames = _wavy_frames()
    obj = _keyed_shape_object(scene, frames)
    anim = read_object_animation(scene, obj, frame_start=2, frame_end=4)
    np.testing.assert_allclose(anim.positions, frames[1:4], atol=1e-6)


def test_reads_armature_animation(scene):
    """A two-bone armature bends a cylinder: the top half turns rigidly about the joint, the bottom half stays."""
    vertices, faces = _cylinder()
    obj = _mesh_object(scene, "cylinder", vertices, faces)
    arm_data = bpy.data.armatures.new("rig")
    rig = bpy.data.objects.new("rig", arm_data)
    scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    lower = arm_data.edit_bones.new("lower")
    lower.head, lower.tail = (0, 0, 0), (0, 0, 1)
    upper = arm_data.edit_bones.new("upper")
    upper.head, upper.tail = (0, 0, 1), (0, 0, 2)
    upper.parent, upper.use_connect = lower, True
    bpy.ops.object.mode_set(mode='OBJECT')
    top = vertices[:, 2] > 1.0 + 1e-9
    for name, mask in (("lower", ~top), ("upper", top)):
        group = obj.vertex_groups.new(name=name)
        group.add(np.flatnonzero(mask).tolist(), 1.0, 'REPLACE')
    obj.modifiers.new("rig", 'ARMATURE').object = rig
    bone = rig.pose.bones["upper"]
    bone.rotation_mode = 'XYZ'
    for frame, angle in ((1, 0.0), (5, math.pi / 2)):
        bone.rotation_euler = (angle, 0.0, 0.0)
        bone.keyframe_insert("rotation_euler", frame=frame)
    scene.frame_start, scene.frame_end = 1, 5

    anim = read_object_animation(bpy.context, obj)

    np.testing.assert_allclose(anim.positions[0], vertices, atol=1e-6)
    moved = np.linalg.norm(anim.positions - vertices, axis=2)
    assert moved[:, ~top].max() < 1e-6, "the bottom half is rigid"
    assert (moved[1:, top].max(axis=1) > 0.05).all(), "the top half moves on every later frame"
    # Frame 5: the top half has turned a quarter about the x axis through the joint (0, 0, 1).
    joint = np.array([0.0, 0.0, 1.0])
    quarter = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(anim.positions[-1, top], (vertices[top] - joint) @ quarter.T + joint, atol=1e-5)


def test_reads_point_cache_and_alembic_animation(scene, tmp_path):
    """MeshCache (a .pc2 written by the core) and MeshSequenceCache (Alembic exported by Blender) play back as written."""
    rng = np.random.default_rng(1)
    vertices, faces = _grid()
    anim = MeshAnimation(faces, vertices + rng.normal(scale=0.3, size=(4, len(vertices), 3)), name="cache")
    scene.frame_start, scene.frame_end = 1, anim.n_frames
    write_pc2(tmp_path / "cache.pc2", anim)
    obj = _mesh_object(scene, "pc2", anim.positions[0], faces)
    cache = obj.modifiers.new("cache", 'MESH_CACHE')
    cache.cache_format, cache.filepath, cache.frame_start = 'PC2', str(tmp_path / "cache.pc2"), 1
    np.testing.assert_allclose(read_object_animation(bpy.context, obj).positions, anim.positions, atol=1e-5)

    keyed = animation_to_object(anim, scene.collection, "keyed")
    for other in scene.objects:
        other.select_set(other == keyed)
    assert bpy.ops.wm.alembic_export(filepath=str(tmp_path / "cache.abc"), selected=True, start=1, end=4) == {'FINISHED'}
    assert bpy.ops.wm.alembic_import(filepath=str(tmp_path / "cache.abc")) == {'FINISHED'}
    imported = bpy.context.selected_objects[0]
    assert imported not in (obj, keyed) and imported.modifiers[0].type == 'MESH_SEQUENCE_CACHE'
    np.testing.assert_allclose(read_object_animation(bpy.context, imported).positions, anim.positions, atol=1e-5)


def test_round_trip_through_a_shape_keyed_object(scene):
    rng = np.random.default_rng(0)
    vertices, faces = _grid(5)
    positions = vertices + rng.normal(scale=0.2, size=(6, len(vertices), 3))
    anim = MeshAnimation(faces, positions, name="trip")
    obj = animation_to_object(anim, scene.collection, "trip")
    assert len(obj.data.shape_keys.key_blocks) == anim.n_frames and not obj.data.shape_keys.use_relative
    scene.frame_start, scene.frame_end = 1, anim.n_frames
    back = read_object_animation(scene, obj)
    np.testing.assert_allclose(back.positions, positions, atol=1e-5)
    np.testing.assert_array_equal(back.faces, faces)
    # Between two frames the keys blend linearly: frame 2.5 is the mean of frames 2 and 3.
    scene.frame_set(2, subframe=0.5)
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    co = np.empty(3 * len(vertices), np.float32)
    evaluated.to_mesh().vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    np.testing.assert_allclose(co.reshape(-1, 3), positions[1:3].mean(axis=0), atol=1e-5)


def test_read_errors_restore_the_frame(scene):
    empty = bpy.data.objects.new("empty", None)
    scene.collection.objects.link(empty)
    with pytest.raises(InputError, match="empty.*not a mesh"):
        read_object_animation(bpy.context, empty)

    vertices, faces = _cylinder()
    obj = _mesh_object(scene, "growing", vertices, faces)
    build = obj.modifiers.new("build", 'BUILD')
    build.frame_start, build.frame_duration = 1, 10
    scene.frame_start, scene.frame_end = 1, 10
    scene.frame_set(4)
    with pytest.raises(InputError, match="growing: frame 2 .*topology must not change"):
        read_object_animation(bpy.context, obj)
    assert scene.frame_current == 4
    with pytest.raises(InputError, match="fewer than 2 frames"):
        read_object_animation(bpy.context, obj, frame_start=3, frame_end=3)


def test_the_blender_layer_uses_the_extensions_own_core():
    """One import identity: every operator module reaches the core inside the extension package."""
    from bl_ext.dev.animcollage import animcollage as core

    assert InputError is core.InputError
    loaded = [m for name, m in sys.modules.items() if name.startswith("bl_ext.dev.animcollage.operators.")]
    assert len(loaded) > 10 and all(getattr(m, "animcollage", core) is core for m in loaded)


def _write_frames(folder, frames, names):
    """Write OBJ files ``names`` into ``folder``, one (vertices, faces) pair each."""
    folder.mkdir()
    for name, (vertices, faces) in zip(names, frames):
        write_obj(folder / name, vertices, faces)


def test_import_operator_makes_a_playing_object(scene, tmp_path):
    frames = _wavy_frames(3)
    _, faces = _grid()
    # Natural order: 2.obj before 10.obj; the operator must not sort them as text.
    _write_frames(tmp_path / "wave", [(f, faces) for f in frames], ["1.obj", "2.obj", "10.obj"])
    assert bpy.ops.animcollage.import_obj_sequence(directory=str(tmp_path / "wave")) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.name == "wave" and obj.select_get()
    assert [k.name for k in obj.data.shape_keys.key_blocks] == ["frame_0001", "frame_0002", "frame_0003"]
    assert (scene.frame_start, scene.frame_end) == (1, 3) and scene.animcollage.source == obj
    # Y up in the files (the default, as Blender's OBJ importer has it): Blender's Z up is the files' Y
    np.testing.assert_allclose(read_object_animation(bpy.context, obj).positions, frames @ Y_UP[:3, :3].T,
                               atol=1e-5)
    assert bpy.ops.animcollage.import_obj_sequence(directory=str(tmp_path / "wave"), axis_forward='Y',
                                                   axis_up='Z') == {'FINISHED'}
    again = bpy.context.active_object
    assert again != obj and scene.animcollage.source == again  # the new import is the Source
    np.testing.assert_allclose(read_object_animation(bpy.context, again).positions, frames, atol=1e-5)


def test_import_operator_reports_bad_folders_and_changes_nothing(scene, tmp_path):
    vertices, faces = _grid()
    _write_frames(tmp_path / "bad", [(vertices, faces), (vertices[:-1], faces[:3])], ["a1.obj", "a2.obj"])
    scene.frame_end = 77
    before = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.actions))
    for folder, message in ((tmp_path / "bad", r"a2\.obj: frame 1 has 15 vertices"),
                            (tmp_path / "missing", "no such folder")):
        with pytest.raises(RuntimeError, match=message):  # bpy.ops raises on an ERROR report (CANCELLED)
            bpy.ops.animcollage.import_obj_sequence(directory=str(folder))
    assert (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.actions)) == before
    assert scene.frame_end == 77
