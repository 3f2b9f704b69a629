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
