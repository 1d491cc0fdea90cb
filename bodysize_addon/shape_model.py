"""The block shape model: per-region PCA of deformation codes and regression from measurements.

Gao, Jiang & Shi (2017) §4.1: the 15-vector deformation codes (see
:mod:`.encoding`) of the triangles of each of the 16 regions get their own PCA;
a linear map with variable selection (:mod:`.selection`) takes the 26
standardised measurements to that region's PCA weights.  A new body's code is
the per-region reconstruction; triangles in an overlap band take the mean of
their two regions' codes (α = β = 0.5).

Model file (npz, ``allow_pickle=False``): measurement standardisation,
per region ``r{i}_triangles``, ``r{i}_offset``, ``r{i}_basis`` (float16:
halves the file at < 1e-3 relative error of a code), ``r{i}_A``,
``r{i}_kept``, ``r{i}_explained`` (see :class:`RegionModel` for why the map is
stored in reduced-rank form); the population's measurement model under the
prefix ``mm_`` (see :mod:`.recovery`); training metadata; and, optionally,
``span_jacobian`` (13380, 3, 26) float32, metres per mm: how the decoded body
moves per mm of each input at the mean input (:mod:`.calibration`; a file
without it gets it computed on first use); and, optionally, the direct vertex
regression of the same training bodies under the prefix ``vr_``
(:mod:`.vertex_regression`: the unrefined path's quick first body).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import linalg

from .assets import load_npz
from .encoding import CODE_SIZE
from .errors import BodysizeError
from .keys import KEYS, check_sex
from .selection import fit_selected
from .vertex_regression import VertexRegression

FORMAT_VERSION = 2
EXPLAINED_VARIANCE = 0.9995  # per-region PCA keeps this fraction of the training variance
MAX_COMPONENTS = 120
RANK_VARIANCE = 0.99995  # share of the fitted (regression) variance the stored map keeps


@dataclass
class RegionModel:
    """One region's PCA + selected regression, stored as a reduced-rank linear map.

    The method's map is code = mean + (f B + b0) C with C the k PCA components
    (k chosen by explained variance).  A linear map of 26 inputs reaches at most
    26 directions of the k-dimensional weight space: V (k, r), the right
    singular vectors of the least-squares fit holding ``RANK_VARIANCE`` of its
    variance.  The regression with variable selection is fitted to W V, and the
    file keeps code = offset + f A D with D = V^T C (r orthonormal rows), A the
    selected coefficients and offset = mean + b0 D.  Same predictions as storing
    C and B, at a fraction of the size.

    triangles: (t,) int template triangle indices; offset: (t*15,) float32;
    basis: (r, t*15) float (D); A: (26, r) float64; kept: (26,) bool measurements
    the regression keeps; explained: (k,) variance fraction of each PCA component.
    """

    name: str
    triangles: np.ndarray
    offset: np.ndarray
    basis: np.ndarray
    A: np.ndarray
    kept: np.ndarray
    explained: np.ndarray

    def code(self, f: np.ndarray) -> np.ndarray:
        """(..., 26) standardised measurements -> (..., t, 15) codes of this region's triangles."""
        flat = self.offset + (f @ self.A).astype(np.float32) @ self.basis
        return flat.reshape(*f.shape[:-1], len(self.triangles), CODE_SIZE)


@dataclass
class ShapeModel:
    """Block shape model of one sex.

    f_mean, f_sd: (26,) mm, standardisation of the measurements.
    regions: 16 RegionModel; n_triangles: template triangles (26,756).
    measurement_arrays: the embedded population measurement model (prefix ``mm_``).
    meta: training metadata (JSON-serialisable).
    jacobian: (13380, 3, 26) float32 metres per mm or None: the span Jacobian
    (:func:`.calibration.span_jacobian`).
    vertex_regression: :class:`.vertex_regression.VertexRegression` of the training
    bodies, or None (a file trained without one).
    """

    sex: str
    f_mean: np.ndarray
    f_sd: np.ndarray
    regions: list[RegionModel]
    n_triangles: int
    measurement_arrays: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    jacobian: np.ndarray | None = None
    vertex_regression: VertexRegression | None = None

    def __post_init__(self):
        count = np.zeros(self.n_triangles)
        for r in self.regions:
            count[r.triangles] += 1
        if (count == 0).any():
            raise BodysizeError(f"shape model: {int((count == 0).sum())} triangles belong to no region")
        self._blend = (1.0 / count).astype(np.float32)

    def standardise(self, values: np.ndarray) -> np.ndarray:
        """(..., 26) mm in KEYS order -> standardised."""
        return (np.asarray(values, dtype=np.float64) - self.f_mean) / self.f_sd

    def code(self, values: np.ndarray) -> np.ndarray:
        """(26,) or (B, 26) mm -> (26756, 15) or (B, 26756, 15) float32 blended code."""
        f = self.standardise(values).astype(np.float32)
        out = np.zeros(f.shape[:-1] + (self.n_triangles, CODE_SIZE), dtype=np.float32)
        for r in self.regions:
            out[..., r.triangles, :] += r.code(f)
        return out * self._blend[:, None]

    def kept_measurements(self) -> dict[str, list[str]]:
        """{region name: measurement keys its regression keeps}."""
        return {r.name: [k for k, keep in zip(KEYS, r.kept) if keep] for r in self.regions}

    # ----------------------------------------------------------------- files
    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {
            "shape_format_version": np.array(FORMAT_VERSION),
            "kind": np.array("bodysize-shape-model"),
            "sex": np.array(self.sex),
            "keys": np.array(KEYS),
            "f_mean": self.f_mean,
            "f_sd": self.f_sd,
            "n_triangles": np.array(self.n_triangles),
            "region_names": np.array([r.name for r in self.regions]),
            "meta": np.array(json.dumps(self.meta)),
        }
        for i, r in enumerate(self.regions):
            arrays[f"r{i}_triangles"] = r.triangles.astype(np.int32)
            arrays[f"r{i}_offset"] = r.offset.astype(np.float32)
            arrays[f"r{i}_basis"] = r.basis.astype(np.float16)
            arrays[f"r{i}_A"] = r.A
            arrays[f"r{i}_kept"] = r.kept
            arrays[f"r{i}_explained"] = r.explained
        if self.jacobian is not None:
            arrays["span_jacobian"] = np.asarray(self.jacobian, dtype=np.float32)
        if self.vertex_regression is not None:
            arrays.update(self.vertex_regression.to_arrays())
        arrays.update(self.measurement_arrays)
        return arrays

    def save(self, path: str | Path) -> Path:
        """Write the model to ``path`` (.npz) atomically (unique temporary name, renamed)."""
        from .files import atomic_savez

        return atomic_savez(Path(path), self.to_arrays())

    @classmethod
    def load(cls, path: str | Path) -> ShapeModel:
        """Read and validate a shape model (:func:`.assets.load_npz`, then :func:`.inputs.validate_shape_model`)."""
        from .inputs import validate_shape_model

        path = Path(path)
        a = validate_shape_model(
            load_npz(path, "shape model", missing_hint=" (run 'make model')"), path, FORMAT_VERSION
        )
        try:
            regions = [
                RegionModel(
                    name=str(name),
                    triangles=a[f"r{i}_triangles"].astype(np.int64),
                    offset=a[f"r{i}_offset"].astype(np.float32),
                    basis=a[f"r{i}_basis"].astype(np.float32),
                    A=a[f"r{i}_A"],
                    kept=a[f"r{i}_kept"].astype(bool),
                    explained=a[f"r{i}_explained"],
                )
                for i, name in enumerate(a["region_names"])
            ]
            return cls(
                sex=str(a["sex"]),
                f_mean=a["f_mean"],
                f_sd=a["f_sd"],
                regions=regions,
                n_triangles=int(a["n_triangles"]),
                measurement_arrays={k: v for k, v in a.items() if k.startswith("mm_")},
                meta=json.loads(str(a["meta"])),
                jacobian=a.get("span_jacobian"),
                vertex_regression=VertexRegression.from_arrays(a),
            )
        except KeyError as exc:
            raise BodysizeError(f"{path}: shape model is missing {exc}") from None


def pca(X: np.ndarray, explained: float = EXPLAINED_VARIANCE, max_components: int = MAX_COMPONENTS):
    """PCA of rows of X (n, d) via the n x n Gram matrix (n << d).

    Returns mean (d,), components (k, d) orthonormal rows, explained (k,)
    fractions; k is the smallest count reaching ``explained`` of the variance.
    """
    X = np.asarray(X, dtype=np.float32)
    mean = X.mean(axis=0)
    Xc = X - mean
    gram = (Xc @ Xc.T).astype(np.float64)
    evals, evecs = np.linalg.eigh(gram)
    evals, evecs = evals[::-1].clip(min=0), evecs[:, ::-1]
    total = evals.sum()
    if total <= 0:
        return mean, np.zeros((0, X.shape[1]), np.float32), np.zeros(0)
    frac = evals / total
    k = int(np.searchsorted(np.cumsum(frac), explained) + 1)
    k = max(1, min(k, max_components, len(evals)))
    comps = (evecs[:, :k].T.astype(np.float32) @ Xc) / np.sqrt(evals[:k]).astype(np.float32)[:, None]
    return mean, comps, frac[:k]


def _fitted_directions(F: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(k, r) orthonormal directions of the PCA-weight space that a linear map of F reaches.

    The right singular vectors of the least-squares fit F B_ols holding
    ``RANK_VARIANCE`` of its variance; r <= 26.
    """
    Fc, Wc = F - F.mean(axis=0), W - W.mean(axis=0)
    G = Fc.T @ Fc
    B = linalg.solve(G + 1e-10 * np.trace(G) * np.eye(len(G)), Fc.T @ Wc, assume_a="pos")
    # right singular vectors of Fc B = eigenvectors of B^T G B (k x k, small)
    ev, vec = np.linalg.eigh(B.T @ G @ B)
    ev, vec = ev[::-1].clip(min=0), vec[:, ::-1]
    share = np.cumsum(ev) / max(ev.sum(), 1e-300)
    rank = int(min(np.searchsorted(share, RANK_VARIANCE) + 1, F.shape[1]))
    return vec[:, :rank]


def train_shape_model(
    sex: str,
    codes: np.ndarray,
    measurements: np.ndarray,
    region_triangles: list[tuple[str, np.ndarray]],
    progress=None,
    explained: float = EXPLAINED_VARIANCE,
    seed: int = 0,
) -> ShapeModel:
    """Fit per-region PCA and selected regressions.

    codes: (n, 26756, 15) float32 of the training bodies; measurements: (n, 26)
    mm; region_triangles: [(region name, (t,) triangle indices)] for the 16 regions.
    """
    check_sex(sex)
    measurements = np.asarray(measurements, dtype=np.float64)
    f_mean = measurements.mean(axis=0)
    f_sd = measurements.std(axis=0, ddof=1)
    F = (measurements - f_mean) / f_sd
    regions = []
    for name, tris in region_triangles:
        X = codes[:, tris, :].reshape(len(codes), -1)
        mean, comps, frac = pca(X, explained)
        W = (X - mean) @ comps.T
        V = _fitted_directions(F, W)
        # Selection and fit run on the r directions a linear map can reach (r <= 26): the
        # rest of W is orthogonal to every fit, so this only makes the search ~k/r times faster.
        reg = fit_selected(F, W @ V, seed=seed)
        basis = (V.T @ comps.astype(np.float64)).astype(np.float32)
        offset = mean + (reg.b0 @ basis).astype(np.float32)
        rank = V.shape[1]
        regions.append(RegionModel(name, np.asarray(tris), offset, basis, reg.B, reg.kept, frac))
        if progress:
            kept = ", ".join(k for k, keep in zip(KEYS, reg.kept) if keep)
            progress(
                f"region {name}: {len(tris)} triangles, {len(frac)} components "
                f"({frac.sum():.4f} of variance), rank {rank}, keeps {int(reg.kept.sum())}: {kept}"
            )
    return ShapeModel(sex=sex, f_mean=f_mean, f_sd=f_sd, regions=regions, n_triangles=codes.shape[1])
