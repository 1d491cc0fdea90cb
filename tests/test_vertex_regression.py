"""The vertex regression: its fit, its file arrays, and the unrefined default body grown from it."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.errors import BodysizeError
from bodysize_addon.keys import KEYS
from bodysize_addon.template import N_VERTICES
from bodysize_addon.vertex_regression import VertexRegression


def _linear_bodies(n: int, seed: int = 0):
    """n bodies that are an exact linear function of 26 values: (values (n, 26) mm, vertices (n, 13380, 3) m, truth)."""
    rng = np.random.default_rng(seed)
    f = 1000.0 + 50.0 * rng.standard_normal((n, len(KEYS)))
    x0 = rng.standard_normal(3 * N_VERTICES)
    slopes = 1e-4 * rng.standard_normal((len(KEYS), 3 * N_VERTICES))  # metres per mm
    return f, (x0 + (f - 1000.0) @ slopes).reshape(n, N_VERTICES, 3), (x0, slopes)


def test_the_fit_reproduces_a_linear_population_to_a_hundredth_of_a_millimetre():
    f, vertices, (x0, slopes) = _linear_bodies(60)
    reg = VertexRegression.fit(f, vertices)
    new = np.full(len(KEYS), 1000.0) + 80.0  # outside every training value's SD
    want = (x0 + (new - 1000.0) @ slopes).reshape(N_VERTICES, 3)
    got = reg.body(new)
    assert got.shape == (N_VERTICES, 3) and got.dtype == np.float64
    assert np.abs(got - want).max() < 1e-5  # metres: float32 rounding only


def test_the_arrays_round_trip_and_a_file_without_them_has_none():
    f, vertices, _ = _linear_bodies(40)
    reg = VertexRegression.fit(f, vertices)
    arrays = reg.to_arrays()
    assert arrays["vr_slopes"].dtype == np.float32 and arrays["vr_offset"].dtype == np.float32
    back = VertexRegression.from_arrays(arrays)
    values = f[3]
    assert np.array_equal(back.body(values), reg.body(values))
    assert VertexRegression.from_arrays({"f_mean": np.zeros(26)}) is None


@pytest.mark.parametrize(
    "change, message",
    [
        ({"vr_slopes": np.zeros((25, 3 * N_VERTICES), np.float32)}, "expected (26,), (26,)"),
        ({"vr_sd": np.zeros(26)}, "standard deviation <= 0"),
        ({"vr_offset": np.full(3 * N_VERTICES, np.nan, np.float32)}, "non-finite"),
    ],
)
def test_a_broken_regression_in_a_model_file_is_named(change, message):
    f, vertices, _ = _linear_bodies(40)
    arrays = {**VertexRegression.fit(f, vertices).to_arrays(), **change}
    with pytest.raises(BodysizeError, match="vertex regression") as err:
        VertexRegression.from_arrays(arrays)
    assert message in str(err.value)


def test_an_ignored_key_does_not_move_the_body():
    """A key the map does not take (men's chest breadth in the shipped models): its slope is 0, and
    the body is the one the other 25 values give."""
    f, vertices, _ = _linear_bodies(60)
    reg = VertexRegression.fit(f, vertices, ignored=("chest_breadth",))
    i = KEYS.index("chest_breadth")
    assert not reg.slopes[i].any() and reg.slopes[KEYS.index("chest_girth")].any()
    wide = f[0].copy()
    wide[i] += 300.0
    assert np.array_equal(reg.body(wide), reg.body(f[0]))


def test_too_few_bodies_are_refused():
    f, vertices, _ = _linear_bodies(20)
    with pytest.raises(BodysizeError, match="more than 27 bodies"):
        VertexRegression.fit(f, vertices)


def _held_out(sex: str, n: int):
    from bodysize_addon.ansur import read_ansur_split

    return [dict(zip(KEYS, map(float, row))) for row in read_ansur_split(sex, "test")[:n]]


@pytest.mark.parametrize("sex", ["female", "male"])
def test_the_unrefined_default_grows_from_the_regression_and_hits_real_people(sex):
    """The shipped models carry a regression; held-out ANSUR II people's unrefined bodies start from it
    and hit every given value a body can have within 2 mm (men's chest breadth: no body has ANSUR's),
    or name the miss: held-out man #2's chest girth comes out 2.7 mm wide, and the decoded body with
    its feedback, tried then, misses it by 4.7 mm (and three more values by 2.3-4.3 mm)."""
    from bodysize_addon.generate import NO_FEEDBACK, Generator, _tapeable_back

    gen = Generator(sex)
    assert gen.shape.vertex_regression is not None
    ignored = [k for k, slope in zip(KEYS, gen.shape.vertex_regression.slopes) if not slope.any()]
    assert ignored == list(NO_FEEDBACK[sex])
    starts, hit = [], 0
    for given in _held_out(sex, 8):
        body = gen.generate(given, refine=False)
        starts.append(body.start)
        aims = {**given, **_tapeable_back(given, body.source)}
        missed = {k for k in KEYS if k not in NO_FEEDBACK[sex] and abs(body.measured[k] - aims[k]) > 2.0}
        assert max(abs(body.measured[k] - aims[k]) for k in KEYS if k not in NO_FEEDBACK[sex]) < 3.0
        assert missed <= {w.split()[0] for w in body.warnings}, (missed, body.warnings)
        hit += not missed
        assert body.report()["start"] == body.start
    assert hit >= 7 and starts.count("vertex regression") >= 7, (hit, starts)


def test_a_degenerate_regression_body_falls_back_to_the_decoded_one(monkeypatch):
    """A regression body that is no body (here: flat) is not our answer: the shape model decodes."""
    from bodysize_addon.generate import Generator
    from bodysize_addon.template import load_template

    gen = Generator("female")
    flat = load_template().vertices * np.array([1.0, 1.0, 0.0])
    monkeypatch.setattr(type(gen.shape.vertex_regression), "body", lambda self, values: flat)
    given = _held_out("female", 1)[0]
    body = gen.generate(given, refine=False)
    assert body.start == "shape model"
    assert max(abs(body.measured[k] - given[k]) for k in KEYS if k != "waist_back_length") <= 2.0


def test_a_model_without_a_regression_decodes_as_before():
    from bodysize_addon.generate import Generator

    gen = Generator("female")
    gen.shape.vertex_regression = None  # this generator's own model object
    given = _held_out("female", 1)[0]
    body = gen.generate(given, refine=False)
    assert body.start == "shape model"
    assert max(abs(body.measured[k] - given[k]) for k in KEYS if k != "waist_back_length") <= 2.0


def test_refined_bodies_grow_from_the_decoded_body_and_unrefined_ones_from_the_regression():
    """A held-out person's refined body grows from the decoded
    body (the regression's start made real women's volumes weigh worse, docs/results.md), the
    unrefined one from the regression's; both hit every given value a tape can have within 2 mm."""
    from bodysize_addon.generate import Generator, _tapeable_back

    for sex in ("female", "male"):
        given = _held_out(sex, 2)[1]
        assert Generator(sex).generate(given, refine=False).start == "vertex regression"
    for sex, start in (("female", "shape model"), ("male", "shape model")):
        given = _held_out(sex, 2)[1]
        body = Generator(sex).generate(given)
        assert body.start == start
        aims = {**given, **_tapeable_back(given, body.source)}
        assert max(abs(body.measured[k] - aims[k]) for k in KEYS) <= 2.0


def test_meshes_that_face_anywhere_are_turned_onto_the_template_first(template):
    """A user's training meshes may face any way: turned onto the template about Z before the fit,
    the regression's body faces -Y as the template does (an average of turned bodies is no body)."""
    from bodysize_addon.generate import place_on_floor
    from bodysize_addon.training import REGRESSION_MIN_BODIES, _vertex_regression

    rng = np.random.default_rng(3)
    n = REGRESSION_MIN_BODIES
    scale = rng.uniform(0.9, 1.1, n)
    turn = rng.uniform(-np.pi, np.pi, n)
    c, s = np.cos(turn), np.sin(turn)
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    bodies = np.einsum("nij,vj->nvi", rot, template.vertices) * scale[:, None, None]
    values = 1000.0 + rng.standard_normal((n, len(KEYS)))
    values[:, 0] = 1700.0 * scale  # the stature follows the scale
    reg = _vertex_regression("female", values, bodies, align=True)
    want = place_on_floor(template.vertices * scale.mean())
    assert np.abs(reg.body(values.mean(axis=0)) - want).max() < 1e-4  # metres
    assert _vertex_regression("female", values[: n - 1], bodies[: n - 1], align=True) is None
