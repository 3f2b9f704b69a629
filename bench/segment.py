"""Rigid segmentation benchmark: residual, disconnected patches, label count and seconds.

Goals (issue 3; Dem Bones figures from ../shared/data/README.md, measured on this machine):
horse-gallop k=35 residual < 0.00478 with 0 disconnected patches, k=17 < 0.00788, about 2 s at
k=35; cylinder ARI >= 0.9 against the dominant bone at k=4. Also prints the procedural
creature (ARI against its parts) and the eigengap's choice for k=auto. Seconds are wall time of
:func:`animcollage.segment.segment` (loading excluded), the median of ``--repeat`` runs after one
warm-up run.

    .venv/bin/python bench/segment.py [--repeat 3] [--no-creature]

Dem Bones itself is not run: the README's figures are printed beside ours (the py-dem-bones
0.13 binding's weight getter does not return the computed weights).
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from sklearn.metrics import adjusted_rand_score

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

from animcollage.animation import MeshAnimation  # noqa: E402
from animcollage.io import load_animation, read_obj  # noqa: E402
from animcollage.segment import disconnected_patches, rigid_residual, segment  # noqa: E402

DEM_BONES = {35: (0.00478, 14, 5.2), 17: (0.00788, 3, 2.6)}  # residual, disconnected, seconds


def load_cylinder():
    """The bending cylinder (rest + 4 poses) and its dominant bone per vertex."""
    d = DATA / "cylinder"
    frames = [read_obj(d / "rest.obj")] + [read_obj(d / f"pose-{i}.obj") for i in range(1, 5)]
    anim = MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name="cylinder")
    values = (d / "weights.DMAT").read_text().split()
    weights = np.array(values[2:], float).reshape(int(values[0]), int(values[1]))
    return anim, weights.argmax(axis=0)


def vertex_labels(faces, face_labels, n_vertices):
    """(V,) label of the majority of each vertex's triangles."""
    votes = np.zeros((n_vertices, face_labels.max() + 1))
    np.add.at(votes, (faces.ravel(), np.repeat(face_labels, 3)), 1)
    return votes.argmax(axis=1)


def timed(anim, k, repeat, **kw):
    """Segment once to warm up, then ``repeat`` times; returns (Segmentation, median seconds, first seconds)."""
    start = time.perf_counter()
    seg = segment(anim, k=k, **kw)
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        again = segment(anim, k=k, **kw)
        runs.append(time.perf_counter() - start)
        assert np.array_equal(again.face_labels, seg.face_labels), "same seed gave different labels"
    return seg, (statistics.median(runs) if runs else first), first


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed runs after the warm-up (default 3)")
    parser.add_argument("--no-creature", action="store_true", help="skip the procedural creature")
    args = parser.parse_args()

    horse = load_animation(DATA / "horse-gallop")
    print(f"horse-gallop: {horse.n_frames} frames, {horse.n_vertices} vertices, {horse.n_faces} triangles")
    for k in (35, 17):
        seg, seconds, first = timed(horse, k, args.repeat)
        res = rigid_residual(horse, seg.face_labels)
        disc = disconnected_patches(horse.faces, seg.face_labels)
        goal_res, goal_disc, goal_s = DEM_BONES[k]
        print(f"  k={k}: residual {res:.5f} (Dem Bones {goal_res}), {disc} disconnected (Dem Bones {goal_disc}), "
              f"{seg.k} labels, {seconds:.2f} s (first run {first:.2f} s; Dem Bones {goal_s} s)"
              f"  -> {'PASS' if res < goal_res and disc == 0 else 'FAIL'}")
        plain = segment(horse, k=k, refine=False)
        print(f"        without refinement: residual {rigid_residual(horse, plain.face_labels):.5f}, "
              f"{plain.k} labels")
        exact = segment(horse, k=k, min_patch=float("inf"))  # fold every cut-off piece, split none
        print(f"        min_patch=inf: residual {rigid_residual(horse, exact.face_labels):.5f}, "
              f"{disconnected_patches(horse.faces, exact.face_labels)} disconnected, {exact.k} labels")
    seg, seconds, _ = timed(horse, "auto", 0)
    print(f"  k=auto: eigengap chose {seg.eigengap_k}, {seg.k} labels, residual "
          f"{rigid_residual(horse, seg.face_labels):.5f}, {seconds:.2f} s")

    cyl, bones = load_cylinder()
    for k in (4, "auto"):
        seg, seconds, _ = timed(cyl, k, 0)
        per_vertex = adjusted_rand_score(bones, vertex_labels(cyl.faces, seg.face_labels, cyl.n_vertices))
        triangle_bone = np.array([np.bincount(bones[f], minlength=4).argmax() for f in cyl.faces])
        per_triangle = adjusted_rand_score(triangle_bone, seg.face_labels)
        chose = f", eigengap chose {seg.eigengap_k}" if seg.eigengap_k else ""
        print(f"cylinder k={k}: ARI {per_vertex:.3f} per vertex, {per_triangle:.3f} per triangle, {seg.k} labels"
              f"{chose}, residual {rigid_residual(cyl, seg.face_labels):.5f}, {seconds:.2f} s"
              + (f"  -> {'PASS' if per_vertex >= 0.9 else 'FAIL'}" if k == 4 else ""))

    if not args.no_creature:
        from animcollage.creature import make_creature

        creature = make_creature()
        anim, truth = creature.animation, creature.face_labels
        n_parts = len(creature.part_names)
        for k in (n_parts, "auto"):
            seg, seconds, _ = timed(anim, k, 0)
            chose = f", eigengap chose {seg.eigengap_k}" if seg.eigengap_k else ""
            print(f"creature k={k}: ARI {adjusted_rand_score(truth, seg.face_labels):.3f}, {seg.k} labels{chose}, "
                  f"residual {rigid_residual(anim, seg.face_labels):.5f} (ground truth "
                  f"{rigid_residual(anim, truth):.5f}), "
                  f"{disconnected_patches(anim.faces, seg.face_labels)} disconnected, {seconds:.2f} s")


if __name__ == "__main__":
    main()
