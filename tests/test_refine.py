"""Trust-region refinement: targets reached, smooth deformation, weights, exact gradients, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.errors import BodysizeError
from bodysize_addon.gauges import gauge_gradient
from bodysize_addon.keys import KEYS
from bodysize_addon.measure import locate, measure
from bodysize_addon.refine import refine


@pytest.fixture(scope="module")
def bodies():
    from bodysize_build.population import synthesise

    return synthesise("female", 6, seed=3).vertices.astype(np.float64)


@pytest.fixture(scope="module")
def waist_plus_80(bodies):
    v = bodies[0]
    m = measure(v)
    targets = dict(m)
    targets["waist_girth"] += 80.0
    weights = {k: 0.5 for k in KEYS}
    weights["waist_girth"] = 1.0
    return v, targets, refine(v, targets, weights)


def test_reaches_another_bodys_measurements(bodies):
    targets = measure(bodies[1])
    out = refine(bodies[0], targets, {k: 1.0 for k in KEYS})
    got = measure(out)
    err = np.array([abs(got[k] - targets[k]) for k in KEYS])
    start = np.array([abs(measure(bodies[0])[k] - targets[k]) for k in KEYS])
    assert start.max() > 50.0  # the bodies really differ
    assert err.mean() < 1.5, err.round(2)
    assert err.max() < 5.0, dict(zip(KEYS, err.round(2)))


def test_one_key_far_others_held(waist_plus_80):
    v, targets, out = waist_plus_80
    got = measure(out)
    assert abs(got["waist_girth"] - targets["waist_girth"]) < 1.5
    others = [abs(got[k] - targets[k]) for k in KEYS if k != "waist_girth"]
    # held keys are soft (weight 0.5): waist breadth conflicts with a +80 mm girth, and the
    # buttock landmark (most posterior vertex) is re-chosen on the fuller body
    assert np.mean(others) < 1.0
    assert max(others) < 5.0, dict(zip([k for k in KEYS if k != "waist_girth"], np.round(others, 2)))


def test_tapes_handed_on_give_the_same_body_as_tapes_located_anew(bodies):
    """info["gauges"] are the tapes of the returned body: a next call given them (the body
    moved, as generate moves it to the floor) refines exactly as one that locates them."""
    targets = measure(bodies[1])
    info = {}
    first = refine(bodies[0], targets, info=info)
    assert {k: g.evaluate(first) for k, g in info["gauges"].items()} == pytest.approx(info["measured"], abs=1e-9)
    moved = first + np.array([0.3, -0.2, 0.05])
    a, b = {}, {}
    handed = refine(moved, targets, info=a, gauges=info["gauges"])
    anew = refine(moved, targets, info=b)
    # (a translated body's section parameters differ in the last bits: 1e-9 m and 1e-5 mm, not more)
    np.testing.assert_allclose(handed, anew, atol=1e-8)
    assert a["measured"] == pytest.approx(b["measured"], abs=1e-4)


def test_deformation_is_smooth(template, waist_plus_80):
    v, _, out = waist_plus_80
    e = template.edges
    before = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    after = np.linalg.norm(out[e[:, 0]] - out[e[:, 1]], axis=1)
    assert np.max(np.abs(after / before - 1.0)) < 0.35
    tri = template.triangles

    def normals(x):
        return np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]])

    dots = np.einsum("ij,ij->i", normals(v), normals(out))
    assert np.all(dots > 0)
    # displacement is spread out, not a ridge: rings 3 cm above and below the tape still move
    d = np.linalg.norm(out - v, axis=1) * 1000.0
    z_waist = (locate(v)["waist_girth"].P @ v)[:, 2].mean()
    near = np.abs(v[:, 2] - z_waist) < 0.005
    away = np.abs(np.abs(v[:, 2] - z_waist) - 0.03) < 0.005
    assert d[away].max() > 0.5 * d[near].max()


def test_zero_weight_key_is_not_pulled(bodies):
    v = bodies[0]
    m = measure(v)
    targets = {"hip_girth": m["hip_girth"] + 30.0, "waist_girth": m["waist_girth"] + 80.0}
    out = refine(v, targets, {"hip_girth": 1.0, "waist_girth": 0.0})
    got = measure(out)
    assert abs(got["hip_girth"] - targets["hip_girth"]) < 1.0
    assert abs(got["waist_girth"] - m["waist_girth"]) < 30.0  # nowhere near +80


def test_only_zero_weights_leave_the_body_unchanged(bodies):
    v = bodies[0]
    out = refine(v, {"stature": 2000.0}, {"stature": 0.0})
    np.testing.assert_array_equal(out, v)


def test_analytic_gradients_match_finite_differences(bodies):
    v = bodies[2]
    gauges = locate(v)
    rng = np.random.default_rng(0)
    h = 1e-4  # mm
    for k in KEYS:
        value, grad = gauge_gradient(gauges[k], v)
        assert value == pytest.approx(gauges[k].evaluate(v), abs=1e-6)
        direction = rng.normal(size=v.shape)
        fd = (gauges[k].evaluate(v + 1e-3 * h * direction) - gauges[k].evaluate(v - 1e-3 * h * direction)) / (2 * h)
        assert np.sum(grad * direction) == pytest.approx(fd, rel=1e-4, abs=1e-6), k


def test_bad_input(bodies):
    v = bodies[0]
    with pytest.raises(BodysizeError, match="unknown measurement key 'waist'"):
        refine(v, {"waist": 700.0}, {"waist": 1.0})
    with pytest.raises(BodysizeError, match="weights"):
        refine(v, {"waist_girth": 700.0}, {"waist_girth": -1.0})
    with pytest.raises(BodysizeError, match="energy"):
        refine(v, {"waist_girth": 700.0}, energy="elastic")
    with pytest.raises(BodysizeError, match="13380"):
        refine(v[:100], {"waist_girth": 700.0})


def test_a_hull_is_reused_only_while_it_still_is_the_hull():
    from scipy.spatial import ConvexHull

    from bodysize_addon.gauges import hull_order

    rng = np.random.default_rng(5)
    q = rng.normal(size=(80, 2))
    h = hull_order(q)
    assert hull_order(q + 1e-9 * rng.normal(size=q.shape), h) is h  # a tiny step keeps it
    inner = np.setdiff1d(np.arange(len(q)), h)[0]
    moved = q.copy()
    moved[inner] = 3.0 * np.abs(q).max() * np.array([1.0, 1.0])  # an inner point now sticks out
    h2 = hull_order(moved, h)
    assert inner in h2
    closed = moved[np.r_[h2, h2[0]]]
    assert np.linalg.norm(np.diff(closed, axis=0), axis=1).sum() == pytest.approx(ConvexHull(moved).area, rel=1e-12)


def test_the_fixed_back_tape_ends_where_the_profile_crosses_the_waist_level(template):
    """Refinement's waist back length follows the omphalion's height: lift the front of the belly
    (omphalion +10 mm, the back unmoved) and the fixed gauge agrees with re-measuring the body, as
    its gradient agrees with finite differences.  With the end frozen where the profile crossed
    the waist level at the start, it kept the start's length (the re-located tape disagreed by
    1-3 mm a round on held-out people)."""
    from bodysize_addon.definitions import get_measurer
    from bodysize_addon.landmarks import load_landmarks
    from bodysize_addon.refine import _back_profile, _backline_value_grad

    x = template.vertices
    P, basis = _back_profile(get_measurer().align(x))
    val, G = _backline_value_grad(P @ x, basis)
    assert val == pytest.approx(measure(x)["waist_back_length"], abs=1e-9)
    rng = np.random.default_rng(1)
    d = rng.normal(size=G.shape) * 1e-3
    h = 1e-4
    fd = (_backline_value_grad(P @ x + h * d, basis)[0] - _backline_value_grad(P @ x - h * d, basis)[0]) / (2 * h)
    assert fd == pytest.approx(1000.0 * np.sum(G * d), rel=1e-6)

    om = x[load_landmarks().vertices["omphalion"]]
    lifted = x.copy()
    front = np.clip((om[1] + 0.08 - x[:, 1]) / 0.05, 0.0, 1.0)  # 1 up to 3 cm behind the navel, 0 at the back
    near = np.exp(-(((x[:, 2] - om[2]) / 0.08) ** 2))  # the belly around the waist level
    lifted[:, 2] += 0.010 * front * near
    after = measure(lifted)["waist_back_length"]
    assert after < measure(x)["waist_back_length"] - 5.0  # the waist level rose against the back
    assert _backline_value_grad(P @ lifted, basis)[0] == pytest.approx(after, abs=0.5)


def test_a_gauss_newton_start_saves_evaluations_and_reaches_the_same_values(bodies, monkeypatch):
    """Least squares starting from one Gauss-Newton step (when it lowers the cost) reaches another
    body's measurements as the plain trust region does, in fewer evaluations of the tapes."""
    import bodysize_addon.refine as refine_module

    targets = measure(bodies[1])
    runs = {}
    for on in (False, True):
        monkeypatch.setattr(refine_module, "GAUSS_NEWTON_START", on)
        info = {}
        out = refine(bodies[0], targets, info=info)
        runs[on] = (measure(out), info["nfev"], info["rounds"])
    (plain, plain_nfev, _), (gn, gn_nfev, gn_rounds) = runs[False], runs[True]
    err = {k: abs(gn[k] - targets[k]) for k in KEYS}
    assert max(err.values()) < 5.0 and np.mean(list(err.values())) < 1.5, err
    assert np.mean([abs(gn[k] - plain[k]) for k in KEYS]) < 0.5
    # the step itself evaluates the tapes twice a round (at the start and at the trial)
    assert gn_nfev + 2 * gn_rounds < plain_nfev, (gn_nfev, gn_rounds, plain_nfev)


@pytest.mark.parametrize(
    "key, landmark",
    [
        ("waist_girth", "omphalion"),
        ("chest_breadth", "nipple.L"),
        ("head_girth", "forehead"),
        ("neck_base_girth", "cervicale"),  # tilted and cut at its two side lines
    ],
)
def test_a_sliding_tape_follows_its_moved_landmark(bodies, key, landmark):
    """A section tape's points slid onto the plane through the moved landmarks measure what the
    tape located anew measures, where the fixed points do not; their gradient is exact."""
    from bodysize_addon.gauges import slide_rows, slide_value_grad
    from bodysize_addon.geometry import plane_basis
    from bodysize_addon.landmarks import load_landmarks

    x0 = bodies[0]
    gauge = locate(x0)[key]
    plane = gauge.plane
    rows = slide_rows(plane)
    basis = plane_basis(gauge.normal) if gauge.kind == "hull" else None

    def slid(x):
        return slide_value_grad(rows @ x, plane, gauge.kind, basis, gauge.axis)

    assert slid(x0)[0] == pytest.approx(gauge.evaluate(x0), abs=1e-9)
    # the landmark raised 1 mm against the skin around it (a smooth bump, 5 cm wide)
    c = x0[load_landmarks().vertices[landmark]]
    x1 = x0.copy()
    x1[:, 2] += 0.001 * np.exp(-np.sum((x0 - c) ** 2, axis=1) / (2 * 0.05**2))
    anew = locate(x1)[key].evaluate(x1)
    assert abs(gauge.evaluate(x1) - anew) > 0.1  # the fixed points are off
    assert abs(slid(x1)[0] - anew) < 0.05
    _, G, _ = slid(x0)
    grad = rows.T @ G
    rng = np.random.default_rng(1)
    for _ in range(3):
        dx = 1e-7 * rng.standard_normal(x0.shape)
        fd = (slid(x0 + dx)[0] - slid(x0 - dx)[0]) / 2
        assert fd == pytest.approx(1000.0 * float(np.sum(grad * dx)), rel=1e-4)


def test_a_rounds_jacobian_is_exact_and_its_heights_share_one_floor(bodies):
    """A round's residual rows (all 26, with the hinges) start at the located values, and their
    Jacobian over a smooth basis matches finite differences; the ~900 vertices near the floor,
    which any height may come to stand on, are stacked once for all heights."""
    import bodysize_addon.refine as refine_module

    x0 = bodies[2]
    located = locate(x0)
    terms, n_hinge = refine_module._terms(list(KEYS), [located[k] for k in KEYS], x0)
    floors = [tm for tm in terms if tm.kind == "floor"]
    heights = [tm for tm in terms if tm.kind == "height"]
    assert len(floors) == 1 and floors[0].P.shape[0] > 100
    assert len(heights) >= 8 and all(tm.floor is floors[0] and tm.P.shape[0] == tm.n_top for tm in heights)
    # six smooth displacement fields (mm per unit coefficient) as the basis
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(6, 3)) * 3.0, rng.uniform(0, 2 * np.pi, size=6)
    raw = np.stack([np.sin(x0 @ a[i] + b[i])[:, None] * rng.normal(size=3) for i in range(6)], axis=-1)
    n_t = len(KEYS)
    problem = refine_module._RoundProblem(
        terms, n_t, n_hinge, x0, raw.reshape(-1, 6), np.eye(6), np.zeros(n_t), np.ones(n_t), np.zeros(n_t)
    )
    assert np.allclose(problem.gauges_at(np.zeros(6))[0][:n_t], [located[k].evaluate(x0) for k in KEYS], atol=1e-6)
    # away from the start, where the flat sole's vertices tie for the lowest
    z = rng.normal(size=6)
    vals, jac = problem.gauges_at(z)
    h = 1e-4
    for _ in range(3):
        dz = rng.normal(size=6)
        fd = (problem.gauges_at(z + h * dz)[0] - problem.gauges_at(z - h * dz)[0]) / (2 * h)
        assert np.allclose(fd, jac @ dz, rtol=1e-4, atol=1e-5), np.abs(fd - jac @ dz).max()
