"""Small shaded pictures of library shapes (for the shape picker), drawn by a numpy z-buffer.

No GPU and no renderer: triangles are projected orthographically, rasterised at pixel centres
(2x supersampled), depth-tested, coloured per triangle or by a texture, and shaded with one
directional light.
"""

import numpy as np

from ..geometry import triangle_normals
from ..io import atomic_output
from ..library.colour import linear_to_srgb, srgb_to_linear


def _view(azimuth: float, elevation: float):
    """Rows right, up, towards-viewer of an orthographic camera looking at the origin, z up."""
    a, e = np.radians(azimuth), np.radians(elevation)
    back = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(back, right), back])


def render_thumbnail(vertices, faces, color, size: int = 128, azimuth: float = -60.0,
                     elevation: float = 25.0, uv=None, texture=None) -> np.ndarray:
    """Picture of a closed mesh, lit from the upper left of the viewer, on a transparent background.

    Parameters
    ----------
    vertices : (V, 3) float
        Any units; the mesh is fitted into the picture with a small margin. z is up.
    faces : (T, 3) int
        Outward-oriented triangles (back faces are culled).
    color : (3,) or (T, 3) float
        Linear RGB base colour, 0..1, of the mesh or of each triangle.
    size : int
        Picture width and height, pixels.
    azimuth, elevation : float
        Viewing direction, degrees (azimuth about z from +x; elevation above the xy plane).
    uv : (T, 3, 2) float, optional
        Texture coordinates of each triangle corner (0, 0 at the image's lower left; repeating).
    texture : (H, W, 3 or 4) uint8, optional
        sRGB image (row 0 at the top) that, with ``uv``, colours the surface instead of ``color``.

    Returns
    -------
    (size, size, 4) uint8
        sRGB colour and alpha, row 0 at the top.
    """
    view = _view(azimuth, elevation)
    p = np.asarray(vertices, float) @ view.T  # x right, y up, z towards the viewer
    f = np.asarray(faces, np.int64)
    colors = np.broadcast_to(np.asarray(color, float), (len(f), 3))
    n = 2 * size  # supersampled
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    scale = 0.9 * n / max((hi - lo).max(), 1e-12)
    xy = (p[:, :2] - 0.5 * (lo + hi)) * scale + 0.5 * n
    xy[:, 1] = n - xy[:, 1]  # image rows grow downwards
    normals = triangle_normals(f, p)
    length = np.linalg.norm(normals, axis=1)
    front = (normals[:, 2] > 0) & (length > 0)
    f, normals, colors = f[front], normals[front] / length[front, None], colors[front]
    uv = None if uv is None or texture is None else np.asarray(uv, float)[front]
    light = np.array([-0.5, 0.6, 0.65]) / np.linalg.norm([-0.5, 0.6, 0.65])
    shade = 0.3 + 0.7 * np.clip(normals @ light, 0.0, 1.0)

    # every (triangle, pixel) pair in the triangle's pixel bounding box
    a, b, c = xy[f[:, 0]], xy[f[:, 1]], xy[f[:, 2]]
    x0 = np.clip(np.floor(np.minimum(np.minimum(a[:, 0], b[:, 0]), c[:, 0]) - 0.5), 0, n - 1).astype(np.int64)
    x1 = np.clip(np.ceil(np.maximum(np.maximum(a[:, 0], b[:, 0]), c[:, 0]) - 0.5), 0, n - 1).astype(np.int64)
    y0 = np.clip(np.floor(np.minimum(np.minimum(a[:, 1], b[:, 1]), c[:, 1]) - 0.5), 0, n - 1).astype(np.int64)
    y1 = np.clip(np.ceil(np.maximum(np.maximum(a[:, 1], b[:, 1]), c[:, 1]) - 0.5), 0, n - 1).astype(np.int64)
    w, h = x1 - x0 + 1, y1 - y0 + 1
    tri = np.repeat(np.arange(len(f)), w * h)
    local = np.arange(len(tri)) - np.repeat(np.cumsum(w * h) - w * h, w * h)
    px = x0[tri] + local % w[tri]
    py = y0[tri] + local // w[tri]
    centre = np.stack([px + 0.5, py + 0.5], axis=1)

    # barycentric coordinates of the pixel centres; inside when all are >= 0
    e1, e2, d = b[tri] - a[tri], c[tri] - a[tri], centre - a[tri]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    u = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
    v = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
    inside = ok & (u >= 0) & (v >= 0) & (u + v <= 1)
    tri, px, py, u, v = tri[inside], px[inside], py[inside], u[inside], v[inside]
    z = p[f[tri, 0], 2] * (1 - u - v) + p[f[tri, 1], 2] * u + p[f[tri, 2], 2] * v

    # z-buffer: per pixel keep the fragment nearest the viewer (largest z)
    pixel = py * n + px
    order = np.lexsort((-z, pixel))
    first = np.unique(pixel[order], return_index=True)[1]
    keep = order[first]
    if uv is None:
        albedo = colors[tri[keep]]
    else:  # the texel under each kept fragment, by its barycentric texture coordinates
        bary = np.stack([1 - u[keep] - v[keep], u[keep], v[keep]], axis=1)
        st = np.einsum("kc,kcd->kd", bary, uv[tri[keep]]) % 1.0
        rows, cols = texture.shape[:2]
        row = np.minimum(((1 - st[:, 1]) * rows).astype(np.int64), rows - 1)
        col = np.minimum((st[:, 0] * cols).astype(np.int64), cols - 1)
        albedo = srgb_to_linear(texture[row, col, :3] / 255)
    rgba = np.zeros((n * n, 4))
    rgba[pixel[keep], :3] = shade[tri[keep], None] * albedo
    rgba[pixel[keep], 3] = 1.0
    rgba = rgba.reshape(size, 2, size, 2, 4).mean(axis=(1, 3))
    rgb = np.where(rgba[..., 3:] > 0, rgba[..., :3] / np.maximum(rgba[..., 3:], 1e-12), 0.0)
    out = np.concatenate([linear_to_srgb(rgb), rgba[..., 3:]], axis=2)
    return np.round(255 * out).astype(np.uint8)


def save_png(path, rgba: np.ndarray):
    """Write an (h, w, 4) uint8 RGBA picture as PNG, atomically (pillow)."""
    from PIL import Image

    with atomic_output(path) as tmp:
        Image.fromarray(np.ascontiguousarray(rgba), "RGBA").save(tmp, format="PNG")
