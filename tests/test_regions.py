"""The 16 body regions: coverage, bands only between neighbours, symmetry, file round trip."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csgraph

from bodysize_addon.errors import BodysizeError
from bodysize_addon.regions import (
    ADJACENT,
    BAND_RINGS,
    INDEX,
    MIRROR_REGION,
    REGION_NAMES,
    REGIONS_FILE,
    load_regions,
    triangle_membership,
)
from bodysize_build.regions import build_regions


@pytest.fixture(scope="module")
def regions():
    return load_regions()


@pytest.fixture(scope="module")
def fresh(template):
    return build_regions(template)


def _adjacent_matrix():
    adj = np.zeros((16, 16), dtype=bool)
    for a, b in ADJACENT:
        adj[INDEX[a], INDEX[b]] = adj[INDEX[b], INDEX[a]] = True
    return adj


def test_every_vertex_in_one_region_or_two_neighbours(regions):
    m = regions.membership
    counts = m.sum(axis=1)
    assert counts.min() == 1 and counts.max() == 2
    adj = _adjacent_matrix()
    rows = np.flatnonzero(counts == 2)
    pairs = np.array([np.flatnonzero(m[i]) for i in rows])
    assert adj[pairs[:, 0], pairs[:, 1]].all()
    # A concrete non-neighbour pair never overlaps.
    assert len(regions.band("hand.L", "chest")) == 0
    assert len(regions.band("thigh.L", "thigh.R")) == 0
    # The core label is always one of the vertex's regions.
    assert m[np.arange(len(m)), regions.label].all()


def test_every_listed_band_is_a_few_rings_wide(regions, template):
    adj = template.adjacency
    for a, b in ADJACENT:
        band = regions.band(a, b)
        assert len(band) >= 20, f"{a}/{b} band has {len(band)} vertices"
        smaller = min(regions.membership[:, INDEX[a]].sum(), regions.membership[:, INDEX[b]].sum())
        assert len(band) < 0.5 * smaller, f"{a}/{b} band is most of a region"
        # Each band vertex is within BAND_RINGS edge rings of the other region's core.
        for own, other in ((a, b), (b, a)):
            side = band[regions.label[band] == INDEX[own]]
            assert len(side), f"{a}/{b} band is one-sided"
            target = np.zeros(len(regions.label), bool)
            target[regions.label == INDEX[other]] = True
            reach = target.copy()
            for _ in range(BAND_RINGS):
                reach |= (adj @ reach.astype(float)) > 0
            assert reach[side].all()
            # ... and the ring just beyond the band is not in it.
            beyond = ((adj @ reach.astype(float)) > 0) & ~reach & (regions.label == INDEX[own])
            assert beyond.any() and not regions.membership[beyond, INDEX[other]].any()


def test_every_region_is_connected(regions, template):
    adj = template.adjacency
    for k, name in enumerate(REGION_NAMES):
        for idx in (np.flatnonzero(regions.membership[:, k]), regions.core_of(name)):
            n, _ = csgraph.connected_components(adj[idx][:, idx], directed=False)
            assert n == 1, f"{name} has {n} pieces"


def test_mirror_symmetry(regions, template):
    mir = template.mirror
    assert np.array_equal(regions.label[mir], MIRROR_REGION[regions.label])
    assert np.array_equal(regions.membership[mir][:, MIRROR_REGION], regions.membership)
    np.testing.assert_allclose(regions.weights[mir][:, MIRROR_REGION], regions.weights, atol=1e-6)


def test_weights_sum_to_one_and_blend_in_bands(regions):
    w, m = regions.weights, regions.membership
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert np.all(w[~m] == 0)
    single = m.sum(axis=1) == 1
    assert np.all(w[single][m[single]] == 1.0)
    band = w[~single][m[~single]]
    assert band.min() > 0.0 and band.max() < 1.0
    # Across a cut the two rings touching it get complementary weights, so both
    # sides of the blend are present: some band weights below and above 0.5.
    assert (band < 0.5).any() and (band > 0.5).any()


def test_left_is_plus_x_and_landmarks(regions, template):
    v = template.vertices
    for name in REGION_NAMES:
        x = v[regions.core_of(name), 0]
        if name.endswith(".L"):
            assert x.min() > 0, name
        elif name.endswith(".R"):
            assert x.max() < 0, name
        else:
            assert abs(x.mean()) < 1e-9, name
    top = int(np.argmax(v[:, 2]))
    assert regions.label[top] == INDEX["head_neck"]
    plus = np.flatnonzero(v[:, 0] > 0)
    assert regions.label[plus[np.argmin(v[plus, 2])]] == INDEX["foot.L"]
    assert regions.label[int(np.argmax(v[:, 0]))] == INDEX["hand.L"]
    assert regions.label[int(np.argmin(v[:, 0]))] == INDEX["hand.R"]
    # Heights of the cores are in body order.
    z = {n: np.median(v[regions.core_of(n), 2]) for n in REGION_NAMES}
    order = ["head_neck", "chest", "abdomen", "pelvis", "thigh.L", "shank.L", "foot.L"]
    assert all(z[a] > z[b] for a, b in zip(order, order[1:]))
    assert z["upper_arm.L"] > z["forearm.L"] > z["hand.L"]


def test_region_sizes_plausible(regions):
    core = np.bincount(regions.label, minlength=16)
    assert core.sum() == 13380
    assert core.min() >= 150  # no sliver regions
    # The detailed head and hands hold many vertices; the limbs are coarse.
    assert core[INDEX["head_neck"]] > 3000 and core[INDEX["hand.L"]] > 1000


def test_triangle_membership(regions, template):
    tm = triangle_membership(template, regions)
    assert tm.shape == (26756, 16)
    counts = tm.sum(axis=1)
    assert counts.min() == 1 and counts.max() == 2
    adj = _adjacent_matrix()
    pairs = np.array([np.flatnonzero(r) for r in tm[counts == 2]])
    assert adj[pairs[:, 0], pairs[:, 1]].all()
    # A triangle inside a region's core belongs to that region only.
    tris = template.triangles
    lab = regions.label[tris]
    inner = (lab == lab[:, :1]).all(axis=1) & (regions.membership[tris].sum(axis=2) == 1).all(axis=1)
    assert np.array_equal(np.argmax(tm[inner], axis=1), lab[inner, 0])


def test_file_matches_fresh_build(fresh):
    with np.load(REGIONS_FILE, allow_pickle=False) as z:
        assert z["names"].dtype.kind == "U"
        assert tuple(z["names"]) == REGION_NAMES
        for key in ("membership", "weights", "label"):
            np.testing.assert_array_equal(z[key], fresh[key], err_msg=key)


def test_bad_inputs(regions, tmp_path):
    with pytest.raises(BodysizeError, match="unknown region"):
        regions.vertices_of("tail")
    with pytest.raises(BodysizeError, match="not found"):
        load_regions(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, names=np.array(["a"]))
    with pytest.raises(BodysizeError, match="not a bodysize regions file|has regions"):
        load_regions(bad)
