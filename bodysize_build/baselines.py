"""Baselines the block method is compared with in ``evaluate``.

* :class:`GlobalLinear` — Hasler et al. (2009) style: one PCA of the whole
  body's deformation codes and one linear least-squares map from the 26
  standardised measurements to its weights.
* :class:`GlobalGP` — a non-linear stand-in for the paper's SGPLVM baseline:
  Gaussian-process regression (squared-exponential kernel with one length
  scale per measurement, hyper-parameters by maximum marginal likelihood)
  from the standardised measurements to the same global PCA weights.

Both produce a (26756, 15) code from (26,) mm, decoded like the block model.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, optimize
from scipy.spatial.distance import cdist

from bodysize_addon.shape_model import pca

GLOBAL_EXPLAINED = 0.999
GLOBAL_MAX_COMPONENTS = 80


class _GlobalPCA:
    """Shared part: global PCA of codes and measurement standardisation."""

    def __init__(self, codes: np.ndarray, measurements: np.ndarray):
        n, t, c = codes.shape
        self.shape = (t, c)
        self.mean, self.components, self.explained = pca(codes.reshape(n, -1), GLOBAL_EXPLAINED, GLOBAL_MAX_COMPONENTS)
        self.W = (codes.reshape(n, -1) - self.mean) @ self.components.T
        m = np.asarray(measurements, dtype=np.float64)
        self.f_mean, self.f_sd = m.mean(axis=0), m.std(axis=0, ddof=1)
        self.F = (m - self.f_mean) / self.f_sd

    def _code(self, w: np.ndarray) -> np.ndarray:
        return (self.mean + w.astype(np.float32) @ self.components).reshape(self.shape)


class GlobalLinear(_GlobalPCA):
    """Global PCA + one linear regression (OLS with intercept)."""

    name = "global PCA + linear (Hasler-style)"

    def __init__(self, codes, measurements):
        super().__init__(codes, measurements)
        X = np.column_stack([self.F, np.ones(len(self.F))])
        self.coef, *_ = np.linalg.lstsq(X, self.W, rcond=None)

    def code(self, values: np.ndarray) -> np.ndarray:
        """(26,) mm -> (26756, 15) code."""
        f = (np.asarray(values) - self.f_mean) / self.f_sd
        return self._code(np.append(f, 1.0) @ self.coef)


class GlobalGP(_GlobalPCA):
    """Global PCA + Gaussian-process regression (ARD squared-exponential kernel)."""

    name = "global PCA + Gaussian process (SGPLVM stand-in)"

    def __init__(self, codes, measurements, max_train: int = 1200):
        super().__init__(codes, measurements)
        F, W = self.F[:max_train], self.W[:max_train]
        self.w_mean = W.mean(axis=0)
        self.w_sd = W.std(axis=0) + 1e-12
        Y = (W - self.w_mean) / self.w_sd
        d = F.shape[1]
        x0 = np.concatenate([np.log(np.full(d, 3.0)), [0.0, np.log(0.1)]])
        res = optimize.minimize(self._nll, x0, args=(F, Y), jac=True, method="L-BFGS-B", options={"maxiter": 80})
        self.log_params = res.x
        ell, sf2, sn2 = self._unpack(res.x)
        K = self._kernel(F / ell, F / ell, sf2) + sn2 * np.eye(len(F))
        self._cho = linalg.cho_factor(K, lower=True)
        self.alpha = linalg.cho_solve(self._cho, Y)
        self.F_train, self.ell, self.sf2 = F, ell, sf2

    @staticmethod
    def _unpack(p):
        d = len(p) - 2
        return np.exp(p[:d]), np.exp(2 * p[d]), np.exp(2 * p[d + 1]) + 1e-6

    @staticmethod
    def _kernel(A, B, sf2):
        return sf2 * np.exp(-0.5 * cdist(A, B, "sqeuclidean"))

    def _nll(self, p, F, Y):
        """Negative log marginal likelihood summed over the outputs, and its gradient."""
        n, k = Y.shape
        ell, sf2, sn2 = self._unpack(p)
        Fs = F / ell
        Kf = self._kernel(Fs, Fs, sf2)
        K = Kf + sn2 * np.eye(n)
        try:
            cho = linalg.cho_factor(K, lower=True)
        except linalg.LinAlgError:
            return 1e20, np.zeros_like(p)
        alpha = linalg.cho_solve(cho, Y)
        logdet = 2 * np.log(np.diag(cho[0])).sum()
        nll = 0.5 * (Y * alpha).sum() + 0.5 * k * logdet
        # dNLL/dθ = -1/2 tr((α αᵀ - k K⁻¹) dK/dθ), summed over outputs
        Q = alpha @ alpha.T - k * linalg.cho_solve(cho, np.eye(n))
        grad = np.empty_like(p)
        for j in range(len(ell)):
            D = (Fs[:, j : j + 1] - Fs[:, j : j + 1].T) ** 2
            grad[j] = -0.5 * (Q * (Kf * D)).sum()
        grad[-2] = -0.5 * (Q * (2 * Kf)).sum()
        grad[-1] = -0.5 * np.trace(Q) * 2 * (sn2 - 1e-6)
        return nll, grad

    def code(self, values: np.ndarray) -> np.ndarray:
        f = ((np.asarray(values) - self.f_mean) / self.f_sd)[None, :]
        k = self._kernel(f / self.ell, self.F_train / self.ell, self.sf2)
        w = (k @ self.alpha)[0] * self.w_sd + self.w_mean
        return self._code(w)
