"""Benchmark of the cells stage on horse-gallop (goals of issue 4).

Prints: the cells stage time for all 48 frames (goal <= 3 s), whether every cell is closed,
consistently oriented and of positive volume in every frame (goal: all), how many skeleton
points and added cell vertices (the ribbons' skeleton points and the loops' centres) fall
outside the surface, and how the cells' volumes add up to the horse's. ``--compare`` also
measures the design alternative, the inner Voronoi pole depth.

    .venv/bin/python bench/cells.py [--k 35] [--compare]
"""

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.segment.stage import segment
from animcollage import geometry, mesh  # noqa: E402
from animcollage.cells.closure import build_cells
from animcollage.io import load_animation  # noqa: E402
from animcollage.cells.skeleton import medial_skeleton, vertex_normals
from animcollage.settings import Settings  # noqa: E402

_JITTER = np.array([1.234e-5, 2.345e-5])


def _crossings(points, tri, cell):
    """(M,) int: triangles (K, 3, 3) crossed by the ray from each point (M, 3) along +z; ray axis last."""
    lo = np.minimum(points[:, :2].min(0), tri[:, :, :2].min((0, 1)))
    pq = np.floor((points[:, :2] - lo) / cell).astype(np.int64)
    nx, ny = pq.max(0) + 1
    key = pq[:, 0] * ny + pq[:, 1]
    order = np.argsort(key, kind="stable")
    start = np.searchsorted(key[order], np.arange(nx * ny + 1))
    tlo = np.floor((tri[:, :, :2].min(1) - lo) / cell).astype(np.int64)
    thi = np.minimum(np.floor((tri[:, :, :2].max(1) - lo) / cell).astype(np.int64), [nx - 1, ny - 1])
    span = np.maximum(thi - tlo + 1, 0)
    count = span[:, 0] * span[:, 1]
    t = np.repeat(np.arange(len(tri)), count)  # (triangle, grid cell) pairs ...
    r = np.arange(len(t)) - np.repeat(np.cumsum(count) - count, count)
    cid = (tlo[t, 0] + r // span[t, 1]) * ny + tlo[t, 1] + r % span[t, 1]
    npts = start[cid + 1] - start[cid]
    t = np.repeat(t, npts)  # ... expanded to (triangle, point) pairs
    pidx = order[np.repeat(start[cid], npts) + np.arange(len(t)) - np.repeat(np.cumsum(npts) - npts, npts)]
    p = points[pidx, :2]
    a, b, c = tri[t, 0, :2], tri[t, 1, :2], tri[t, 2, :2]

    def edge(u, v):
        return (v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])

    w0, w1, w2 = edge(b, c), edge(c, a), edge(a, b)
    area = w0 + w1 + w2
    hit = (np.abs(area) > 1e-18) & (((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0)))
    w = np.stack([w0[hit], w1[hit], w2[hit]], 1) / area[hit, None]
    above = np.einsum("ij,ij->i", w, tri[t[hit], :, 2]) > points[pidx[hit], 2]
    return np.bincount(pidx[hit][above], minlength=len(points))


def inside(points, vertices, faces):
    """(M,) bool: point inside the mesh by majority of ray parity along x, y and z (copes with small holes)."""
    tri = np.asarray(vertices, float)[faces]
    ext = np.ptp(tri.reshape(-1, 3), axis=0)
    cell = float(np.sqrt(ext.prod() ** (2 / 3) * 4 / max(len(points), 1))) + 1e-12
    votes = np.zeros(len(points), int)
    for axis in range(3):
        order = [(axis + 1) % 3, (axis + 2) % 3, axis]
        q = np.asarray(points, float)[:, order]
        q[:, :2] += _JITTER * ext[order[:2]]
        votes += _crossings(q, tri[:, :, order], cell) % 2
    return votes >= 2


def voronoi_pole_depth(points, normals):
    """(V,) float: depth along the inner normal of each point's inner Voronoi pole (Amenta et al.)."""
    tets = Delaunay(points).simplices
    e = points[tets[:, 1:]] - points[tets[:, :1]]  # (M, 3, 3)
    cross = np.cross(e[:, [1, 2, 0]], e[:, [2, 0, 1]])
    det = 2 * np.einsum("ij,ij->i", e[:, 0], cross[:, 0])
    ok = np.abs(det) > 1e-15
    centre = points[tets[ok, 0]] + np.einsum("mi,mij->mj", (e[ok] ** 2).sum(2), cross[ok]) / det[ok, None]
    owner = tets[ok].ravel()
    d = np.repeat(centre, 4, axis=0) - points[owner]
    dist = np.linalg.norm(d, axis=1)
    inner = np.einsum("ij,ij->i", d, normals[owner]) < 0
    pole = np.full(len(points), -1)
    order = np.lexsort((dist, owner))  # last per owner = farthest
    order = order[inner[order]]
    pole[owner[order]] = order
    return np.where(pole >= 0, -np.einsum("ij,ij->i", d[pole], normals[owner[pole]]), 0.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=35)
    ap.add_argument("--compare", action="store_true", help="also measure the inner Voronoi pole depth")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    anim = load_animation(ROOT.parent / "shared" / "data" / "horse-gallop")
    t = time.perf_counter()
    labels = segment(anim, Settings(k=args.k)).face_labels
    print(f"segmentation: segment.segment, k={args.k} -> {len(np.unique(labels))} patches ({time.perf_counter() - t:.1f} s)")

    stage, skel = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        skeleton = medial_skeleton(anim)
        t1 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cells = build_cells(anim, labels, skeleton=skeleton)
        stage.append(time.perf_counter() - t0)
        skel.append(t1 - t0)
    print(f"cells stage, {anim.n_frames} frames, {anim.n_vertices} vertices: min {min(stage):.2f} s, "
          f"median {np.median(stage):.2f} s over {args.repeats} runs (skeleton {min(skel):.2f} s)  [goal <= 3 s]")
    for w in caught:
        print(f"  warning: {w.message}")

    closed = oriented = positive = 0
    added = []
    volumes = np.zeros(anim.n_frames)
    for c in cells:
        directed = mesh.face_edges(c.faces)
        closed += bool((mesh.edge_face_counts(c.faces) == 2).all())
        oriented += len(np.unique(directed, axis=0)) == len(directed)
        v = geometry.signed_volume(c.faces, c.positions.astype(float))
        positive += bool((v > 0).all())
        volumes += v
        added.append(c.positions[:, c.source_vertex == -1])
    n = len(cells)
    print(f"cells: {n}; closed {closed}/{n}, consistently oriented {oriented}/{n}, "
          f"positive volume in all frames {positive}/{n}  [goal: all]")
    print(f"added vertices per cell: median {int(np.median([(c.source_vertex == -1).sum() for c in cells]))}, "
          f"most {max((c.source_vertex == -1).sum() for c in cells)}")
    horse = geometry.signed_volume(anim.faces, anim.positions)
    ratio = volumes / horse
    print(f"sum of cell volumes / horse volume: min {ratio.min():.3f}, max {ratio.max():.3f} over frames")

    added = np.concatenate(added, axis=1)
    out_skel, out_added = [], []
    for f in range(anim.n_frames):
        out_skel.append(int((~inside(skeleton[f], anim.positions[f], anim.faces)).sum()))
        out_added.append(int((~inside(added[f], anim.positions[f], anim.faces)).sum()))
    print(f"skeleton points outside the surface per frame (of {anim.n_vertices}): "
          f"min {min(out_skel)}, median {int(np.median(out_skel))}, max {max(out_skel)}")
    print(f"added vertices outside the surface: {sum(out_added)} of {added.shape[1] * anim.n_frames} (all frames)")

    if args.compare:
        p = anim.positions[0]
        normals = vertex_normals(anim.faces, p)
        t = time.perf_counter()
        depth = voronoi_pole_depth(p, normals)
        t_pole = time.perf_counter() - t
        raw = medial_skeleton(anim, smoothing_iterations=0, spike_iterations=0)[0]
        for name, points in [("inner Voronoi pole depth", p - depth[:, None] * normals),
                             ("shrinking ball, no filter/smoothing", raw),
                             ("shrinking ball + filter + smoothing", skeleton[0])]:
            print(f"frame 0, {name}: {int((~inside(points, p, anim.faces)).sum())} points outside")
        print(f"one Voronoi (Delaunay) pole computation: {t_pole:.2f} s per frame")


if __name__ == "__main__":
    main()
