"""The live preview (bodysize_addon.preview): the vertex regression's body, or, for a model without
one, the shape model linearised around an exactly decoded body."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bodysize_addon.assets import default_model_path
from bodysize_addon.generate import Generator
from bodysize_addon.keys import KEYS
from bodysize_addon.preview import TRUST, Preview

BASE = {"stature": 1700.0, "waist_girth": 800.0}


@pytest.fixture(scope="module")
def gen():
    if not default_model_path("female").is_file():
        pytest.fail("assets/models/female.npz missing: run `make model`")
    return Generator("female")


@pytest.fixture(scope="module")
def decoded(gen):
    """The female model without its vertex regression (a model trained from fewer than 100 meshes)."""
    return Generator("female", dataclasses.replace(gen.shape, vertex_regression=None))


def regression_body(gen, given):
    from bodysize_addon.generate import place_on_floor

    pred = gen.predict(given)
    return place_on_floor(gen.shape.vertex_regression.body(np.array([pred.values[k] for k in KEYS])))


def test_with_a_vertex_regression_every_body_is_the_regressions_and_nothing_is_decoded(gen):
    assert gen.shape.vertex_regression is not None
    pv = Preview(gen)
    for given in (
        BASE,
        {**BASE, "stature": 1705.0},
        {**BASE, "stature": 1700.0 + 3 * TRUST["mm"]},
        {**BASE, "hip_girth": 1000.0},
    ):
        x, pred, exact = pv.body(given)
        assert exact and np.array_equal(x, regression_body(gen, given))
        assert pred.values["stature"] == given["stature"] and abs(x[:, 2].min()) < 1e-12
    assert pv.exact_decodes == 0
    x, _ = pv.exact(BASE)
    assert np.array_equal(x, regression_body(gen, BASE)) and pv.exact_decodes == 0


def test_with_a_vertex_regression_a_drag_keeps_the_feedback_of_the_body_at_rest(gen):
    pv = Preview(gen)
    given = {**BASE, "hip_girth": 1000.0}
    rest = pv.settled(given)
    want = gen.generate(given, refine=False)
    assert np.array_equal(rest.vertices, want.vertices) and rest.start == "vertex regression"
    x, _, _ = pv.body(given)
    assert np.abs(x - rest.vertices).max() < 1e-12  # at the same values: the body at rest
    step = {**given, "stature": 1720.0}
    x, _, exact = pv.body(step)
    there = gen.generate(step, refine=False).vertices
    near = 1000 * np.linalg.norm(x - there, axis=1).max()
    plain_off = 1000 * np.linalg.norm(regression_body(gen, step) - there, axis=1).max()
    assert exact and near < 0.2 * plain_off, (near, plain_off)  # ~0.2 against ~2 mm
    assert abs(x[:, 2].min()) < 1e-12


def exact_body(gen, given):
    pred = gen.predict(given)
    return gen.body_from_values(np.array([pred.values[k] for k in KEYS]))


def test_previews_stay_near_the_exact_body_and_decode_only_when_needed(decoded):
    gen = decoded
    pv = Preview(gen)
    x, _ = pv.exact(BASE)
    assert pv.exact_decodes == 1 and np.array_equal(x, exact_body(gen, BASE))
    _, _, exact = pv.body({**BASE, "stature": 1705.0})  # the first stature step learns its column
    assert exact and pv.exact_decodes == 2
    for step, tol_mm in ((-40.0, 0.3), (15.0, 0.05), (45.0, 0.3)):
        given = {**BASE, "stature": 1700.0 + step}
        x, pred, exact = pv.body(given)
        assert not exact and pv.exact_decodes == 2
        assert pred.values["stature"] == given["stature"]
        err = 1000 * np.linalg.norm(x - exact_body(gen, given), axis=1).max()
        assert 0.0 < err < tol_mm, (step, err)
        assert abs(x[:, 2].min()) < 1e-12  # on the floor
    # two keys: the waist's first step decodes, then both combine
    pv.body({**BASE, "waist_girth": 810.0})
    assert pv.exact_decodes == 3
    given = {"stature": 1730.0, "waist_girth": 830.0}
    x, _, exact = pv.body(given)
    assert not exact and 1000 * np.linalg.norm(x - exact_body(gen, given), axis=1).max() < 0.3


def test_jumps_and_new_key_sets_are_decoded_exactly(decoded):
    gen = decoded
    pv = Preview(gen)
    pv.exact(BASE)
    pv.body({**BASE, "stature": 1710.0})
    n = pv.exact_decodes
    far = {**BASE, "stature": 1700.0 + TRUST["mm"] + 10.0}
    x, _, exact = pv.body(far)
    assert exact and pv.exact_decodes == n + 1 and np.allclose(x, exact_body(gen, far))
    # the jump re-anchored there and kept the stature column: a small step is a preview again
    _, _, exact = pv.body({**far, "stature": far["stature"] + 5.0})
    assert not exact and pv.exact_decodes == n + 1
    other = {**BASE, "hip_girth": 1000.0}  # another set of given keys: a new anchor
    x, _, exact = pv.body(other)
    assert exact and np.allclose(x, exact_body(gen, other))
    pv.reset()
    _, _, exact = pv.body(other)
    assert exact


def test_bad_values_get_the_generators_errors(gen):
    from bodysize_addon.errors import BodysizeError

    pv = Preview(gen)
    with pytest.raises(BodysizeError, match="stature"):
        pv.body({"stature": -3.0})
    with pytest.raises(BodysizeError, match="unknown measurement"):
        pv.body({"statue": 1700.0})


def test_the_body_at_rest_is_the_unrefined_body_and_the_next_bodies_keep_its_feedback(decoded):
    gen = decoded
    pv = Preview(gen)
    given = {**BASE, "hip_girth": 1000.0}
    pv.body(given)
    rest = pv.settled(given)
    want = gen.generate(given, refine=False)
    assert np.array_equal(rest.vertices, want.vertices) and rest.measured == want.measured
    plain = exact_body(gen, given)
    # the feedback moved the shape-model body onto the given values
    missed = max(abs(rest.measured[k] - v) for k, v in given.items())
    assert missed < 1.0, rest.measured
    assert 1000 * np.linalg.norm(rest.vertices - plain, axis=1).max() > 2.0  # so there was something to do
    # a preview at the same values is the body at rest; a step from it carries the same offset
    x, _, _ = pv.body(given)
    assert np.abs(x - rest.vertices).max() < 1e-12
    pv.body({**given, "stature": 1705.0})  # learns the stature column
    step = {**given, "stature": 1720.0}
    x, _, exact = pv.body(step)
    assert not exact
    there = gen.generate(step, refine=False).vertices
    near = 1000 * np.linalg.norm(x - there, axis=1).max()
    plain_off = 1000 * np.linalg.norm(exact_body(gen, step) - there, axis=1).max()
    assert near < 0.1 * plain_off, (near, plain_off)  # ~0.3 against ~12 mm
    assert abs(x[:, 2].min()) < 1e-12  # on the floor
    # the hip girth unlocked (predicted 1004 mm where 1000 was locked): another key set, decoded exactly,
    # and the offset still carries the feedback (0.3 mm from the body at rest there; the shape-model
    # body is 12 mm from it), so the body does not fall back by it before it settles again
    x, _, exact = pv.body(BASE)
    assert exact
    there = gen.generate(BASE, refine=False).vertices
    near = 1000 * np.linalg.norm(x - there, axis=1).max()
    plain_off = 1000 * np.linalg.norm(exact_body(gen, BASE) - there, axis=1).max()
    assert near < 0.2 * plain_off, (near, plain_off)
    pv.reset()
    x, _, exact = pv.body(BASE)
    assert exact and np.allclose(x, exact_body(gen, BASE))  # no body at rest: the shape-model body
