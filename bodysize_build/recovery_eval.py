"""How well the recovery methods predict missing measurements (Figure 4 of the paper).

:func:`evaluate_recovery` fits a :class:`bodysize_addon.recovery.MeasurementModel`
on training rows and measures the mean absolute error of the non-given keys
on test rows for random subsets of given keys; :func:`recovery_report` runs it
on ANSUR II's held-out 10 % per sex (``scripts/recovery_report.py``, ``evaluate``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bodysize_addon.ansur import holdout_split, read_ansur
from bodysize_addon.keys import KEYS, SEXES
from bodysize_addon.recovery import METHODS, N_KEYS, MeasurementModel


def evaluate_recovery(
    train, test, n_given=(1, 2, 4, 6, 10), trials: int = 100, seed: int = 0, methods=METHODS
) -> dict[tuple[str, int], float]:
    """Mean absolute error (mm) of the non-given measurements on ``test`` rows.

    The model is fitted on ``train`` ((n, 26) mm); for each k in ``n_given``,
    ``trials`` random subsets of k keys (numpy seed ``seed``, the same subsets
    for every method) are given and the rest predicted for every test row.
    Returns {(method, k): MAE}, including method "mean" (predict the mean).
    """
    test = np.asarray(test, dtype=np.float64)
    model = MeasurementModel.fit(train)
    rng = np.random.default_rng(seed)
    sums: dict[tuple[str, int], float] = {}
    for k in n_given:
        for _ in range(trials):
            g = np.sort(rng.choice(N_KEYS, size=k, replace=False))
            m = np.setdiff1d(np.arange(N_KEYS), g)
            given_keys = [KEYS[i] for i in g]
            err = {"mean": np.abs(model.mean[m] - test[:, m]).mean()}
            for method in methods:
                pred = model.predict_rows(given_keys, test[:, g], method)
                err[method] = np.abs(pred[:, m] - test[:, m]).mean()
            for name, e in err.items():
                sums[(name, k)] = sums.get((name, k), 0.0) + float(e)
    return {key: total / trials for key, total in sums.items()}


def recovery_report(
    data_dir: str | Path | None = None, n_given=(1, 2, 4, 6, 10), trials: int = 100, seed: int = 0
) -> str:
    """Markdown table of :func:`evaluate_recovery` on ANSUR II's held-out 10 % per sex."""
    names = {
        "mean": "mean only",
        "algorithm2": "Algorithm 2",
        "linear": "linear regression",
        "gaussian": "conditional Gaussian",
    }
    lines = []
    for sex in SEXES:
        rows = read_ansur(sex, data_dir)
        train, test = holdout_split(sex)
        mae = evaluate_recovery(rows[train], rows[test], n_given, trials, seed)
        lines.append(f"**{sex}** (fit on {train.size} rows, tested on {test.size})\n")
        lines.append("| method | " + " | ".join(f"{k} given" for k in n_given) + " |")
        lines.append("|---|" + "---:|" * len(n_given))
        for method in ("mean", "algorithm2", "linear", "gaussian"):
            lines.append(f"| {names[method]} | " + " | ".join(f"{mae[(method, k)]:.1f}" for k in n_given) + " |")
        lines.append("")
    return "\n".join(lines)
