"""Robustness corpus (issue 26, item 6): rigged bodies in every scene format and scale, baked as an artist would.

    .venv/bin/python bench/corpus.py [--only NAME,...] [--quick] [--regenerate] [--keep] [--python PATH]
                                     [--generate-only]

The cases are made here with bpy, not kept in the repo: each in its own folder of the cache
(``$ANIMCOLLAGE_CORPUS``, else ``~/.cache/animcollage/corpus``), made again when it is missing, when
:data:`GENERATOR` changed, or with ``--regenerate``. A case is a body, rigged with a chain of
bones and Parent > With Automatic Weights, each bone keyed on frames 1..24 with the issue's bend
(XYZ Euler ``(0.6 sin(f/4 + i), 0, 0.3 cos(f/5 + i))`` for bone i), scaled, and written in one
format. Bodies (:data:`BODIES`): ``cylinder``, the issue's reference rig exactly (32 vertices,
radius 0.3, depth 3, subdivided with 12 cuts, so its n-gon caps of 416 vertices triangulate into
slivers: 220 of its 11644 triangles have less than 1e-9 square units at rest; 3 bones along Z;
object ``Arm``), ``uvsphere``, ``icosphere``, ``torus`` (6 bones
round its ring), ``suzanne`` (3 bones ear to ear; her eyes are separate pieces) and
``character`` (torso, head, arms and legs unioned into one piece, eyes and ears joined to it as
separate pieces; 6 bones). Formats (:data:`FORMATS`): ``blend``, ``fbx``, ``glb-smooth``,
``glb-flat`` (every face flat: the exporter splits the vertices between faces of different
normals), ``abc`` and ``obj`` (one OBJ per frame, written Y-up). Scales 0.001 to 1000 scale the
rigged body and its bones (the weights are computed at size 1: at 0.001 bone heat finds no
solution and leaves Suzanne without weights). :data:`CASES`
lists the spread: the reference in every format, every body as .blend, and every scale over
bodies and formats.

Each case folder holds the scene file (or ``frames/``), ``animation.npz`` (the mesh as the bake
reads it: :func:`operators.scene_io.read_scene_file` for a scene file, the core's OBJ reader for
the frames; float64, bit for bit the bake's input), ``truth.npz`` and ``case.json``.
``truth.npz``: ``face_bone`` (T,) int, each triangle's dominant bone (argmax of the bone weights
summed over its corners, -1 for none), ``main`` (T,) bool, the triangles of the main piece (the
largest edge-connected piece once coinciding vertices are welded: not an eye or an ear). The
weights are those of the rigged source; a vertex of the file gets those of the source vertex
that moves the same way in every frame (an exporter may split or reorder vertices and
triangulate otherwise), and the match is checked (:data:`EXACT`, :data:`MATCH`); on the .fbx and
.glb cases it agrees on every triangle with the weights the file itself holds.

Each case is baked with ``python -m animcollage bake INPUT [--object NAME] -k K -o out.blend
--timings timings.json --quiet`` (``--python`` chooses the interpreter) and printed as one row:

format, scale, triangles
    The case's format and scale, and the triangles the bake reads.
bones, k
    The rig's bones, and k, as many: separate pieces (Suzanne's eyes, the character's eyes and ears) join
    the patch they ride with.
parts bound
    Parts of the baked .blend (objects with ``operators.names.CELL``) whose MeshDeform or Surface
    Deform is bound, or that have none, and whose every vertex moves, their viewport mesh's too
    (:data:`CHECK_PARTS`); of all parts. Goal: all.
ARI
    Adjusted Rand index of the segmentation (the bake's own segment stage, in this process, at
    the same k and seed) against the dominant bones, over the main piece's triangles. Goal >= 0.8.
closure
    The cells' worst closure area ratio over cells and frames, :func:`animcollage.cells.closure.closure_ratios`
    (the closure's area over that of flat fans from each cut loop's centroid). Goal <= 3.
seconds
    Wall time of the bake command.
result
    ``ok``, or the bake's ``error:`` line. Its ``warning:`` lines are listed under the table.

A missed goal is marked ``!``. The exit code is 0 even when cases fail: it is a benchmark.

``--shared`` adds the shared sequences of ``../shared/data`` (:data:`SHARED`), baked the same way from their own
files at ``bench/quality.py``'s k, with their parts bound and worst closure ratio (no bones: ARI n/a; the
cylinder's is in ``bench/segment.py``). ``--only`` takes their names too.

For ``bench/quality.py``: :func:`corpus_rows` gives ``{"corpus/NAME": (loader, k)}`` like its
``SEQUENCES`` (the loader reads the cached ``animation.npz``; missing cases are generated first, in a
subprocess, so the caller needs no bpy).

Blender versions: the cases are written by the Blender running this script (bpy 5.0.1 in
``.venv``; 4.2 and 5.2 generate and bake ``--quick`` alike). A .blend saved by 5.0 does not open in
4.2 ("not a blend file"; 4.5 opens it with a warning), so ``--python .venv-bpy-4.2/bin/python``
fails the .blend cases; to bake them with 4.2, generate with it:
``ANIMCOLLAGE_CORPUS=DIR .venv-bpy-4.2/bin/python bench/corpus.py``.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from sklearn.metrics import adjusted_rand_score

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.cells.closure import closure_ratios  # noqa: E402
from animcollage.intake import weld_map  # noqa: E402
from animcollage.io import load_animation, read_npz  # noqa: E402
from animcollage.library.load import library_shapes
from animcollage.mesh import face_components  # noqa: E402
from animcollage.pipeline import Pipeline  # noqa: E402
from animcollage.settings import DEFAULTS, Settings  # noqa: E402
from bench.extension import blender_module  # noqa: E402  (the extension's Blender layer)
from bench.rigs import BODIES, FRAMES, rig, scale  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
CACHE = Path(os.environ.get("ANIMCOLLAGE_CORPUS", "~/.cache/animcollage/corpus")).expanduser()
GENERATOR = 4
"""Version of the generated files: bump it when a change here changes them, and every case is made again."""
EXACT = 1e-4
"""A file's vertices within this share of the diagonal of the rig's in every frame move as the rig does: files round
(FBX by 1.5e-6 units on the 3-unit cylinder). A case beyond it gets a note."""
MATCH = 1e-2
"""Beyond this share of the diagonal the file's vertices are too far from the rig's to take their weights: no ground
truth. Between EXACT and MATCH the exporter changed the motion itself (glTF keeps 4 bone influences per vertex:
0.3 % on the character)."""
GOALS = {"ari": 0.8, "closure": 3.0}
"""ARI at least, worst closure ratio at most; and every part bound, and the bake succeeding."""
BAKE_TIMEOUT = 900
"""Seconds after which a bake counts as hung: far beyond any corpus bake's time (bench/RESULTS.md)."""
Y_UP = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
"""Y-up file coordinates (x, y, z) to Blender's Z-up (x, -z, y): how the OBJ exporter's Y up, -Z forward is undone."""


# ----------------------------------------------------------------------------- the cases

@dataclass(frozen=True)
class Case:
    """One corpus case: a body of :data:`BODIES`, a format of :data:`FORMATS`, a scale."""

    body: str
    format: str
    scale: float

    @property
    def name(self) -> str:
        return f"{self.body}-{self.format}-{self.scale:g}"

    @property
    def folder(self) -> Path:
        return CACHE / self.name


FORMATS = ("blend", "fbx", "glb-smooth", "glb-flat", "abc", "obj")
"""The formats a case is written in (see :func:`_write`)."""
CASES = [Case(*spec) for spec in (
    # the reference rig in every format (its .blend, .fbx and flat-shaded .glb are the issue's own files)
    ("cylinder", "blend", 1), ("cylinder", "fbx", 1), ("cylinder", "glb-flat", 1), ("cylinder", "glb-smooth", 1),
    ("cylinder", "abc", 1), ("cylinder", "obj", 1),
    # every other body as a .blend
    ("uvsphere", "blend", 1), ("icosphere", "blend", 1), ("torus", "blend", 1), ("suzanne", "blend", 1),
    ("character", "blend", 1), ("character", "fbx", 1),
    # scales 0.001 .. 1000 over bodies and formats
    ("cylinder", "blend", 0.001), ("character", "glb-smooth", 0.001), ("uvsphere", "fbx", 0.01),
    ("icosphere", "glb-flat", 0.1), ("suzanne", "abc", 10), ("torus", "abc", 100), ("suzanne", "obj", 1000),
    ("cylinder", "fbx", 1000),
    # a low-poly game asset, exported flat-shaded: every triangle its own vertices
    ("animal", "glb-flat", 1), ("animal", "fbx", 1),
)]
QUICK = ("cylinder-blend-1", "cylinder-fbx-1", "cylinder-glb-flat-1", "torus-abc-100", "suzanne-obj-1000",
         "character-glb-smooth-0.001")
"""``--quick``: every format, four bodies, three scales."""


@dataclass(frozen=True)
class Shared:
    """A shared sequence baked as a row (``--shared``): its input under :data:`DATA`, the extra bake arguments
    (paths under :data:`DATA`), k as ``bench/quality.py`` bakes it."""

    name: str
    input: str
    base: str | None
    k: int
    scale = 1

    @property
    def format(self) -> str:
        return Path(self.input).suffix[1:] or "obj"

    @property
    def folder(self) -> Path:
        return CACHE / "shared" / self.name

    def info(self) -> dict:
        """The row's ``info`` as :func:`stamp` gives a case's (triangles from the file as the core or bpy reads it)."""
        path = DATA / self.input
        anim = scene_animation(path) if self.format in ("abc", "glb") else \
            load_animation(path, base=None if self.base is None else DATA / self.base)
        return dict(input=str(path), object=None, k=self.k, bones="-", triangles=anim.n_faces, match=None,
                    arguments=[] if self.base is None else ["--base", str(DATA / self.base)], animation=anim)


SHARED = [Shared(*spec) for spec in (
    ("horse", "horse-gallop", None, 35), ("lion", "lion-poses", None, 25), ("cat", "cat-poses", None, 25),
    ("chicken", "chicken-crossing/chicken.pc2", "chicken-crossing/base.obj", 45),
    ("pdance", "pdance/pdance.mdd", "pdance/base.obj", 20), ("pcow", "pcow/pcow.abc", None, 12),
    ("face", "face-poses/face.glb", None, 12), ("cylinder", "cylinder", None, 4),
)]


# ----------------------------------------------------------------------------- generation (bpy)

def _bone_weights(body, names) -> np.ndarray:
    """(V, B) float: each vertex's weight in the vertex group of each bone of ``names``.

    Blender has no bulk accessor for vertex-group weights, so this walks the vertices once (the corpus
    meshes have at most 6k)."""
    column = {g.index: names.index(g.name) for g in body.vertex_groups if g.name in names}
    rows = np.array([(v.index, column[g.group], g.weight) for v in body.data.vertices for g in v.groups
                     if g.group in column]).reshape(-1, 3)
    weights = np.zeros((len(body.data.vertices), len(names)))
    np.add.at(weights, (rows[:, 0].astype(int), rows[:, 1].astype(int)), rows[:, 2])
    return weights


def _write(case, body, folder) -> Path:
    """Write the open scene in ``case.format`` into ``folder``; returns the bake's input (file or frames folder)."""
    import bpy

    stem = folder / case.body
    if case.format == "blend":
        bpy.ops.wm.save_as_mainfile(filepath=str(stem.with_suffix(".blend")))
        return stem.with_suffix(".blend")
    if case.format == "fbx":
        bpy.ops.export_scene.fbx(filepath=str(stem.with_suffix(".fbx")))
        return stem.with_suffix(".fbx")
    if case.format.startswith("glb"):
        if case.format == "glb-smooth":
            body.data.shade_smooth()
        else:
            body.data.shade_flat()
        bpy.ops.export_scene.gltf(filepath=str(stem.with_suffix(".glb")), export_format='GLB')
        return stem.with_suffix(".glb")
    if case.format == "abc":
        bpy.ops.wm.alembic_export(filepath=str(stem.with_suffix(".abc")), start=1, end=FRAMES, as_background_job=False)
        return stem.with_suffix(".abc")
    frames = folder / "frames"  # body0001.obj ... body0024.obj
    frames.mkdir()
    bpy.ops.wm.obj_export(filepath=str(frames / f"{case.body}.obj"), export_animation=True, start_frame=1,
                          end_frame=FRAMES, forward_axis='NEGATIVE_Z', up_axis='Y', export_materials=False)
    return frames


def _trajectories(positions) -> np.ndarray:
    """(V, 3N): each vertex's positions in every frame of (N, V, 3), one row."""
    return positions.transpose(1, 0, 2).reshape(positions.shape[1], -1)


def ground_truth(anim, source, weights, y_up=False):
    """Each triangle's dominant bone and the main piece of ``anim`` (the file as the bake reads it).

    Parameters
    ----------
    anim : MeshAnimation
        The file's mesh; Y-up when ``y_up`` (OBJ), else in Blender's world space like ``source``.
    source : MeshAnimation
        The rigged body in Blender, evaluated on the same frames.
    weights : (V_source, B) float
        The source vertices' bone weights.

    Returns
    -------
    face_bone : (T,) int
        argmax of the weights summed over the corners (those of the matching source vertex), -1 for none.
    main : (T,) bool
        The largest edge-connected piece after welding.
    pieces : int
        The edge-connected pieces after welding.
    match : float
        The worst distance of a file vertex from its source vertex, in any frame, over the diagonal.
    """
    if anim.n_frames != source.n_frames:
        raise ValueError(f"the file has {anim.n_frames} frames, the rig {source.n_frames}")
    positions = anim.positions @ Y_UP.T if y_up else anim.positions
    nearest = cKDTree(_trajectories(source.positions)).query(_trajectories(positions))[1]
    diagonal = source.diagonal(0)
    match = float(np.linalg.norm(positions - source.positions[:, nearest], axis=2).max() / diagonal)
    face_weights = weights[nearest][anim.faces].sum(axis=1)
    face_bone = np.where(face_weights.max(axis=1) > 0, face_weights.argmax(axis=1), -1)
    piece = face_components(weld_map(positions, DEFAULTS.weld * diagonal)[anim.faces])
    main = piece == np.bincount(piece).argmax()
    return face_bone, main, int(piece.max()) + 1, match


def generate(case):
    """Make ``case``'s folder afresh (see the module docstring); ``case.json`` is written last."""
    import bpy

    scene_io = blender_module("operators.scene_io")
    shutil.rmtree(case.folder, ignore_errors=True)
    case.folder.mkdir(parents=True)
    with scene_io._silenced():  # Blender's operators and exporters talk on stdout and stderr
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        body, bones = BODIES[case.body]()
        armature = rig(body, bones)
        if case.scale != 1:
            scale(body, armature, case.scale)
        names = [b[0] for b in bones]
        weights = _bone_weights(body, names)
        source = scene_io.read_object_animation(bpy.context.scene, body)
        path = _write(case, body, case.folder)
        anim = load_animation(path) if case.format == "obj" else scene_io.read_scene_file(path)
    face_bone, main, pieces, match = ground_truth(anim, source, weights, y_up=case.format == "obj")
    np.savez_compressed(case.folder / "animation.npz", positions=anim.positions, faces=anim.faces.astype(np.int32),
                        name=anim.name, fps=anim.fps)  # float64: io.write_npz would round to float32
    np.savez_compressed(case.folder / "truth.npz", face_bone=face_bone, main=main, bones=np.array(names))
    data = dict(generator=GENERATOR, body=case.body, format=case.format, scale=case.scale, bones=len(bones),
                pieces=pieces, k=len(bones), input=path.name,
                object=None if case.format == "obj" else anim.name, vertices=anim.n_vertices, triangles=anim.n_faces,
                unweighted=int((weights.sum(axis=1) == 0).sum()), match=match, blender=bpy.app.version_string)
    (case.folder / "case.json").write_text(json.dumps(data, indent=2) + "\n")


def stamp(case):
    """The case's ``case.json`` if it is up to date, else None."""
    path = case.folder / "case.json"
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    same = (data.get("generator"), data.get("body"), data.get("format"), data.get("scale")) == \
           (GENERATOR, case.body, case.format, case.scale)
    return data if same else None


def corpus_rows(names=None) -> dict:
    """``{"corpus/NAME": (loader, k)}`` for the cases ``names`` (default all), as ``bench/quality.py``'s SEQUENCES.

    ``loader()`` reads the cached animation (a MeshAnimation); k is the case's bones.
    Missing or stale cases are generated first by this script with ``--generate-only``, in a subprocess (bpy).
    """
    chosen = [c for c in CASES if names is None or c.name in names]
    if any(stamp(c) is None for c in chosen):
        subprocess.run([sys.executable, __file__, "--generate-only", "--only", ",".join(c.name for c in chosen)],
                       check=True)
    made = [(c, stamp(c)) for c in chosen]
    return {f"corpus/{c.name}": ((lambda c=c: read_npz(c.folder / "animation.npz")), info["k"])
            for c, info in made if info is not None}  # a case Blender failed to make is left out


def scene_animation(path, name=None):
    """The animation of a scene file (a .abc, .glb, ...) as the bake reads it, as a MeshAnimation, for benches that
    run without bpy: read once by Blender's importers in a subprocess (``--read-scene``) and cached as an .npz
    (float64) in ``CACHE/scenes``, made again when the file changed."""
    path = Path(path).resolve()
    cached = CACHE / "scenes" / f"{path.stem}-{path.stat().st_mtime_ns}.npz"
    if not cached.is_file():
        cached.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, __file__, "--read-scene", str(path), str(cached)] + ([name] if name else []),
                       check=True)
    return read_npz(cached)


def _read_scene(path, out, name=None):
    """Write the animation of scene file ``path`` (object ``name``) as the bake reads it to ``out`` (.npz)."""
    scene_io = blender_module("operators.scene_io")
    with scene_io._silenced():
        anim = scene_io.read_scene_file(path, name)
    np.savez_compressed(out, positions=anim.positions, faces=anim.faces.astype(np.int32), name=anim.name, fps=anim.fps)


# ----------------------------------------------------------------------------- running a case

CHECK_PARTS = r"""
import json, sys
import bpy
import numpy as np
bpy.ops.wm.open_mainfile(filepath=sys.argv[1], load_ui=False)
cell = sys.argv[2]  # the parts' key, operators.names.CELL
scene = bpy.context.scene
parts = [o for o in bpy.data.objects if cell in o]
deforms = ("MESH_DEFORM", "SURFACE_DEFORM")
shown = {o: [o] + [c for c in o.children if c.type == "MESH"] for o in parts}  # a part and its viewport mesh
for o in (t for ts in shown.values() for t in ts):
    for m in o.modifiers:  # each evaluated by its own deform modifier, as renders see the part
        m.show_viewport = m.type in deforms or m.type != "NODES" and m.show_viewport
def positions(obj, depsgraph):
    mesh = obj.evaluated_get(depsgraph).to_mesh()
    co = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", co)
    obj.evaluated_get(depsgraph).to_mesh_clear()
    return co.reshape(-1, 3)
frames = {}
for f in (scene.frame_start, (scene.frame_start + scene.frame_end) // 2, scene.frame_end):
    scene.frame_set(f)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for t in (t for ts in shown.values() for t in ts):
        frames.setdefault(t, []).append(positions(t, depsgraph))
def follows(t):  # every vertex moves between the first, middle and last frame
    first, *rest = frames[t]
    return bool(np.any([np.any(p != first, axis=1) for p in rest], axis=0).all())
bound = sum(all(m.is_bound for t in ts for m in t.modifiers if m.type in deforms) and all(map(follows, ts))
            for ts in shown.values())
print("CORPUS " + json.dumps({"parts": len(parts), "bound": bound}))
"""
"""Run by the bake's interpreter on ``out.blend``: the parts and those bound, a part counting when its deform
modifiers and its viewport mesh's are bound (or it has none) and every vertex of both moves between the first,
middle and last frame (a bind can leave vertices still)."""


def _shown(path) -> str:
    """``path`` relative to the repo root when it is inside it (``.venv/bin/python``), else as it is."""
    path = Path(os.path.abspath(path))
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def bake(case, info, python, keep):
    """Bake ``case`` with ``python -m animcollage bake``; returns a dict: seconds, error, warnings, parts, bound."""
    out = case.folder / "out.blend"
    out.unlink(missing_ok=True)
    case.folder.mkdir(parents=True, exist_ok=True)
    command = [python, "-m", "animcollage", "bake", str(case.folder / info["input"]), "-k", str(info["k"]),
               "-o", str(out), "--timings", str(case.folder / "timings.json"), "--quiet"] + info.get("arguments", [])
    if info["object"] is not None:
        command[5:5] = ["--object", info["object"]]
    result = dict(command=f"cd {ROOT} && {' '.join([_shown(python)] + command[1:])}", parts=None, bound=None)
    start = time.perf_counter()
    try:
        run = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BAKE_TIMEOUT)
        lines = run.stderr.splitlines()
        errors = [ln for ln in lines if ln.startswith("error:")]
        result["error"] = errors[0] if errors else (None if run.returncode == 0 else f"exit code {run.returncode}")
        result["warnings"] = [ln for ln in lines if ln.startswith("warning:")]
    except subprocess.TimeoutExpired:
        result.update(error=f"error: no result after {BAKE_TIMEOUT} s", warnings=[])
    result["seconds"] = time.perf_counter() - start
    if result["error"] is None:
        check = subprocess.run([python, "-c", CHECK_PARTS, str(out), blender_module("operators.names").CELL],
                               capture_output=True, text=True)
        line = next((ln for ln in check.stdout.splitlines() if ln.startswith("CORPUS ")), None)
        if line is None:
            result["error"] = f"error: out.blend unreadable ({(check.stderr.strip().splitlines() or ['?'])[-1]})"
        else:
            result.update(json.loads(line[len("CORPUS "):]))
    if not keep:
        out.unlink(missing_ok=True)
    return result


def segmentation(case, info, shapes):
    """(ARI over the main piece or None, worst closure ratio) from the bake's own segment and cells stages."""
    anim = info["animation"] if "animation" in info else read_npz(case.folder / "animation.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # InputWarnings, e.g. more pieces than k
        pipeline = Pipeline(anim, shapes, Settings().replace(k=info["k"]))
        pipeline.segment()
        cells = pipeline.build_cells()
    closure = max(float(closure_ratios(c).max()) for c in cells)  # (N,) per cell: one per frame
    if info["match"] is None or info["match"] > MATCH:
        return None, closure
    truth = np.load(case.folder / "truth.npz")
    main = truth["main"]
    return adjusted_rand_score(truth["face_bone"][main], pipeline.face_labels[main]), closure


# ----------------------------------------------------------------------------- the table

def _cell(value, fmt, missed):
    """A figure of the table: n/a for None, ``!`` when ``missed``."""
    return "n/a" if value is None else f"{value:{fmt}}{' !' if missed else ''}"


def print_table(rows):
    print("| case | format | scale | triangles | bones | k | parts bound | ARI (main piece) | worst closure ratio "
          "| seconds | result |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for case, info, r in rows:
        bound = "-" if r.get("parts") is None else \
            f"{r['bound']}/{r['parts']}{' !' if r['bound'] < r['parts'] or not r['parts'] else ''}"
        ari = _cell(r.get("ari"), ".3f", r.get("ari") is not None and r["ari"] < GOALS["ari"])
        closure = _cell(r.get("closure"), ".2f", r.get("closure") is not None and r["closure"] > GOALS["closure"])
        seconds = "-" if r.get("seconds") is None else f"{r['seconds']:.1f}"
        result = "ok" if r["error"] is None else f"! {r['error']}"
        triangles, bones, k = ("-", "-", "-") if info is None else (info["triangles"], info["bones"], info["k"])
        print(f"| {case.name} | {case.format} | {case.scale:g} | {triangles} | {bones} | {k} | {bound} | {ari} "
              f"| {closure} | {seconds} | {result} |")


def missed(r) -> bool:
    """Whether a row misses a goal."""
    return (r["error"] is not None or r.get("parts") is None or r["bound"] < r["parts"] or not r["parts"]
            or (r.get("ari") is not None and r["ari"] < GOALS["ari"])
            or (r.get("closure") is not None and r["closure"] > GOALS["closure"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help=f"comma-separated case names ({', '.join(c.name for c in CASES)}), bodies "
                                   f"({', '.join(BODIES)}) or formats ({', '.join(FORMATS)})")
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    ap.add_argument("--shared", action="store_true", help=f"also the shared sequences ({', '.join(s.name for s in SHARED)})")
    ap.add_argument("--regenerate", action="store_true", help="make the cases again even if they are up to date")
    ap.add_argument("--keep", action="store_true", help="keep each case's out.blend")
    ap.add_argument("--python", default=sys.executable, help="interpreter with bpy that runs the bakes")
    ap.add_argument("--generate-only", action="store_true", help="make the missing cases and stop (no bakes)")
    ap.add_argument("--read-scene", nargs="+", metavar="PATH", help=argparse.SUPPRESS)  # for scene_animation()
    args = ap.parse_args()
    if args.read_scene:
        return _read_scene(*args.read_scene)
    names = set(args.only.split(",")) if args.only else set(QUICK) if args.quick else None
    unknown = (names or set()) - {c.name for c in CASES + SHARED} - set(BODIES) - set(FORMATS)
    if unknown:
        ap.error(f"unknown case(s) {', '.join(sorted(unknown))}")
    chosen = [c for c in CASES if names is None or names & {c.name, c.body, c.format}] + \
        [s for s in SHARED if (args.shared and names is None) or s.name in (names or ())]
    began = time.perf_counter()
    rows, shapes = [], None
    for case in chosen:
        if args.generate_only and isinstance(case, Shared):
            continue
        info = case.info() if isinstance(case, Shared) else None if args.regenerate else stamp(case)
        if info is None:
            print(f"  generating {case.name} in {case.folder}", file=sys.stderr, flush=True)
            try:
                generate(case)
                info = stamp(case)
            except Exception as e:  # a Blender that cannot export or read its own file: a row, not a crash
                rows.append((case, None, dict(error=f"error: generating: {type(e).__name__}: {e}")))
                continue
        if args.generate_only:
            continue
        print(f"  baking {case.name} ...", file=sys.stderr, flush=True)
        result = bake(case, info, args.python, args.keep)
        shapes = shapes or library_shapes()
        result["notes"] = [] if isinstance(case, Shared) else \
            [f"the file's vertices move up to {info['match']:.2g} of the diagonal from the rig's"
             f"{': no ground truth' if info['match'] > MATCH else ''}"] * (info["match"] > EXACT) + \
            [f"{info['unweighted']} vertices without bone weights"] * bool(info["unweighted"])
        try:
            result["ari"], result["closure"] = segmentation(case, info, shapes)
        except Exception as e:  # the bake's own stages failing here too: a note, not a crash
            result["notes"].append(f"segmentation: {type(e).__name__}: {e}")
        rows.append((case, info, result))
        print(f"    {result['seconds']:.1f} s, {result['error'] or 'ok'}", file=sys.stderr, flush=True)
    if args.generate_only:
        return
    print(f"command: {' '.join([_shown(sys.executable)] + sys.argv)}  (cache {CACHE}, bakes by "
          f"{_shown(args.python)})\n")
    print_table(rows)
    print(f"\ngoals: every part bound, ARI >= {GOALS['ari']}, worst closure ratio <= {GOALS['closure']}, "
          f"the bake succeeding  (! = missed)")
    for case, _, r in rows:
        for line in r.get("warnings", []) + r.get("notes", []):
            print(f"- {case.name}: {line}")
        if r["error"] is not None and "command" in r:
            print(f"- {case.name}: `{r['command']}`")
    failed = sum(r["error"] is not None for _, _, r in rows)
    print(f"\n{len(rows)} cases: {len(rows) - failed} baked, {failed} failed, {sum(missed(r) for _, _, r in rows)} "
          f"missing a goal; {time.perf_counter() - began:.0f} s in all")


if __name__ == "__main__":
    main()
