"""Skeletons that fit a generated body: MakeHuman's CC0 rigs placed by regressed joints.

Build time (``bodysize_build.rig``, needs the ``anny`` package):
``python -m bodysize_addon rig --build`` converts MakeHuman's ``rigs/standard/rig.{default,game_engine}.json`` and
their ``weights.*.json`` into ``assets/rig_{default,game_engine}.npz``.  Every
bone end of the JSON has a placement strategy:

* ``CUBE``: the centre of a ``joint-*`` helper cube -> the joint regressor's
  row for it (``bodysize_addon.joints``);
* ``VERTEX``: one mesh vertex;
* ``MEAN``: the mean of several mesh vertices.

A vertex index >= 13,380 is a MakeHuman helper vertex, replaced by the
regressor's ``vertex-<index>`` row.  So every end becomes a fixed sparse
combination of body vertices, stored as ``end_indices`` / ``end_weights``
(B, 2, M) (axis 1: head, tail), and the runtime needs only numpy and the
asset.  The JSON ``default_position`` values are in the canonical frame up to
the template's translation (checked at build time), so no axis conversion is
needed; rolls are radians as Blender's ``EditBone.roll``.

Asset arrays: ``names`` (B,) str, ``parents`` (B,) int (-1: none), ``rolls``
(B,) float, ``use_connect`` (B,) bool, ``end_indices`` (B, 2, M) int32,
``end_weights`` (B, 2, M) float64, skin weights as coordinate lists
``weight_bone`` / ``weight_vertex`` (nnz,) int32 and ``weight_value`` (nnz,)
float32 (body vertices only).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .assets import RIG_NAMES, load_npz, rig_path
from .errors import BodysizeError

N_BODY = 13380
__all__ = ["N_BODY", "RIG_NAMES", "Rig", "bone_positions", "load_rig", "rig_file"]


def rig_file(name: str) -> Path:
    """``assets/rig_{name}.npz`` (see :func:`.assets.rig_path`)."""
    return rig_path(name)


@dataclass(frozen=True)
class Rig:
    name: str
    names: tuple[str, ...]
    parents: np.ndarray
    rolls: np.ndarray
    use_connect: np.ndarray
    end_indices: np.ndarray
    end_weights: np.ndarray
    weight_bone: np.ndarray
    weight_vertex: np.ndarray
    weight_value: np.ndarray

    def bone_weights(self, bone: int) -> tuple[np.ndarray, np.ndarray]:
        """(vertex indices, weights) of one bone's skin weights."""
        sel = self.weight_bone == bone
        return self.weight_vertex[sel], self.weight_value[sel]


def bone_positions(vertices: np.ndarray, rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """vertices (13380, 3) metres -> heads (B, 3), tails (B, 3), rolls (B,), parents (B,)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.shape != (N_BODY, 3) or not np.all(np.isfinite(v)):
        raise BodysizeError(f"a rig needs finite ({N_BODY}, 3) vertices, got shape {v.shape}")
    ends = np.einsum("bem,bemd->bed", rig.end_weights, v[rig.end_indices])
    return ends[:, 0], ends[:, 1], rig.rolls.copy(), rig.parents.copy()


_CACHE: dict = {}


def load_rig(name: str) -> Rig:
    path = rig_file(name)
    if path not in _CACHE:
        fields = (
            "parents",
            "rolls",
            "use_connect",
            "end_indices",
            "end_weights",
            "weight_bone",
            "weight_vertex",
            "weight_value",
        )
        z = load_npz(
            path, "rig asset", required=("names", *fields), missing_hint=" (run `python -m bodysize_addon rig --build`)"
        )
        _CACHE[path] = Rig(name=name, names=tuple(str(s) for s in z["names"]), **{k: z[k] for k in fields})
    return _CACHE[path]
