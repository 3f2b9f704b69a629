"""Animation cells (paper Sect. 5): one closed, outward-oriented volume mesh per patch, every frame.

A cell is its patch's triangles plus a closure of every boundary loop of the patch. The
paper closes each loop by a fan of triangles around one added vertex, the centroid of the
loop vertices' medial-skeleton points. That suits a band around a limb, but a patch on a
flank or a torso becomes a shallow cone, and the cones of neighbouring patches leave the
inside of the body to no cell. So a
loop that cuts the patch off a neighbour is closed by a ribbon from the loop down to its
vertices' skeleton points, then a fan from those points to their centroid; the neighbour has
the very same ribbon, so the cells meet inside the body. A loop on
holes of the input only keeps the paper's fan. The added vertices move with the skeleton in
every frame; the connectivity is the same in every frame.

A closure must stay near its cut: a loop whose closure takes more than ``Settings.closure_area`` times the
area of a flat fan from the centroid of its own vertices, at some frame, goes less deep, half the way
to the skeleton, a quarter, down to ``Settings.closure_shallowest``, else it is closed by that flat fan
(both sides of a cut make the same choice, so their cells still meet). A small patch on a thick body, whose ribbon would be far
deeper than the patch is wide, so keeps a cell about as deep as it is wide; a jagged cut across long,
thin triangles, where the ribbon's pleats grow, is closed flat.

A closure must leave its patch a volume. The skeleton keeps the reference frame's medial depth, so where
the body is thinner in some frame (squashed on landing, flattened), a patch's skeleton points can lie
past the body's middle or outside it, and the closures of two of its cuts reach past each other: the
patch closes to (nearly) no volume there (``Settings.min_volume_ratio``). Its loops then go less deep,
halving as above, with every loop across the same cuts (so the cells still meet), until it has volume in
every frame. Only a patch that flat fans leave no volume in some frame, e.g. a flat or single-triangle
patch, or a flap that folds through itself, is closed as a shell: the patch, a copy pushed inward along
its normals, and side walls along its loops; a warning says so.

A patch without boundary loops is a closed piece of the input (a feather, an eye, a button):
its cell is the piece itself, however thin, even in frames where it passes through itself
(a folding feather). A shell would push a copy of a thin piece inward by more than its
thickness, through its far side, and the cell would lie mostly outside the body.
"""

import warnings

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError, InputWarning
from ..geometry import breadth, cross, norm, signed_volume, triangle_normals
from ..mesh import face_components, face_edges, unique_edges
from ..settings import DEFAULTS, Settings
from .cell import Cell, group_sums, is_sheet, sheet_pieces
from .skeleton import MedialSkeleton, frame_block, outward_faces, vertex_normals


def closure_ratios(cell) -> np.ndarray:
    """(N,) float: at every frame, the area of ``cell``'s closure (its area less its patch's) over that of flat
    fans from the centroid of each of its patch's boundary loops; 0 for a closed piece (no loop). A shell's
    inner layer and side walls are its closure. :func:`build_cells` keeps it within ``Settings.closure_area``
    everywhere but on shells."""
    x = np.asarray(cell.positions, float)
    own = (cell.source_vertex[cell.faces] >= 0).all(axis=1)
    area = 0.5 * norm(triangle_normals(cell.faces, x))
    fans = np.zeros(len(x))
    for loop in boundary_loops(cell.faces[own]):
        p = x[:, loop]
        middle = p.mean(axis=1, keepdims=True)
        fans += 0.5 * norm(cross(p - middle, np.roll(p, -1, axis=1) - middle)).sum(axis=1)
    closure = area[:, ~own].sum(axis=1)
    return np.divide(closure, fans, out=np.zeros_like(fans), where=fans > 0)


def _simple_cycles(walk):
    """Split a closed vertex walk (last vertex joins the first) at repeated vertices into simple cycles."""
    cycles, stack, where = [], [], {}
    for v in walk:
        if v in where:
            i = where[v]
            cycles.append(np.array(stack[i:]))
            for u in stack[i + 1:]:
                del where[u]
            del stack[i + 1:]
        else:
            where[v] = len(stack)
            stack.append(v)
    cycles.append(np.array(stack))
    return cycles


def boundary_loops(faces: np.ndarray) -> list:
    """Boundary loops of a set of triangles as ordered, simple vertex cycles.

    The boundary is counted with orientation: an edge is a boundary edge when the triangles
    use it more often in one direction than in the other (once for an open manifold edge), so
    non-manifold fans and holes of the surface are handled alike. Walks through a vertex
    several times (loops touching at a vertex) are split there into simple cycles.

    Parameters
    ----------
    faces : (T, 3) int

    Returns
    -------
    list of (L,) int arrays, L >= 3
        Each loop runs with the triangles' orientation: ``loop[i] -> loop[i+1]`` (and last
        to first) is a side of a triangle.
    """
    directed = face_edges(faces)
    edges, side_edge = unique_edges(faces)
    sign = np.sign(directed[:, 1] - directed[:, 0])  # +1 along (small, large), 0 for a repeated corner
    net = np.bincount(side_edge.ravel(), weights=sign, minlength=len(edges)).astype(np.int64)
    half = np.repeat(np.where(net[:, None] > 0, edges, edges[:, ::-1]), np.abs(net), axis=0)  # (B, 2)
    b = len(half)
    if b == 0:
        return []
    # every vertex has as many boundary half-edges in as out: pair them up in sorted order
    nxt = np.empty(b, np.int64)
    nxt[np.argsort(half[:, 1], kind="stable")] = np.argsort(half[:, 0], kind="stable")
    n_walks, walk = connected_components(csr_matrix((np.ones(b), (np.arange(b), nxt)), shape=(b, b)),
                                         directed=True, connection="weak")
    # order each walk by list ranking (pointer jumping): cut it before its smallest half-edge
    head = np.full(n_walks, b)
    np.minimum.at(head, walk, np.arange(b))
    prev = np.empty(b, np.int64)
    prev[nxt] = np.arange(b)
    succ, tail = nxt.copy(), prev[head]
    succ[tail] = tail
    to_tail = np.ones(b, np.int64)
    to_tail[tail] = 0
    while not np.array_equal(succ, succ[succ]):
        to_tail += to_tail[succ]
        succ = succ[succ]
    order = np.lexsort((-to_tail, walk))
    starts = half[order, 0]
    loops = []
    for w in np.split(starts, np.cumsum(np.bincount(walk, minlength=n_walks))[:-1]):
        loops.extend([w] if len(np.unique(w)) == len(w) else _simple_cycles(w.tolist()))
    return loops


def _closed_cell(patch_faces, loops, ribbons, n_vertices):
    """(m, 3) int: the patch faces, and every loop closed by a ribbon and a fan, or by a fan alone.

    The added vertices follow the patch's ``n_vertices``, loop after loop. A loop with a ribbon
    (``ribbons[j]``, a cut to a neighbouring patch) adds its skeleton points in loop order, then
    its centre: a loop side ``a -> b`` with skeleton points ``sa``, ``sb`` and centre ``c`` gives
    the quad ``(b, a, sa, sb)`` and the triangle ``(sb, sa, c)``. The quad's diagonal joins the
    larger of ``a``, ``b`` to the smaller one's skeleton point, so the neighbour across the cut,
    whose loop runs the other way, has the very same ribbon. Any other loop (a hole of the input)
    adds its centre only, and its sides the triangles ``(b, a, c)``.
    """
    out, start = [patch_faces], n_vertices
    for loop, ribbon in zip(loops, ribbons):
        a, b = loop, np.roll(loop, -1)
        if ribbon:
            sa = start + np.arange(len(loop))
            sb, c = np.roll(sa, -1), np.full(len(loop), start + len(loop))
            first = a < b  # the quad's diagonal joins the larger vertex to the smaller one's skeleton point
            out += [np.where(first[:, None], np.stack([b, a, sa], axis=1), np.stack([b, a, sb], axis=1)),
                    np.where(first[:, None], np.stack([b, sa, sb], axis=1), np.stack([a, sa, sb], axis=1)),
                    np.stack([sb, sa, c], axis=1)]
            start += len(loop) + 1
        else:
            out.append(np.stack([b, a, np.full(len(loop), start)], axis=1))
            start += 1
    return np.vstack(out)


def _cuts(faces, patch_of_face, loops, n_patches):
    """(loops,) bool: loops with a side that the patch shares with another patch (not only holes of the input).

    ``faces`` (T, 3) int are the mesh's triangles, ``patch_of_face`` (T,) int their patches,
    ``loops`` the patches' boundary loops (mesh vertex indices).
    """
    edges, side_edge = unique_edges(faces)
    low, high = np.full(len(edges), n_patches), np.full(len(edges), -1)
    np.minimum.at(low, side_edge.ravel(), np.repeat(patch_of_face, 3))
    np.maximum.at(high, side_edge.ravel(), np.repeat(patch_of_face, 3))
    shared = low < high
    n = int(faces.max()) + 1
    key = edges[:, 0].astype(np.int64) * n + edges[:, 1]  # sorted, as unique_edges gives the edges
    out = []
    for loop in loops:
        a, b = np.asarray(loop, np.int64), np.roll(loop, -1).astype(np.int64)
        out.append(shared[np.searchsorted(key, np.minimum(a, b) * n + np.maximum(a, b))].any())
    return np.array(out, bool)


def _across(loops, n_vertices) -> np.ndarray:
    """(loops,) int: a group per set of loops joined by a shared side (the two sides of a cut, and on), 0..groups-1.

    ``loops`` as in :func:`_closures` (mesh vertex indices below ``n_vertices``)."""
    if not loops:
        return np.zeros(0, int)
    stacked = np.concatenate(loops).astype(np.int64)
    sizes = np.array([len(loop) for loop in loops], int)
    loop_of = np.repeat(np.arange(len(loops)), sizes)
    following = np.concatenate([np.roll(loop, -1) for loop in loops]).astype(np.int64)
    side = np.minimum(stacked, following) * n_vertices + np.maximum(stacked, following)
    order = np.argsort(side, kind="stable")
    same = np.flatnonzero(side[order][1:] == side[order][:-1])
    pairs = np.stack([loop_of[order][same], loop_of[order][same + 1]])
    graph = csr_matrix((np.ones(pairs.shape[1]), pairs), shape=(len(loops), len(loops)))
    return connected_components(graph, directed=False)[1]


def _fans(loops, positions):
    """(N, loops) float: the area of a flat fan from the centroid of each loop's vertices (the least a closure of
    it takes) at every frame, square scene units. ``loops`` as in :func:`_closures`."""
    if not loops:
        return np.zeros((len(positions), 0))
    stacked = np.concatenate(loops)
    sizes = np.array([len(loop) for loop in loops], int)
    firsts = np.cumsum(sizes) - sizes
    loop_of = np.repeat(np.arange(len(loops)), sizes)
    nxt = np.arange(len(stacked)) + 1
    nxt[firsts + sizes - 1] = firsts  # a loop's last vertex is followed by its first
    fans = np.zeros((len(positions), len(loops)))
    block = frame_block(len(stacked))
    for start in range(0, len(positions), block):
        own = positions[start:start + block, stacked]
        middle = np.add.reduceat(own, firsts, axis=1) / sizes[None, :, None]
        sides = cross(own - middle[:, loop_of], own[:, nxt] - middle[:, loop_of])
        fans[start:start + block] = np.add.reduceat(0.5 * norm(sides), firsts, axis=1)
    return fans


def _closures(loops, patch_of_loop, ribbons, depth, positions, skeleton, n_patches):
    """The vertices the loops' closures add, and the volumes and areas the closures take.

    Parameters
    ----------
    loops : list of (L,) int
        Boundary loops of all patches (mesh vertex indices, in the patch triangles' direction).
    patch_of_loop : (loops,) int
        Patch each loop bounds.
    ribbons : (loops,) bool
        Loops closed with a ribbon (:func:`_closed_cell`).
    depth : (loops,) float
        How far down each loop's closure goes, a share of the way from each loop vertex to its skeleton
        point: 1 to the skeleton (the paper's), 0 a flat fan from the centroid of the loop's vertices.
    positions : (N, V, 3) float
        Mesh positions, scene units.
    skeleton : (N, M, 3) float
        The medial skeleton at the M loop vertices ``np.unique(np.concatenate(loops))``, every frame.
    n_patches : int

    Returns
    -------
    added : (N, A, 3) float
        The vertices :func:`_closed_cell` adds, loop after loop: a ribbon's skeleton points (``depth`` of the
        way down), then the loop's centre, their centroid.
    owner : (A,) int
        The patch of each added vertex.
    volumes : (N, n_patches) float
        Signed volume of every patch's closure triangles (with the patch's own, the volume of the patch closed
        as :func:`_closed_cell` closes it), cubic scene units.
    closure : (N, loops) float
        Area of every loop's closure, square scene units.
    """
    n_frames, n_vertices = positions.shape[:2]
    if not loops:
        return np.zeros((n_frames, 0, 3)), np.zeros(0, int), np.zeros((n_frames, n_patches)), np.zeros((n_frames, 0))
    stacked = np.concatenate(loops)  # all loops end to end
    points, point = np.unique(stacked, return_inverse=True)  # skeleton's M vertices, and each loop vertex's
    sizes = np.array([len(loop) for loop in loops], int)
    firsts = np.cumsum(sizes) - sizes
    loop_of = np.repeat(np.arange(len(loops)), sizes)
    # where each loop's skeleton points (ribbons only) and centre go among the added vertices
    count = np.where(ribbons, sizes + 1, 1)
    starts = np.cumsum(count) - count
    on_ribbon = np.repeat(ribbons, sizes)
    skeleton_slot = (np.repeat(starts - firsts, sizes) + np.arange(len(stacked)))[on_ribbon]
    centre_slot = starts + np.where(ribbons, sizes, 0)
    # every closure triangle, on the loop vertices (0..M-1) then the added ones
    closing = _closed_cell(np.zeros((0, 3), np.int64), loops, ribbons, n_vertices)
    closing = np.where(closing < n_vertices, np.searchsorted(points, np.minimum(closing, n_vertices - 1)),
                       closing - n_vertices + len(points))
    closing_loop = np.repeat(np.arange(len(loops)), np.where(ribbons, 3, 1) * sizes)
    own = positions[:, stacked]
    s = own + depth[loop_of][None, :, None] * (skeleton[:, point] - own)
    added = np.zeros((n_frames, int(count.sum()), 3))
    added[:, skeleton_slot] = s[:, on_ribbon]
    added[:, centre_slot] = np.add.reduceat(s, firsts, axis=1) / sizes[None, :, None]
    x = np.concatenate([positions[:, points], added], axis=1)
    volumes, closure = group_sums(closing, np.stack([patch_of_loop[closing_loop], n_patches + closing_loop]),
                             n_patches + len(loops), x)
    return added, np.repeat(patch_of_loop, count), volumes[:, :n_patches], closure[:, n_patches:]


def _shell(patch_faces, loops, outer, depth):
    """Closed shell: outer layer ``outer`` (N, n, 3), inner copy ``depth`` (n,) inward, side walls on the loops."""
    n = outer.shape[1]
    inner = outer - depth[None, :, None] * vertex_normals(patch_faces, outer)
    sides = []
    for loop in loops:
        a, b = loop, np.roll(loop, -1)
        sides += [np.stack([b, a, a + n], axis=1), np.stack([b, a + n, b + n], axis=1)]
    faces = np.vstack([patch_faces, patch_faces[:, ::-1] + n] + sides)
    return faces, np.concatenate([outer, inner], axis=1)


def build_cells(anim, face_labels, settings: Settings = DEFAULTS, skeleton=None, reference_frame: int = 0) -> list:
    """Close every patch into a cell with the same connectivity in every frame.

    Parameters
    ----------
    anim : MeshAnimation
    face_labels : (T,) int
        Patch label of every triangle (any integers; patches need not be edge-connected).
    skeleton : (N, V, 3) float, optional
        Medial skeleton positions; when omitted, :class:`~animcollage.cells.skeleton.MedialSkeleton`
        computes it where the cells need it (the loop vertices, and the reference frame for shells).
    reference_frame : int
        Frame for the skeleton and for sizes.
    settings : Settings
        ``closure_area`` and ``closure_shallowest`` (how deep a loop's closure may go, see the module
        docstring); ``sheet`` (which patches are sheets, :func:`~.cell.is_sheet`); ``min_volume_ratio`` (a
        closure whose volume in some frame is at most this times (patch area at the reference frame)^1.5 is
        degenerate: its loops go less deep, and where even flat fans leave that little, it is replaced by a
        shell, with a warning; a patch with no boundary loop, a closed piece, never is: its cell is the piece)
        and ``shell_thickness`` (the least shell thickness, a share of sqrt(patch area); it is otherwise half
        the vertex's skeleton depth).

    Returns
    -------
    list of Cell
        One per label present, ordered by label; consistently oriented, positive volume (a closed
        piece of the input is its own cell, and keeps its volume where it passes through itself).
        Every edge is in exactly two triangles, except where the patch itself has a
        non-manifold edge or a shell's loops touch at a vertex: there the cell is still
        closed in the sense that every edge is used equally often in both directions.
    """
    labels = np.asarray(face_labels)
    if labels.shape != (anim.n_faces,) or not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"{anim.name}: face labels must be {anim.n_faces} integers, got {labels.dtype} {labels.shape}")
    if not 0 <= reference_frame < anim.n_frames:
        raise InputError(f"{anim.name}: reference frame {reference_frame} outside 0..{anim.n_frames - 1}")
    if skeleton is not None:
        skeleton = np.asarray(skeleton, float)
        if skeleton.shape != anim.positions.shape:
            raise InputError(f"{anim.name}: skeleton must have shape {anim.positions.shape}, got {skeleton.shape}")
    faces = outward_faces(anim, reference_frame)
    patches, patch_of_face = np.unique(labels, return_inverse=True)
    order = np.argsort(patch_of_face, kind="stable")
    parts = []  # (vertices, local faces, loops in local indices) of every patch
    for patch_faces in np.split(faces[order], np.cumsum(np.bincount(patch_of_face))[:-1]):
        vertices, local = np.unique(patch_faces, return_inverse=True)
        local = local.reshape(-1, 3)
        parts.append((vertices, local, boundary_loops(local)))
    loops = [vertices[loop] for vertices, _, patch_loops in parts for loop in patch_loops]  # mesh vertex indices
    patch_of_loop = np.repeat(np.arange(len(parts)), [len(part[2]) for part in parts])
    loop_points = np.unique(np.concatenate(loops)) if loops else np.zeros(0, int)
    if skeleton is None and not loops:  # closed pieces only: no closure, no skeleton
        loop_skeleton = np.zeros((anim.n_frames, 0, 3))
    elif skeleton is None:
        medial = MedialSkeleton(anim, reference_frame=reference_frame, depth_frames=settings.depth_frames,
                                vertices=loop_points)
        block = frame_block(anim.n_faces)
        loop_skeleton = np.concatenate([medial.frames(start, start + block) for start in range(0, anim.n_frames, block)])

        def reference_skeleton(vertices):
            return MedialSkeleton(anim, reference_frame=reference_frame, depth_frames=1,
                                  vertices=vertices).frames(reference_frame, reference_frame + 1)[0]
    else:
        loop_skeleton = skeleton[:, loop_points]  # the closures need the loop vertices' only

        def reference_skeleton(vertices):
            return skeleton[reference_frame, vertices]
    # the patches' own triangles and the mesh's pieces, once: only the closures change as they go less deep
    piece = face_components(faces)
    n_pieces = int(piece.max()) + 1
    own_volumes, own_areas = group_sums(faces, np.stack([patch_of_face, len(patches) + piece]),
                                   len(patches) + n_pieces, anim.positions)
    areas, fans = own_areas[:, :len(patches)], _fans(loops, anim.positions)
    cuts, depth = _cuts(faces, patch_of_face, loops, len(patches)), np.ones(len(loops))

    def close(depth):
        """The closures at ``depth`` (loops,): (added, owner, volumes with the patches' own, closure areas)."""
        added, owner, volumes, closure = _closures(loops, patch_of_loop, cuts & (depth > 0), depth, anim.positions,
                                                   loop_skeleton, len(patches))
        return added, owner, volumes + own_volumes[:, :len(patches)], closure

    def shallower(loose):
        """Halve the depth of the ``loose`` loops (loops,) bool, down to ``closure_shallowest``, then a flat fan."""
        depth[loose] = np.where(depth[loose] > settings.closure_shallowest, depth[loose] / 2, 0.0)

    added, owner, volumes, closure = close(depth)
    # whether a patch is a sheet: most of it on a sheet piece of the mesh (a feather cut in two), or thin itself,
    # closed down to the skeleton (the body's depth there: an ear)
    on_sheet = sheet_pieces(faces, anim.positions, piece, settings.sheet,
                            (own_volumes[:, len(patches):], own_areas[:, len(patches):]))[piece]
    share = np.bincount(patch_of_face, on_sheet, len(parts)) / np.bincount(patch_of_face, minlength=len(parts))
    sheets = [share[i] > 0.5 or is_sheet(volumes[:, i], areas[:, i], breadth(anim.positions[:, part[0]]), settings.sheet)
              for i, part in enumerate(parts)]
    # a loop whose closure takes too much area goes less deep, halving, down to a flat fan
    while (loose := (depth > 0) & ~(closure <= settings.closure_area * fans).all(axis=0)).any():
        shallower(loose)
        added, owner, volumes, closure = close(depth)
    # a patch that its closures leave (nearly) no volume in some frame, though flat fans leave it some, has them go
    # less deep with every loop across its cuts, halving, down to flat fans
    least = settings.min_volume_ratio * areas[reference_frame] ** 1.5  # (patches,)
    if (volumes <= least).any():
        sound = (close(np.zeros(len(loops)))[2] > least).all(axis=0)
        group = _across(loops, anim.n_vertices)
        while True:
            empty = sound & (volumes <= least).any(axis=0)  # (patches,)
            deep = (depth > 0) & np.isin(group, group[empty[patch_of_loop]])
            if not deep.any():
                break
            shallower(deep)
            added, owner, volumes, closure = close(depth)
    ribbons = cuts & (depth > 0)
    owners = np.split(np.argsort(owner, kind="stable"), np.cumsum(np.bincount(owner, minlength=len(parts)))[:-1])
    cells = []
    for i, (patch, (vertices, local, patch_loops)) in enumerate(zip(patches, parts)):
        positions = np.concatenate([anim.positions[:, vertices], added[:, owners[i]]], axis=1).astype(np.float32)
        cell_faces = _closed_cell(local, patch_loops, ribbons[patch_of_loop == i], len(vertices))
        source = np.concatenate([vertices, np.full(positions.shape[1] - len(vertices), -1)])
        area, volume = areas[reference_frame, i], volumes[:, i]
        if patch_loops and volume.min() <= settings.min_volume_ratio * area ** 1.5:
            inward = norm(reference_skeleton(vertices) - anim.positions[reference_frame, vertices])
            floor = settings.shell_thickness * np.sqrt(area)
            cell_faces, shell_positions = _shell(local, patch_loops, anim.positions[:, vertices],
                                                 np.maximum(0.5 * inward, floor))
            positions = shell_positions.astype(np.float32)
            source = np.concatenate([vertices, np.full(len(vertices), -1)])
            shell_volume = signed_volume(cell_faces, shell_positions).min()
            warnings.warn(f"{anim.name}: patch {patch} ({len(local)} triangles) closes to volume {volume.min():.3g} "
                          f"<= {settings.min_volume_ratio:g} * area^1.5; closed as a shell instead (least volume "
                          f"{shell_volume:.3g})", InputWarning, stacklevel=2)
        cells.append(Cell(int(patch), cell_faces.astype(np.int32), positions, source.astype(np.int32),
                          "surface" if sheets[i] else "cage"))
    return cells
