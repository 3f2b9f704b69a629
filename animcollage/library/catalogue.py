"""The built-in shapes, modelled in numpy: nothing is downloaded.

Surfaces of revolution of a profile curve (a helical thread is a displacement of the radius by
the phase ``z / pitch - θ / 2π``), tubes swept along a curve (banana, chili, spring) and one
implicit surface meshed by marching cubes (a bunch of grapes).
"""

from functools import lru_cache

import numpy as np
from scipy.special import logsumexp

from ..geometry import smooth_min
from .colour import srgb_to_linear
from .model import Material, Shape, _normalised

_TAU = 2.0 * np.pi


def _theta(u):
    """(U,) float: azimuths 0 .. 2π (exclusive) of U columns."""
    return np.arange(u) * (_TAU / u)


def _quads(idx):
    """(2 (R-1) U, 3) int: two triangles per quad between consecutive rows of ``idx`` (R, U), columns wrap."""
    nxt = np.roll(idx, -1, axis=1)
    a, b, c, d = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def _sphere_grid(p):
    """Closed genus-0 mesh of a grid whose first and last rows are poles.

    p : (R, U, 3) float, R >= 3; all points of row 0 (and of row R-1) coincide.
    Returns vertices (2 + (R-2) U, 3) float and faces (2 (R-2) U, 3) int.
    """
    r, u = p.shape[:2]
    vertices = np.vstack([p[0, :1], p[1:-1].reshape(-1, 3), p[-1, :1]])
    idx = 1 + np.arange((r - 2) * u).reshape(r - 2, u)
    nxt = np.roll(idx, -1, axis=1)
    bottom = np.stack([np.zeros(u, np.int64), nxt[0], idx[0]], -1)
    top = np.stack([np.full(u, len(vertices) - 1), idx[-1], nxt[-1]], -1)
    return vertices, np.vstack([bottom, _quads(idx), top])


def _torus_grid(p):
    """Closed genus-1 mesh of a grid periodic in rows and columns: p (R, U, 3) → (R U, 3), (2 R U, 3)."""
    r, u = p.shape[:2]
    idx = np.arange(r * u).reshape(r, u)
    return p.reshape(-1, 3), _quads(np.vstack([idx, idx[:1]]))


def _revolve(r, z, u):
    """(R, U, 3) grid of a surface of revolution about z; ``r`` and ``z`` broadcast to (R, U)."""
    th = _theta(u)
    shape = np.broadcast_shapes(np.shape(r), np.shape(z), (1, u))
    r, z = np.broadcast_to(r, shape), np.broadcast_to(z, shape)
    return np.stack([r * np.cos(th), r * np.sin(th), z], axis=-1)


def _resample(curve, step):
    """(n + 1, 2) points at equal arc length, at most ``step`` apart, along polyline ``curve`` (M, 2); ends kept."""
    curve = np.asarray(curve, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], max(1, int(np.ceil(s[-1] / step))) + 1)
    return np.column_stack([np.interp(t, s, curve[:, 0]), np.interp(t, s, curve[:, 1])])


def _path(*pieces, step):
    """(M, 2) profile through ``pieces`` in order, each resampled at about ``step``.

    A piece is a polyline (n, 2) (a single point means a straight segment to it) or a pair
    ``(polyline, step)`` with its own step. Consecutive pieces are joined by straight
    segments; piece ends are kept exactly, so they stay sharp corners.
    """
    out = []
    for piece in pieces:
        curve, own = piece if isinstance(piece, tuple) else (piece, step)
        curve = np.atleast_2d(np.asarray(curve, float))
        if out and not np.allclose(out[-1][-1], curve[0]):
            out.append(_resample([out[-1][-1], curve[0]], own)[1:])
        if len(curve) > 1:
            out.append(_resample(curve, own)[int(bool(out)):])
        elif not out:
            out.append(curve)
    return np.vstack(out)


def _meridian(n=801):
    """cos φ, sin φ for latitudes φ from -π/2 (bottom pole) to π/2 (top pole), (n,) each."""
    phi = np.linspace(-np.pi / 2, np.pi / 2, n)
    c = np.cos(phi)
    c[[0, -1]] = 0.0
    return c, np.sin(phi)


def _with_stem(body, r_stem, z_top):
    """Pieces for :func:`_path`: ``body`` (n, 2), bottom pole to top pole, cut where r < r_stem near the top,
    then a stem of radius ~r_stem straight up to ``z_top`` with a flat end."""
    k = len(body) - 1 - np.argmax(body[::-1, 0] >= r_stem)  # last point outside the stem
    w = (body[k, 0] - r_stem) / (body[k, 0] - body[k + 1, 0])
    cut = np.vstack([body[:k + 1], (1 - w) * body[k] + w * body[k + 1]])
    return [cut, [(r_stem, z_top)], [(0.0, z_top)]]


def _bend(v, z0, radius):
    """(V, 3): ``v`` with the part above z = z0 bent towards +x around an arc of ``radius`` (lengths along z kept)."""
    v = v.copy()
    up = v[:, 2] > z0
    a = (v[up, 2] - z0) / radius
    d = radius - v[up, 0]
    v[up, 0] = radius - d * np.cos(a)
    v[up, 2] = z0 + d * np.sin(a)
    return v


def _lathe_sdf(sdf, z_lo, z_hi, r_max, n=2000):
    """Dense profile (m, 2), bottom pole to top pole, of the solid of revolution {sdf(r, z) < 0}.

    ``sdf`` maps (r, z) arrays to signed distances; every horizontal slice of the solid must be
    one disc (sdf increasing in r) and the slices must form one z interval inside [z_lo, z_hi].
    """
    z = np.linspace(z_lo, z_hi, n)
    inside = np.flatnonzero(sdf(np.zeros(n), z) < 0)
    z = z[inside[0]:inside[-1] + 1]
    lo, hi = np.zeros_like(z), np.full_like(z, r_max)
    for _ in range(40):  # bisection on r per slice
        mid = 0.5 * (lo + hi)
        neg = sdf(mid, z) < 0
        lo, hi = np.where(neg, mid, lo), np.where(neg, hi, mid)
    dz = (z_hi - z_lo) / (n - 1)
    a, b = np.array([z[0] - dz, z[-1] + dz]), np.array([z[0], z[-1]])  # outside, inside
    for _ in range(40):  # bisection on z for the two poles
        mid = 0.5 * (a + b)
        neg = sdf(np.zeros(2), mid) < 0
        a, b = np.where(neg, a, mid), np.where(neg, mid, b)
    return np.vstack([[0.0, b[0]], np.column_stack([lo, z]), [0.0, b[1]]])


def _sweep(c, t, n, r, u):
    """(R, U, 3) grid of a tube around centreline ``c`` (R, 3) with unit tangents ``t`` and normals ``n`` (R, 3).

    ``r`` (R,) or (R, U) is the radius; rows with r = 0 are poles.
    """
    b = np.cross(t, n)
    th = _theta(u)
    r = np.broadcast_to(np.asarray(r, float).reshape(len(c), -1), (len(c), u))
    return c[:, None] + r[..., None] * (np.cos(th)[:, None] * n[:, None] + np.sin(th)[:, None] * b[:, None])


def _planar_frames(c):
    """Unit tangents and normals (R, 3) of a centreline in the xz plane (the other frame axis is ±y)."""
    t = np.gradient(c, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    n = np.cross(t, [0.0, 1.0, 0.0])
    return t, n


def _hex(th):
    """(U,) float: radius of a regular hexagon with apothem 1 and corners at azimuths k·60°."""
    return 1.0 / np.cos((th % (np.pi / 3)) - np.pi / 6)


def _thread(z, th, pitch):
    """Right-hand helical thread wave in 0..1 (crest 1), shape (R, U) from z (R, 1) and azimuth th (U,)."""
    return 1.0 - 2.0 * np.abs((z / pitch - th / _TAU) % 1.0 - 0.5)


def _lin(hex_rgb):
    """Linear RGB (3,) floats from an sRGB hex string such as ``"ff8800"``."""
    s = np.array([int(hex_rgb[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])
    return tuple(float(round(x, 4)) for x in srgb_to_linear(s))


def _mat(color, roughness, metallic=0.0, pattern=None, pattern_color=None, scale=1.0):
    """A :class:`Material` from sRGB hex colours."""
    return Material(_lin(color), roughness, metallic, pattern, _lin(pattern_color) if pattern_color else None, scale)


def _apple():
    c, s = _meridian()
    r = 0.5 * c * (1 + 0.12 * s)
    z = 0.42 * s - 0.13 * np.exp(-(r / 0.11) ** 2) * (s > 0) + 0.06 * np.exp(-(r / 0.09) ** 2) * (s < 0)
    prof = _path(*_with_stem(np.column_stack([r, z]), 0.022, 0.52), step=0.045)
    th = _theta(40)
    lobes = 1 + 0.03 * np.cos(5 * th) * np.clip(-prof[:, 1:] / 0.4, 0, 1)
    v, f = _sphere_grid(_revolve(prof[:, :1] * lobes, prof[:, 1:], 40))
    return _bend(v, 0.32, 0.5), f


def _pear():
    def sdf(r, z):
        return smooth_min(np.hypot(r, z - 0.42) - 0.42, np.hypot(r, z - 1.0) - 0.22, 0.35)
    body = _lathe_sdf(sdf, -0.1, 1.4, 0.6)
    prof = _path(*_with_stem(body, 0.025, body[-1, 1] + 0.16), step=0.045)
    v, f = _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))
    return _bend(v, body[-1, 1] - 0.03, 0.4), f


def _banana():
    s = np.linspace(0.0, 1.0, 72)
    a = (s - 0.5) * 1.5
    c = np.column_stack([0.9 * (1 - np.cos(a)), np.zeros_like(s), 0.9 * np.sin(a)])
    body = 0.1 * np.sin(np.pi * np.clip(s / 0.88, 0, 1)) ** 0.5
    stalk = 0.03 * (s > 0.7)
    r = np.convolve(np.pad(np.maximum(body, stalk), 2, mode="edge"), np.ones(5) / 5, "valid")
    r[0] = r[-1] = 0.0
    r[-2] = 0.03
    t, n = _planar_frames(c)
    c[-1] = c[-2]  # flat cut end of the stalk
    ridges = 1 + 0.06 * np.cos(5 * _theta(30))
    return _sphere_grid(_sweep(c, t, n, r[:, None] * ridges, 30))


def _lemon():
    c, s = _meridian()
    r = 0.34 * c
    z = 0.42 * s + np.sign(s) * 0.08 * np.exp(-(r / 0.07) ** 2)
    prof = _path(np.column_stack([r, z]), step=0.04)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))


def _orange():
    c, s = _meridian()
    r = 0.5 * c
    z = 0.47 * s - np.sign(s) * 0.02 * np.exp(-(r / 0.06) ** 2)
    prof = _path(np.column_stack([r, z]), step=0.055)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 48))


def _cherry():
    c, s = _meridian()
    r = 0.5 * c * (1 + 0.06 * s)
    z = 0.43 * s - 0.1 * np.exp(-(r / 0.13) ** 2) * (s > 0)
    prof = _path(*_with_stem(np.column_stack([r, z]), 0.018, 1.05), step=0.045)
    th = _theta(36)
    suture = 1 - 0.03 * np.exp(-((np.minimum(th, _TAU - th)) / 0.3) ** 2)
    v, f = _sphere_grid(_revolve(prof[:, :1] * suture, prof[:, 1:], 36))
    return _bend(v, 0.3, 0.9), f


def _plum():
    c, s = _meridian()
    r = 0.45 * c
    z = 0.5 * s - 0.05 * np.exp(-(r / 0.08) ** 2) * (s > 0)
    prof = _path(np.column_stack([r, z]), step=0.05)
    th = _theta(40)
    groove = 1 - 0.05 * np.exp(-((np.minimum(th, _TAU - th)) / 0.25) ** 2)
    return _sphere_grid(_revolve(prof[:, :1] * groove, prof[:, 1:], 40))


def _grape():
    c, s = _meridian()
    prof = _path(np.column_stack([0.4 * c, 0.48 * s]), step=0.05)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))


def _grapes():
    """A bunch: soft union of berries on shrinking rings plus a stalk, meshed by marching cubes."""
    from skimage.measure import marching_cubes

    rng = np.random.default_rng(3)  # fixed: the bunch is a constant
    centres = [(0.0, 0.0, 0.12)]
    for k, z in enumerate(np.linspace(0.9, 0.25, 6)):
        ring = 0.27 * (1 - k / 8)
        count = int(round(_TAU * ring / 0.19))
        a = (np.arange(count) + 0.5 * (k % 2)) * _TAU / count + rng.uniform(-0.15, 0.15, count)
        centres += [(ring * np.cos(x), ring * np.sin(x), z + rng.uniform(-0.03, 0.03)) for x in a] + [(0.0, 0.0, z)]
    centres = np.array(centres)
    h = 0.04
    axes = [np.arange(-0.5, 0.5 + h, h)] * 2 + [np.arange(-0.05, 1.3, h)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    berries = np.linalg.norm(g[..., None, :] - centres, axis=-1) - 0.105
    stalk_t = np.clip((g[..., 2] - 0.85) / 0.3, 0, 1)
    stalk = np.linalg.norm(g - np.stack([0.04 * stalk_t, 0 * stalk_t, 0.85 + 0.3 * stalk_t], -1), axis=-1) - 0.05
    field = -0.02 * logsumexp(-np.concatenate([berries, stalk[..., None]], -1) / 0.02, axis=-1)
    field = np.where(field < 0, np.minimum(field, -0.1 * h), np.maximum(field, 0.1 * h))  # no slivers at grid nodes
    v, f, _, _ = marching_cubes(field, 0.0, spacing=(h, h, h), allow_degenerate=False)
    return v, f.astype(np.int64)


def _strawberry():
    t = np.linspace(0.0, 1.0, 800)
    r = 0.42 * t ** 0.7 * (1 - t ** 5) ** 0.3
    z = 0.95 * t - 0.05 * np.exp(-(r / 0.1) ** 2) * (t > 0.5)
    prof = _path(*_with_stem(np.column_stack([r, z]), 0.014, 1.0), step=0.04)
    rows, cols = np.indices((len(prof), 40))
    seeds = (rows % 2 == 0) & ((cols + rows // 2) % 2 == 0)  # staggered lattice, a quarter of the vertices
    pits = 1 - 0.04 * seeds * (prof[:, 1:] < 0.85)
    return _sphere_grid(_revolve(prof[:, :1] * pits, prof[:, 1:], 40))


def _watermelon():
    c, s = _meridian()
    prof = _path(np.column_stack([0.37 * c, 0.52 * s]), step=0.05)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 44))


def _potato():
    """A potato: an ellipsoid (1 : 0.64 : 0.54) with a few shallow bumps and dents (fixed, not random)."""
    c, s = _meridian(41)
    th = _theta(48)
    x, y, z = (0.5 * s)[:, None] * np.ones_like(th), 0.32 * c[:, None] * np.cos(th), 0.27 * c[:, None] * np.sin(th)
    p = np.stack([x, y, z], axis=-1)
    unit = p / np.linalg.norm(p, axis=-1, keepdims=True).clip(1e-12)
    bumps = np.array([[0.6, 0.5, 0.6], [-0.5, 0.7, -0.5], [0.1, -0.9, 0.4], [-0.8, -0.2, 0.6], [0.3, 0.3, -0.9]])
    bumps /= np.linalg.norm(bumps, axis=1, keepdims=True)
    height = np.array([0.07, -0.05, 0.06, 0.05, -0.04])
    scale = 1 + np.einsum("b,rub->ru", height, np.exp((unit @ bumps.T - 1) / 0.12))
    return _sphere_grid(p * scale[..., None])


def _onion():
    """An onion bulb: round below, drawn up into a short neck, with a flat root disc."""
    c, s = _meridian()
    r = 0.42 * c * (1 - 0.55 * np.clip(s, 0, 1) ** 3)
    z = 0.4 * s + 0.22 * np.clip(s, 0, 1) ** 4
    r = np.where(s < -0.96, r * 0.9, r)  # the root disc
    prof = _path(*_with_stem(np.column_stack([r, z]), 0.03, 0.72), step=0.045)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))


def _leaf():
    """A leaf (basil, lettuce): a thin blade, broad below the middle and pointed at the tip, thickest
    along the midrib, curled along its length and cupped across; genus 0, its poles at stalk and tip."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, 61))[:, None]  # along the blade, rows closer at the ends
    th = _theta(36)[None]
    x = s - 0.5
    width = 0.3 * np.sin(np.pi * s) ** 0.8 * (1.15 - 0.3 * s)
    y = width * np.cos(th)
    half = 0.018 * np.sin(np.pi * s) ** 0.5 * (1 + 1.2 * np.exp(-(y / np.maximum(0.12 * width, 1e-9)) ** 2))
    z = half * np.sin(th) + 0.12 * x ** 2 + 0.25 * y ** 2
    return _sphere_grid(np.stack(np.broadcast_arrays(x, y, z), axis=-1))


def _pumpkin():
    c, s = _meridian()
    r = 0.5 * c
    z = 0.33 * s - 0.12 * np.exp(-(r / 0.14) ** 2) * (s > 0) + 0.06 * np.exp(-(r / 0.1) ** 2) * (s < 0)
    prof = _path(*_with_stem(np.column_stack([r, z]), 0.055, 0.42), step=0.05)
    th = _theta(60)
    lobes = 1 - np.clip(prof[:, :1] / 0.2 - 0.5, 0, 1) * 0.1 * (1 - np.sqrt(np.abs(np.sin(5 * th))))
    v, f = _sphere_grid(_revolve(prof[:, :1] * lobes, prof[:, 1:], 60))
    return _bend(v, 0.25, 0.35), f


def _carrot():
    z = np.linspace(0.0, 0.95, 400)
    body = np.column_stack([0.11 * z ** 0.7, z])
    a = np.linspace(0, np.pi / 2, 20)
    shoulder = np.column_stack([0.04 + (body[-1, 0] - 0.04) * np.cos(a), 0.95 + 0.05 * np.sin(a)])
    prof = _path(body, shoulder, [(0.03, 1.0)], [(0.03, 1.06)], [(0.0, 1.06)], step=0.025)
    rings = 1 - 0.06 * np.exp(-(((prof[:, 1:] * 11) % 1 - 0.5) / 0.08) ** 2) * (prof[:, 1:] < 0.92)
    return _sphere_grid(_revolve(prof[:, :1] * rings, prof[:, 1:], 32))


def _cucumber():
    s = np.linspace(0.0, 1.0, 56)
    a = (s - 0.5) * 0.35
    c = np.column_stack([3.0 * (1 - np.cos(a)), np.zeros_like(s), 3.0 * np.sin(a)])
    r = 0.095 * np.abs(1 - np.abs(2 * s - 1) ** 6) ** 0.5
    t, n = _planar_frames(c)
    return _sphere_grid(_sweep(c, t, n, r, 32))


def _eggplant():
    def sdf(r, z):
        return smooth_min(np.hypot(r, z - 0.3) - 0.3, np.hypot(r, z - 0.78) - 0.15, 0.4)
    body = _lathe_sdf(sdf, -0.1, 1.1, 0.5)
    prof = _path(*_with_stem(body, 0.04, body[-1, 1] + 0.14), step=0.04)
    v, f = _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))
    return _bend(v, 0.3, 1.6), f


def _chili():
    s = np.linspace(-0.14, 1.0, 70)
    a = 2.0 * np.clip(s, 0, 1) ** 2  # tangent angle: straight stalk, hooked tip
    d = np.column_stack([np.sin(a), np.zeros_like(a), -np.cos(a)])
    c = np.cumsum(d, axis=0) * (s[1] - s[0])
    shoulder = np.sqrt(np.clip(1 - ((0.07 - s) / 0.07) ** 2, 0, 1))
    body = 0.075 * np.where(s < 0.07, shoulder, (1 - np.clip(s, 0, 1)) ** 0.8 / (1 - 0.07) ** 0.8)
    r = np.maximum(body, 0.018 * (s < 0.03))
    r[0] = r[-1] = 0.0
    r[1] = 0.018
    t, n = _planar_frames(c)
    c[0] = c[1]  # flat cut end of the stalk
    lobes = 1 + 0.05 * np.cos(3 * _theta(28))
    return _sphere_grid(_sweep(c, t, n, r[:, None] * lobes, 28))


def _screw():
    """Wood screw: pointed tip, right-hand thread, pan head with a Phillips (cross) recess."""
    u, pitch = 40, 0.11
    th = _theta(u)
    z = np.arange(0.015, 0.8, pitch / 6)[:, None]
    core = 0.055 * np.minimum(1, z / 0.16) ** 0.8
    depth = 0.032 * np.minimum(1, z / 0.2) * np.clip((0.76 - z) / 0.05, 0, 1)
    shank = core + depth * _thread(z, th, pitch)
    arm = np.minimum(1 / np.maximum(np.abs(np.cos(th)), 1e-9), 0.22 / np.maximum(np.abs(np.sin(th)), 1e-9))
    cross = np.maximum(arm, np.roll(arm, u // 4)) * 0.075  # union of two bars, arms 0.075 long
    head = [(0.055, 0.82), (0.16, 0.82), (0.165, 0.86), (0.15, 0.905), (0.12, 0.935), (0.09, 0.945)]
    r = [np.zeros(u)] + list(shank) + [np.full(u, x) for x, _ in head] + [cross, 0.6 * cross, 0.25 * cross, np.zeros(u)]
    zs = [0.0] + list(z[:, 0]) + [y for _, y in head] + [0.945, 0.92, 0.895, 0.88]
    return _sphere_grid(_revolve(np.array(r), np.array(zs)[:, None], u))


def _bolt():
    """Hex bolt: chamfered hex head on top, plain shank, threaded end below."""
    u, pitch, a = 42, 0.07, 0.13
    th = _theta(u)
    z = np.arange(0.02, 0.45, pitch / 6)[:, None]
    shank = 0.065 + 0.015 * _thread(z, th, pitch) * np.clip((0.44 - z) / 0.03, 0, 1)
    zh = np.array([0.86, 0.93, 0.95, 0.962, 0.972, 0.98])[:, None]
    head = np.minimum(a * _hex(th), a + (0.98 - zh) / np.tan(np.radians(30)))
    rows = ([np.zeros(u), np.full(u, 0.06), np.full(u, 0.075)] + list(shank)
            + [np.full(u, 0.08)] * 3 + list(head) + [np.full(u, 0.065), np.zeros(u)])
    zs = [0.0, 0.0, 0.012] + list(z[:, 0]) + [0.5, 0.7, 0.86] + list(zh[:, 0]) + [0.98, 0.98]
    return _sphere_grid(_revolve(np.array(rows), np.array(zs)[:, None], u))


def _nut():
    """Hex nut (genus 1): chamfered hex outside, threaded hole."""
    u, pitch, a, h = 48, 0.1, 0.5, 0.225
    th = _theta(u)
    zi = np.linspace(-h + 0.02, h - 0.02, 27)[:, None]
    inner = 0.3 - 0.045 * _thread(zi, th, pitch)
    zo = np.array([h, h - 0.012, h - 0.025, h - 0.037, h - 0.05, h - 0.12, 0.0])
    zo = np.concatenate([zo, -zo[::-1][1:]])[:, None]
    outer = np.minimum(a * _hex(th), a + (h - np.abs(zo)) / np.tan(np.radians(30)))
    rows = list(inner) + [np.full(u, 0.3), np.full(u, 0.4)] + list(outer) + [np.full(u, 0.4), np.full(u, 0.3)]
    zs = list(zi[:, 0]) + [h, h] + list(zo[:, 0]) + [-h, -h]
    return _torus_grid(_revolve(np.array(rows), np.array(zs)[:, None], u))


def _washer():
    a = np.linspace(0, np.pi / 2, 5)
    rr, q = 0.035, 0.04  # edge rounding, half thickness

    def arc(cr, cz, a0):
        return np.column_stack([cr + rr * np.cos(a0 + a), cz + rr * np.sin(a0 + a)])
    loop = _path(arc(0.5 - rr, -q + rr, -np.pi / 2), arc(0.5 - rr, q - rr, 0.0),
                 arc(0.22 + rr, q - rr, np.pi / 2), arc(0.22 + rr, -q + rr, np.pi), [(0.5 - rr, -q)], step=0.05)[:-1]
    return _torus_grid(_revolve(loop[:, :1], loop[:, 1:], 64))


def _spring():
    """Helical compression spring: a tube along 5.5 turns with rounded ends."""
    turns, rc, pitch, rw, per_turn = 5.5, 0.16, 0.16, 0.033, 32
    t = np.linspace(0, _TAU * turns, int(turns * per_turn) + 1)
    c = np.column_stack([rc * np.cos(t), rc * np.sin(t), pitch * t / _TAU])
    tan = np.column_stack([-rc * np.sin(t), rc * np.cos(t), np.full_like(t, pitch / _TAU)])
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    nrm = np.column_stack([-np.cos(t), -np.sin(t), np.zeros_like(t)])
    cap = np.linspace(0, np.pi / 2, 4)[:-1]  # hemisphere rows, pole first
    c = np.vstack([c[0] - np.outer(rw * np.cos(cap), tan[0]), c, c[-1] + np.outer(rw * np.cos(cap[::-1]), tan[-1])])
    r = np.concatenate([rw * np.sin(cap), np.full(len(t), rw), rw * np.sin(cap[::-1])])
    tan = np.vstack([np.repeat(tan[:1], 3, 0), tan, np.repeat(tan[-1:], 3, 0)])
    nrm = np.vstack([np.repeat(nrm[:1], 3, 0), nrm, np.repeat(nrm[-1:], 3, 0)])
    return _sphere_grid(_sweep(c, tan, nrm, r, 10))


def _barrel():
    z = np.linspace(0.0, 1.0, 200)
    hoops = sum(np.exp(-((z - zc) / 0.018) ** 2) for zc in (0.1, 0.27, 0.73, 0.9))
    side = np.column_stack([0.29 + 0.07 * np.sin(np.pi * z) + 0.008 * hoops, z])
    prof = _path([(0.0, 0.04)], [(0.27, 0.04)], [(0.27, 0.0)], side, [(0.27, 1.0)], [(0.27, 0.96)], [(0.0, 0.96)],
                 step=0.032)
    staves = 1 - 0.012 * (np.arange(42) % 3 == 0)  # a groove every third column: 14 staves
    return _sphere_grid(_revolve(prof[:, :1] * staves, prof[:, 1:], 42))


def _bottle():
    a = np.linspace(0, np.pi / 2, 30)
    shoulder = np.column_stack([0.05 + 0.09 * np.cos(a), 0.6 + 0.18 * np.sin(a) ** 1.5])
    prof = _path([(0.0, 0.07)], [(0.07, 0.05)], [(0.115, 0.0)], [(0.14, 0.025)], [(0.14, 0.6)], shoulder,
                 [(0.045, 0.8)], [(0.043, 0.95)], [(0.055, 0.955)], [(0.055, 0.99)], [(0.04, 1.0)], [(0.0, 1.0)],
                 step=0.03)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))


def _can():
    prof = _path([(0.0, 0.07)], [(0.22, 0.025)], [(0.245, 0.0)], [(0.27, 0.0)], [(0.3, 0.06)], [(0.3, 0.88)],
                 [(0.265, 0.96)], [(0.27, 0.995)], [(0.255, 1.0)], [(0.245, 0.975)], [(0.0, 0.975)], step=0.04)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 48))


def _gear():
    """Spur gear (genus 1): 16 trapezoidal teeth, raised hub, bore."""
    u = 160
    phase = (_theta(u) * 16 / _TAU) % 1.0
    teeth = 0.4 + 0.07 * np.clip((0.35 - np.abs(phase - 0.5)) / 0.2, 0, 1)
    rz = [(0.1, -0.12), (0.1, 0.12), (0.2, 0.12), (0.2, 0.07), (0.3, 0.07), (teeth, 0.07), (teeth, -0.07),
          (0.3, -0.07), (0.2, -0.07), (0.2, -0.12)]
    rows = np.array([np.broadcast_to(r, (u,)) for r, _ in rz])
    return _torus_grid(_revolve(rows, np.array([z for _, z in rz])[:, None], u))


def _pipe():
    """Flanged pipe section (genus 1)."""
    loop = _path([(0.12, -0.5)], [(0.12, 0.5)], [(0.25, 0.5)], [(0.25, 0.44)], [(0.15, 0.44)], [(0.15, -0.44)],
                 [(0.25, -0.44)], [(0.25, -0.5)], [(0.12, -0.5)], step=0.05)[:-1]
    return _torus_grid(_revolve(loop[:, :1], loop[:, 1:], 44))


def _light_bulb():
    """Pear-shaped glass bulb on an Edison screw base."""
    def sdf(r, z):
        glass = smooth_min(np.hypot(r, z - 0.66) - 0.33, np.maximum(r - 0.12, np.abs(z - 0.4) - 0.12), 0.2)
        base = np.maximum(r - 0.125, np.abs(z - 0.17) - 0.13)
        contact = np.maximum(r - 0.07, np.abs(z - 0.025) - 0.025)
        return np.minimum(np.minimum(glass, base), contact)
    prof = _lathe_sdf(sdf, -0.05, 1.05, 0.5)
    low = prof[:, 1] < 0.3
    prof = _path((prof[low], 0.012), (prof[~low], 0.045), step=0.045)
    z = prof[:, 1:]
    rounded = 0.5 - 0.5 * np.cos(np.pi * _thread(z, _theta(40), 0.07))
    thread = 0.014 * rounded * ((z > 0.07) & (z < 0.28))
    return _sphere_grid(_revolve(prof[:, :1] + thread, z, 40))


def _gas_cylinder():
    a = np.linspace(0, np.pi / 2, 25)
    dome = np.column_stack([0.04 + 0.11 * np.cos(a), 0.75 + 0.1 * np.sin(a)])
    corner = np.column_stack([0.12 + 0.03 * np.sin(a), 0.03 - 0.03 * np.cos(a)])
    prof = _path([(0.0, 0.0)], corner, [(0.15, 0.75)], dome, [(0.04, 0.88)], [(0.06, 0.88)], [(0.06, 0.95)],
                 [(0.08, 0.95)], [(0.08, 0.98)], [(0.0, 0.98)], step=0.035)
    return _sphere_grid(_revolve(prof[:, :1], prof[:, 1:], 40))


def _tire():
    """Car tyre (genus 1): rounded cross-section with tread blocks and a centre groove."""
    u = 80
    a = np.linspace(-np.pi / 2, np.pi / 2, 13)
    tread = np.column_stack([0.42 + 0.08 * np.abs(np.cos(a)) ** 0.3, 0.16 * np.sin(a)])
    loop = _path([(0.25, -0.12)], [(0.3, -0.16)], tread, [(0.3, 0.16)], [(0.25, 0.12)], [(0.25, -0.12)], step=0.04)[:-1]
    outer = (loop[:, :1] > 0.47) * (0.012 * (np.arange(u) % 4 == 0) + 0.015 * (np.abs(loop[:, 1:]) < 0.02))
    return _torus_grid(_revolve(loop[:, :1] - outer, loop[:, 1:], u))


def _traffic_cone():
    u = 48
    th = _theta(u)
    square = (np.abs(np.cos(th)) ** 8 + np.abs(np.sin(th)) ** 8) ** -0.125
    a = np.linspace(0, np.pi / 2, 6)
    tip = np.column_stack([0.035 * np.cos(a), 0.965 + 0.035 * np.sin(a)])
    prof = _path([(0.0, 0.0)], [(0.35, 0.0)], [(0.35, 0.04)], [(0.24, 0.04)], tip, step=0.04)
    plate = (prof[:, :1] > 0.3) & (prof[:, 1:] < 0.05)
    return _sphere_grid(_revolve(prof[:, :1] * np.where(plate, square, 1.0), prof[:, 1:], u))


def _dumbbell():
    """Hex dumbbell: two hexagonal plates on a round bar."""
    u, bar, plate = 42, 0.035, 0.17
    hexagon = _hex(_theta(u))
    prof = _path([(0.0, -0.5)], [(plate, -0.5)], [(plate, -0.38)], [(bar, -0.38)], [(bar, 0.38)], [(plate, 0.38)],
                 [(plate, 0.5)], [(0.0, 0.5)], step=0.04)
    r, z = prof[:, :1], np.abs(prof[:, 1:])
    inner = bar + (r - bar) * (plate * hexagon - bar) / (plate - bar)  # plate faces towards the bar, and sides
    r = np.where(z > 0.5 - 1e-9, r * hexagon, np.where(z > 0.38 - 1e-9, inner, r))
    return _sphere_grid(_revolve(r, prof[:, 1:], u))


# name, builder, tags, material
_CATALOGUE = [
    ("apple", _apple, ("fruit", "round"), _mat("c8202a", 0.35, pattern="speckles", pattern_color="e8c040", scale=60)),
    ("pear", _pear, ("fruit", "round"), _mat("b8c040", 0.5, pattern="speckles", pattern_color="8a6a30", scale=50)),
    ("banana", _banana, ("fruit", "long", "curved"), _mat("f0d040", 0.45)),
    ("lemon", _lemon, ("fruit", "round"), _mat("f5e040", 0.4, pattern="speckles", pattern_color="d8c030", scale=120)),
    ("orange", _orange, ("fruit", "round"), _mat("f08a18", 0.45, pattern="speckles", pattern_color="d07010", scale=120)),
    ("cherry", _cherry, ("fruit", "round"), _mat("8a0a18", 0.2)),
    ("plum", _plum, ("fruit", "round"), _mat("4a2050", 0.55)),
    ("grape", _grape, ("fruit", "round"), _mat("a8c860", 0.3)),
    ("grapes", _grapes, ("fruit", "round"), _mat("502060", 0.4)),
    ("strawberry", _strawberry, ("fruit", "round"), _mat("d01828", 0.3, pattern="seeds", pattern_color="f0d060", scale=30)),
    ("watermelon", _watermelon, ("fruit", "round"), _mat("3a7a30", 0.35, pattern="stripes", pattern_color="1a4018", scale=8)),
    ("pumpkin", _pumpkin, ("vegetable", "round"), _mat("e07818", 0.5)),
    ("carrot", _carrot, ("vegetable", "long"), _mat("f07820", 0.6)),
    ("leaf", _leaf, ("vegetable", "flat"), _mat("3f8a2a", 0.55)),
    ("potato", _potato, ("vegetable", "round"), _mat("a87a48", 0.8, pattern="seeds", pattern_color="5a3a1a", scale=8)),
    ("onion", _onion, ("vegetable", "round"), _mat("c88a3a", 0.45, pattern="stripes", pattern_color="a86a28", scale=12)),
    ("cucumber", _cucumber, ("vegetable", "long"), _mat("2a5a20", 0.4, pattern="speckles", pattern_color="90b060", scale=40)),
    ("eggplant", _eggplant, ("vegetable", "long"), _mat("3a1040", 0.15)),
    ("chili", _chili, ("vegetable", "long", "curved"), _mat("c01010", 0.15)),
    ("screw", _screw, ("industrial", "fastener", "thread", "long"), _mat("c8c8cc", 0.3, 1.0)),
    ("bolt", _bolt, ("industrial", "fastener", "thread", "long"), _mat("9a9aa0", 0.4, 1.0)),
    ("nut", _nut, ("industrial", "fastener", "thread", "hole", "flat"), _mat("a0a0a8", 0.35, 1.0)),
    ("washer", _washer, ("industrial", "fastener", "hole", "flat"), _mat("b8b8c0", 0.3, 1.0)),
    ("spring", _spring, ("industrial", "long"), _mat("8a8a90", 0.3, 1.0)),
    ("barrel", _barrel, ("industrial", "container", "round"), _mat("8a5a30", 0.7, pattern="staves", pattern_color="4a2a10", scale=14)),
    ("bottle", _bottle, ("industrial", "container", "long"), _mat("1a5a28", 0.05)),
    ("can", _can, ("industrial", "container", "round"), _mat("d0d0d8", 0.25, 1.0)),
    ("gear", _gear, ("industrial", "hole", "flat"), _mat("707078", 0.45, 1.0)),
    ("pipe", _pipe, ("industrial", "hole", "long"), _mat("8a9098", 0.5, 1.0)),
    ("light_bulb", _light_bulb, ("industrial", "thread", "round"), _mat("f4f0e0", 0.15)),
    ("gas_cylinder", _gas_cylinder, ("industrial", "container", "long"), _mat("b82020", 0.35, pattern="rings", pattern_color="f0f0f0", scale=1.5)),
    ("tire", _tire, ("industrial", "hole", "flat"), _mat("1a1a1a", 0.85)),
    ("traffic_cone", _traffic_cone, ("industrial", "round"), _mat("f05a10", 0.5, pattern="rings", pattern_color="f0f0f0", scale=3)),
    ("dumbbell", _dumbbell, ("industrial", "long"), _mat("303034", 0.5, 0.5)),
]


@lru_cache(maxsize=1)
def _builtin():
    shapes = []
    for name, build, tags, material in _CATALOGUE:
        v, f, _ = _normalised(*build())
        v.setflags(write=False)
        f.setflags(write=False)
        shapes.append(Shape(name, v, f, tags, material))
    return tuple(shapes)


def builtin_shapes() -> list[Shape]:
    """The built-in library: a new list of the 31 shared, read-only :class:`Shape` constants, in a fixed order.

    Built once per process and cached.
    """
    return list(_builtin())
