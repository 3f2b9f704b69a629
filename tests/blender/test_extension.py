"""`make extension` builds zips that Blender's tool validates; the zip for this machine installs and runs in bpy.

Each zip holds the wheels of both Pythons Blender uses (3.11: Blender 4.2 to 5.0, 3.13: 5.2), so
the same zip is installed by whichever bpy runs this test (see the README for the versions tried).

`make test` builds the zips once and passes their folder ($ANIMCOLLAGE_DIST); run alone, the
test builds them into a temporary folder (the wheel download into wheels/ happens only on the
first run on a machine). Blender's user folders point into a temporary folder (see
conftest.py), so the install touches nothing of the user's own Blender set-up.
"""

import email.parser
import importlib
import io
import os
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name, parse_wheel_filename

from bl_ext.dev.animcollage.animcollage.io import read_obj, write_obj

ROOT = Path(__file__).resolve().parents[2]
MANIFEST = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
ADDON_FILES = {"__init__.py", "blender_manifest.toml", "animcollage", "operators", "panels", "wheels"}
PYTHONS = {"cp311": "3.11", "cp313": "3.13"}
"""The wheels' Python tags: Blender 4.2 to 5.0 run Python 3.11, Blender 5.2 Python 3.13."""
BLENDER_NUMPY = {"3.11": "1.26.4", "3.13": "2.2.0"}
"""numpy of Blender (never bundled): 1.26.4 up to 5.0 (bpy 5.0.1 requires numpy<2), at least 2.2 in 5.2 (bpy 5.2.3)."""


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """The folder of the zips `make extension` built: $ANIMCOLLAGE_DIST (`make test` builds them once for
    every Blender it tests), or else a temporary folder it builds them into now."""
    if os.environ.get("ANIMCOLLAGE_DIST"):
        return Path(os.environ["ANIMCOLLAGE_DIST"]).resolve()
    dist = tmp_path_factory.mktemp("dist")
    run = subprocess.run(["make", "--no-print-directory", "extension", f"DIST={dist}"], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return dist


@pytest.fixture(scope="session")
def this_zip(built):
    """The zip for this machine's platform (Blender's naming, e.g. linux_x64)."""
    from bl_pkg.cli.blender_ext import platform_from_this_system

    return built / f"{MANIFEST['id']}-{MANIFEST['version']}-{platform_from_this_system().replace('-', '_')}.zip"


def _bundled_wheels(zip_path):
    """{wheel name in the zip: its bytes} and the generated manifest of that zip."""
    with zipfile.ZipFile(zip_path) as z:
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
        wheels = {n: z.read(n) for n in z.namelist() if n.endswith(".whl")}
    return wheels, manifest


def test_one_validated_zip_per_platform_with_only_the_addon(built):
    zips = sorted(p.name for p in built.glob("*.zip"))
    assert zips == sorted(f"animcollage-0.1.0-{p.replace('-', '_')}.zip" for p in MANIFEST["platforms"])
    for name in zips:
        wheels, manifest = _bundled_wheels(built / name)
        with zipfile.ZipFile(built / name) as z:
            names = z.namelist()
        assert {n.split("/")[0] for n in names} == ADDON_FILES
        assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".zip"))]
        platform = manifest["build"]["generated"]["platforms"]
        assert sorted(wheels) == sorted(w.removeprefix("./") for w in manifest["build"]["generated"]["wheels"])
        # Per Python, one wheel per distribution: the compiled ones for this platform only, plus the pure ones.
        for tag in PYTHONS:
            dists = [parse_wheel_filename(Path(w).name)[0] for w in wheels if w.split("-")[-3] in (tag, "py3")]
            assert len(dists) == len(set(dists)) == 14, (platform, tag, sorted(dists))
            assert "numpy" not in dists
        assert {w.split("-")[-3] for w in wheels} == {*PYTHONS, "py3"}


def test_bundled_wheels_are_the_pins_and_cover_their_dependencies(this_zip):
    """Every wheel is at its requirements.txt pin and every dependency it declares is bundled or is Blender's numpy."""
    pins = dict(line.split("==") for line in (ROOT / "requirements.txt").read_text().splitlines()
                if "==" in line and not line.startswith("#"))
    pins = {canonicalize_name(k): v.strip() for k, v in pins.items()}
    for wheel in MANIFEST["wheels"]:
        dist, version, _, _ = parse_wheel_filename(Path(wheel).name)
        assert pins[dist] == str(version), f"{wheel}: requirements.txt pins {dist}=={pins[dist]}"
    wheels, _ = _bundled_wheels(this_zip)
    for tag, python in PYTHONS.items():
        bundled = {}
        requires = []
        for name, data in wheels.items():
            if name.split("-")[-3] not in (tag, "py3"):
                continue  # the other Python's
            dist, version, _, _ = parse_wheel_filename(Path(name).name)
            bundled[dist] = str(version)
            with zipfile.ZipFile(io.BytesIO(data)) as whl:
                meta = next(n for n in whl.namelist() if n.endswith(".dist-info/METADATA"))
                text = whl.read(meta).decode()
            requires += [(dist, Requirement(r)) for r in email.parser.Parser().parsestr(text).get_all("Requires-Dist", [])]
        available = {**bundled, "numpy": BLENDER_NUMPY[python]}
        env = {"python_version": python, "python_full_version": f"{python}.0", "extra": ""}
        for dist, req in requires:
            if req.marker is not None and not req.marker.evaluate(env):
                continue  # an optional extra or another Python
            name = canonicalize_name(req.name)
            assert name in available, f"{dist} needs {req} on Python {python}, which is not bundled"
            assert req.specifier.contains(available[name], prereleases=True), \
                f"{dist} needs {req} on Python {python}, bundled {available[name]}"


def _rigged_tube(scene, n_frames, scene_io):
    """A closed tube (radius 0.2, 1.6 along z) skinned to a two-bone armature, both made in this Blender.

    The upper bone swings about x by up to 60° over frames 1..n_frames (keyframed pose); the
    vertices blend from the lower to the upper bone between heights 0.6 and 1.0. ``scene_io`` is
    the extension's module that makes the mesh object.
    """
    rings, segments = 17, 16
    around = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    heights = np.linspace(0, 1.6, rings)
    ring = np.stack([0.2 * np.cos(around), 0.2 * np.sin(around)], axis=1)
    vertices = np.concatenate([np.column_stack([np.tile(ring, (rings, 1)), np.repeat(heights, segments)]),
                               [[0, 0, 0], [0, 0, 1.6]]])
    r, k = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    a, b = r * segments + k, r * segments + (k + 1) % segments
    sides = np.concatenate([np.stack([a, b, b + segments], -1), np.stack([a, b + segments, a + segments], -1)])
    bottom, top = len(vertices) - 2, len(vertices) - 1
    caps = [(bottom, (i + 1) % segments, i) for i in range(segments)]
    caps += [(top, (rings - 1) * segments + i, (rings - 1) * segments + (i + 1) % segments) for i in range(segments)]
    tube = scene_io.mesh_object(vertices, np.concatenate([sides.reshape(-1, 3), caps]), scene.collection, "Tube")

    rig = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    lower = rig.data.edit_bones.new("Lower")
    lower.head, lower.tail = (0, 0, 0), (0, 0, 0.8)
    upper = rig.data.edit_bones.new("Upper")
    upper.head, upper.tail = (0, 0, 0.8), (0, 0, 1.6)
    upper.parent, upper.use_connect = lower, True
    bpy.ops.object.mode_set(mode='OBJECT')

    up = np.clip((vertices[:, 2] - 0.6) / 0.4, 0, 1)
    for name, weights in (("Lower", 1 - up), ("Upper", up)):
        group = tube.vertex_groups.new(name=name)
        for i in np.flatnonzero(weights):
            group.add([int(i)], float(weights[i]), 'REPLACE')
    tube.modifiers.new("Armature", 'ARMATURE').object = rig
    bone = rig.pose.bones["Upper"]
    bone.rotation_mode = 'XYZ'
    for frame in range(1, n_frames + 1):
        bone.rotation_euler = (np.radians(60) * (frame - 1) / (n_frames - 1), 0, 0)
        bone.keyframe_insert("rotation_euler", frame=frame)
    return tube


@pytest.fixture(scope="module")
def installed(this_zip, tmp_path_factory):
    """The zip installed into a throw-away extension repository and enabled, as Get Extensions > Install from Disk
    does. Gives ``module`` (the extension's package), ``load(name)`` (one of its modules), ``repo`` (the
    repository's module name) and ``command`` (what it registered as ``blender -c animcollage``)."""
    extensions_home = bpy.utils.user_resource('EXTENSIONS')
    assert extensions_home == os.environ["BLENDER_USER_EXTENSIONS"], "Blender's user folders must be temporary"
    assert "import_obj_sequence" not in dir(bpy.ops.animcollage), "registered by something else before the install"
    prefs = bpy.context.preferences
    repo = prefs.extensions.repos.new(name="animcollage test", module="animcollage_test",
                                      custom_directory=str(tmp_path_factory.mktemp("repo")))
    module = f"bl_ext.{repo.module}.{MANIFEST['id']}"
    commands, register = {}, bpy.utils.register_cli_command

    def registered(name, run):  # what Blender keeps for its -c argument
        commands[name] = run
        return register(name, run)

    bpy.utils.register_cli_command = registered
    try:
        result = bpy.ops.extensions.package_install_files(filepath=str(this_zip), repo=repo.module,
                                                          enable_on_install=True)
    finally:
        bpy.utils.register_cli_command = register
    assert result == {'FINISHED'} and module in prefs.addons, f"not enabled: {sorted(prefs.addons.keys())}"
    yield SimpleNamespace(module=module, repo=repo.module, command=commands.get("animcollage"),
                          load=lambda name: importlib.import_module(f"{module}.{name}"))
    bpy.ops.preferences.addon_disable(module=module)
    prefs.extensions.repos.remove(repo)
    assert "import_obj_sequence" not in dir(bpy.ops.animcollage)


def _tube_scene(installed, n_frames=4):
    """An empty file with the rigged tube playing on frames 1..n_frames as the Collage panel's Source (k 3)."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, n_frames
    tube = _rigged_tube(scene, n_frames, installed.load("operators.scene_io"))
    s = scene.animcollage
    s.source, s.auto_k, s.k, s.samples = tube, False, 3, 300
    return scene


def rendered(scene):
    """The mesh objects F12 renders: neither they nor every collection they are in (or its parents) hidden in
    renders."""
    parents = {}
    for collection in (scene.collection, *scene.collection.children_recursive):
        for child in collection.children:
            parents.setdefault(child.name, []).append(collection)

    def shown(collection):
        return not collection.hide_render and all(shown(p) for p in parents.get(collection.name, []))

    return {o for o in scene.objects if o.type == 'MESH' and not o.hide_render and any(map(shown, o.users_collection))}


EXPORTS = ("export_pov", "export_alembic", "export_usd")


def test_installs_into_bpy_and_runs(installed, tmp_path):
    extensions_home = bpy.utils.user_resource('EXTENSIONS')
    # The bundled wheels were unpacked into Blender's extension site-packages, which is on sys.path.
    python = f"{sys.version_info.major}.{sys.version_info.minor}"
    site = Path(extensions_home, ".local", "lib", f"python{python}", "site-packages")
    assert (site / "scipy").is_dir() and (site / "sklearn").is_dir() and (site / "trimesh").is_dir()
    assert str(site) in sys.path
    # Only this Python's wheels of the two in the zip were installed.
    (scipy_info,) = site.glob("scipy-*.dist-info")
    tag = next(t for t, v in PYTHONS.items() if v == python)
    assert f"Tag: {tag}-{tag}-" in (scipy_info / "WHEEL").read_text()

    assert bpy.types.ANIMCOLLAGE_OT_import_obj_sequence.__module__.startswith(installed.module + ".operators")
    # The installed operators reach the installed core.
    assert installed.load("operators.stages").animcollage.__name__ == installed.module + ".animcollage"


def test_run_all_leaves_a_scene_ready_for_f12_and_the_artists_things_alone(installed):
    """The whole pipeline in the installed extension (its core, its scipy/sklearn/trimesh) on an armature-skinned
    mesh made here. An artist's own collection named "Collage" survives Run All and a re-bake; of what Run All
    made or used only the collage renders; the exports wait for a collage; the cache is the extension's own
    folder."""
    scene = _tube_scene(installed)
    s, collages = scene.animcollage, installed.load("operators.collages")
    tube = s.source
    mine = bpy.data.collections.new("Collage")
    scene.collection.children.link(mine)
    chair = bpy.data.objects.new("Chair", bpy.data.meshes.new("Chair"))
    mine.objects.link(chair)
    lamp = bpy.data.objects.new("Lamp", bpy.data.meshes.new("Lamp"))
    scene.collection.objects.link(lamp)
    lamp.hide_render = True  # the artist's choice
    assert not any(getattr(bpy.ops.animcollage, name).poll() for name in EXPORTS)
    with pytest.raises(RuntimeError, match="Bake the collage first"):  # the greyed-out button's tooltip
        bpy.ops.animcollage.export_alembic(filepath="never.abc")

    assert bpy.ops.animcollage.run_all() == {'FINISHED'}
    first = collages.collage_of(scene, tube)
    assert first.name == "Tube Collage" and len(first.objects) >= 3
    assert all(p.modifiers["MeshDeform"].is_bound for p in first.objects)
    cache = Path(bpy.utils.user_resource('EXTENSIONS'), ".user", installed.repo, MANIFEST["id"], "cache")
    assert len(list((cache / "descriptors").glob("*.npy"))) >= 3  # where Blender keeps the extension's own files
    assert mine.name == "Collage" and list(mine.objects) == [chair] and mine.name in scene.collection.children
    assert rendered(scene) == set(first.objects) | {chair}  # not the source, the previews, the cages, the lamp
    assert tube.hide_render and lamp.hide_render and not chair.hide_render
    assert all(getattr(bpy.ops.animcollage, name).poll() for name in EXPORTS)

    kept = set(first.objects)
    assert bpy.ops.animcollage.bake() == {'FINISHED'}  # a re-bake of nothing changed: both collages as they were
    again = collages.collage_of(scene, tube)
    assert collages.collages(scene) == [again] and set(again.objects) == kept
    assert list(mine.objects) == [chair] and rendered(scene) == set(again.objects) | {chair}


def test_the_registered_command_bakes_from_the_installed_extension(installed, tmp_path, capsys):
    """``blender -c animcollage bake …``: the command Blender runs for -c, called as Blender calls it."""
    assert installed.command is not None, "the extension registered no command"
    scene = _tube_scene(installed)
    anim = installed.load("operators.scene_io").read_object_animation(scene, scene.animcollage.source)
    for i, frame in enumerate(anim.positions):
        write_obj(tmp_path / "tube" / f"{i + 1:04d}.obj", frame, anim.faces)
    height = anim.positions[0][anim.faces].mean(axis=1)[:, 2]  # three patches up the tube, not to segment again
    np.savez(tmp_path / "seg.npz", face_labels=np.digitize(height, [0.55, 1.05]).astype(np.int32), k=3)
    out = tmp_path / "tube.blend"
    assert installed.command(["bake", str(tmp_path / "tube"), "--segmentation", str(tmp_path / "seg.npz"),
                              "--shapes", "fruit", "--z-up", "-o", str(out), "--quiet"]) == 0
    assert out.is_file() and capsys.readouterr().out.splitlines()[-1].endswith(f"-> {out}")
    assert installed.command(["bake", str(tmp_path / "missing"), "-k", "3", "-o", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_a_new_k_returns_at_once_and_the_patches_follow(installed):
    scene = _tube_scene(installed)
    s, stages, live_k = scene.animcollage, installed.load("operators.stages"), installed.load("operators.live_k")
    assert bpy.ops.animcollage.segment() == {'FINISHED'} and s.patches == 3
    start = time.perf_counter()
    s.k = 4  # the slider's update
    assert time.perf_counter() - start < 0.1 and s.patches == 3
    assert bpy.app.timers.is_registered(live_k.resegment_now)
    bpy.app.timers.unregister(live_k.resegment_now)
    live_k.resegment_now()  # what the timer does once the slider rests
    assert s.patches == 4 == stages.stored_labels(s).max() + 1


def test_esc_stops_a_segment_within_half_a_second(installed, job_operator):
    """Esc in the middle of Segment's computation (the modal path of every stage button): the job stops at the next
    timer step and the scene is as it was; meanwhile the view can be turned, and clicks wait."""
    scene = _tube_scene(installed)
    s, stages, jobs = scene.animcollage, installed.load("operators.stages"), installed.load("operators.jobs")
    op = job_operator(jobs, stages.segment, stages.Job)
    op._start(bpy.context, threaded=True)
    while op._future is None:  # the frames read, then the segmentation sent to its thread
        assert op._step(bpy.context) is None

    def event(kind):
        return SimpleNamespace(type=kind, value='PRESS')

    assert op.modal(bpy.context, event('MIDDLEMOUSE')) == {'PASS_THROUGH'}  # orbiting the view
    assert op.modal(bpy.context, event('LEFTMOUSE')) == {'RUNNING_MODAL'}  # a click waits for the job
    start = time.perf_counter()
    assert op.modal(bpy.context, event('ESC')) == {'RUNNING_MODAL'}  # "cancelling…" in the status bar
    assert op.modal(bpy.context, event('TIMER')) == {'CANCELLED'}
    assert time.perf_counter() - start < 0.5
    assert op.log == [({'WARNING'}, "Job: cancelled; the scene is as it was")] and s.segmentation is None
    assert not jobs.busy()


def test_the_horse_imported_stands_upright(installed, shared_data, tmp_path):
    """File > Import > OBJ Sequence, Y up as the files are: the horse's height (its Y extent on disk) is its Z
    extent in Blender, and it is the Collage panel's Source. Two of its 48 frames are enough."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    (tmp_path / "horse").mkdir()
    for name in ("0001.obj", "0002.obj"):
        (tmp_path / "horse" / name).symlink_to(shared_data / "horse-gallop" / name)
    assert bpy.ops.animcollage.import_obj_sequence(directory=str(tmp_path / "horse")) == {'FINISHED'}
    horse = bpy.context.active_object
    assert bpy.context.scene.animcollage.source == horse
    vertices, _ = read_obj(shared_data / "horse-gallop" / "0001.obj")
    on_disk = np.ptp(vertices, axis=0)
    shown = np.ptp(installed.load("operators.scene_io").vertex_positions(horse.data, horse.matrix_world), axis=0)
    np.testing.assert_allclose(shown, on_disk[[0, 2, 1]], rtol=1e-5)  # x stays; the height is Blender's Z
