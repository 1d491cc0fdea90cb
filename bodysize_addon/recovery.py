"""Recovery of missing body measurements, and how plausible the given ones are.

A :class:`MeasurementModel` holds the mean and covariance of the 26
measurements (millimetres, ``keys.KEYS`` order) of a training population:
the ANSUR II survey (``assets/measurement_model_{sex}.npz``, built by
:func:`build_ansur_models`) or the synthetic bodies of the shape model
(embedded in ``assets/models/{sex}.npz`` under the prefix ``mm_``).

From any subset of given measurements it predicts the others by one of:

``"gaussian"``   the conditional Gaussian: mu_m + S_mg S_gg^-1 (x_g - mu_g), with
                 the Schur complement S_mm - S_mg S_gg^-1 S_gm giving an SD per key.
``"algorithm2"`` Gao, Jiang & Shi (2017) section 4.2, Algorithm 2: a missing
                 measurement whose most correlated given one has |r| > 0.9 is
                 predicted from it by the simple regression y = k x + b; the others
                 by principal-component regression of the standardised missing
                 block on the standardised given block, keeping the singular
                 values of the given block's correlation matrix that exceed 0.5.
``"linear"``     ordinary least squares of each missing on all given, with
                 intercept.  Mean and covariance are sufficient statistics for it,
                 so its predicted values equal the conditional Gaussian's; its SD
                 is the residual SD with n - |g| - 1 degrees of freedom.

Every predictor is affine in the given values, so each (given subset, method)
is solved once, cached, and applied to one person (:meth:`predict`) or to a
matrix of people (:meth:`predict_rows`, used for evaluation).

Plausibility of the given values is the Mahalanobis distance d^2 of x_g under
N(mu_g, S_gg), with its chi-square p-value on |g| degrees of freedom:
"typical" p >= 0.05, "unusual" 0.001 <= p < 0.05, "very unusual" p < 0.001.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.stats import chi2

from .errors import BodysizeError
from .keys import INDEX, KEYS, RANGES, SEXES, check_sex, check_values
from .template import ASSETS

FORMAT_VERSION = 1
METHODS = ("gaussian", "algorithm2", "linear")
# Algorithm 2's two thresholds (Gao, Jiang & Shi 2017, section 4.2).
R_THRESHOLD = 0.9
SINGULAR_VALUE_THRESHOLD = 0.5
# Plausibility labels by chi-square p-value of the given values.
P_TYPICAL = 0.05
P_VERY_UNUSUAL = 0.001

N_KEYS = len(KEYS)
_RANGE_LO = np.array([RANGES[k][0] for k in KEYS], dtype=np.float64)
_RANGE_HI = np.array([RANGES[k][1] for k in KEYS], dtype=np.float64)
_CACHE_LIMIT = 4096


@dataclass(frozen=True)
class Plausibility:
    """How typical the given values are jointly.

    d2: squared Mahalanobis distance (dimensionless); dof: number of given
    values; p: chi-square survival probability of d2 on dof degrees of
    freedom (1.0 when nothing is given); label: "typical" | "unusual" |
    "very unusual".
    """

    d2: float
    dof: int
    p: float
    label: str


@dataclass(frozen=True)
class Prediction:
    """All 26 measurements for one person.

    values: {key: mm} for every key in KEYS order (given ones unchanged);
    sd: {key: mm} uncertainty of each value (0 for given ones);
    source: {key: "input" | "predicted"}; plausibility of the given values;
    method: the recovery method used.
    """

    values: dict[str, float]
    sd: dict[str, float]
    source: dict[str, str]
    plausibility: Plausibility
    method: str

    def to_json(self) -> dict:
        """{key: {"value", "sd", "source"}} for all keys plus "plausibility"."""
        out: dict = {k: {"value": self.values[k], "sd": self.sd[k], "source": self.source[k]}
                     for k in KEYS}
        pl = self.plausibility
        out["plausibility"] = {"d2": pl.d2, "dof": pl.dof, "p": pl.p, "label": pl.label}
        return out


@dataclass(frozen=True)
class _Predictor:
    """x_missing = intercept + x_given @ coef, residual SD ``sd``.

    given: (g,) int indices; missing: (m,) int indices; intercept: (m,) mm;
    coef: (g, m) dimensionless; sd: (m,) mm.
    """

    given: np.ndarray
    missing: np.ndarray
    intercept: np.ndarray
    coef: np.ndarray
    sd: np.ndarray


def plausibility_label(p: float) -> str:
    """'typical' (p >= 0.05), 'unusual' (0.001 <= p < 0.05) or 'very unusual'."""
    if p >= P_TYPICAL:
        return "typical"
    if p >= P_VERY_UNUSUAL:
        return "unusual"
    return "very unusual"


class MeasurementModel:
    """Mean and covariance of the 26 measurements of a training population.

    mean: (26,) float64 mm; cov: (26, 26) float64 mm^2 (sample covariance,
    ddof = 1, symmetric positive definite); n_samples: rows it was fitted on;
    label: free text saying where it came from.
    """

    def __init__(self, mean, cov, n_samples: int, label: str = ""):
        mean = np.asarray(mean, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
        if mean.shape != (N_KEYS,) or cov.shape != (N_KEYS, N_KEYS):
            raise BodysizeError(f"measurement model needs mean (26,) and cov (26, 26), "
                                f"got {mean.shape} and {cov.shape}")
        if not (np.isfinite(mean).all() and np.isfinite(cov).all()):
            raise BodysizeError("measurement model has non-finite mean or covariance")
        if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-8 * np.abs(cov).max()):
            raise BodysizeError("measurement model covariance is not symmetric")
        if int(n_samples) != n_samples or n_samples < N_KEYS + 2:
            raise BodysizeError(f"measurement model needs at least {N_KEYS + 2} samples, got {n_samples}")
        try:
            cho_factor(cov)
        except LinAlgError:
            raise BodysizeError("measurement model covariance is not positive definite") from None
        self.mean = mean
        self.cov = 0.5 * (cov + cov.T)
        self.n_samples = int(n_samples)
        self.label = str(label)
        self.sd = np.sqrt(np.diag(self.cov))
        self.corr = self.cov / np.outer(self.sd, self.sd)
        self._cache: dict[tuple, object] = {}

    # ------------------------------------------------------------ construction
    @classmethod
    def fit(cls, rows, label: str = "") -> "MeasurementModel":
        """Fit to ``rows``: (n, 26) float mm in KEYS order, n >= 28."""
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != N_KEYS:
            raise BodysizeError(f"measurement rows must be (n, 26), got shape {rows.shape}")
        if not np.isfinite(rows).all():
            raise BodysizeError("measurement rows contain NaN or infinite values")
        if rows.shape[0] < N_KEYS + 2:
            raise BodysizeError(f"need at least {N_KEYS + 2} rows to fit a measurement model, "
                                f"got {rows.shape[0]}")
        return cls(rows.mean(axis=0), np.cov(rows, rowvar=False), rows.shape[0], label)

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The model as plain arrays (no objects), keys prefixed by ``prefix``."""
        return {
            f"{prefix}format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            f"{prefix}keys": np.array(KEYS),
            f"{prefix}mean": self.mean,
            f"{prefix}cov": self.cov,
            f"{prefix}n_samples": np.array(self.n_samples, dtype=np.int64),
            f"{prefix}label": np.array(self.label),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], prefix: str = "",
                    name: str = "measurement model") -> "MeasurementModel":
        """Inverse of :meth:`to_arrays`; ``name`` (e.g. the file) starts error messages."""
        try:
            if f"{prefix}format_version" not in arrays:
                raise BodysizeError(f"{name}: not a measurement model (no {prefix}format_version entry)")
            version = int(np.asarray(arrays[f"{prefix}format_version"]))
            if version != FORMAT_VERSION:
                raise BodysizeError(f"{name}: measurement model format version {version}, "
                                    f"expected {FORMAT_VERSION}; rebuild it")
            keys = tuple(str(k) for k in np.asarray(arrays[f"{prefix}keys"]).ravel())
            if keys != KEYS:
                raise BodysizeError(f"{name}: measurement keys differ from this version's 26 keys")
            return cls(arrays[f"{prefix}mean"], arrays[f"{prefix}cov"],
                       int(np.asarray(arrays[f"{prefix}n_samples"])),
                       str(np.asarray(arrays[f"{prefix}label"])))
        except BodysizeError as exc:
            msg = str(exc)
            raise BodysizeError(msg if msg.startswith(f"{name}:") else f"{name}: {msg}") from None
        except (KeyError, ValueError, TypeError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise BodysizeError(f"{name}: corrupt measurement model ({type(exc).__name__}: {exc})") from None

    def save(self, path: str | Path) -> Path:
        """Write the model to ``path`` (.npz), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, **self.to_arrays())
            os.chmod(tmp, 0o644)  # mkstemp creates 0600; the file is a shared asset
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path, prefix: str | None = None) -> "MeasurementModel":
        """Read a model saved by :meth:`save`, or embedded under ``prefix`` in another npz.

        With ``prefix=None`` a stand-alone model is tried first, then one
        embedded under ``mm_`` (a shape-model file).
        """
        path = Path(path)
        if not path.is_file():
            raise BodysizeError(f"measurement model file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as npz:
                if prefix is None:
                    prefix = "mm_" if ("format_version" not in npz.files
                                       and "mm_format_version" in npz.files) else ""
                return cls.from_arrays(npz, prefix=prefix, name=str(path))
        except BodysizeError:
            raise
        except Exception as exc:  # any failure to parse the file means it is corrupt
            raise BodysizeError(f"{path}: not a readable measurement model file "
                                f"({type(exc).__name__}: {exc})") from None

    # --------------------------------------------------------------- predictors
    def _given_indices(self, given_keys) -> np.ndarray:
        idx = []
        for k in given_keys:
            if k not in INDEX:
                raise BodysizeError(f"unknown measurement {k!r}; known: {', '.join(KEYS)}")
            idx.append(INDEX[k])
        if len(set(idx)) != len(idx):
            raise BodysizeError("a measurement is given more than once")
        return np.array(sorted(idx), dtype=np.int64)

    def _cached(self, key: tuple, build):
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) >= _CACHE_LIMIT:
                self._cache.clear()
            hit = self._cache[key] = build()
        return hit

    def _gaussian_parts(self, g: np.ndarray):
        """Cholesky factor of S_gg and S_gg^-1 S_gm for given indices ``g``."""
        def build():
            m = np.setdiff1d(np.arange(N_KEYS), g)
            if g.size == 0:
                return None, m, np.zeros((0, m.size))
            factor = cho_factor(self.cov[np.ix_(g, g)])
            return factor, m, cho_solve(factor, self.cov[np.ix_(g, m)])
        return self._cached(("gauss", g.tobytes()), build)

    def _residual_sd(self, g: np.ndarray, m: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """SD of x_m - x_g @ coef over the training population: (m,) mm (ddof 1)."""
        s_gm = self.cov[np.ix_(g, m)]
        var = (np.diag(self.cov)[m] - 2.0 * np.einsum("gm,gm->m", coef, s_gm)
               + np.einsum("gm,gm->m", coef, self.cov[np.ix_(g, g)] @ coef))
        return np.sqrt(np.clip(var, 0.0, None))

    def _build_predictor(self, g: np.ndarray, method: str) -> _Predictor:
        factor, m, gauss_coef = self._gaussian_parts(g)
        if method == "gaussian":
            coef = gauss_coef
            sd = self._residual_sd(g, m, coef)
        elif method == "linear":
            coef = gauss_coef
            # Residual sum of squares over n - |g| - 1 degrees of freedom (OLS with intercept).
            rss = (self.n_samples - 1) * self._residual_sd(g, m, coef) ** 2
            sd = np.sqrt(rss / (self.n_samples - g.size - 1))
        elif method == "algorithm2":
            coef = self._algorithm2_coef(g, m)
            sd = self._residual_sd(g, m, coef)
        else:
            raise BodysizeError(f"unknown recovery method {method!r}; expected one of {', '.join(METHODS)}")
        intercept = self.mean[m] - self.mean[g] @ coef
        return _Predictor(g, m, intercept, coef, sd)

    def _algorithm2_coef(self, g: np.ndarray, m: np.ndarray) -> np.ndarray:
        """(g, m) coefficients of Algorithm 2 in raw (mm per mm) units."""
        coef = np.zeros((g.size, m.size))
        if g.size == 0 or m.size == 0:
            return coef
        r_gm = self.corr[np.ix_(g, m)]
        best = np.abs(r_gm).argmax(axis=0)
        strong = np.abs(r_gm[best, np.arange(m.size)]) > R_THRESHOLD
        # Strongly correlated pair: the simple regression slope k = r * sd_y / sd_x.
        cols = np.flatnonzero(strong)
        coef[best[cols], cols] = r_gm[best[cols], cols] * self.sd[m[cols]] / self.sd[g[best[cols]]]
        rest = np.flatnonzero(~strong)
        if rest.size:
            # Truncated-SVD pseudo-inverse of the given block's correlation matrix:
            # principal-component regression on the standardised given values.
            u, s, vt = np.linalg.svd(self.corr[np.ix_(g, g)])
            keep = s > SINGULAR_VALUE_THRESHOLD
            pinv = (vt[keep].T / s[keep]) @ u[:, keep].T
            beta_std = pinv @ r_gm[:, rest]
            coef[:, rest] = beta_std * self.sd[m[rest]][None, :] / self.sd[g][:, None]
        return coef

    def predictor(self, given_keys, method: str = "gaussian") -> _Predictor:
        """The cached affine predictor for a set of given keys and a method."""
        if method not in METHODS:
            raise BodysizeError(f"unknown recovery method {method!r}; expected one of {', '.join(METHODS)}")
        g = self._given_indices(given_keys)
        return self._cached((method, g.tobytes()), lambda: self._build_predictor(g, method))

    # ---------------------------------------------------------------- inference
    def plausibility(self, given: Mapping[str, float]) -> Plausibility:
        """Plausibility of validated given values {key: mm} (see module docstring)."""
        g = self._given_indices(given)
        if g.size == 0:
            return Plausibility(0.0, 0, 1.0, "typical")
        factor, _, _ = self._gaussian_parts(g)
        delta = np.array([given[KEYS[i]] for i in g], dtype=np.float64) - self.mean[g]
        d2 = float(delta @ cho_solve(factor, delta))
        p = float(chi2.sf(d2, g.size))
        return Plausibility(d2, int(g.size), p, plausibility_label(p))

    def predict(self, given: Mapping[str, float], method: str = "gaussian") -> Prediction:
        """All 26 measurements from the ``given`` ones ({key: mm}, validated).

        Given values pass through unchanged with SD 0; with nothing given the
        prediction is the population mean.  Predicted values are clipped to
        ``keys.RANGES``.
        """
        checked = check_values(dict(given))
        pred = self.predictor(checked.keys(), method)
        x_g = np.array([checked[KEYS[i]] for i in pred.given], dtype=np.float64)
        full = self.mean.copy()
        sd = np.zeros(N_KEYS)
        full[pred.missing] = pred.intercept + x_g @ pred.coef
        # Far outside the population a linear predictor can leave the physical
        # ranges; clip so a downstream fit never gets an impossible target (such
        # inputs are always flagged "very unusual").
        full = np.clip(full, _RANGE_LO, _RANGE_HI)
        sd[pred.missing] = pred.sd
        values = {k: float(v) for k, v in zip(KEYS, full)}
        values.update(checked)
        return Prediction(
            values=values,
            sd={k: float(v) for k, v in zip(KEYS, sd)},
            source={k: "input" if k in checked else "predicted" for k in KEYS},
            plausibility=self.plausibility(checked),
            method=method,
        )

    def predict_rows(self, given_keys, given_values, method: str = "gaussian") -> np.ndarray:
        """Batch prediction: (n, |g|) mm for ``given_keys`` (in that order) -> (n, 26) mm.

        No range checks (training/evaluation use); given columns are copied through.
        """
        given_keys = list(given_keys)
        x = np.asarray(given_values, dtype=np.float64).reshape(-1, len(given_keys))
        pred = self.predictor(given_keys, method)
        order = [given_keys.index(KEYS[i]) for i in pred.given]
        x_g = x[:, order]
        out = np.empty((x.shape[0], N_KEYS))
        out[:, pred.given] = x_g
        out[:, pred.missing] = pred.intercept + x_g @ pred.coef
        return out


# ------------------------------------------------------------------- loading
def ansur_model_path(sex: str) -> Path:
    """Path of the committed ANSUR II measurement model for ``sex``."""
    return ASSETS / f"measurement_model_{check_sex(sex)}.npz"


def load_measurement_model(sex: str, source: str | Path = "ansur") -> MeasurementModel:
    """The measurement model for ``sex`` from ``source``.

    "ansur": ``assets/measurement_model_{sex}.npz`` (ANSUR II statistics);
    "population": the model embedded under ``mm_`` in ``assets/models/{sex}.npz``;
    anything else: a path to a model file (stand-alone or embedded).
    """
    check_sex(sex)
    if source == "ansur":
        path = ansur_model_path(sex)
        if not path.is_file():
            raise BodysizeError(f"ANSUR measurement model missing: {path} "
                                f"(rebuild with `python -m bodysize_addon measurement-models`)")
        return MeasurementModel.load(path, prefix="")
    if source == "population":
        path = ASSETS / "models" / f"{sex}.npz"
        if not path.is_file():
            raise BodysizeError(f"shape model {path} not found: run `make model` to train it")
        return MeasurementModel.load(path, prefix="mm_")
    return MeasurementModel.load(Path(source))


def build_ansur_models(data_dir: str | Path | None = None,
                       out_dir: str | Path | None = None) -> dict[str, Path]:
    """Fit both sexes' models on the ANSUR II training rows and save them; returns {sex: path}.

    The held-out 10 % (:func:`.ansur.holdout_split`) is left out: it is the test set.
    """
    from .ansur import ansur_path, read_ansur_split

    out_dir = Path(out_dir) if out_dir is not None else ASSETS
    written = {}
    for sex in SEXES:
        rows = read_ansur_split(sex, "train", data_dir)
        label = (f"ANSUR II 2012 {sex}, {rows.shape[0]} training subjects (held-out 10 % excluded; "
                 f"{ansur_path(sex, data_dir).name})")
        written[sex] = MeasurementModel.fit(rows, label).save(out_dir / f"measurement_model_{sex}.npz")
    return written


# ---------------------------------------------------------------- evaluation
def evaluate_recovery(train, test, n_given=(1, 2, 4, 6, 10), trials: int = 100,
                      seed: int = 0, methods=METHODS) -> dict[tuple[str, int], float]:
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


def recovery_report(data_dir: str | Path | None = None, n_given=(1, 2, 4, 6, 10),
                    trials: int = 100, seed: int = 0) -> str:
    """Markdown table of :func:`evaluate_recovery` on ANSUR II's held-out 10 % per sex."""
    from .ansur import holdout_split, read_ansur

    names = {"mean": "mean only", "algorithm2": "Algorithm 2", "linear": "linear regression",
             "gaussian": "conditional Gaussian"}
    lines = []
    for sex in SEXES:
        rows = read_ansur(sex, data_dir)
        train, test = holdout_split(sex)
        mae = evaluate_recovery(rows[train], rows[test], n_given, trials, seed)
        lines.append(f"**{sex}** (fit on {train.size} rows, tested on {test.size})\n")
        lines.append("| method | " + " | ".join(f"{k} given" for k in n_given) + " |")
        lines.append("|---|" + "---:|" * len(n_given))
        for method in ("mean", "algorithm2", "linear", "gaussian"):
            lines.append(f"| {names[method]} | "
                         + " | ".join(f"{mae[(method, k)]:.1f}" for k in n_given) + " |")
        lines.append("")
    return "\n".join(lines)


# ----------------------------------------------------------------------- CLI
def parse_settings(settings: list[str] | None) -> dict[str, float]:
    """``["stature=1650", ...]`` -> validated {key: mm}; a bad item raises BodysizeError."""
    given: dict[str, float] = {}
    for item in settings or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise BodysizeError(f"--set {item!r}: expected KEY=MILLIMETRES, e.g. stature=1650")
        if key in given:
            raise BodysizeError(f"--set {key} is given more than once")
        given[key] = value.strip()
    return check_values(given)


def format_table(pred: Prediction) -> str:
    """Aligned text table of a prediction (one line per key, then plausibility)."""
    width = max(len(k) for k in KEYS)
    lines = [f"{'measurement':<{width}}  {'value mm':>9}  {'sd mm':>7}  source"]
    for k in KEYS:
        lines.append(f"{k:<{width}}  {pred.values[k]:9.1f}  {pred.sd[k]:7.1f}  {pred.source[k]}")
    pl = pred.plausibility
    lines.append(f"plausibility: {pl.label} (d2 = {pl.d2:.2f} on {pl.dof} measurements, p = {pl.p:.3g})")
    return "\n".join(lines)


def _cmd_predict(args) -> int:
    given = parse_settings(args.set)
    model = load_measurement_model(args.sex, args.measurement_model)
    pred = model.predict(given, method=args.method)
    pl = pred.plausibility
    if pl.label != "typical":
        print(f"warning: {pl.label} combination of measurements (p = {pl.p:.3g}, d2 = {pl.d2:.1f} "
              f"on {pl.dof}); predictions extrapolate the training population", file=sys.stderr)
    if args.json:
        print(json.dumps(pred.to_json(), indent=None))
    else:
        print(format_table(pred))
    return 0


def _cmd_build(args) -> int:
    for sex, path in build_ansur_models(args.data_dir, args.out_dir).items():
        print(f"{sex}: {path} ({path.stat().st_size} bytes)")
    return 0


def register_cli(subparsers) -> None:
    """Add the ``predict`` and ``measurement-models`` sub-commands."""
    p = subparsers.add_parser(
        "predict", help="predict missing measurements from the given ones",
        description="Predict all 26 measurements (mm) from any subset, with an SD per value.")
    p.add_argument("--sex", required=True, choices=SEXES)
    p.add_argument("--set", action="append", metavar="KEY=MM", default=[],
                   help="a given measurement in millimetres (repeatable)")
    p.add_argument("--method", choices=METHODS, default="gaussian")
    p.add_argument("--measurement-model", default="ansur", metavar="ansur|population|PATH",
                   help="statistics to predict from (default: ansur)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_predict)

    b = subparsers.add_parser(
        "measurement-models", help="rebuild assets/measurement_model_{female,male}.npz from ANSUR II",
        description="Fit the ANSUR II measurement models on the survey's training rows (the seeded held-out 10 %% excluded) and write them.")
    b.add_argument("--data-dir", type=Path, default=None, help="folder of the ANSUR II CSVs")
    b.add_argument("--out-dir", type=Path, default=None, help="output folder (default: assets/)")
    b.set_defaults(func=_cmd_build)
