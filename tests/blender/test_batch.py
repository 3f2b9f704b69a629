"""Headless batch bakes: an object of a .blend, and a JSON job list where one job fails."""

import hashlib
import json

import bpy
import numpy as np
import pytest

from bl_ext.dev.animcollage.animcollage.data.creature import make_creature
from bl_ext.dev.animcollage.animcollage.io import write_npz
from bl_ext.dev.animcollage.animcollage.metrics import coverage_precision
from bl_ext.dev.animcollage.animcollage.segment.stage import segment
from bl_ext.dev.animcollage.animcollage.settings import Settings
from bl_ext.dev.animcollage.operators import batch, collages, commands, scene_io


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A .blend with a shape-keyed creature 'Critter' (Z-up scene data) and the same animation as .npz."""
    folder = tmp_path_factory.mktemp("batch")
    anim = make_creature(n_frames=12).animation
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene_io.animation_to_object(anim, scene.collection, "Critter")
    scene.frame_start, scene.frame_end = 1, 12
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "critter.blend"))
    write_npz(folder / "critter.npz", anim)
    labels = segment(anim, Settings(k=6, samples=300)).face_labels
    np.savez(folder / "seg6.npz", face_labels=labels, k=6)
    np.savez(folder / "short.npz", face_labels=labels[:-1], k=6)
    return folder


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_object_of_a_blend_is_baked_beside_it(inputs, capsys):
    blend, out = inputs / "critter.blend", inputs / "one.blend"
    before = digest(blend)
    assert batch.main(["--blend", str(blend), "--object", "Critter", "-k", "8", "--samples", "300",
                       "-o", str(out)]) == 0
    assert "parts" in capsys.readouterr().out and digest(blend) == before
    bpy.ops.wm.open_mainfile(filepath=str(out))
    parts = collages.collage_root(bpy.context.scene).objects
    assert len(parts) >= 8 and all(p.modifiers["MeshDeform"].is_bound for p in parts)
    source = bpy.data.objects["Critter"]
    assert not source.modifiers and len(source.data.shape_keys.key_blocks) == 12  # untouched
    scene = bpy.context.scene
    scene.frame_set(6)
    dg = bpy.context.evaluated_depsgraph_get()
    coverage, precision = coverage_precision(*scene_io.evaluated_mesh(source, dg),
                                             [scene_io.evaluated_mesh(p, dg) for p in parts], resolution=64)
    assert coverage > 0.7 and precision > 0.6, (coverage, precision)  # in the scene's own (Z-up) space


def test_output_must_not_be_the_input(inputs, capsys):
    blend = inputs / "critter.blend"
    before = digest(blend)
    assert batch.main(["--blend", str(blend), "--object", "Critter", "-o", str(blend)]) == 2
    assert capsys.readouterr().err.startswith("error: ") and digest(blend) == before


def test_job_list_runs_every_job_and_reports_failures(inputs):
    jobs = inputs / "jobs.json"
    jobs.write_text(json.dumps({
        "output": "results",
        "inputs": [{"blend": "critter.blend", "object": "Critter"}, {"path": "critter.npz", "segmentation": "seg6.npz"},
                   {"blend": "critter.blend", "object": "Nobody"}, {"path": "critter.npz", "segmentation": "short.npz"}],
        "styles": [{"name": "fruit", "k": 4, "shapes": "fruit", "samples": 300, "viewport_vertices": 100000},
                   {"name": "broken", "k": 4, "shapes": "no-such-tag"}],
    }))
    lines = []
    assert batch.run_jobs(jobs, log=lines.append) == 6
    assert len(lines) == 9 and lines[-1] == "batch: 2 of 8 jobs done, 6 failed"
    assert lines[0].startswith("[1/8] Critter-fruit: ok, 4 parts")
    assert lines[2].startswith("[3/8] critter-fruit: ok, 6 parts")  # the given labels, not k=4
    assert "Nobody" in lines[4] and "no-such-tag" in lines[1] and "short.npz" in lines[6]
    written = sorted(p.name for p in (inputs / "results").iterdir())
    assert written == ["Critter-fruit.blend", "critter-fruit.blend"]
    for name in written:  # a viewport budget above every shape: no part plays as a light copy
        bpy.ops.wm.open_mainfile(filepath=str(inputs / "results" / name))
        parts = collages.collage_root(bpy.context.scene).objects
        assert parts and not any(collages.viewport_mesh(p) for p in parts)


def test_bad_job_list_is_one_error(inputs, capsys):
    bad = inputs / "bad.json"
    bad.write_text("{not json")
    assert batch.main(["--jobs", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "bad.json" in err and err.count("\n") == 1


def test_unknown_option_is_one_error(capsys):
    assert batch.main(["--frobnicate"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--frobnicate" in err and err.count("\n") == 1


def test_blenders_command_runs_job_lists_and_their_named_styles(inputs, capsys):
    """``blender -c animcollage batch JOBS.json`` (the command the extension registers); a style may be just the
    name of a named style (its shapes), an unknown one is one error; a style's bad setting is named by the style."""
    jobs = inputs / "named.json"
    jobs.write_text(json.dumps({"output": "named", "inputs": [{"path": "nowhere"}],
                                "styles": ["fruit+vegetable", {"name": "steel", "shapes": "industrial"},
                                           {"name": "wild", "samples": 1}, {"samples": 1}]}))
    assert commands.command(["batch", str(jobs)]) == 2  # the input is missing: the jobs fail, by their styles' names
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[:4]] == ["[1/4] nowhere-fruit+vegetable", "[2/4] nowhere-steel",
                                                          "[3/4] nowhere-wild", "[4/4] nowhere-style4"]
    assert lines[2].endswith("error: style 'wild': samples must be >= 2, got 1")
    assert lines[3].endswith("error: style 'style4': samples must be >= 2, got 1")
    assert lines[-1] == "batch: 0 of 4 jobs done, 4 failed"
    jobs.write_text(json.dumps({"inputs": [{"path": "nowhere"}], "styles": ["steel"]}))
    assert commands.command(["batch", str(jobs)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no style named 'steel'" in err and "fruit+vegetable" in err
    assert commands.command(["batch", "--help"]) == 0 and "blender -c animcollage batch" in capsys.readouterr().out
