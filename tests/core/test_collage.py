"""The whole pipeline: rigid invariance, the demo creature's collage, the collage and bake commands."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from animcollage.animation import MeshAnimation
from animcollage.cells.cell import Cell
from animcollage.cli import Progress, main
from animcollage.animate.collage import animate_part, load_collage, save_collage
from animcollage.pipeline import make_collage
from animcollage.settings import Settings
from animcollage.data.creature import make_creature
from animcollage.geometry import kabsch
from animcollage.io import write_npz
from animcollage.library.catalogue import builtin_shapes
from animcollage.metrics import coverage_precision


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.fixture(scope="module")
def demo():
    creature = make_creature(n_frames=24)
    collage = make_collage(creature.animation, builtin_shapes(), Settings(k=12, samples=600))
    return creature, collage


def test_a_rigidly_moving_cell_moves_its_shape_rigidly():
    box = trimesh.creation.box(extents=[1.0, 0.4, 0.3])
    frames = [box.vertices @ rotation([1, 2, 3], 0.3 * t).T + [0.2 * t, -0.1 * t, 0.05 * t] for t in range(5)]
    cell = Cell(0, box.faces.astype(np.int32), np.stack(frames).astype(np.float32), np.arange(8, dtype=np.int32))
    shape = trimesh.creation.capsule(height=0.5, radius=0.12, count=[12, 12])
    shape_rest = shape.vertices @ rotation([1, 2, 3], 0.6).T + [0.4, -0.2, 0.1]  # placed in the cell at frame 2
    part = animate_part(cell, shape_rest, shape.faces, reference_frame=2, radius=0.05)
    np.testing.assert_allclose(part.positions[2], shape_rest, atol=1e-4)
    for t in range(5):
        r, tr = kabsch(part.positions[2].astype(float), part.positions[t].astype(float))
        moved = part.positions[2] @ r.T + tr
        assert np.abs(moved - part.positions[t]).max() < 1e-4  # rigid, not just close
        np.testing.assert_allclose(r, rotation([1, 2, 3], 0.3 * (t - 2)), atol=1e-4)


@pytest.mark.slow
def test_a_part_computes_its_frames_only_when_asked_and_its_hull_bounds_them(demo):
    _, collage = demo
    for part in collage.parts[:4]:
        fresh = dataclasses.replace(part, _positions=None)
        bounds = fresh.bounds()  # from the convex hull alone
        assert fresh._positions is None
        np.testing.assert_allclose(fresh.positions[part.reference_frame], part.vertices, atol=1e-5)
        size = np.ptp(part.vertices, axis=0).max()
        assert np.abs(bounds - fresh.bounds()).max() < 0.02 * size  # the bending parts too, nearly
        assert (bounds[:, 1] >= bounds[:, 0]).all() and bounds.shape == (len(part.cage_positions), 2, 3)


@pytest.mark.slow
def test_demo_collage_rebuilds_the_creature(demo):
    creature, collage = demo
    anim = creature.animation
    assert len(collage.parts) >= 12 and set(collage.timings) == {"segment", "cells", "fit", "animate"}
    names = {s.name for s in builtin_shapes()}
    for part in collage.parts:
        assert part.shape in names and 0 <= part.reference_frame < anim.n_frames
        assert part.positions.shape[:1] == (anim.n_frames,) and part.cage_positions.shape[0] == anim.n_frames
    for frame in (0, 9):
        coverage, precision = coverage_precision(anim.positions[frame], anim.faces,
                                                 [(p.positions[frame], p.faces) for p in collage.parts], resolution=64)
        assert coverage > 0.75 and precision > 0.65, (frame, coverage, precision)


@pytest.mark.slow
def test_collage_file_round_trip(demo, tmp_path):
    _, collage = demo
    save_collage(tmp_path / "c.npz", collage)
    back = load_collage(tmp_path / "c.npz")
    assert [p.shape for p in back.parts] == [p.shape for p in collage.parts]
    np.testing.assert_array_equal(back.parts[3].positions, collage.parts[3].positions)
    np.testing.assert_array_equal(back.face_labels, collage.face_labels)


@pytest.mark.slow
def test_collage_command_writes_the_documented_file(tmp_path, capsys):
    out, timings = tmp_path / "c.npz", tmp_path / "t.json"
    assert main(["collage", "demo", "-k", "6", "--samples", "400", "--shapes", "fruit", "--assign", "2=pear",
                 "-o", str(out), "--timings", str(timings)]) == 0
    with np.load(out) as data:
        count = int(data["count"])
        assert count >= 6 and str(data["part_2_shape"]) == "pear"  # chosen by hand
        for i in range(count):
            assert data[f"part_{i}_positions"].dtype == np.float32 and data[f"part_{i}_positions"].ndim == 3
            assert data[f"part_{i}_faces"].shape[1] == 3
            assert "fruit" in next(s.tags for s in builtin_shapes() if s.name == str(data[f"part_{i}_shape"]))
            assert 0 <= int(data[f"part_{i}_reference_frame"]) < 48
            assert data[f"part_{i}_iou"].shape == (48,) and np.all((data[f"part_{i}_iou"] >= 0) & (data[f"part_{i}_iou"] <= 1))
    assert set(json.loads(timings.read_text())) == {"segment", "cells", "fit", "animate"}
    captured = capsys.readouterr()
    assert "parts" in captured.out
    assert captured.err.splitlines() == ["segment ...", "cells ...", "fit ...", "animate ..."]  # not a terminal


def test_progress_is_a_bar_on_a_terminal_and_nothing_when_quiet():
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    tty = Terminal()
    progress = Progress(stream=tty)
    for stage, fraction in (("segment", 0.0), ("bake", 0.0), ("bake", 0.5), ("done", 1.0)):
        progress(stage, fraction)
    progress.close()
    lines = tty.getvalue().split("\n")
    assert len(lines) == 3 and lines[-1] == ""  # one finished bar per stage
    assert lines[0].startswith("\rsegment  [") and lines[0].split("\r")[-1].startswith("segment  [" + "#" * 24 + "] 100%")
    assert "[" + "#" * 12 + " " * 12 + "]  50%" in lines[1] and lines[1].split("\r")[-1].startswith("bake     [#")
    broken = Terminal()
    with pytest.raises(ValueError), Progress(stream=broken) as progress:
        progress("fit", 0.0)
        raise ValueError("a failing stage")
    assert broken.getvalue().endswith("\n") and "100%" not in broken.getvalue()  # ended, not shown as finished
    quiet = Terminal()
    silent = Progress(quiet=True, stream=quiet)
    silent("segment", 0.0)
    silent.close()
    assert quiet.getvalue() == ""


@pytest.mark.parametrize("argv, message", [
    (["-k", "0"], "k"),
    (["-k", "12", "--shapes", "no-such-shape"], "no-such-shape"),
    (["-k", "12", "--offset", "-1"], "offset"),
    (["-k", "12", "--assign", "2"], "--assign"),
    (["-k", "12", "--assign", "2=no-such-shape"], "no-such-shape"),
])
def test_collage_command_errors(tmp_path, capsys, argv, message):
    out = tmp_path / "c.npz"
    assert main(["collage", "demo", *argv, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.slow
def test_collage_on_the_labels_of_another_sequence_of_the_same_mesh(tmp_path, cylinder, capsys):
    anim = cylinder[0]
    write_npz(tmp_path / "bend.npz", anim)
    write_npz(tmp_path / "back.npz", MeshAnimation(anim.faces, anim.positions[::-1].copy()))
    seg, out, timings = tmp_path / "seg.npz", tmp_path / "c.npz", tmp_path / "t.json"
    assert main(["segment", str(tmp_path / "bend.npz"), "-k", "4", "-o", str(seg)]) == 0
    assert main(["collage", str(tmp_path / "back.npz"), "--segmentation", str(seg), "--shapes", "fruit",
                 "-o", str(out), "--timings", str(timings)]) == 0
    assert set(json.loads(timings.read_text())) == {"cells", "fit", "animate"}  # no segmenting
    labels = np.load(seg)["face_labels"]
    with np.load(out) as data:
        assert int(data["count"]) == 4
        assert all(data[f"part_{i}_positions"].shape[0] == anim.n_frames for i in range(4))
    assert load_collage(out).face_labels.tolist() == labels.tolist()


def test_collage_with_bad_segmentation_exits_2_without_output(tmp_path, cylinder, capsys):
    anim = cylinder[0]
    write_npz(tmp_path / "cyl.npz", anim)
    labels = np.zeros(anim.n_faces, np.int32)
    np.savez(tmp_path / "fewer.npz", face_labels=labels[:-2], k=1)
    np.savez(tmp_path / "range.npz", face_labels=labels + 4, k=4)
    np.savez(tmp_path / "nolabels.npz", k=4)
    for bad, message in (("fewer.npz", "triangles"), ("range.npz", "outside 0..k-1"), ("nolabels.npz", "face_labels")):
        capsys.readouterr()
        out = tmp_path / "c.npz"
        assert main(["collage", str(tmp_path / "cyl.npz"), "--segmentation", str(tmp_path / bad), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {tmp_path / bad}") and message in err and err.count("\n") == 1
        assert not out.exists()
    assert main(["collage", str(tmp_path / "cyl.npz"), "-k", "3", "--segmentation", str(tmp_path / "range.npz"),
                 "-o", str(out)]) == 2  # one or the other
    assert "not allowed with" in capsys.readouterr().err and not out.exists()


@pytest.mark.slow
def test_every_part_lies_inside_its_cage(demo):
    from animcollage.animate.mvc import winding_numbers

    _, collage = demo
    for part in collage.parts:  # MeshDeform in Blender only moves what its cage holds
        t = part.reference_frame
        inside = winding_numbers(part.cage_positions[t], part.cage_faces, part.positions[t]) > 0.5
        assert inside.mean() > 0.995, (part.shape, inside.mean())


@pytest.mark.slow
def test_imperfect_real_world_mesh_still_gives_a_finite_collage():
    from animcollage.animation import MeshAnimation

    base = make_creature(n_frames=8).animation
    f, v = base.faces, base.n_vertices
    fin = base.positions[:, f[0, :2]].mean(axis=1, keepdims=True) + [0, 0.05, 0]
    positions = np.concatenate([base.positions, fin, base.positions[:, :1] + 5], axis=1)  # + an unused vertex
    faces = np.concatenate([f, [[f[0, 0], f[0, 0], f[0, 1]]], f[5:6], [[f[0, 0], f[0, 1], v]]])
    anim = MeshAnimation(faces, positions, name="imperfect")  # degenerate, duplicate and fin triangles
    report = anim.manifold_report()
    assert report["degenerate_faces"] == 1 and report["nonmanifold_edges"] > 0 and report["unused_vertices"] == 1
    collage = make_collage(anim, builtin_shapes(), Settings(k=4, samples=400))
    assert len(collage.parts) >= 4
    for part in collage.parts:
        assert np.isfinite(part.positions).all() and np.isfinite(part.cage_positions).all()


def test_bake_without_blender_says_what_to_do(monkeypatch, tmp_path, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "bpy" else real(name, *a))
    assert main(["bake", "demo", "-k", "8", "-o", str(tmp_path / "x.blend")]) == 2
    assert "needs Blender" in capsys.readouterr().err and not (tmp_path / "x.blend").exists()


def test_bake_hands_its_whole_argument_list_to_the_blender_side(monkeypatch):
    """Options and ``--help`` included, as they are, to the entry script run with this Python; its exit code."""
    import importlib.util
    import subprocess
    import sys
    from types import SimpleNamespace

    from animcollage.cli import ENTRY_SCRIPT

    real, runs = importlib.util.find_spec, []
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: object() if name == "bpy" else real(name, *a))
    monkeypatch.setattr(subprocess, "run", lambda argv: runs.append(argv) or SimpleNamespace(returncode=3))
    given = ["demo", "-k", "8", "--help", "-o", "x.blend", "--", "--frame"]
    assert main(["bake", *given]) == 3
    assert runs == [[sys.executable, str(ENTRY_SCRIPT), "--", "bake", *given]]


def _bending_bar(n_frames=5, angle=1.0, ripple=0.0):
    """A bar along x (length 2) bending about z more and more over the frames, as a cell; its skin
    ripples by ``ripple`` (a wave running along it), the small non-rigid motion a stiff part ignores."""
    bar = trimesh.creation.box(extents=[2.0, 0.3, 0.3]).subdivide_to_size(0.1)
    frames = []
    for t in range(n_frames):
        bend = angle * t / (n_frames - 1)
        x, y, z = bar.vertices.T
        a = bend * (x + 1) / 2  # 0 at the left end, ``bend`` at the right
        r = 2 / max(bend, 1e-9)
        y = y + ripple * np.sin(6 * np.pi * x + 2.0 * t) * np.sign(y)
        frames.append(np.stack([(r - y) * np.sin(a) - 1, r - (r - y) * np.cos(a), z], axis=1) if bend > 0
                      else np.stack([x, y, z], axis=1))
    cell = Cell(0, bar.faces.astype(np.int32), np.stack(frames).astype(np.float32),
                np.arange(len(bar.vertices), dtype=np.int32))
    shape = trimesh.creation.box(extents=[1.6, 0.2, 0.2]).subdivide_to_size(0.1)
    return cell, shape


@pytest.mark.slow
def test_a_larger_cage_offset_makes_a_stiffer_part():
    from animcollage.metrics import non_rigidity

    cell, shape = _bending_bar(ripple=0.03)
    diagonal = np.linalg.norm(np.ptp(cell.positions[0], axis=0))
    values = [non_rigidity(animate_part(cell, shape.vertices, shape.faces, 0, fraction * diagonal).positions)
              for fraction in (0.005, 0.015, 0.05, 0.15)]
    assert all(b < a for a, b in zip(values, values[1:])), values  # larger offset, stiffer part


def test_part_iou_follows_the_part_over_every_frame(tmp_path):
    cell, shape = _bending_bar()
    part = animate_part(cell, shape.vertices, shape.faces, 0, 0.05)
    assert part.iou.shape == (len(cell.positions),)
    truth = (1.6 * 0.2 * 0.2) / (2.0 * 0.3 * 0.3)  # the shape lies inside the bar
    assert abs(part.iou[0] - truth) < 0.05
    assert np.all((part.iou > 0.2) & (part.iou <= 1.0))
    from animcollage.animate.collage import Collage

    save_collage(tmp_path / "c.npz", Collage([part], np.zeros(3, np.int32)))
    np.testing.assert_allclose(load_collage(tmp_path / "c.npz").parts[0].iou, part.iou, rtol=1e-6)


@pytest.mark.slow
def test_a_shape_on_a_bending_sheet_is_pressed_onto_it_and_rides_it():
    """A sheet 1/100 as thick as long (an ear, a fin, a feather) bent by up to 70 degrees: no cage keeps a
    shape with volume inside it, so a fitted apple is pressed onto it (fit.place) and rides the cell's own
    surface ("surface" binding, the cell as its cage): it stays inside the sheet at every frame. The cell
    itself as its shape misses the cell's vertices by < 0.02x what the cell's best rigid motion misses."""
    from animcollage.fit.stage import Fit
    from animcollage.fit.register import fit_shape
    from animcollage.fit.conform import place
    from animcollage.library.model import select_shapes
    from animcollage.animate.mvc import winding_numbers

    sheet = trimesh.creation.box(extents=[2.0, 0.02, 0.5]).subdivide_to_size(0.1)
    x, y, z = sheet.vertices.T
    frames = [sheet.vertices.copy()]
    for a in (0.4, 0.8, 1.2):
        r = 2.0 / a
        frames.append(np.stack([(r - y) * np.sin(x / r), r - (r - y) * np.cos(x / r), z], axis=1))
    frames = np.stack(frames)
    cell = Cell(0, sheet.faces.astype(np.int32), frames.astype(np.float32),
                np.arange(len(sheet.vertices), dtype=np.int32))
    radius = 0.015 * np.linalg.norm(np.ptp(sheet.vertices, axis=0))
    apple = select_shapes(builtin_shapes(), "apple")[0]
    fit = Fit(0, "apple", 1, fit_shape(apple.vertices, apple.faces, frames[1], sheet.faces), 0.0, 0.0)
    part = animate_part(cell, place(apple, fit, cell), apple.faces, 1, radius)
    assert part.binding == "surface" and np.array_equal(part.cage_faces, cell.faces)
    for t in range(len(frames)):
        assert np.mean(winding_numbers(frames[t], sheet.faces, part.positions[t]) > 0.5) > 0.99, t

    itself = animate_part(cell, sheet.vertices, sheet.faces, 0, radius)
    miss = np.sqrt(((itself.positions - frames) ** 2).sum(axis=-1).mean(axis=-1))[1:]
    r, shift = kabsch(frames[0], frames[1:])
    rigid = np.sqrt(((frames[0] @ np.swapaxes(r, -1, -2) + shift[:, None] - frames[1:]) ** 2).sum(-1).mean(-1))
    assert np.all(miss < 0.02 * rigid), miss / rigid
    # the sheet has no voxel centre inside at 16 voxels along it: its IoU probes come from a finer grid
    assert itself.iou.min() > 0.9, itself.iou


def test_a_stiff_part_still_follows_a_thin_cell_that_squashes():
    """A bar squashed to half its thickness (and widened to keep its volume) keeps only the cage's share of
    that motion far from rest (kept_share = bend_share), but where the part would leave the bar by more than
    Settings.stray (thickness + offset), it keeps more; a larger offset never keeps more."""
    from animcollage.animate.collage import bend_share, kept_share
    from animcollage.settings import DEFAULTS
    from animcollage.geometry import thickness

    bar = trimesh.creation.box(extents=[2.0, 0.3, 0.3]).subdivide_to_size(0.1)
    squash = np.array([1.0, 0.95, 0.75, 0.5])
    frames = np.stack([bar.vertices * [1.0, s, 1 / s] for s in squash])
    rot, shift = kabsch(frames[0], frames)
    radii = (0.1, 0.3, 0.6)  # 0.4x to 1.7x the bar's breadth
    shares = [kept_share(frames[0], bar.faces, frames, rot, shift, radius, DEFAULTS.stray) for radius in radii]
    for radius, share in zip(radii, shares):
        assert share[0] == bend_share(frames[0], radius)  # nothing to stray from at rest
        stray = np.sqrt(((frames - frames[0] @ np.swapaxes(rot, -1, -2) - shift[:, None]) ** 2).sum(-1).mean(-1))
        kept = (1 - share) * stray  # what the part leaves out of the cell's motion
        assert np.all(kept <= DEFAULTS.stray * (thickness(bar.faces, frames[0]) + radius) + 1e-12)
        assert share[-1] > bend_share(frames[0], radius)
    assert np.all(np.diff(np.stack(shares), axis=0) <= 0)


@pytest.mark.slow
def test_a_collage_file_keeps_each_parts_binding(tmp_path):
    from animcollage.animate.collage import Collage
    from animcollage.errors import InputError

    cell, shape = _bending_bar()
    part = animate_part(cell, shape.vertices, shape.faces, 0, 0.05)
    sheet = dataclasses.replace(part, binding="surface")
    save_collage(tmp_path / "c.npz", Collage([part, sheet], np.zeros(3, np.int32)))
    assert [p.binding for p in load_collage(tmp_path / "c.npz").parts] == ["cage", "surface"]
    with np.load(tmp_path / "c.npz") as d:
        arrays = dict(d)
    del arrays["part_0_binding"]  # a file from before bindings: its parts sit in cages
    arrays["part_1_binding"] = np.array("glue")
    np.savez(tmp_path / "old.npz", **arrays)
    with pytest.raises(InputError, match="part 1 has binding 'glue'"):
        load_collage(tmp_path / "old.npz")
    arrays["part_1_binding"] = np.array("surface")
    np.savez(tmp_path / "old.npz", **arrays)
    assert [p.binding for p in load_collage(tmp_path / "old.npz").parts] == ["cage", "surface"]
