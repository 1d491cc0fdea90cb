"""Training from a folder of meshes (the Blender Training sub-panel's core): progress, cancel, result."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.errors import BodysizeError, Cancelled
from bodysize_addon.generate import Generator
from bodysize_addon.meshio import write_obj
from bodysize_addon.training import MIN_MESHES, train_from_meshes


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """30 synthetic male bodies written as OBJ files into a folder named 'scans'."""
    from bodysize_build.population import synthesise

    d = tmp_path_factory.mktemp("train") / "scans"
    d.mkdir()
    pop = synthesise("male", 30, seed=5)
    return [write_obj(d / f"body_{i:02d}.obj", v) for i, v in enumerate(pop.vertices)]


def test_trains_with_progress_and_meta(meshes):
    calls = []
    model = train_from_meshes("male", meshes, progress=lambda f, msg: calls.append((f, msg)), cancel=lambda: False)
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and 0.95 <= fractions[-1] <= 1.0
    assert any(msg.startswith("measuring body_00.obj") for _, msg in calls)
    assert any(msg.startswith("region ") for _, msg in calls)  # one step per fitted region
    assert model.sex == "male" and len(model.regions) == 16
    assert model.meta["meshes"] == "scans" and model.meta["n_train"] == 30
    assert model.meta["measurement_model"] == "meshes scans" and model.meta["trained_in"] == "blender"
    # 30 meshes are enough for a 26 x 26 covariance: the embedded model is theirs
    assert int(model.measurement_arrays["mm_n_samples"]) == 30
    body = Generator("male", shape_model=model).generate({"stature": 1780, "waist_girth": 900})
    assert abs(body.measured["stature"] - 1780) < 2 and abs(body.measured["waist_girth"] - 900) < 2
    assert np.isfinite(body.vertices).all()


def test_cancel_stops_between_steps(meshes):
    seen = []

    def progress(f, msg):
        seen.append(msg)

    with pytest.raises(Cancelled):
        train_from_meshes("male", meshes, progress=progress, cancel=lambda: len(seen) >= 3)
    assert len(seen) == 3  # stopped at the third step, not after the whole run
    assert issubclass(Cancelled, BodysizeError)


def test_too_few_meshes_or_bad_sex_are_one_line_errors(meshes):
    with pytest.raises(BodysizeError, match=f"need at least {MIN_MESHES}"):
        train_from_meshes("male", meshes[: MIN_MESHES - 1])
    with pytest.raises(BodysizeError, match="unknown sex"):
        train_from_meshes("robot", meshes)


def test_measuring_and_encoding_in_processes_give_the_serial_result(meshes):
    from bodysize_addon.meshio import read_mesh
    from bodysize_addon.training import encode_all, measure_all

    v = np.stack([read_mesh(p) for p in meshes[:5]])
    lines = []
    serial = measure_all(v)
    parallel = measure_all(v, progress=lines.append, workers=2)
    np.testing.assert_array_equal(parallel, serial)
    assert lines[-1] == "measured 5/5 bodies"
    assert 1400 < serial[:, 0].min() and serial[:, 0].max() < 2200  # statures of real bodies, mm
    np.testing.assert_array_equal(encode_all(v, workers=2), encode_all(v))
