"""Fit the ANSUR II measurement models ``assets/measurement_model_{female,male}.npz``.

``python -m bodysize_addon measurement-models [--data-dir D] [--out-dir D]``:
the mean and covariance of the 26 measurements (mm) and body weight (kg, the
27th variable) over the training people of each sex: the held-out 10 % of
:func:`bodysize_addon.ansur.holdout_split` are left out
(:class:`bodysize_addon.recovery.MeasurementModel`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bodysize_addon.ansur import ANSUR_ROWS, holdout_split, read_ansur_survey
from bodysize_addon.assets import ASSETS
from bodysize_addon.errors import BodysizeError
from bodysize_addon.keys import SEXES
from bodysize_addon.recovery import MeasurementModel


def ansur_training_rows(sex: str, data_dir: str | Path | None = None) -> tuple[np.ndarray, str]:
    """(n, 27) rows (26 mm, weight kg) of ANSUR II's training people for ``sex``, and a label.

    The held-out people of :func:`bodysize_addon.ansur.holdout_split` are left out.
    """
    survey = read_ansur_survey(sex, data_dir)
    if survey.weight_kg is None:
        raise BodysizeError(f"{survey.path}: no weightkg column")
    if len(survey.values) != ANSUR_ROWS[sex]:
        raise BodysizeError(
            f"ANSUR II {sex} file has {len(survey.values)} rows, expected {ANSUR_ROWS[sex]}: "
            "the held-out split is defined over the public file's rows"
        )
    train, test = holdout_split(sex)
    rows = np.column_stack([survey.values, survey.weight_kg])[train]
    label = (
        f"ANSUR II 2012 {sex}, {train.size} training subjects of {train.size + test.size} "
        f"(held-out {test.size} left out; {survey.path.name}), with weight"
    )
    return rows, label


def build_ansur_models(data_dir: str | Path | None = None, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Fit both sexes' 27-variable models (26 + weight) on ANSUR II's training people; returns {sex: path}."""
    out_dir = Path(out_dir) if out_dir is not None else ASSETS
    written = {}
    for sex in SEXES:
        rows, label = ansur_training_rows(sex, data_dir)
        written[sex] = MeasurementModel.fit(rows, label).save(out_dir / f"measurement_model_{sex}.npz")
    return written


def run_cli(args) -> int:
    """``measurement-models [--data-dir D] [--out-dir D]``."""
    for sex, path in build_ansur_models(args.data_dir, args.out_dir).items():
        print(f"{sex}: {path} ({path.stat().st_size} bytes)")
    return 0
