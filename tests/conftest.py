"""Shared fixtures: the real data in ../shared/data and small synthetic animations."""

import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"

# bpy reads these when first imported: Blender's user config, scripts and extensions of a test run
# live in a throw-away folder, never in the user's own (~/.config/blender).
BLENDER_HOME = tempfile.mkdtemp(prefix="animcollage-blender-")
for _kind in ("RESOURCES", "CONFIG", "SCRIPTS", "EXTENSIONS", "DATAFILES"):
    os.environ[f"BLENDER_USER_{_kind}"] = os.path.join(BLENDER_HOME, _kind.lower())
os.environ["ANIMCOLLAGE_CACHE"] = os.path.join(BLENDER_HOME, "animcollage-cache")  # descriptor cache of the run


_exit_status = 0


def pytest_sessionfinish(session, exitstatus):
    global _exit_status
    _exit_status = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    shutil.rmtree(BLENDER_HOME, ignore_errors=True)
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.version[:2] == (4, 2):
        # bpy 4.2 (the module, not Blender) segfaults in its C exit handlers (~SpaceType frees a Python
        # class after Python is gone) once a class with a property callback (poll, update, items) was
        # registered, as the add-on's settings are: end the process here, with pytest's exit status.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status)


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


@pytest.fixture(scope="session")
def toy_collage():
    """A hand-made collage for render tests: strawberry, watermelon and banana side by side along x.

    Y-up like the horse: each library shape (unit extent) stands with its z axis along +y inside
    an icosphere cage (radius 0.75, 162 vertices); over 4 frames every part rises 0.25 per frame
    and turns 20° per frame about its vertical axis. Part i is centred at (1.3 i, 0, 0) at frame 0.
    Returns (Collage, {name: Shape}).
    """
    import trimesh

    from animcollage.collage import Collage, Part
    from animcollage.library import builtin_shapes

    names = ("strawberry", "watermelon", "banana")
    shapes = {s.name: s for s in builtin_shapes() if s.name in names}
    cage = trimesh.creation.icosphere(subdivisions=2, radius=0.75)
    angles = np.radians(20.0) * np.arange(4)
    c, s = np.cos(angles), np.sin(angles)
    turn = np.zeros((4, 3, 3))  # about y
    turn[:, 0, 0], turn[:, 0, 2], turn[:, 2, 0], turn[:, 2, 2], turn[:, 1, 1] = c, s, -s, c, 1
    stand = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # library z onto y

    def move(points, center):
        lift = np.array([0.0, 0.25, 0.0]) * np.arange(4)[:, None]
        return (np.einsum("fij,vj->fvi", turn, points) + center + lift[:, None]).astype(np.float32)

    parts = []
    for i, name in enumerate(names):
        center = np.array([1.3 * i, 0.0, 0.0])
        parts.append(Part(i, name, 0, shapes[name].faces.astype(np.int32),
                          move(shapes[name].vertices @ stand.T, center),
                          cage.faces.astype(np.int32), move(cage.vertices, center)))
    return Collage(parts, np.zeros(0, np.int64)), shapes


@pytest.fixture(scope="module")
def addon():
    """The add-on's operators and panels registered from the source tree for one test module."""
    import operators
    import panels

    operators.register()
    panels.register()
    yield
    panels.unregister()
    operators.unregister()
