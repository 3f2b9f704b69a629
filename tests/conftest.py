"""Fixtures of every test: the real data in ../shared/data. Core tests (tests/core) need no bpy; Blender tests
(tests/blender) run the extension linked into a throw-away extension repository (see tests/blender/conftest.py).
"""

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"

os.environ["ANIMCOLLAGE_CACHE"] = CACHE = tempfile.mkdtemp(prefix="animcollage-cache-")  # the CLI's cache of a run


def pytest_unconfigure(config):
    shutil.rmtree(CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The folder of real sequences (../shared/data from the project root); it must exist."""
    assert SHARED.is_dir(), f"real data folder missing: {SHARED}"
    return SHARED


@pytest.fixture(scope="session")
def horse(shared_data):
    """The 48-frame galloping horse as a MeshAnimation."""
    from animcollage.io import load_animation

    return load_animation(shared_data / "horse-gallop")


@pytest.fixture(scope="session")
def cylinder(shared_data):
    """The bending cylinder (rest + 4 poses) and its dominant-bone labels per vertex.

    Returns (MeshAnimation, (V,) int labels).
    """
    from animcollage.animation import MeshAnimation
    from animcollage.io import read_obj

    d = shared_data / "cylinder"
    frames = [read_obj(d / "rest.obj")] + [read_obj(d / f"pose-{i}.obj") for i in range(1, 5)]
    anim = MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name="cylinder")
    lines = (d / "weights.DMAT").read_text().split()
    cols, rows = int(lines[0]), int(lines[1])
    weights = np.array(lines[2:], float).reshape(cols, rows)  # column by column: bones × vertices
    return anim, weights.argmax(axis=0)


@pytest.fixture
def textured_shapes(tmp_path):
    """A shapes folder holding ``Checker.obj`` with ``Checker.mtl`` and ``checker.png`` (8×8, red and blue
    quadrants): a closed box whose faces map the whole image (two triangles per side, corners 0..1).

    Returns (folder, (8, 8, 3) uint8 image, (12, 3, 2) corner texture coordinates as written).
    """
    import trimesh
    from PIL import Image

    folder = tmp_path / "textured"
    folder.mkdir()
    image = np.zeros((8, 8, 3), np.uint8)
    red, blue = (230, 30, 30), (30, 60, 230)
    image[:4, :4] = image[4:, 4:] = red
    image[:4, 4:] = image[4:, :4] = blue
    Image.fromarray(image).save(folder / "checker.png")
    box = trimesh.creation.box()
    corners = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    uv = corners[np.arange(len(box.faces)) % 2]
    lines = ["mtllib Checker.mtl"] + [f"v {x} {y} {z}" for x, y, z in box.vertices]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "usemtl skin"]
    for i, face in enumerate(box.faces):
        tex = (1, 2, 3) if i % 2 == 0 else (1, 3, 4)
        lines.append("f " + " ".join(f"{v + 1}/{t}" for v, t in zip(face, tex)))
    (folder / "Checker.obj").write_text("\n".join(lines) + "\n")
    (folder / "Checker.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd checker.png\n")
    return folder, image, uv
