"""Plane-section geometry: a loop in order along the body, a polygon cut by a plane, many hulls' perimeters
and many sections' nearest loops at once."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.errors import BodysizeError
from bodysize_addon.geometry import X_AXIS, Z_AXIS, cut_polygon, loop_order


def test_a_cut_square_keeps_its_inside_and_adds_the_crossings_as_combinations():
    square = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], dtype=float)
    pts, coeffs = cut_polygon(square, np.eye(4), X_AXIS, 1.5)  # keep x <= 1.5
    want = [[0, 0, 0], [1.5, 0, 0], [1.5, 1, 0], [0, 1, 0]]
    assert pts == pytest.approx(np.array(want, dtype=float))
    assert coeffs @ square == pytest.approx(pts)  # every point is its combination of the corners
    assert coeffs.sum(axis=1) == pytest.approx(np.ones(4))
    # a corner crossing the plane moves the cut polygon continuously
    nudged = square.copy()
    nudged[1, 0] = 1.5 + 1e-9
    a, _ = cut_polygon(nudged, np.eye(4), X_AXIS, 1.5)
    nudged[1, 0] = 1.5 - 1e-9
    b, _ = cut_polygon(nudged, np.eye(4), X_AXIS, 1.5)
    perimeter = [np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1).sum() for p in (a, b)]
    assert perimeter[0] == pytest.approx(perimeter[1], abs=1e-6)


def test_a_section_loop_comes_in_order_along_the_body(template):
    from bodysize_addon.definitions import get_measurer

    ms = get_measurer()
    v = template.vertices
    sec = ms.section(v, Z_AXIS, np.array([0.0, 0.0, v[:, 2].min() + 1.0]), ms.parts["torso"])
    sel = sec.comp == np.argmax(np.bincount(sec.comp))
    idx = loop_order(sec, sel, ms.parts["torso"])
    assert sorted(idx) == sorted(np.flatnonzero(sel))
    p = sec.points(v, idx)
    gaps = np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1)
    # neighbours along the loop are a quad's width apart; a shuffled order jumps across the body
    assert gaps.max() < 0.05
    assert gaps.sum() < 1.2 * 2 * np.pi * np.linalg.norm(p - p.mean(axis=0), axis=1).mean()


def test_hull_perimeters_taken_together_are_qhulls_perimeters():
    # the limb sweeps take 48 loops' perimeters at once; each must be Qhull's, also for points on
    # a hull side, coincident points, a circle's points jittered by rounding and sets too large
    # for the pairwise array; a set with no area is refused with the message a single set gets
    from bodysize_addon.geometry import SMALL_SET, convex_hull, hull_perimeters

    rng = np.random.default_rng(3)
    loops = [0.05 * rng.standard_normal((int(m), 2)) for m in rng.integers(3, SMALL_SET + 1, 60)]
    turn = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    ring = 0.04 * np.c_[np.cos(turn), np.sin(turn)]
    loops += [
        np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.5]]),  # on the sides
        np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.3, 0.8]]),  # two points in one
        np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]),  # one at the centroid
        ring + 1e-15 * rng.standard_normal(ring.shape),
        0.05 * rng.standard_normal((SMALL_SET + 25, 2)),
        np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]),
    ]
    # a vertex just off the line of a side, from below the collinear tolerance to well above it
    # (a successor rule with a tolerance of its own once counted the side twice: 25 mm at 1e-12)
    for eps in (1e-13, 1e-12, 2e-12, 1e-9):
        square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, -0.5 * eps]])
        loops += [square, 0.05 * np.r_[square, [[0.99, 1e-3]]]]
    got = hull_perimeters(loops)
    want = np.array([convex_hull(q).area for q in loops])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
    assert got[60] == pytest.approx(4.0, rel=1e-14)  # the square, whatever lies on its sides
    with pytest.raises(BodysizeError, match="^a measurement section is degenerate"):
        hull_perimeters(loops[:3] + [np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 1.0]])])
    with pytest.raises(BodysizeError, match="^a measurement section is degenerate"):
        hull_perimeters([np.zeros((0, 2))] + loops[:3])  # a loop the plane missed


def test_the_nearest_loops_picked_together_are_the_ones_picked_one_by_one(template):
    # a sweep's loops are picked in one pass over all its sections: the loop nearest each
    # centre, as Section.pick_nearest picks it, on sections of several loops each
    from bodysize_addon.definitions import get_measurer
    from bodysize_addon.geometry import nearest_loops, sections

    v = template.vertices
    ms = get_measurer()
    up = np.array([0.0, 0.0, 1.0])
    secs = sections(v, up, v[:, 2].min() + np.array([0.05, 0.5, 1.2]), ms.full)  # feet, thighs, arms and torso
    assert [s.n_comp >= 2 for s in secs] == [True, True, True]
    # each foot, each thigh, an arm and the torso: the centres pick different loops of one section
    secs = [secs[0], secs[0], secs[1], secs[1], secs[2], secs[2]]
    centres = [np.array([x, 0.0, 0.0]) for x in (-0.1, 0.1, -0.1, 0.1, 0.35, 0.0)]
    got = nearest_loops(v, secs, centres)
    for s, c, sel in zip(secs, centres, got):
        assert np.array_equal(sel, s.pick_nearest(v, c))
    assert all(not np.array_equal(a, b) for a, b in zip(got[0::2], got[1::2]))
    with pytest.raises(BodysizeError, match="misses the limb"):
        nearest_loops(v, secs + sections(v, up, np.array([5.0]), ms.full), [np.zeros(3)] * 4)


def test_the_pseudo_angle_orders_directions_as_their_angles():
    # the hull perimeters rank directions by it instead of np.arctan2: the same order, the same
    # ends (-pi and pi, by the sign of a zero), the same sign
    from bodysize_addon.geometry import _pseudo_angle

    rng = np.random.default_rng(5)
    s, c = rng.standard_normal(2000), rng.standard_normal(2000)
    s = np.r_[s, 0.0, -0.0, 0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300]
    c = np.r_[c, 1.0, 1.0, -1.0, -1.0, 0.0, 0.0, -1.0, -1.0]
    ang, pseudo = np.arctan2(s, c), _pseudo_angle(s, c)
    np.testing.assert_array_equal(np.argsort(ang, kind="stable"), np.argsort(pseudo, kind="stable"))
    np.testing.assert_array_equal(np.signbit(ang), np.signbit(pseudo))
    assert pseudo[-8:-4].tolist() == [0.0, 0.0, 2.0, -2.0] and abs(pseudo).max() <= 2.0
