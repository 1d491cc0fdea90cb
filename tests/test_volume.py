"""Enclosed volume of a mesh and its gradient (bodysize_addon.volume)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bodysize_addon.errors import BodysizeError
from bodysize_addon.volume import (
    VolumeMesh,
    body_volume,
    boundary_loops,
    load_densities,
    template_volume_mesh,
)


def box(a=0.3, b=0.2, c=1.7):
    """Axis-aligned box a x b x c metres as 6 outward quads (8 vertices), one corner off the origin."""
    v = np.array([[x, y, z] for z in (0, c) for y in (0, b) for x in (0, a)], dtype=float) + [5.0, -3.0, 2.0]
    quads = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]])
    return v, quads


def uv_sphere(r=0.15, n_lat=60, n_lon=120):
    """Quad UV sphere with a vertex at each pole (pole caps as degenerate quads -> triangles)."""
    lat = np.linspace(0, math.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * math.pi, n_lon, endpoint=False)
    ring = np.stack(
        [
            np.outer(np.sin(lat), np.cos(lon)),
            np.outer(np.sin(lat), np.sin(lon)),
            np.outer(np.cos(lat), np.ones_like(lon)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    v = r * np.vstack([[0, 0, 1], ring, [0, 0, -1]])
    tris = []
    idx = lambda i, j: 1 + i * n_lon + (j % n_lon)  # noqa: E731
    for j in range(n_lon):
        tris.append([0, idx(0, j), idx(0, j + 1)])
        tris.append([len(v) - 1, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            tris += [[a, b, c], [a, c, d]]
    return v, np.array(tris)


def test_box_volume_is_exact_and_winding_independent():
    v, q = box()
    m = VolumeMesh(q, len(v))
    assert m.loops == []
    assert m.volume(v) == pytest.approx(0.3 * 0.2 * 1.7, rel=1e-12)
    assert m.signed_volume(v) > 0  # outward quads
    flipped = VolumeMesh(q[:, ::-1], len(v))
    assert flipped.signed_volume(v) < 0 and flipped.volume(v) == pytest.approx(0.102, rel=1e-12)
    # the gradient of |V| does not depend on the winding either (same triangles, reversed)
    tri = m.triangles
    out, inv = VolumeMesh(tri, len(v)), VolumeMesh(tri[:, ::-1], len(v))
    np.testing.assert_allclose(inv.volume_gradient(v)[1], out.volume_gradient(v)[1], atol=1e-15)
    # moving the top face up by h adds a * b * h: its four corners share a * b
    assert out.volume_gradient(v)[1][4:, 2].sum() == pytest.approx(0.3 * 0.2, rel=1e-12)


def test_sphere_volume_approaches_four_thirds_pi_r_cubed():
    v, t = uv_sphere()
    vol = VolumeMesh(t, len(v)).volume(v)
    exact = 4 / 3 * math.pi * 0.15**3
    # an inscribed polyhedron: slightly smaller, by about the chord error (~0.1 % at 120 x 60)
    assert 0.995 * exact < vol < exact


def test_open_box_is_closed_with_a_fan_at_the_hole_centroid():
    v, q = box()
    open_q = q[1:]  # the bottom quad removed: one boundary loop of 4 vertices
    loops = boundary_loops(open_q)
    assert len(loops) == 1 and sorted(loops[0].tolist()) == [0, 1, 2, 3]
    assert VolumeMesh(open_q, len(v)).volume(v) == pytest.approx(0.102, rel=1e-12)


@pytest.mark.parametrize("faces", ["closed", "open"])
def test_gradient_matches_finite_differences(template, faces):
    quads = template.quads if faces == "closed" else template.quads[25:]  # "open": holes in the mesh
    m = VolumeMesh(quads, len(template.vertices))
    assert (m.loops == []) == (faces == "closed")
    x = template.vertices
    vol, grad = m.volume_gradient(x)
    assert vol == pytest.approx(m.volume(x), rel=1e-14)
    rng = np.random.default_rng(1)
    for _ in range(3):
        d = rng.normal(size=x.shape) * 1e-3  # metres
        h = 1e-4
        fd = (m.volume(x + h * d) - m.volume(x - h * d)) / (2 * h)
        assert float(np.sum(grad * d)) == pytest.approx(fd, rel=1e-6)
    # a single vertex moved along x, by hand
    i = 4321
    e = np.zeros_like(x)
    e[i, 0] = 1e-5
    fd = (m.volume(x + e) - m.volume(x - e)) / 2e-5
    assert grad[i, 0] == pytest.approx(fd, rel=1e-5, abs=1e-12)


def test_template_body_is_closed_and_about_55_litres(template):
    m = template_volume_mesh()
    assert m.loops == []  # hm08's body group has no openings: every edge has two quads
    vol = body_volume(template.vertices)
    assert 0.045 < vol < 0.075  # a ~1.7 m adult: 55 L (water-density mass 55 kg)
    moved = template.vertices @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + [3.0, 1.0, 0.5]
    assert body_volume(moved) == pytest.approx(vol, rel=1e-12)  # rigid motion keeps the volume
    assert body_volume(1.1 * template.vertices) == pytest.approx(1.331 * vol, rel=1e-12)


def test_densities_file_is_read_and_checked(tmp_path):
    good = load_densities()
    assert set(good) == {"female", "male"} and all(900 < d.base < 1200 for d in good.values())
    bad = tmp_path / "d.json"
    bad.write_text('{"female": {"density_kg_m3": 5}, "male": {"density_kg_m3": 1000}}')
    with pytest.raises(BodysizeError, match="female density 5.0 kg/m"):
        load_densities(bad)
    bad.write_text('{"female": {"density_kg_m3": 1030}, "male": {"density_kg_m3": 1020, "waist_hip_slope_kg_m3": "x"}}')
    with pytest.raises(BodysizeError, match="no density_kg_m3 for male"):
        load_densities(bad)
    bad.write_text(
        '{"female": {"density_kg_m3": 1030, "waist_hip_slope_kg_m3": -5000}, "male": {"density_kg_m3": 1020}}'
    )
    with pytest.raises(BodysizeError, match="female waist/hip slope -5000.0 kg/m"):
        load_densities(bad)
    bad.write_text("{not json")
    with pytest.raises(BodysizeError, match="not a readable density file"):
        load_densities(bad)
    with pytest.raises(BodysizeError, match="missing"):
        load_densities(tmp_path / "none.json")


def test_refinement_volume_term_hits_a_weight_and_keeps_the_lengths(template):
    from bodysize_addon.keys import KEYS
    from bodysize_addon.measure import measure
    from bodysize_addon.refine import refine

    x = template.vertices - [0.0, 0.0, template.vertices[:, 2].min()]
    targets = measure(x)
    rho = 1000.0
    m0 = rho * body_volume(x)
    targets["weight"] = 1.03 * m0  # 1.6 kg heavier at the same 26 measurements
    info = {}
    y = refine(x, dict(targets), density=rho, info=info)
    mass = rho * body_volume(y)
    assert abs(mass - targets["weight"]) < 0.01 * targets["weight"] and info["mass_kg"] == pytest.approx(mass)
    got = measure(y)
    assert max(abs(got[k] - targets[k]) for k in KEYS) < 2.0
    # weight 0 leaves the mass free; a weight target without a density is refused
    free = refine(x, dict(targets), {"weight": 0.0}, density=rho)
    assert abs(rho * body_volume(free) - m0) < 0.005 * m0
    with pytest.raises(BodysizeError, match="density"):
        refine(x, dict(targets))


def test_a_density_falls_with_the_waist_for_the_hips():
    """Density = base + slope (waist/hip - 0.9), the ratio clamped to 0.65-1.15: a woman with a
    thick waist for her hips weighs less per litre; no slope, one density for every body."""
    from bodysize_addon.volume import Density

    d = Density(1030.0, -175.0)
    assert d.at() == d.at({"waist_girth": 900.0, "hip_girth": 1000.0}) == 1030.0
    assert d.at({"waist_girth": 1000.0, "hip_girth": 1000.0}) == pytest.approx(1030.0 - 17.5)
    assert d.at({"waist_girth": 700.0, "hip_girth": 1000.0}) == pytest.approx(1030.0 + 35.0)
    assert d.at({"waist_girth": 3000.0, "hip_girth": 1000.0}) == pytest.approx(1030.0 - 0.25 * 175.0)  # clamped
    assert Density(1030.0).at({"waist_girth": 1000.0, "hip_girth": 1000.0}) == 1030.0
