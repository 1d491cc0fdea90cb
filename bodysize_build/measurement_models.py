"""Fit the ANSUR II measurement models ``assets/measurement_model_{female,male}.npz``.

``python -m bodysize_addon measurement-models [--data-dir D] [--out-dir D]``:
the mean and covariance of the 26 measurements over the training rows (the seeded held-out 10 %
excluded) of each sex (:class:`bodysize_addon.recovery.MeasurementModel`).
"""

from __future__ import annotations

from pathlib import Path

from bodysize_addon.ansur import ansur_path, read_ansur_split
from bodysize_addon.assets import ASSETS
from bodysize_addon.keys import SEXES
from bodysize_addon.recovery import MeasurementModel


def build_ansur_models(data_dir: str | Path | None = None, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Fit both sexes' models on the ANSUR II training rows and save them; returns {sex: path}.

    The held-out 10 % (:func:`bodysize_addon.ansur.holdout_split`) is left out: it is the test set.
    """
    out_dir = Path(out_dir) if out_dir is not None else ASSETS
    written = {}
    for sex in SEXES:
        rows = read_ansur_split(sex, "train", data_dir)
        label = (
            f"ANSUR II 2012 {sex}, {rows.shape[0]} training subjects (held-out 10 % excluded; "
            f"{ansur_path(sex, data_dir).name})"
        )
        written[sex] = MeasurementModel.fit(rows, label).save(out_dir / f"measurement_model_{sex}.npz")
    return written


def run_cli(args) -> int:
    """``measurement-models [--data-dir D] [--out-dir D]``."""
    for sex, path in build_ansur_models(args.data_dir, args.out_dir).items():
        print(f"{sex}: {path} ({path.stat().st_size} bytes)")
    return 0
