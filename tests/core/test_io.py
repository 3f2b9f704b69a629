"""Readers and writers on real and malformed files, the data model's validation and the CLI error contract."""

import os

import numpy as np
import pytest

from animcollage.animation import MeshAnimation
from animcollage.cli import main
from animcollage.errors import InputError
from animcollage.io import (load_animation, read_mdd, read_obj, read_obj_sequence, write_npz, write_obj,
                            write_pc2)

TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def tetra_animation(frames=3):
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    positions = np.stack([base + [0.1 * i, 0, 0] for i in range(frames)])
    return MeshAnimation(TETRA_FACES, positions, name="tetra")


def write_frames(folder, anim):
    folder.mkdir()
    for i, p in enumerate(anim.positions):
        write_obj(folder / f"f{i + 1}.obj", p, anim.faces)
    return folder


@pytest.mark.slow
def test_horse_sequence_reads_with_its_known_size(horse):
    assert (horse.n_frames, horse.n_vertices, horse.n_faces) == (48, 8431, 16843)
    report = horse.manifold_report()
    assert report["boundary_edges"] == 19 and not report["closed"] and report["components"] == 1
    # frames differ (it gallops) and the first vertex matches the file's first line
    assert np.abs(horse.positions[10] - horse.positions[0]).max() > 0.05
    np.testing.assert_allclose(horse.positions[0, 0], [-0.0227390159, 0.9790707, -0.636148499])


def test_obj_with_texture_indices_and_quads(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("# comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1\n")
    v, f = read_obj(path)
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_natural_frame_order(tmp_path):
    anim = tetra_animation(frames=12)
    read = read_obj_sequence(write_frames(tmp_path / "seq", anim))
    np.testing.assert_allclose(read.positions, anim.positions, atol=1e-6)  # f2 before f10


@pytest.mark.parametrize("text, where", [
    ("v 0 0 0\nv 1 0 x\nv 0 1 0\nf 1 2 3\n", ":2:"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", ":4:"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "outside"),
    ("v 0 0 0\n", "no faces"),
])
def test_malformed_obj_names_file_and_line(tmp_path, text, where):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(InputError, match=where) as info:
        read_obj(path)
    assert "bad.obj" in str(info.value)


def test_sequence_with_changed_connectivity_is_rejected(tmp_path):
    folder = write_frames(tmp_path / "seq", tetra_animation())
    v, f = read_obj(folder / "f2.obj")
    write_obj(folder / "f2.obj", v, f[::-1])
    with pytest.raises(InputError, match="f2.obj: frame 1 has other faces"):
        read_obj_sequence(folder)


def test_validation_of_the_data_model():
    anim = tetra_animation()
    with pytest.raises(InputError, match="at least 2 frames"):
        MeshAnimation(anim.faces, anim.positions[:1])
    bad = anim.positions.copy()
    bad[2, 3, 1] = np.nan
    with pytest.raises(InputError, match="frame 2: vertex 3"):
        MeshAnimation(anim.faces, bad)
    with pytest.raises(InputError, match="outside 0..3"):
        MeshAnimation(anim.faces + 1, anim.positions)


def test_npz_and_pc2_round_trips(tmp_path):
    anim = tetra_animation()
    write_npz(tmp_path / "a.npz", anim)
    back = load_animation(tmp_path / "a.npz")
    np.testing.assert_allclose(back.positions, anim.positions, atol=1e-6)
    assert np.array_equal(back.faces, anim.faces) and back.name == "tetra"

    write_obj(tmp_path / "base.obj", anim.positions[0], anim.faces)
    write_pc2(tmp_path / "a.pc2", anim)
    back = load_animation(tmp_path / "a.pc2", base=tmp_path / "base.obj")
    np.testing.assert_allclose(back.positions, anim.positions, atol=1e-6)
    with pytest.raises(InputError, match="--base"):
        load_animation(tmp_path / "a.pc2")


def test_pc2_keeps_its_start_frame_and_sample_rate(tmp_path):
    """A cache starting on frame 10 plays from frame 10; two samples a frame play at twice the fps."""
    anim = tetra_animation()
    write_obj(tmp_path / "base.obj", anim.positions[0], anim.faces)
    for name, start, rate in (("ten", 10.0, 1.0), ("half", 10.0, 0.5), ("bad", 10.0, 0.0)):
        head = np.array([(b"POINTCACHE2\0", 1, anim.n_vertices, start, rate, anim.n_frames)],
                        "S12,<i4,<i4,<f4,<f4,<i4").tobytes()
        (tmp_path / f"{name}.pc2").write_bytes(head + anim.positions.astype("<f4").tobytes())
    ten = load_animation(tmp_path / "ten.pc2", base=tmp_path / "base.obj")
    assert (ten.frame_start, ten.fps) == (10, 24.0)
    np.testing.assert_allclose(ten.positions, anim.positions, atol=1e-6)
    half = load_animation(tmp_path / "half.pc2", base=tmp_path / "base.obj", fps=25)
    assert (half.frame_start, half.fps) == (10, 50.0)
    with pytest.raises(InputError, match=r"bad.pc2: header has start frame 10 and sample rate 0[^\n]*$"):
        load_animation(tmp_path / "bad.pc2", base=tmp_path / "base.obj")
    write_pc2(tmp_path / "back.pc2", ten)
    assert load_animation(tmp_path / "back.pc2", base=tmp_path / "base.obj").frame_start == 10


def test_mdd_reader(tmp_path):
    anim = tetra_animation()
    n, v = anim.n_frames, anim.n_vertices
    data = (np.array([n, v], ">i4").tobytes() + np.arange(n, dtype=">f4").tobytes()
            + anim.positions.astype(">f4").tobytes())
    (tmp_path / "a.mdd").write_bytes(data)
    write_obj(tmp_path / "base.obj", anim.positions[0], anim.faces)
    back = read_mdd(tmp_path / "a.mdd", tmp_path / "base.obj")
    np.testing.assert_allclose(back.positions, anim.positions, atol=1e-6)
    (tmp_path / "short.mdd").write_bytes(data[:-4])
    with pytest.raises(InputError, match="short.mdd: header says 3 frames"):
        read_mdd(tmp_path / "short.mdd", tmp_path / "base.obj")


def test_mdd_reader_with_rest_frame(tmp_path):
    """Blender's exporter writes a rest frame before the frames (one block more than the header says)."""
    anim = tetra_animation()
    n, v = anim.n_frames, anim.n_vertices
    rest = anim.positions[0] + 5.0  # not a frame of the animation
    data = (np.array([n, v], ">i4").tobytes() + np.arange(n, dtype=">f4").tobytes()
            + rest.astype(">f4").tobytes() + anim.positions.astype(">f4").tobytes())
    (tmp_path / "b.mdd").write_bytes(data)
    write_obj(tmp_path / "base.obj", anim.positions[0], anim.faces)
    back = read_mdd(tmp_path / "b.mdd", tmp_path / "base.obj")
    assert back.n_frames == n
    np.testing.assert_allclose(back.positions, anim.positions, atol=1e-6)
    (tmp_path / "long.mdd").write_bytes(data + b"\0" * 4)
    with pytest.raises(InputError, match=r"long.mdd: header says 3 frames[^\n]*$"):
        read_mdd(tmp_path / "long.mdd", tmp_path / "base.obj")


def test_failed_write_leaves_no_file(tmp_path):
    anim = tetra_animation()

    class Boom(Exception):
        pass

    from animcollage.io import atomic_output

    with pytest.raises(Boom):
        with atomic_output(tmp_path / "out.npz") as tmp:
            tmp.write_bytes(b"partial")
            raise Boom
    assert os.listdir(tmp_path) == []
    write_npz(tmp_path / "out.npz", anim)
    assert os.listdir(tmp_path) == ["out.npz"]


@pytest.mark.slow
def test_cli_info_reports_the_horse(shared_data, capsys):
    assert main(["info", str(shared_data / "horse-gallop")]) == 0
    out = capsys.readouterr().out
    assert "frames:     48" in out and "triangles:  16843" in out and "19 boundary edges" in out


@pytest.mark.parametrize("argv, message", [
    (["info", "missing-folder"], "missing-folder: no such file or folder"),
    (["info"], "required: input"),
    (["frobnicate"], "invalid choice"),
])
def test_cli_errors_are_one_line_with_exit_2(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_an_internal_failure_is_one_line_too(monkeypatch, capsys):
    import animcollage.cli as cli

    def broken(args):
        raise RuntimeError("boom")

    monkeypatch.setattr(cli, "cmd_info", broken)
    monkeypatch.delenv("ANIMCOLLAGE_DEBUG", raising=False)
    assert main(["info", "demo"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: internal failure (RuntimeError: boom)") and err.count("\n") == 1
