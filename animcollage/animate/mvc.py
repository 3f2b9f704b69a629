"""Mean value coordinates for closed triangle meshes (Ju, Schaefer and Warren 2005; Floater,
Kós and Reimers 2005), and the deformation they drive.

The coordinates of a point x with respect to a closed mesh with vertices p_j are weights
w_j(x), summing to 1, with sum_j w_j(x) p_j = x (linear precision). They are defined
everywhere off the surface: inside they are the mean value interpolant, outside they are
its signed continuation (weights may be negative), and on a triangle they become that
triangle's barycentric coordinates. Moving the mesh vertices and recombining with fixed
weights deforms space smoothly; an affine map of the mesh moves every point by the same
affine map.

Per point x and triangle (unit vectors u_i from x to the corners, distances d_i), the
integral of the unit direction over the spherical triangle is m = 1/2 sum_i theta_i n_i,
with theta_i the arc opposite corner i and n_i = e_i / |e_i|, e_i = u_{i+1} x u_{i+2};
writing m = sum_i lambda_i u_i gives lambda_i = e_i . m / det(u_0, u_1, u_2), and the
triangle's share of corner i's weight is lambda_i / d_i. The dot products e_i . e_j come
from the arcs' cosines alone (Binet-Cauchy), so the work per point-triangle pair is a few
scalar operations on per-edge arcs. Points in a triangle's plane are handled exactly: on
the triangle the row becomes its barycentric coordinates; outside it the triangle
contributes nothing (its solid angle vanishes). The work is vectorised over points x
triangles, in batches of points. For an open mesh the rows still sum to 1, so affine maps
are still reproduced, but ``W @ vertices`` misses the points by about the holes' solid angle.
"""

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..geometry import cross, norm, signed_volume, triangle_normals
from ..mesh import unique_edges

# x lies in a triangle's plane when its height over the plane is below this fraction of its
# distance to the nearest corner: near the triangle the general formula's relative error is
# then ~1e-16 / height and the in-plane limit's ~height, so both are ~1e-8.
_PLANE = 1e-8
# A signed barycentric coordinate above -_EDGE counts as on the triangle.
_EDGE = 1e-9
# A point closer than this fraction of the mesh size to a vertex takes that vertex's weight.
_VERTEX = 1e-12
# Point-triangle pairs per batch (about 50 float64 numbers each are alive at once, 6.5 MB: cache-sized; larger
# batches were slower, smaller ones no faster).
_PAIRS = 1 << 14
# Fewest points per batch: the (vertex, coordinate, point) arrays are gathered by rows of a batch's points, and
# a row shorter than a cache line (8 float64) costs a call's overhead per row (a large cell: 1 or 2 points).
_ROW = 8


def _chunks(n_points: int, n_faces: int, chunk):
    size = chunk if chunk else max(_ROW, _PAIRS // max(n_faces, 1))
    return [slice(s, min(s + size, n_points)) for s in range(0, n_points, size)]


def _check(vertices, faces, points):
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    x = np.asarray(points, float)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"need vertices (m,3), faces (f,3), points (p,3); got {v.shape}, {f.shape}, {x.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("faces index outside vertices")
    return v, f, x


def _with_area(v, f):
    """The triangles of ``f`` with a non-zero area (zero-area ones subtend no solid angle), and their normals."""
    normal = triangle_normals(f, v)  # (f, 3), twice the area
    scale = float(np.ptp(v, axis=0).max()) if len(v) else 1.0
    keep = np.linalg.norm(normal, axis=1) > 1e-14 * scale ** 2
    return f[keep], normal[keep]


def mean_value_coordinates(cage_vertices, cage_faces, points, chunk: int = None) -> np.ndarray:
    """Mean value coordinates of ``points`` with respect to a closed triangle mesh.

    Parameters
    ----------
    cage_vertices : (m, 3) float
        Mesh vertices, scene units.
    cage_faces : (f, 3) int
        Triangles of a closed mesh (either consistent orientation; outward is the convention).
    points : (p, 3) float
        Where to evaluate, inside or outside the mesh, or on it.
    chunk : int, optional
        Points per batch (memory is about 0.4 kB per point-triangle pair in a batch);
        by default batches hold about 16 000 pairs.

    Returns
    -------
    (p, m) float
        Rows sum to 1 and reproduce the points: ``W @ cage_vertices == points``, to about
        1e-11 of the mesh size near the mesh and 1e-8 ten sizes away; further out the
        coordinates grow large and lose digits (they are ill-conditioned there). A point on
        a triangle gets its barycentric coordinates, a point on a vertex that vertex alone.
    """
    v, f, x = _check(cage_vertices, cage_faces, points)
    m = len(v)
    centre = v.mean(axis=0) if m else np.zeros(3)
    v, x = v - centre, x - centre  # keeps det(p0 - x, p1 - x, p2 - x) = N . (p0 - x) accurate
    scale = float(np.ptp(v, axis=0).max()) if m else 1.0
    f, normal = _with_area(v, f)
    edges, side = unique_edges(f)
    # corner-major (3, f) index arrays keep the per-corner slices below contiguous
    opp = side[:, [1, 2, 0]].T  # the arc opposite corner i is side (i + 1) % 3
    corners = f.T
    offset = np.einsum("fk,fk->f", normal, v[f[:, 0]])
    plane = _PLANE * np.linalg.norm(normal, axis=1)[:, None]
    # scatter (3, f) per-corner contributions onto the m vertices
    gather = sp.csr_matrix((np.ones(f.size), (corners.ravel(), np.arange(f.size))), shape=(m, f.size))
    out = np.empty((len(x), m))
    for s in _chunks(len(x), len(f), chunk):
        rel = v[:, :, None] - x[s].T[None]  # (m, 3, p): vertices relative to the points
        dist = np.sqrt(np.einsum("mkp,mkp->mp", rel, rel))  # (m, p)
        u = rel / np.maximum(dist, 1e-300)[:, None]
        # per edge and point: the arc between the two unit directions
        chord = u[edges[:, 0]] - u[edges[:, 1]]
        half = np.minimum(np.sqrt(np.einsum("ekp,ekp->ep", chord, chord)) / 2, 1.0)  # (E, p) sin(theta / 2)
        theta = 2 * np.arcsin(half)
        sin_t = 2 * half * np.sqrt(1 - half ** 2)
        ratio = theta / np.maximum(sin_t, 1e-300)
        # per face: with e_i = u_{i+1} x u_{i+2} (|e_i| = sin theta_i) and m = 1/2 sum_j theta_j e_j / |e_j|,
        # corner i's weight is e_i . m / (d_i det(u0, u1, u2)); e_i . e_j = cos_i cos_j - cos_l
        # (Binet-Cauchy), written with g = 1 - cos to keep small arcs accurate
        g, r, ts = (2 * half ** 2)[opp], ratio[opp], (theta * sin_t)[opp]  # (3, f, p)
        dot = [g[l] - g[i] - g[j] + g[i] * g[j] for i, j, l in ((1, 2, 0), (2, 0, 1), (0, 1, 2))]
        dc = dist[corners]  # (3, f, p)
        det = offset[:, None] - normal @ x[s].T  # (f, p): det(p0 - x, p1 - x, p2 - x)
        general = np.abs(det) > plane * dc.min(axis=0)  # det = height * |normal|
        inv = np.where(general, 1 / np.where(general, det, 1.0), 0.0)
        w = np.empty_like(g)  # dot[k] is e_i . e_j for the pair (i, j) without k
        w[0] = (ts[0] + r[1] * dot[2] + r[2] * dot[1]) * dc[1] * dc[2] * inv
        w[1] = (ts[1] + r[0] * dot[2] + r[2] * dot[0]) * dc[2] * dc[0] * inv
        w[2] = (ts[2] + r[0] * dot[1] + r[1] * dot[0]) * dc[0] * dc[1] * inv
        total = gather @ w.reshape(f.size, -1)  # (m, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            row = (total / total.sum(axis=0)).T  # (p, m)

        # in-plane pairs: signed barycentric coordinates of x in the triangle
        ff, pp = np.nonzero(~general)
        if len(ff):
            corner = rel[f[ff], :, pp[:, None]]  # (k, 3, 3) corners relative to x
            bary = np.einsum("kij,kj->ki", np.cross(corner[:, [1, 2, 0]], corner[:, [2, 0, 1]]), normal[ff])
            bary /= np.maximum(np.einsum("kj,kj->k", normal[ff], normal[ff]), 1e-300)[:, None]
            on = bary.min(axis=1) > -_EDGE
            pp, ff, bary = pp[on], ff[on], np.clip(bary[on], 0, None)
            pp, first = np.unique(pp, return_index=True)
            row[pp] = 0.0
            np.add.at(row, (pp[:, None], f[ff[first]]), bary[first] / bary[first].sum(axis=1, keepdims=True))
        # points on a vertex
        jv, pv = np.nonzero(dist <= _VERTEX * scale)
        row[pv] = 0.0
        row[pv, jv] = 1.0
        out[s] = row
    return out


def winding_numbers(vertices, faces, points, chunk: int = None) -> np.ndarray:
    """Generalised winding number of a triangle mesh around each point.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (f, 3) int
        Outward-oriented triangles.
    points : (p, 3) float
    chunk : int, optional
        Points per batch; by default batches hold about 16 000 point-triangle pairs.

    Returns
    -------
    (p,) float
        Sum of signed solid angles / 4 pi (van Oosterom and Strackee): 1 inside a closed
        outward mesh, 0 outside, -1 inside an inward one; fractional near holes.
    """
    v, f, x = _check(vertices, faces, points)
    centre = v.mean(axis=0) if len(v) else np.zeros(3)
    v, x = v - centre, x - centre
    f, normal = _with_area(v, f)
    edges, side = unique_edges(f)
    offset = np.einsum("fk,fk->f", normal, v[f[:, 0]])
    out = np.empty(len(x))
    for s in _chunks(len(x), len(f), chunk):
        rel = v[:, :, None] - x[s].T[None]  # (m, 3, p)
        dist = np.sqrt(np.einsum("mkp,mkp->mp", rel, rel))
        dots = np.einsum("ekp,ekp->ep", rel[edges[:, 0]], rel[edges[:, 1]])[side]  # (f, 3, p): sides 01, 12, 20
        d = dist[f]
        det = offset[:, None] - normal @ x[s].T  # det(a, b, c) for corners a, b, c relative to x
        den = (d[:, 0] * d[:, 1] * d[:, 2] + dots[:, 0] * d[:, 2] + dots[:, 1] * d[:, 0] + dots[:, 2] * d[:, 1])
        out[s] = np.arctan2(det, den).sum(axis=0) / (2 * np.pi)
    return out


def fast_winding_numbers(vertices, faces, points, per_cluster: int = 64, reach: float = 3.0) -> np.ndarray:
    """:func:`winding_numbers` of a large mesh, the far field approximated (Barill et al. 2018, first order).

    The triangles are grouped into clusters of about ``per_cluster`` (cells of a grid over their centroids).
    A cluster farther from a point than ``reach`` times its radius counts as the dipole of its summed vector
    area at its area-weighted centroid (relative error about 1 / reach**2 of its small share); the near ones
    count exactly. ``(p,)`` float, as :func:`winding_numbers`; the cost grows with points times (clusters +
    near triangles), not points times triangles.
    """
    v, f, x = _check(vertices, faces, points)
    f, normal = _with_area(v, f)
    if len(f) <= 4 * per_cluster:
        return winding_numbers(v, f, x)
    centroid = v[f].mean(axis=1)
    lo, hi = centroid.min(axis=0), centroid.max(axis=0)
    cells = max(1, len(f) // per_cluster)
    size = max(float(np.prod(np.maximum(hi - lo, 1e-12)) / cells) ** (1 / 3), 1e-12)
    key = np.floor((centroid - lo) / size).astype(np.int64)
    _, cluster = np.unique(key, axis=0, return_inverse=True)
    cluster = cluster.ravel()
    n = cluster.max() + 1
    area = 0.5 * np.linalg.norm(normal, axis=1)
    weight = np.bincount(cluster, area, n)
    centre = np.stack([np.bincount(cluster, area * centroid[:, i], n) for i in range(3)], axis=1) / weight[:, None]
    dipole = np.stack([np.bincount(cluster, 0.5 * normal[:, i], n) for i in range(3)], axis=1)
    corner = np.linalg.norm(v[f] - centre[cluster][:, None], axis=2).max(axis=1)
    radius = np.zeros(n)
    np.maximum.at(radius, cluster, corner)
    out = np.zeros(len(x))
    near = np.zeros((len(x), n), bool)
    step = max(1, (1 << 22) // n)
    for s in range(0, len(x), step):
        gap = centre[None] - x[s:s + step, None]  # (q, clusters, 3)
        distance = np.linalg.norm(gap, axis=2)
        near[s:s + step] = distance < reach * radius[None]
        far = np.einsum("qck,ck->qc", gap, dipole) / (4 * np.pi * np.maximum(distance, 1e-300) ** 3)
        out[s:s + step] = np.where(near[s:s + step], 0.0, far).sum(axis=1)
    order = np.argsort(cluster, kind="stable")
    members = np.split(order, np.cumsum(np.bincount(cluster, minlength=n))[:-1])
    for c in np.flatnonzero(near.any(axis=0)):  # a loop over clusters
        which = np.flatnonzero(near[:, c])
        tri = v[f[members[c]]]  # (t, 3 corners, 3)
        for s in range(0, len(which), max(1, _PAIRS // len(tri))):
            q = which[s:s + max(1, _PAIRS // len(tri))]
            rel = tri[None] - x[q, None, None]  # (q, t, 3, 3)
            a, b, c3 = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
            la, lb, lc = norm(a), norm(b), norm(c3)
            det = np.einsum("qtk,qtk->qt", a, cross(b, c3))
            den = (la * lb * lc + np.einsum("qtk,qtk->qt", a, b) * lc + np.einsum("qtk,qtk->qt", b, c3) * la
                   + np.einsum("qtk,qtk->qt", c3, a) * lb)
            out[q] += np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


#: A row of coordinates whose absolute weights sum above this is ill-conditioned (see :func:`surface_following`).
ILL_CONDITIONED = 5.0


def surface_following(vertices, surface_vertices, surface_faces, surface_positions) -> np.ndarray:
    """A closed mesh (a cage) following another closed mesh (its cell) from outside.

    Mean value coordinates of the mesh's vertices with respect to the surface, except where they
    are ill-conditioned: outside a non-convex surface (a cell's concave fans, a bent limb) the
    signed weights of a point can nearly cancel, so their normalised sum of absolute values
    exceeds :data:`ILL_CONDITIONED` and the point is flung far off when the surface moves. Those
    vertices ride the surface by local frames instead (:func:`surface_attachment`: the nearest
    points of the nearest triangles plus the offsets in their frames), which follow rigid motion
    exactly however thin the surface. Around a thin cell (a sheet, a fin, a feather 1/100 as
    thick as long) nearly every row is ill-conditioned (89-100 % of a feather's cage, weights
    summing up to 3862 in absolute value): the harmonic interpolation of the good rows used before
    had nothing to interpolate from there, and the raw coordinates shrank the feathers' cages to
    3-36 % of their volume.

    Parameters
    ----------
    vertices : (k, 3) float
        The following mesh's vertices.
    surface_vertices : (n, 3) float
    surface_faces : (m, 3) int
        The closed surface it follows, in the same pose.
    surface_positions : (n, 3) or (N, n, 3) float
        The surface at one frame or at N frames.

    Returns
    -------
    (k, 3) or (N, k, 3) float
        The following mesh's vertices there.
    """
    x = np.asarray(vertices, float)
    p = np.asarray(surface_vertices, float)
    w = mean_value_coordinates(p, surface_faces, x)
    bad = np.abs(w).sum(axis=1) > ILL_CONDITIONED
    out = deform(w, surface_positions)
    if bad.any():
        out[..., bad, :] = attached(surface_attachment(x[bad], p, surface_faces), surface_positions)
    return out


def deform(weights, cage_positions) -> np.ndarray:
    """Points driven by a moving cage through fixed coordinates.

    Parameters
    ----------
    weights : (p, m) float
        From :func:`mean_value_coordinates` (any weights whose rows sum to 1).
    cage_positions : (m, 3) or (N, m, 3) float
        The cage's vertices, at one frame or at N frames.

    Returns
    -------
    (p, 3) or (N, p, 3) float
        ``weights @ cage_positions`` per frame, computed for all frames as one (p, m) by (m, 3N)
        product (several times faster than N thin ones).
    """
    w = weights if sp.issparse(weights) else np.asarray(weights, float)
    c = np.asarray(cage_positions, float)
    if w.ndim != 2 or c.ndim not in (2, 3) or c.shape[-2:] != (w.shape[1], 3):
        raise ValueError(f"need weights (p,m) and cage positions (m,3) or (N,m,3); got {w.shape}, {c.shape}")
    if c.ndim == 2:
        return w @ c
    n, m = c.shape[:2]
    out = w @ np.moveaxis(c, 0, 1).reshape(m, 3 * n)
    return np.moveaxis(out.reshape(w.shape[0], n, 3), 1, 0)


def _closest_on_triangles(x, a, b, c):
    """(p, 3) barycentric coordinates of the point of each triangle (a, b, c) (p, 3) nearest to x (p, 3).

    Not trimesh's ``closest_point`` and ``points_to_barycentric``: those coordinates are NaN on a
    zero-area triangle, and a cell's ribbon has them where neighbouring skeleton points meet.
    """
    ab, ac, ax = b - a, c - a, x - a
    n = cross(ab, ac)
    nn = np.einsum("pk,pk->p", n, n)
    ok = nn > 0
    inv = np.where(ok, 1 / np.where(ok, nn, 1.0), 0.0)
    # the projection into the plane
    v = np.einsum("pk,pk->p", cross(ax, ac), n) * inv
    w = np.einsum("pk,pk->p", cross(ab, ax), n) * inv
    bary = np.stack([1 - v - w, v, w], axis=1)
    inside = ok & (bary.min(axis=1) >= 0)
    best = np.where(inside, 0.0, np.inf)
    out = np.where(inside[:, None], bary, 0.0)
    corners = (a, b, c)
    for i, j in ((0, 1), (1, 2), (2, 0)):  # else the nearest point on an edge (or a corner)
        p, q = corners[i], corners[j]
        pq = q - p
        t = np.clip(np.einsum("pk,pk->p", x - p, pq) / np.maximum(np.einsum("pk,pk->p", pq, pq), 1e-300), 0, 1)
        gap = x - (p + t[:, None] * pq)
        d = np.einsum("pk,pk->p", gap, gap)
        take = ~inside & (d < best)
        best = np.where(take, d, best)
        edge = np.zeros_like(out)
        edge[:, i], edge[:, j] = 1 - t, t
        out = np.where(take[:, None], edge, out)
    return out


def _frames(tri):
    """Orthonormal frames (..., 3 axes, 3) of triangles (..., 3 corners, 3): first edge, in-plane normal, normal,
    and their perimeters (...)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    e0, e1, e2 = b - a, c - b, a - c
    t1 = e0 / np.maximum(norm(e0), 1e-300)[..., None]
    n = -cross(e0, e2)
    n /= np.maximum(norm(n), 1e-300)[..., None]
    return np.stack([t1, cross(n, t1), n], axis=-2), norm(e0) + norm(e1) + norm(e2)


#: Triangles of the surface each attached point blends (:func:`surface_attachment`).
ATTACH_TRIANGLES = 8


def surface_attachment(vertices, surface_vertices, surface_faces, near: int = ATTACH_TRIANGLES):
    """How points (a cage's vertices) ride a closed surface by local frames instead of coordinates.

    Each point is tied to the ``near`` surface triangles nearest to it: to the point of each nearest
    to it (barycentric) plus its offset in that triangle's orthonormal frame (first edge, normal),
    scaled with the triangle's perimeter; the triangles' predictions are blended with weights
    ``(d_min / d)^4`` of their distances. Every prediction moves rigidly with its triangle, so a
    rigid motion of the surface moves the points rigidly, and a uniform scaling scales them; unlike
    mean value coordinates this stays well-conditioned however thin the surface (a sheet, a fin).
    An anisotropic affine motion is not reproduced exactly: the offsets stay normal to the surface.

    Returns
    -------
    dict
        Pass it to :func:`attached` with the surface's positions.
    """
    x = np.asarray(vertices, float)
    p = np.asarray(surface_vertices, float)
    f = np.asarray(surface_faces, np.int64)
    tri = p[f]
    # candidates: triangles of the nearest surface samples (corners and centre of every triangle)
    samples = np.concatenate([tri, tri.mean(axis=1, keepdims=True)], axis=1).reshape(-1, 3)
    k = min(4 * near, len(samples))
    _, idx = cKDTree(samples).query(x, k=k)
    cand = (np.asarray(idx).reshape(len(x), k) // 4)
    cand = np.sort(cand, axis=1)
    # the first occurrences of each triangle per row, padded with the nearest one
    dup = np.zeros_like(cand, bool)
    dup[:, 1:] = cand[:, 1:] == cand[:, :-1]
    pairs_x, pairs_t = np.repeat(np.arange(len(x)), k), cand.ravel()
    bary = _closest_on_triangles(x[pairs_x], *np.moveaxis(tri[pairs_t], 1, 0))
    foot = np.einsum("pk,pkd->pd", bary, tri[pairs_t])
    d = np.linalg.norm(x[pairs_x] - foot, axis=1).reshape(len(x), k)
    d[dup] = np.inf
    order = np.argsort(d, axis=1)[:, :near]
    rows = np.arange(len(x))[:, None]
    pick = rows * k + order  # into the pairs
    dist = d[rows, order]
    scale = float(np.ptp(p, axis=0).max())
    dist = np.maximum(dist, 1e-9 * scale)
    weight = np.where(np.isfinite(dist), (dist[:, :1] / dist) ** 4, 0.0)
    weight /= weight.sum(axis=1, keepdims=True)
    faces = pairs_t[pick]  # (p, near)
    frame, perimeter = _frames(tri[faces])
    gap = (x[:, None] - foot[pick])  # (p, near, 3)
    local = np.einsum("pnad,pnd->pna", frame, gap) / np.maximum(perimeter, 1e-300)[..., None]
    return {"faces": f[faces], "bary": bary[pick], "local": local, "weight": weight}


def closest_points(points, surface_vertices, surface_faces, inset: float = 0.0,
                   near: int = ATTACH_TRIANGLES) -> np.ndarray:
    """(p, 3) float: for each of ``points`` (p, 3), the nearest point of the closed surface (on its nearest
    triangle among those of its ``4 * near`` nearest corners and centres: :func:`surface_attachment`), moved
    ``inset`` (scene units) inward, along the normals of its ``near`` nearest triangles blended by the
    attachment's weights (beside an edge or a corner, into the solid, not along the edge)."""
    v = np.asarray(surface_vertices, float)
    a = surface_attachment(points, v, surface_faces, near)
    foot = np.einsum("pk,pkd->pd", a["bary"][:, 0], v[a["faces"][:, 0]])
    if not inset:
        return foot
    normals = triangle_normals(a["faces"].reshape(-1, 3), v).reshape(*a["faces"].shape[:2], 3)
    normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-300)
    inward = -np.einsum("pn,pnd->pd", a["weight"], normals) * (np.sign(signed_volume(surface_faces, v)) or 1.0)
    inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-300)
    return foot + inset * inward


def attached(attachment, surface_positions) -> np.ndarray:
    """(N, p, 3) float: the points of :func:`surface_attachment` on the surface at each of its positions (N, n, 3)
    (or (p, 3) for one (n, 3) position)."""
    s = np.asarray(surface_positions, float)
    frames = s.reshape(-1, *s.shape[-2:])
    n_points, near = attachment["weight"].shape
    faces = attachment["faces"].reshape(-1, 3)
    used, which = np.unique(faces, axis=0, return_inverse=True)
    which = which.reshape(-1)
    weight = attachment["weight"].reshape(-1)
    point = np.repeat(np.arange(n_points), near)
    # the blended feet are linear in the surface's vertices
    foot = sp.csr_matrix(((attachment["bary"].reshape(-1, 3) * weight[:, None]).ravel(),
                          (np.repeat(point, 3), faces.ravel())), shape=(n_points, frames.shape[1]))
    # the offsets are linear in each used triangle's frame axes, scaled by its perimeter
    axes, perimeter = _frames(frames[:, used])  # (N, u, 3, 3), (N, u)
    scaled = (axes * perimeter[..., None, None]).reshape(len(frames), 3 * len(used), 3)
    offset = sp.csr_matrix(((attachment["local"].reshape(-1, 3) * weight[:, None]).ravel(),
                            (np.repeat(point, 3), (3 * which[:, None] + np.arange(3)).ravel())),
                           shape=(n_points, 3 * len(used)))
    out = deform(foot, frames) + deform(offset, scaled)
    return out if s.ndim == 3 else out[0]
