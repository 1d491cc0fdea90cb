"""Joint regressor: joint centres as fixed sparse linear combinations of body vertices.

The template has no joint helpers (MakeHuman's ``joint-*`` cubes are helper
geometry outside the 13,380 body vertices), so, as SMPL's ``J_regressor``
does, every joint centre is learnt as ``J = W @ V`` with ``W`` sparse: for
each joint ``K`` = 32 vertices near it, with
non-negative weights summing to one (so the regressor is translation
equivariant), fitted by NNLS on both sexes' training bodies of the
populations (where the cubes move with the same targets as the body).  The
support is chosen by a first NNLS over the ``POOL`` nearest vertices of the
mean body (the K nearest alone all lie on one side of a deep trunk joint);
the K largest weights are refitted and normalised to sum exactly to one.

Some rig bones are placed on MakeHuman *helper* vertices (index >= 13,380,
e.g. the neck and knee helpers); these are not in the populations, so they are
fitted on the base mesh alone (ridge-regularised NNLS onto the nearest body
vertices), named ``vertex-<index>``.

Shapes and units: vertices (..., 13380, 3) metres in any frame that is a
translation of the population frame; joints (..., P, 3) in the same frame.
The asset ``assets/joint_regressor.npz`` (fitted by ``bodysize_build.joints``) holds ``names`` (P,), ``indices``
(P, K) int32 and ``weights`` (P, K) float64.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .assets import REGRESSOR_FILE, load_npz
from .errors import BodysizeError

N_BODY = 13380
K_NEAREST = 32


class JointRegressor:
    """names (P,), indices (P, K) int, weights (P, K) float; ``__call__`` maps vertices to points."""

    def __init__(self, names, indices, weights):
        self.names = tuple(str(n) for n in names)
        self.indices = np.asarray(indices, dtype=np.int64)
        self.weights = np.asarray(weights, dtype=np.float64)
        self._row = {n: i for i, n in enumerate(self.names)}

    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape[-2:] != (N_BODY, 3):
            raise BodysizeError(f"joint regressor needs (..., {N_BODY}, 3) vertices, got {v.shape}")
        # (..., P, K, 3) gather then weighted sum over K
        return np.einsum("pk,...pkd->...pd", self.weights, v[..., self.indices, :])

    def index(self, name: str) -> int:
        try:
            return self._row[name]
        except KeyError:
            raise BodysizeError(f"joint regressor has no point {name!r}") from None


_CACHE: dict = {}


def load_regressor(path: str | Path = REGRESSOR_FILE) -> JointRegressor:
    path = Path(path)
    if path not in _CACHE:
        z = load_npz(
            path,
            "joint regressor",
            required=("names", "indices", "weights"),
            missing_hint=" (run `python -m bodysize_addon joints --build`)",
        )
        _CACHE[path] = JointRegressor(z["names"], z["indices"], z["weights"])
    return _CACHE[path]


def regress_joints(vertices: np.ndarray) -> dict[str, np.ndarray]:
    """Convenience: vertices (13380, 3) -> {point name: (3,)} with the shipped regressor."""
    reg = load_regressor()
    pts = reg(vertices)
    return {n: pts[i] for i, n in enumerate(reg.names)}
