"""The framing camera: the subject in the picture and filling it on every frame, followed smoothly when it travels."""

import numpy as np
import pytest

from animcollage.output import framing
from animcollage.data.creature import make_creature
from animcollage.errors import InputError


def walker(lengths=20.0, frames=120, fps=24.0):
    """(N, M, 3) points of a body 1 long, 0.4 wide, 0.8 tall walking ``lengths`` body lengths along +y
    (a quarter turn from x), bobbing 0.05 up and down twice a second and swinging a leg 0.3 forward and back."""
    t = np.arange(frames) / fps
    rng = np.random.default_rng(0)
    body = rng.uniform(-0.5, 0.5, (300, 3)) * (0.4, 1.0, 0.6) + (0, 0, 0.5)
    leg = rng.uniform(-0.5, 0.5, (60, 3)) * (0.1, 0.1, 0.4) + (0, 0, 0.2)
    step = np.stack([np.zeros_like(t), lengths * t / t[-1], 0.05 * np.sin(4 * np.pi * t)], axis=1)
    swing = np.stack([np.zeros_like(t), 0.3 * np.sin(2 * np.pi * t), np.zeros_like(t)], axis=1)
    return np.concatenate([body[None] + step[:, None], leg[None] + (step + swing)[:, None]], axis=1)


def check_every_frame(points, shot, aspect):
    """Fill and margin per frame; the subject fills FILL and stays inside the margin on every frame."""
    fill, margin = framing.fill_and_margin(framing.project(points, shot.locations, shot.rotation, aspect))
    assert fill.min() >= framing.FILL, fill.min()
    assert margin.min() >= 1 - framing.MARGIN - 1e-9, margin.min()
    return fill, margin


def test_a_travelling_subject_is_followed_smoothly_at_one_distance():
    points = walker()
    shot = framing.frame_subject(points, 16 / 9, 24.0)
    assert shot.follows
    fill, _ = check_every_frame(points, shot, 16 / 9)
    assert fill.max() - fill.min() < 0.25  # the subject keeps its size: the camera keeps its distance
    centres = (points.min(axis=1) + points.max(axis=1)) / 2
    jerk = np.abs(np.diff(shot.locations, 2, axis=0)).max()
    assert jerk < 0.1 * np.abs(np.diff(centres, 2, axis=0)).max()  # the bobbing and the leg are smoothed away
    travel = centres[-1] - centres[0]
    np.testing.assert_allclose(shot.locations[-1] - shot.locations[0], travel, atol=0.02 * np.linalg.norm(travel))
    view = shot.rotation[:, 2]  # from the subject to the camera: across the path, a little ahead, from above
    assert abs(view[1]) < abs(view[0]) and view[1] > 0 and view[2] > 0


@pytest.mark.slow
def test_a_subject_in_place_gets_a_still_camera():
    points = make_creature(n_frames=12).animation.positions[:, ::3] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T
    for aspect in (16 / 9, 0.75):
        shot = framing.frame_subject(points, aspect, 24.0)
        assert not shot.follows and np.ptp(shot.locations, axis=0).max() == 0
        fill, _ = check_every_frame(points, shot, aspect)
        assert fill.min() > 0.6
        near, far = shot.clip
        depth = -((points - shot.locations[:, None]) @ shot.rotation)[..., 2]
        assert near < depth.min() and depth.max() < far


def test_a_still_camera_would_show_the_walker_too_small():
    points = walker()
    lo, hi = points.reshape(-1, 3).min(axis=0), points.reshape(-1, 3).max(axis=0)
    still = np.repeat(((lo + hi) / 2)[None], len(points), axis=0)
    rotation = framing.frame_subject(points, 16 / 9, 24.0).rotation
    distance = framing._distance(points, still, rotation, *framing._half_tangents(16 / 9, framing.LENS, framing.SENSOR))
    fill, _ = framing.fill_and_margin(framing.project(points, still + distance * rotation[:, 2], rotation, 16 / 9))
    assert fill.min() < 0.1  # framing the whole path shows the walker a speck: why the camera follows


def test_smooth_path_keeps_steady_motion_and_removes_wobble():
    t = np.arange(50.0)
    line = np.stack([0.3 * t, -0.1 * t, np.full_like(t, 2.0)], axis=1)
    np.testing.assert_allclose(framing.smooth_path(line, 6.0), line, atol=1e-9)
    wobble = line + np.stack([np.zeros_like(t), np.zeros_like(t), 0.2 * np.sin(t * 2 * np.pi / 6)], axis=1)
    smooth = framing.smooth_path(wobble, 6.0)
    assert np.abs(smooth - line)[18:-18].max() < 0.02  # the wobble is gone 3 sigma from the ends,
    np.testing.assert_allclose(smooth[[0, -1]], wobble[[0, -1]])  # which are kept


def test_silhouette_fill_counts_pixel_edges():
    mask = np.zeros((48, 64), bool)
    mask[12:36, 0:32] = True
    fill, margin = framing.silhouette_fill(mask)
    assert (fill, margin) == (0.5, 0.0)
    assert framing.silhouette_fill(np.zeros((4, 4), bool)) == (0.0, -1.0)


def test_bad_points_are_refused():
    for points in (np.zeros((3, 0, 3)), np.zeros((3, 4, 2)), np.full((2, 4, 3), np.nan)):
        with pytest.raises(InputError):
            framing.frame_subject(points, 1.5, 24.0)
