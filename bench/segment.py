"""Rigid segmentation benchmark (issues 3 and 13): k patches exactly, rigidity, connectivity, ground truth, time.

One row each for horse-gallop at k=35 and k=17, the bending cylinder (k=4; ground-truth skinning),
the demo creature (k = its parts; ground-truth parts), lion-poses and pdance (k=auto): the patch
count (it must equal k, or the eigengap's choice), the rigid residual (RMS Kabsch fit error of
the patches over all frames, a fraction of the bounding-box diagonal), the patches that are
not edge-connected, the adjusted Rand index against the ground truth (per triangle: the
dominant bone of most of its corners; per vertex: the patch of most of its triangles), the
seconds of :func:`animcollage.segment.stage.segment` (loading excluded; the median of ``--repeat``
fresh runs after a warm-up), and the live-k seconds (another k from the run's cached
:class:`~animcollage.segment.stage.MotionAnalysis`: the median over k-2, k-1, k+1 and k+2).

Dem Bones (``py-dem-bones`` 0.13.1 from PyPI: SSDR with rigid bones, one influence per vertex,
20 iterations, every core) runs at the same k on the horse and pdance, in a scratch venv made
on first use (``--dem-bones-venv``, default /tmp/dembones-venv); its vertex bones become face
labels by the majority of the corners, measured with the same residual.

Goals: horse residual below Dem Bones' (k=35 < 0.00478, k=17 < 0.00788 in ../shared/data/README.md)
with 0 disconnected and patches = k; live k <= 0.3 s on the horse; cylinder ARI per triangle
>= 0.95; time (``ours/DB``) <= 0.25 x Dem Bones' on the horse and <= 0.5 x on pdance (long).

    .venv/bin/python bench/segment.py [--repeat 3] [--no-dem-bones] [--dem-bones-venv DIR]
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from sklearn.metrics import adjusted_rand_score

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

from animcollage.animation import MeshAnimation  # noqa: E402
from animcollage.data.creature import make_creature
from animcollage.io import load_animation, read_obj  # noqa: E402
from animcollage.segment.patches import disconnected_patches
from animcollage.segment.rigid import rigid_residual
from animcollage.segment.stage import segment
from animcollage.settings import Settings  # noqa: E402

DEM_BONES_README = {35: 0.00478, 17: 0.00788}  # horse residuals in ../shared/data/README.md
DEM_BONES_RUN = """
import sys, time
import numpy as np
import py_dem_bones
data = np.load(sys.argv[1])
start = time.perf_counter()
result = py_dem_bones.solve_skinning(data["positions"][0], data["positions"], int(sys.argv[2]),
                                     faces=data["faces"].tolist(), max_influences=1, iterations=20)
np.savez(sys.argv[3], bones=result.weights.argmax(axis=0), seconds=time.perf_counter() - start)
"""


def load_cylinder():
    """The bending cylinder (rest + 4 poses) and its dominant bone per vertex."""
    d = DATA / "cylinder"
    frames = [read_obj(d / "rest.obj")] + [read_obj(d / f"pose-{i}.obj") for i in range(1, 5)]
    anim = MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name="cylinder")
    values = (d / "weights.DMAT").read_text().split()
    weights = np.array(values[2:], float).reshape(int(values[0]), int(values[1]))
    return anim, weights.argmax(axis=0)


def majority(faces, vertex_labels):
    """(T,) the label of most of each triangle's corners (of the first corner when all differ)."""
    corner = vertex_labels[faces]
    return np.where(corner[:, 1] == corner[:, 2], corner[:, 1], corner[:, 0])


def vertex_labels(faces, face_labels, n_vertices):
    """(V,) label of the majority of each vertex's triangles."""
    votes = np.zeros((n_vertices, face_labels.max() + 1))
    np.add.at(votes, (faces.ravel(), np.repeat(face_labels, 3)), 1)
    return votes.argmax(axis=1)


def timed(anim, k, repeat):
    """Segment once to warm up, then ``repeat`` times; returns (Segmentation, median seconds)."""
    seg = segment(anim, Settings(k=k))
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        again = segment(anim, Settings(k=k))
        runs.append(time.perf_counter() - start)
        assert np.array_equal(again.face_labels, seg.face_labels), "same seed gave different labels"
    return seg, statistics.median(runs)


def live_seconds(anim, seg):
    """Median seconds of a new k (k-2, k-1, k+1, k+2) from the cached motion analysis; each gives that k."""
    runs = []
    for k in (seg.k - 2, seg.k - 1, seg.k + 1, seg.k + 2):
        start = time.perf_counter()
        other = segment(anim, Settings(k=k), analysis=seg.analysis)
        runs.append(time.perf_counter() - start)
        assert other.k == k and other.analysis is seg.analysis
    return statistics.median(runs)


def dem_bones(venv: Path, anim, k):
    """Dem Bones at ``k`` bones in the scratch venv (made on first use): (face labels (T,), seconds)."""
    python = venv / "bin" / "python"
    if not python.exists():
        subprocess.run(["python3", "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "py-dem-bones==0.13.1", "numpy"], check=True)
    with tempfile.TemporaryDirectory() as tmp:
        np.savez(Path(tmp) / "in.npz", positions=anim.positions, faces=anim.faces)
        subprocess.run([str(python), "-c", DEM_BONES_RUN, str(Path(tmp) / "in.npz"), str(k), str(Path(tmp) / "out.npz")],
                       check=True)
        with np.load(Path(tmp) / "out.npz") as out:
            return majority(anim.faces, out["bones"]), float(out["seconds"])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed runs after the warm-up (default 3)")
    parser.add_argument("--no-dem-bones", action="store_true", help="skip Dem Bones")
    parser.add_argument("--dem-bones-venv", type=Path, default=Path("/tmp/dembones-venv"),
                        help="scratch venv with py-dem-bones (made on first use; default /tmp/dembones-venv)")
    args = parser.parse_args()

    horse = load_animation(DATA / "horse-gallop")
    cylinder, bones = load_cylinder()
    creature = make_creature()
    pdance = load_animation(DATA / "pdance" / "pdance.mdd", base=DATA / "pdance" / "base.obj")
    cases = [("horse k=35", horse, 35, None, True), ("horse k=17", horse, 17, None, True),
             ("cylinder k=4", cylinder, 4, majority(cylinder.faces, bones), False),
             (f"creature k={len(creature.part_names)}", creature.animation, len(creature.part_names),
              creature.face_labels, False),
             ("lion-poses k=auto", load_animation(DATA / "lion-poses"), "auto", None, False),
             ("pdance k=auto", pdance, "auto", None, True)]
    print(f"{'sequence':<18} {'patches':>7} {'residual':>9} {'discon.':>7} {'ARI tri/vert':>12} {'seconds':>8} "
          f"{'live k s':>8} | {'Dem Bones: residual':>19} {'discon.':>7} {'seconds':>8} {'ours/DB':>7}")
    for name, anim, k, truth, compare in cases:
        seg, seconds = timed(anim, k, args.repeat)
        live = live_seconds(anim, seg)
        ari = "-"
        if truth is not None:
            per_vertex = (adjusted_rand_score(bones, vertex_labels(anim.faces, seg.face_labels, anim.n_vertices))
                          if anim is cylinder else None)
            per_triangle = adjusted_rand_score(truth, seg.face_labels)
            ari = (f"{per_triangle:.3f}" + ("!" if anim is cylinder and per_triangle < 0.95 else "")
                   + (f"/{per_vertex:.3f}" if per_vertex else ""))
        shown = f"{seg.k}" + (f" (eigengap {seg.eigengap_k})" if seg.eigengap_k else "")
        row = (f"{name:<18} {shown:>7} {rigid_residual(anim, seg.face_labels):>9.5f} "
               f"{disconnected_patches(anim.faces, seg.face_labels):>7} {ari:>12} {seconds:>8.2f} {live:>8.3f}"
               + ("!" if anim is horse and live > 0.3 else ""))
        if compare and not args.no_dem_bones:
            labels, dem_seconds = dem_bones(args.dem_bones_venv, anim, seg.k)
            readme = f" (README {DEM_BONES_README[seg.k]})" if anim is horse else ""
            ratio, ratio_goal = seconds / dem_seconds, 0.25 if anim is horse else 0.5
            row += (f" | {rigid_residual(anim, labels):>10.5f}{readme:>9} {disconnected_patches(anim.faces, labels):>7} "
                    f"{dem_seconds:>8.2f} {ratio:>7.2f}" + ("!" if ratio > ratio_goal else ""))
        print(row, flush=True)
    print("'!' marks a missed goal: cylinder ARI per triangle >= 0.95, live k <= 0.3 s (horse), "
          "ours/DB <= 0.25 (horse), <= 0.5 (pdance)")


if __name__ == "__main__":
    main()
