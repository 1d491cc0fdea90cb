"""Enclosed volume of a body mesh and its gradient, and the body's mass from it.

The volume of a closed, consistently oriented triangle mesh is, by the
divergence theorem, the sum over its triangles of the signed tetrahedra they
span with the origin::

    V = 1/6 sum_t  v_i . (v_j x v_k)        dV/dv_i = 1/6 sum_{t ∋ i} (v_j x v_k)

(``(i, j, k)`` the triangle's corners in order, cyclically for each corner).
The sum is independent of where the origin is only for a closed surface.

The template's ``body`` group (MakeHuman hm08, 13,378 quads) is closed: every
edge is shared by exactly two quads, with opposite directions (checked by
:func:`boundary_loops`, which finds no loop).  Its quads are triangulated as
in :attr:`.template.Template.triangles` (along the 0-2 diagonal).  A mesh with
openings (another topology) would get its boundary loops closed with fan
triangles to each loop's centroid (:func:`closing_triangles`), the centroid
being the mean of the loop's vertices, so the gradient flows to them too.

The winding is made irrelevant by taking ``|V|`` (and flipping the gradient's
sign with it): MakeHuman winds the body outwards, so ``V > 0`` for it.

Mass of a body: ``mass = density * V`` with the density of ``assets/density.json``
(:class:`Density`: per sex, a base value in kg/m^3 and a slope in the body's waist/hip girth
ratio), fitted by ``scripts/weight_report.py fit-density`` on bodies generated from ANSUR II
training people (see ``docs/measurements.md``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import sparse

from .assets import DENSITY_FILE
from .errors import BodysizeError
from .keys import check_sex

DENSITY_RANGE = (500.0, 2000.0)  # kg/m^3: anything outside is not a body's (water is 1000)
WAIST_HIP_REF = 0.9  # the waist/hip girth ratio at which a density is its base value
# ratios are clamped to this range (it holds every ANSUR II person but one man, at 1.22): the
# slope is not extrapolated beyond the people it was fitted on
WAIST_HIP_RANGE = (0.65, 1.15)
SLOPE_RANGE = (-1000.0, 1000.0)  # kg/m^3 per unit of waist/hip: larger is no body's


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a polygon mesh: each (m,) int64 vertex indices in the faces' order.

    faces: (f, k) int vertex indices (triangles or quads), consistently wound.
    A boundary edge is a directed edge whose reverse is in no face.
    """
    f = np.asarray(faces, dtype=np.int64)
    k = f.shape[1]
    e = np.concatenate([f[:, [c, (c + 1) % k]] for c in range(k)])
    n = int(f.max()) + 1
    code = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    b = e[~np.isin(code, rev)]
    nxt = dict(zip(b[:, 0].tolist(), b[:, 1].tolist()))
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [start], nxt[start]
        seen.add(start)
        while v != start and v not in seen:
            loop.append(v)
            seen.add(v)
            v = nxt.get(v, start)
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def closing_triangles(loops: list[np.ndarray], n_vertices: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Fan triangles closing each boundary loop at an extra vertex (its centroid).

    Returns (triangles (t, 3) int64 using vertex ids n_vertices + loop number
    for the centroids, the loops).  The fan follows the loop reversed, so the
    patch is wound like the faces around it.
    """
    tris = []
    for i, loop in enumerate(loops):
        c = n_vertices + i
        a, b = loop, np.roll(loop, -1)
        tris.append(np.stack([b, a, np.full(len(loop), c)], axis=1))
    return (np.concatenate(tris) if tris else np.zeros((0, 3), dtype=np.int64)), loops


class VolumeMesh:
    """Closed triangulation of one topology, set up once.

    triangles: (t, 3) int64 into the extended vertex array (the mesh's n
    vertices, then one centroid per boundary loop); loops: the boundary loops
    (empty for the template).
    """

    def __init__(self, faces: np.ndarray, n_vertices: int):
        faces = np.asarray(faces, dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] not in (3, 4):
            raise BodysizeError(f"faces must be (f, 3) or (f, 4), got shape {faces.shape}")
        if faces.shape[1] == 4:  # split along the 0-2 diagonal, as Template.triangles does
            tri = np.empty((2 * len(faces), 3), dtype=np.int64)
            tri[0::2] = faces[:, [0, 1, 2]]
            tri[1::2] = faces[:, [0, 2, 3]]
        else:
            tri = faces
        self.n_vertices = int(n_vertices)
        patch, self.loops = closing_triangles(boundary_loops(faces), self.n_vertices)
        self.triangles = np.concatenate([tri, patch])
        # corner -> vertex summation, and centroid -> loop vertices, as one sparse (n, 3t) matrix:
        # np.add.at over 80k corners is ~5x slower than one sparse product
        t = self.triangles
        n_ext = self.n_vertices + len(self.loops)
        corners = sparse.csr_matrix((np.ones(t.size), (t.T.ravel(), np.arange(t.size))), shape=(n_ext, t.size))
        rows, cols, vals = [np.arange(self.n_vertices)], [np.arange(self.n_vertices)], [np.ones(self.n_vertices)]
        for i, loop in enumerate(self.loops):
            rows.append(loop)
            cols.append(np.full(len(loop), self.n_vertices + i))
            vals.append(np.full(len(loop), 1.0 / len(loop)))
        spread = sparse.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.n_vertices, n_ext)
        )
        self._scatter = (spread @ corners).tocsr() / 6.0
        self._corners = tuple(np.ascontiguousarray(t[:, c]) for c in range(3))

    def _extended(self, vertices: np.ndarray) -> np.ndarray:
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != (self.n_vertices, 3):
            raise BodysizeError(f"vertices must be ({self.n_vertices}, 3), got {v.shape}")
        if not self.loops:
            return v
        return np.concatenate([v, np.stack([v[loop].mean(axis=0) for loop in self.loops])])

    def signed_volume(self, vertices: np.ndarray) -> float:
        """Signed enclosed volume (m^3 for vertices in metres); > 0 for outward winding."""
        x = self._extended(vertices)
        t = self.triangles
        # centre first: the sum is origin-independent, but far from the origin it loses digits
        x = x - x[: self.n_vertices].mean(axis=0)
        a, b, c = x[t[:, 0]], x[t[:, 1]], x[t[:, 2]]
        return float(np.einsum("ij,ij->", a, np.cross(b, c))) / 6.0

    def volume(self, vertices: np.ndarray) -> float:
        """Enclosed volume |V| (m^3 for metres), independent of the winding."""
        return abs(self.signed_volume(vertices))

    def volume_gradient(self, vertices: np.ndarray) -> tuple[float, np.ndarray]:
        """(|V| m^3, d|V|/dv (n, 3) m^2) for vertices (n, 3) metres.

        Each triangle adds (v_j x v_k)/6 to corner i (cyclically); centroid
        vertices of closed openings pass their gradient on to their loop's
        vertices equally.
        """
        x = self._extended(vertices)
        x = x - x[: self.n_vertices].mean(axis=0)
        # coordinate columns and explicit cross products: ~1.5x faster than np.cross on (t, 3) rows
        X, Y, Z = (np.ascontiguousarray(x[:, c]) for c in range(3))
        i, j, k = self._corners
        ax, ay, az, bx, by, bz, cx, cy, cz = X[i], Y[i], Z[i], X[j], Y[j], Z[j], X[k], Y[k], Z[k]
        n = len(i)
        G = np.empty((3 * n, 3))  # corner order of _scatter's columns: all first corners, then second, third
        G[:n, 0], G[:n, 1], G[:n, 2] = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
        G[n : 2 * n, 0], G[n : 2 * n, 1], G[n : 2 * n, 2] = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
        G[2 * n :, 0], G[2 * n :, 1], G[2 * n :, 2] = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        signed = float(ax @ G[:n, 0] + ay @ G[:n, 1] + az @ G[:n, 2]) / 6.0
        sign = 1.0 if signed >= 0 else -1.0
        return abs(signed), sign * (self._scatter @ G)


@lru_cache(maxsize=1)
def template_volume_mesh() -> VolumeMesh:
    """The :class:`VolumeMesh` of the bundled template (13,380 vertices)."""
    from .template import load_template

    t = load_template()
    return VolumeMesh(t.quads, len(t.vertices))


def body_volume(vertices: np.ndarray) -> float:
    """Enclosed volume (m^3) of a body in the template topology, vertices (13380, 3) metres."""
    return template_volume_mesh().volume(vertices)


def body_volume_gradient(vertices: np.ndarray) -> tuple[float, np.ndarray]:
    """(volume m^3, gradient (13380, 3) m^2) of a body in the template topology."""
    return template_volume_mesh().volume_gradient(vertices)


# ------------------------------------------------------------------ density and mass
@dataclass(frozen=True)
class Density:
    """Body density of one sex, kg/m^3: ``base + slope * (waist/hip girth ratio - WAIST_HIP_REF)``.

    Fat is lighter than the rest of the body and sits at the waist, so a body with a larger
    waist for its hips is less dense (the fitted slope is negative, docs/measurements.md).
    ``slope`` 0: one density for every body of the sex.
    """

    base: float
    slope: float = 0.0

    def at(self, values: dict | None = None) -> float:
        """kg/m^3 of a body with ``values`` {key: mm} (its waist_girth and hip_girth); None: ``base``."""
        if values is None or not self.slope:
            return self.base
        return float(self.at_ratio(float(values["waist_girth"]) / float(values["hip_girth"])))

    def at_ratio(self, ratio):
        """kg/m^3 at waist/hip girth ratios (a number or an array)."""
        return self.base + self.slope * waist_hip_offset(ratio)


def waist_hip_offset(ratio):
    """The ratio (number or array) clamped to ``WAIST_HIP_RANGE``, minus ``WAIST_HIP_REF``: what the slope multiplies."""
    return np.clip(ratio, *WAIST_HIP_RANGE) - WAIST_HIP_REF


def load_densities(path: str | Path | None = None) -> dict[str, Density]:
    """{sex: :class:`Density`} from ``assets/density.json`` (written by ``scripts/weight_report.py fit-density``).

    Per sex ``density_kg_m3`` (the base) and, optionally, ``waist_hip_slope_kg_m3``.
    """
    path = Path(path) if path is not None else DENSITY_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BodysizeError(
            f"body density file missing: {path} (fit it with `scripts/weight_report.py fit-density`)"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BodysizeError(f"{path}: not a readable density file ({type(exc).__name__})") from None
    out = {}
    for sex in ("female", "male"):
        try:
            rho = float(data[sex]["density_kg_m3"])
            slope = float(data[sex].get("waist_hip_slope_kg_m3", 0.0))
        except (KeyError, TypeError, ValueError, AttributeError):
            raise BodysizeError(f"{path}: no density_kg_m3 for {sex}") from None
        lo, hi = DENSITY_RANGE
        if not (math.isfinite(rho) and lo <= rho <= hi):
            raise BodysizeError(f"{path}: {sex} density {rho!r} kg/m^3 is outside {lo:g}-{hi:g}")
        lo, hi = SLOPE_RANGE
        if not (math.isfinite(slope) and lo <= slope <= hi):
            raise BodysizeError(f"{path}: {sex} waist/hip slope {slope!r} kg/m^3 is outside {lo:g}-{hi:g}")
        out[sex] = Density(rho, slope)
    return out


@lru_cache(maxsize=4)
def _cached_densities(path: str) -> dict[str, Density]:
    return load_densities(path)


def density_model(sex: str, path: str | Path | None = None) -> Density:
    """The fitted :class:`Density` of ``sex`` (read once per process)."""
    return _cached_densities(str(path or DENSITY_FILE))[check_sex(sex)]


def density(sex: str, values: dict | None = None, path: str | Path | None = None) -> float:
    """Fitted body density (kg/m^3) of ``sex`` for a body with ``values`` {key: mm} (None: the base)."""
    return density_model(sex, path).at(values)


def body_mass(vertices: np.ndarray, sex: str, values: dict | None = None) -> float:
    """Mass (kg) of a body in the template topology: density(sex, values) * enclosed volume."""
    return density(sex, values) * body_volume(vertices)
