"""The measurement invariances of the foundation issue, checked on population bodies of both sexes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodysize_addon.keys import KEYS
from bodysize_addon.measure import measure


@pytest.fixture(scope="module", params=["female", "male"])
def bodies(request):
    from bodysize_build.population import synthesise

    pop = synthesise(request.param, 3, seed=21)
    return [v.astype(np.float64) for v in pop.vertices]


def _arr(m):
    return np.array([m[k] for k in KEYS])


def test_translation_and_heading_about_z(bodies):
    rng = np.random.default_rng(0)
    for v in bodies:
        base = _arr(measure(v))
        R = Rotation.from_euler("z", rng.uniform(0, 360), degrees=True).as_matrix()
        moved = v @ R.T + rng.uniform(-2, 2, 3)
        assert np.abs(_arr(measure(moved)) - base).max() < 0.5


def test_uniform_scaling(bodies):
    for v in bodies:
        ratio = _arr(measure(1.1 * v)) / _arr(measure(v))
        assert np.abs(ratio - 1.1).max() < 0.003


def test_mirrored_body(bodies, template):
    for v in bodies:
        # population bodies are symmetric: fatten the left arm and leg so the mirror image differs
        v = v.copy()
        left = v[:, 0] > 0.08
        v[left, 0] += 0.03 * (v[left, 0] - 0.08)
        v[left, 1] *= 1.04
        mirrored = v[template.mirror] * [-1.0, 1.0, 1.0]
        assert np.abs(mirrored - v).max() > 2e-3
        assert np.abs(_arr(measure(mirrored)) - _arr(measure(v))).max() < 0.5


def test_stature_is_vertical_extent(bodies):
    for v in bodies:
        assert abs(measure(v)["stature"] - 1000 * np.ptp(v[:, 2])) < 1.0
