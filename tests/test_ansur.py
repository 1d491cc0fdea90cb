"""ANSUR II reader: row counts, file quirks, generic CSVs and the train/test split."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.ansur import (
    ANSUR_FILES,
    read_ansur,
    read_ansur_survey,
    read_survey,
    read_survey_csv,
    split_indices,
)
from bodysize_addon.errors import BodysizeError
from bodysize_addon.keys import ANSUR_COLUMN, INDEX, KEYS


@pytest.fixture(scope="module")
def surveys(ansur_dir):
    return {sex: read_ansur_survey(sex, ansur_dir) for sex in ("female", "male")}


def _write_csv(path, header, rows, encoding="utf-8", newline="\n"):
    text = newline.join([",".join(header)] + [",".join(str(c) for c in r) for r in rows]) + newline
    path.write_bytes(text.encode(encoding))
    return path


@pytest.mark.parametrize("sex, n", [("female", 1986), ("male", 4082)])
def test_row_counts_and_units(surveys, sex, n):
    values = surveys[sex].values
    assert values.shape == (n, 26) and values.dtype == np.float64
    # Published ANSUR II means: stature 1628.5 mm (female), 1756.2 mm (male).
    expected = {"female": 1628.5, "male": 1756.2}[sex]
    assert values[:, INDEX["stature"]].mean() == pytest.approx(expected, abs=1.0)
    # Order is KEYS: every height below stature, hip girth > hip breadth.
    assert (values[:, INDEX["cervicale_height"]] < values[:, INDEX["stature"]]).all()
    assert (values[:, INDEX["hip_girth"]] > 2 * values[:, INDEX["hip_breadth"]]).all()


def test_id_column_spelled_differently_is_read_for_both_sexes(ansur_dir, surveys):
    # The raw headers differ ("subjectid" vs "SubjectId"); both must give ids.
    male_head = (ansur_dir / ANSUR_FILES["male"]).read_bytes()[:9].decode()
    female_head = (ansur_dir / ANSUR_FILES["female"]).read_bytes()[:9].decode()
    assert male_head == "subjectid" and female_head == "SubjectId"
    for survey in surveys.values():
        ids = survey.subject_ids
        assert ids is not None and ids.dtype == np.int64
        assert len(np.unique(ids)) == len(ids) == len(survey.values)


def test_weight_is_converted_from_tenths_of_kg(surveys):
    for sex, lo, hi in [("female", 55, 75), ("male", 75, 95)]:
        w = surveys[sex].weight_kg
        assert lo < w.mean() < hi
        assert 30 < w.min() and w.max() < 200


def test_read_ansur_matches_survey_values(ansur_dir, surveys):
    np.testing.assert_array_equal(read_ansur("female", ansur_dir), surveys["female"].values)


def test_missing_data_dir_is_an_error(tmp_path):
    with pytest.raises(BodysizeError, match="not found"):
        read_ansur("male", tmp_path)
    with pytest.raises(BodysizeError, match="unknown sex"):
        read_ansur("other", tmp_path)


def test_csv_with_our_keys_latin1_and_crlf(tmp_path, surveys):
    rows = surveys["female"].values[:5]
    path = _write_csv(
        tmp_path / "ours.csv",
        ["name"] + list(KEYS),
        [["Métis"] + list(r) for r in rows],
        encoding="latin-1",
        newline="\r\n",
    )
    np.testing.assert_array_equal(read_survey_csv(path), rows)


def test_csv_with_ansur_columns_in_other_order_and_case(tmp_path, surveys):
    rows = surveys["male"].values[:4]
    header = [ANSUR_COLUMN[k].upper() for k in KEYS][::-1]
    path = _write_csv(tmp_path / "ansur_like.csv", header, [r[::-1] for r in rows])
    survey = read_survey(path)
    np.testing.assert_array_equal(survey.values, rows)
    assert survey.subject_ids is None and survey.weight_kg is None


def test_csv_missing_column_names_it(tmp_path):
    header = [ANSUR_COLUMN[k] for k in KEYS if k != "waist_girth"]
    path = _write_csv(tmp_path / "short.csv", header, [[100] * len(header)])
    with pytest.raises(BodysizeError, match="missing column 'waistcircumference'") as err:
        read_survey_csv(path)
    assert str(path) in str(err.value)


def test_csv_non_numeric_cell_names_row_and_column(tmp_path):
    rows = [[500] * 26 for _ in range(3)]
    rows[1][INDEX["hip_girth"]] = "n/a"
    path = _write_csv(tmp_path / "bad.csv", list(KEYS), rows)
    with pytest.raises(BodysizeError, match=r"row 3, column 'hip_girth': 'n/a' is not a number"):
        read_survey_csv(path)


def test_csv_empty_or_header_only(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(BodysizeError, match="empty file"):
        read_survey_csv(tmp_path / "empty.csv")
    _write_csv(tmp_path / "head.csv", list(KEYS), [])
    with pytest.raises(BodysizeError, match="no data rows"):
        read_survey_csv(tmp_path / "head.csv")


def test_split_is_deterministic_disjoint_and_ninety_ten():
    train, test = split_indices(1986, seed=0)
    assert len(test) == 199 and len(train) == 1787
    assert np.intersect1d(train, test).size == 0
    np.testing.assert_array_equal(np.sort(np.concatenate([train, test])), np.arange(1986))
    again = split_indices(1986, seed=0)
    np.testing.assert_array_equal(again[1], test)
    other = split_indices(1986, seed=1)
    assert not np.array_equal(other[1], test)


def test_split_rejects_bad_arguments():
    with pytest.raises(BodysizeError):
        split_indices(1)
    with pytest.raises(BodysizeError):
        split_indices(100, test_fraction=1.0)


def test_holdout_split_is_fixed_and_never_in_the_measurement_models(surveys):
    from bodysize_addon.ansur import ANSUR_ROWS, holdout_split
    from bodysize_addon.recovery import load_measurement_model

    for sex in ("female", "male"):
        train, test = holdout_split(sex)
        assert len(test) == round(0.1 * ANSUR_ROWS[sex]) and np.intersect1d(train, test).size == 0
        np.testing.assert_array_equal(test, split_indices(ANSUR_ROWS[sex], seed=0)[1])
        rows = surveys[sex].values
        model = load_measurement_model(sex)
        # the committed model is the training rows' statistics, not all rows'
        assert model.n_samples == len(train)
        # the 26 measurements come first in the model (body weight, kg, is its 27th variable)
        np.testing.assert_allclose(model.mean[: rows.shape[1]], rows[train].mean(axis=0), atol=1e-9)
        assert np.abs(model.mean[: rows.shape[1]] - rows.mean(axis=0)).max() > 0.05
