"""The body template: MakeHuman's hm08 base mesh, ``body`` group only.

13,380 vertices and 13,378 quads in MakeHuman's own vertex order, canonical
frame (metres, Z up, facing -Y).  :func:`load_template` reads the compact
``assets/template.npz`` shipped with the extension; ``bodysize_build.template``
makes that file from the MakeHuman source assets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from .assets import TEMPLATE_FILE, load_npz
from .errors import BodysizeError

N_VERTICES = 13380
N_QUADS = 13378


@dataclass(eq=False)
class Template:
    """Template mesh.

    vertices: (13380, 3) float64, metres, canonical frame.
    quads:    (13378, 4) int64 vertex indices, MakeHuman's winding.
    uvs:      (n_uv, 2) float64 texture coordinates.
    quad_uvs: (13378, 4) int64 indices into ``uvs`` per quad corner.
    mirror:   (13380,) int64, index of each vertex's mirror image (x -> -x).
    """

    vertices: np.ndarray
    quads: np.ndarray
    uvs: np.ndarray
    quad_uvs: np.ndarray
    mirror: np.ndarray
    extra: dict = field(default_factory=dict)

    @cached_property
    def triangles(self) -> np.ndarray:
        """(2 * 13378, 3) int64: each quad split along its 0-2 diagonal, quad k -> 2k, 2k+1."""
        q = self.quads
        tris = np.empty((2 * len(q), 3), dtype=np.int64)
        tris[0::2] = q[:, [0, 1, 2]]
        tris[1::2] = q[:, [0, 2, 3]]
        return tris

    @cached_property
    def edges(self) -> np.ndarray:
        """(n_edges, 2) int64 unique quad edges (i < j), sorted."""
        q = self.quads
        e = np.concatenate([q[:, [0, 1]], q[:, [1, 2]], q[:, [2, 3]], q[:, [3, 0]]])
        e.sort(axis=1)
        return np.unique(e, axis=0)

    @cached_property
    def adjacency(self):
        """(13380, 13380) scipy CSR 0/1 vertex adjacency along quad edges."""
        from scipy import sparse

        e = self.edges
        n = len(self.vertices)
        a = sparse.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        return (a + a.T).tocsr()


def _from_npz(path: Path) -> Template:
    z = load_npz(path, "bodysize template file", required=("vertices", "quads", "uvs", "quad_uvs", "mirror"))
    t = Template(
        vertices=z["vertices"].astype(np.float64),
        quads=z["quads"].astype(np.int64),
        uvs=z["uvs"].astype(np.float64),
        quad_uvs=z["quad_uvs"].astype(np.int64),
        mirror=z["mirror"].astype(np.int64),
    )
    if t.vertices.shape != (N_VERTICES, 3) or t.quads.shape != (N_QUADS, 4):
        raise BodysizeError(f"template file {path} has {len(t.vertices)} vertices, expected {N_VERTICES}")
    return t


@lru_cache(maxsize=4)
def load_template(path: str | Path = TEMPLATE_FILE) -> Template:
    """The shipped template (cached: one instance per path)."""
    return _from_npz(Path(path))
