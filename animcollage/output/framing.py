"""A camera that frames a moving subject on every frame, as a camera operator would (no bpy).

The camera keeps one lens and one orientation for the whole shot. A subject that stays in
place gets a still camera; one that travels (a walk across the scene) is followed by a
camera that slides along its smoothed path at a fixed distance, so the subject keeps its size
and there is no jitter. The distance is the least at which every point of every frame lies
within :data:`MARGIN` of the picture: nothing is ever cut by the frame's edge. Coordinates are
z-up scene units; the camera looks along ``-z`` of its rotation with ``+y`` up, as Blender's.
"""

from typing import NamedTuple

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..errors import InputError

LENS = 50.0
"""Focal length of the camera, mm, on a 36 mm sensor spanning the picture's longer side."""
SENSOR = 36.0
"""Sensor size along the picture's longer side, mm (Blender's default, sensor fit auto)."""
MARGIN = 0.9
"""Share of the picture's half-width and half-height that the subject may reach on its worst frame."""
FILL = 0.35
"""Least share of the picture's width or height the subject must fill on every frame for a still camera;
below it on any frame, the camera follows the subject."""
VIEW = (0.6, 1.0, 0.5)
"""Direction from the subject to the camera: along the subject's long horizontal axis (the direction it
travels, when it does), to its right, and up: a three-quarter view from a little above (for a subject
long along +x: from -y, Blender's front)."""
SMOOTHING = 0.5
"""Standard deviation of the Gaussian that smooths a followed subject's path, seconds."""


class Framing(NamedTuple):
    """A camera shot: one lens and orientation, a location per frame.

    Attributes
    ----------
    locations : (N, 3) float
        Camera location at each frame, scene units (all equal for a still camera).
    rotation : (3, 3) float
        Camera-to-world rotation; columns are the camera's right, up and back (``-forward``) axes.
    distance : float
        Distance from the camera to the framed path along its view axis, scene units.
    lens, sensor : float
        Focal length and sensor size along the longer side, mm.
    clip : (float, float)
        Near and far clip distances enclosing every frame, scene units.
    follows : bool
        True when the camera moves with the subject.
    """

    locations: np.ndarray
    rotation: np.ndarray
    distance: float
    lens: float
    sensor: float
    clip: tuple
    follows: bool


def _half_tangents(aspect: float, lens: float, sensor: float):
    """(tan_x, tan_y): tangents of the half field of view across and up the picture, for width/height ``aspect``."""
    tan = sensor / 2 / lens
    return (tan, tan / aspect) if aspect >= 1 else (tan * aspect, tan)


def _rotation(points):
    """(3, 3) camera-to-world rotation viewing ``points`` (N, M, 3) along :data:`VIEW` of their long horizontal axis.

    The long axis is the principal axis of every point's horizontal position over all frames: the
    path of a travelling subject, the body of one in place. It points the way the subject's
    centre travels (for one in place: its larger coordinate positive).
    """
    flat = points.reshape(-1, 3)[:, :2]
    flat = flat[::max(1, len(flat) // 20000)]
    _, vectors = np.linalg.eigh(np.cov(flat, rowvar=False))
    axis = vectors[:, -1]
    travel = points[-1].mean(axis=0)[:2] - points[0].mean(axis=0)[:2]
    sign = np.sign(axis @ travel) if abs(axis @ travel) > 1e-9 else np.sign(axis[np.argmax(np.abs(axis))])
    axis = axis * sign
    along, across, up = VIEW
    back = np.array([along * axis[0] + across * axis[1], along * axis[1] - across * axis[0], up])
    back /= np.linalg.norm(back)
    right = np.cross((0.0, 0.0, 1.0), back)
    right /= np.linalg.norm(right)
    return np.column_stack([right, np.cross(back, right), back])


def _distance(points, targets, rotation, tan_x, tan_y):
    """Least distance behind ``targets`` (N, 3) along the view at which every frame's ``points`` (N, M, 3) fit.

    A point at (x, y) across and up, ``z`` towards the camera from its target, is in the margin
    when ``|x| <= MARGIN tan_x (d - z)`` and likewise for y.
    """
    local = (points - targets[:, None]) @ rotation
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    return float(np.max(np.maximum(np.abs(x) / (MARGIN * tan_x), np.abs(y) / (MARGIN * tan_y)) + z))


def smooth_path(path, sigma: float):
    """The path (N, 3) smoothed over time by a Gaussian of ``sigma`` frames; straight motion stays exact.

    The path is continued past its ends by point reflection about them, so the ends are kept
    and a subject walking at a steady pace is followed without lag up to its first and last frame.
    """
    path = np.asarray(path, float)
    r = min(len(path) - 1, int(np.ceil(3 * sigma)))
    padded = np.concatenate([2 * path[0] - path[r:0:-1], path, 2 * path[-1] - path[-2:-r - 2:-1]])
    return gaussian_filter1d(padded, sigma, axis=0, mode="nearest", truncate=3.0)[r:r + len(path)]


def project(points, locations, rotation, aspect: float, lens: float = LENS, sensor: float = SENSOR):
    """Picture coordinates of each frame's points: (N, M, 2), -1..1 from edge to edge across and up.

    Parameters
    ----------
    points : (N, M, 3) float
        Scene units, in front of the camera.
    locations : (N, 3) float
        Camera location per frame.
    rotation : (3, 3) float
        Camera-to-world rotation (columns right, up, back).
    aspect : float
        Picture width / height.
    """
    local = (np.asarray(points, float) - np.asarray(locations, float)[:, None]) @ rotation
    tan_x, tan_y = _half_tangents(aspect, lens, sensor)
    depth = -local[..., 2]
    return np.stack([local[..., 0] / (depth * tan_x), local[..., 1] / (depth * tan_y)], axis=-1)


def fill_and_margin(picture):
    """Per frame, the subject's fill and its margin from the frame's edge, from picture coordinates (N, M, 2).

    Returns
    -------
    fill : (N,) float
        The larger of the shares of the picture's width and height that the points span.
    margin : (N,) float
        Least distance of a point from the nearest edge, as a share of the half-width or
        half-height (negative: cut by the edge).
    """
    span = (picture.max(axis=1) - picture.min(axis=1)) / 2
    return span.max(axis=1), 1 - np.abs(picture).max(axis=(1, 2))


def silhouette_fill(mask):
    """Fill and margin (as :func:`fill_and_margin`) of a rendered silhouette: ``mask`` (H, W) bool, True on the subject.

    Pixels count by their edges: a silhouette touching the frame's edge has margin 0.
    """
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return 0.0, -1.0
    height, width = mask.shape
    x = np.array([cols[0], cols[-1] + 1]) / width * 2 - 1
    y = np.array([rows[0], rows[-1] + 1]) / height * 2 - 1
    fill = max(np.ptp(x), np.ptp(y)) / 2
    return float(fill), float(1 - max(np.abs(x).max(), np.abs(y).max()))


def frame_subject(points, aspect: float, fps: float, lens: float = LENS, sensor: float = SENSOR) -> Framing:
    """The camera shot framing ``points`` on every frame: still if that fills :data:`FILL` everywhere, else following.

    Parameters
    ----------
    points : (N, M, 3) float
        What must be seen at each of N frames (e.g. the corners of the collage's parts' boxes), scene units, z up.
    aspect : float
        Picture width / height.
    fps : float
        Frames per second (the following camera's smoothing is :data:`SMOOTHING` seconds).
    lens, sensor : float
        Focal length and sensor size along the picture's longer side, mm.
    """
    points = np.asarray(points, float)
    if points.ndim != 3 or points.shape[2] != 3 or points.shape[1] == 0 or not np.isfinite(points).all():
        raise InputError(f"framing needs finite points (N, M, 3), got shape {points.shape}")
    tan_x, tan_y = _half_tangents(aspect, lens, sensor)
    rotation = _rotation(points)
    lo, hi = points.min(axis=1), points.max(axis=1)
    centres = (lo + hi) / 2
    still = np.repeat(((lo.min(axis=0) + hi.max(axis=0)) / 2)[None], len(points), axis=0)
    for targets, follows in ((still, False), (smooth_path(centres, SMOOTHING * fps), True)):
        distance = _distance(points, targets, rotation, tan_x, tan_y)
        locations = targets + distance * rotation[:, 2]
        fill, _ = fill_and_margin(project(points, locations, rotation, aspect, lens, sensor))
        if fill.min() >= FILL:
            break
    size = float(np.linalg.norm(hi - lo, axis=1).max()) + float(np.linalg.norm(targets - centres, axis=1).max())
    clip = (max(distance - size, distance * 1e-3) * 0.5, (distance + size) * 2)
    return Framing(locations, rotation, distance, lens, sensor, clip, follows)
