"""Block shape model: training on a small population, file round trip, generation, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.errors import BodysizeError
from bodysize_addon.keys import KEYS
from bodysize_addon.shape_model import ShapeModel


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A model trained on 120 female bodies (108 train / 12 test), and its population."""
    from bodysize_addon.training import train
    from bodysize_build.population import save_population, synthesise

    d = tmp_path_factory.mktemp("small")
    pop = synthesise("female", 120, seed=11)
    path = save_population(pop, d / "pop.npz")
    model = train("female", path, seed=0)
    return model, pop, model.save(d / "model.npz")


def test_regions_pca_and_selection_shapes(small):
    model, _, _ = small
    assert len(model.regions) == 16
    covered = np.zeros(model.n_triangles, int)
    for r in model.regions:
        covered[r.triangles] += 1
        assert r.A.shape == (26, r.basis.shape[0])
        assert r.basis.shape[1] == 15 * len(r.triangles)
        assert r.offset.shape == (15 * len(r.triangles),)
        # dropped measurements have exactly zero effect on the region
        assert np.all(r.A[~r.kept] == 0)
        assert 0 < r.explained.sum() <= 1.0 + 1e-9
    assert covered.min() == 1 and covered.max() == 2  # bands are shared by exactly two regions
    kept = model.kept_measurements()
    assert set(kept) == {r.name for r in model.regions}
    assert all(set(v) <= set(KEYS) for v in kept.values())


def test_file_round_trip_gives_the_same_codes(small):
    model, _, path = small
    again = ShapeModel.load(path)
    values = model.f_mean + 0.5 * model.f_sd
    assert np.abs(again.code(values) - model.code(values)).max() < 2e-3  # float16 basis in the file
    assert again.kept_measurements() == model.kept_measurements()
    assert again.meta["n_train"] == model.meta["n_train"]


def test_generated_training_body_is_close_to_it(small):
    """Generating from a training body's own measurements lands near that body (no refinement)."""
    from bodysize_addon.ansur import split_indices
    from bodysize_addon.encoding import rigid_align
    from bodysize_addon.generate import Generator
    from bodysize_addon.measure import measure

    model, pop, _ = small
    gen = Generator("female", model)
    train_idx, _ = split_indices(len(pop), seed=0, test_fraction=0.1)
    errs = []
    for i in train_idx[:3]:
        m = measure(pop.vertices[i])
        v = gen.body_from_values(np.array([m[k] for k in KEYS]))
        errs.append(np.linalg.norm(rigid_align(v, pop.vertices[i]) - pop.vertices[i], axis=1).mean() * 1000)
    mean_body = gen.body_from_values(model.f_mean)
    spread = np.mean(
        [
            np.linalg.norm(rigid_align(mean_body, pop.vertices[i]) - pop.vertices[i], axis=1).mean() * 1000
            for i in train_idx[:3]
        ]
    )
    assert np.mean(errs) < 0.7 * spread  # the measurements explain much of the shape


def test_bad_model_files(tmp_path, small):
    _, _, path = small
    with pytest.raises(BodysizeError, match="not found"):
        ShapeModel.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(BodysizeError, match="junk.npz"):
        ShapeModel.load(junk)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["shape_format_version"] = np.array(99)
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    with pytest.raises(BodysizeError, match="format 99"):
        ShapeModel.load(old)


def test_train_cli_refuses_a_population_of_the_other_sex(small, tmp_path, capsys):
    from bodysize_addon.cli import main

    _, _, model_path = small
    pop_path = model_path.parent / "pop.npz"
    out = tmp_path / "m.npz"
    code = main(["train", "--sex", "male", "--population", str(pop_path), "--out", str(out)])
    assert code == 2
    assert "population is female" in capsys.readouterr().err
    assert not out.exists()
