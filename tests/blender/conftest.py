"""Blender tests: the extension linked into a throw-away extension repository, as Blender loads it.

Blender's user folders (config, scripts, extensions) point into a temporary folder before bpy
is first imported, so nothing of the user's own Blender set-up is read or touched. The add-on's
files are linked into the repository ``dev``: the extension is the package
``bl_ext.dev.animcollage`` and its core ``bl_ext.dev.animcollage.animcollage``, the one
identity they have in Blender. The ``addon`` fixture enables it for a test module.
"""

import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
HOME = tempfile.mkdtemp(prefix="animcollage-blender-")
for _kind in ("RESOURCES", "CONFIG", "SCRIPTS", "EXTENSIONS", "DATAFILES"):
    os.environ[f"BLENDER_USER_{_kind}"] = os.path.join(HOME, _kind.lower())

import bpy  # noqa: E402 (after the user folders are set)

REPO = "dev"
EXTENSION = f"bl_ext.{REPO}.animcollage"
ADDON_FILES = ("__init__.py", "blender_manifest.toml", "animcollage", "operators", "panels")
"""What the extension is made of (its zip holds these and the wheels, which the test venv already has)."""


def _link_extension():
    folder = Path(HOME, "repo", "animcollage")
    folder.mkdir(parents=True)
    for name in ADDON_FILES:
        (folder / name).symlink_to(ROOT / name)
    bpy.context.preferences.extensions.repos.new(name="Animation Collage source", module=REPO,
                                                 custom_directory=str(folder.parent), source='USER')


_link_extension()


_exit_status = 0


def pytest_sessionfinish(session, exitstatus):
    global _exit_status
    _exit_status = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    shutil.rmtree(HOME, ignore_errors=True)
    if bpy.app.version[:2] == (4, 2):
        # bpy 4.2 (the module, not Blender) segfaults in its C exit handlers (~SpaceType frees a Python
        # class after Python is gone) once a class with a property callback (poll, update, items) was
        # registered, as the add-on's settings are: end the process here, with pytest's exit status.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status)


def pytest_collection_modifyitems(items):
    """Every test of this folder needs bpy: it is marked ``blender`` (``pytest -m "not blender"`` leaves them out)."""
    for item in items:
        if HERE in item.path.resolve().parents:
            item.add_marker(pytest.mark.blender)


@pytest.fixture
def job_operator():
    """``job_operator(jobs, run, make_job=None)``: a :class:`JobOperator` of the extension's module ``jobs`` (the
    linked or the installed one), as Blender would make it for a button, running the job generator
    ``run(job)``; its reports in ``log``.

    ``make_job(context, backup)`` makes the job (default: the Backup). Drive it as Blender does: ``_start``,
    then ``_step`` (``execute``) or ``modal`` with events (``invoke``).
    """
    return _job_operator


def _job_operator(jobs, run, make_job=None):
    class Operator(jobs.JobOperator):
        bl_idname, bl_label = "test.job", "Job"

        def report(self, level, message):
            self.log.append((level, message))

        def make_job(self, context, backup):
            return backup if make_job is None else make_job(context, backup)

    operator = Operator()
    operator.log, operator.run = [], run
    return operator


@pytest.fixture(scope="module")
def addon():
    """The extension enabled, as Preferences > Add-ons does, for one test module."""
    assert bpy.ops.preferences.addon_enable(module=EXTENSION) == {'FINISHED'}
    yield
    bpy.ops.preferences.addon_disable(module=EXTENSION)


@pytest.fixture(scope="session")
def toy_collage():
    """A hand-made collage for render tests: strawberry, watermelon and banana side by side along x.

    Y-up like the horse: each library shape (unit extent) stands with its z axis along +y inside
    an icosphere cage (radius 0.75, 162 vertices); over 4 frames every part rises 0.25 per frame
    and turns 20° per frame about its vertical axis. Part i is centred at (1.3 i, 0, 0) at frame 0.
    Returns (Collage, {name: Shape}).
    """
    import trimesh

    from bl_ext.dev.animcollage.animcollage.animate.collage import Collage, Part
    from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes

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
                          move(shapes[name].vertices @ stand.T, center)[0],
                          cage.faces.astype(np.int32), move(cage.vertices, center)))
    return Collage(parts, np.zeros(0, np.int64)), shapes


@pytest.fixture(scope="session")
def povray():
    """Path of the povray binary."""
    path = shutil.which("povray")
    if path is None:
        pytest.fail("POV-Ray is missing: `make test` installs Debian's povray (or apt-get install povray)")
    return path


@pytest.fixture(scope="module")
def baked(toy_collage, request):
    """The toy collage baked Z-up in an empty scene with a camera and lights, its pictures of the requesting
    module's ``SIZE`` (width, height); returns the scene."""
    from bl_ext.dev.animcollage.operators import bake, bake_file, collages, render

    collage, shapes = toy_collage
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = request.module.SIZE
    bake.bake_collage(scene, collage, shapes, matrix=bake_file.Y_UP)
    render.frame_subject(scene, collages.collage_points(scene))
    assert scene.camera.animation_data is None  # rising a little in place: a still camera
    return scene
