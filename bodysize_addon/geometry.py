"""Mesh geometry the measurements are built from: plane sections, convex hulls, 2-D alignment.

Nothing here knows a measurement.  A :class:`Section` is the set of template
edges a plane crosses, split into connected loops; its points are fixed
barycentric combinations of two vertices, so a section located on one body
is a sparse matrix (:meth:`Section.rows`) that applies to every body in the
template topology.  Units: metres; vertices (13380, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components, depth_first_order
from scipy.spatial import ConvexHull, QhullError

from .csr import csr
from .errors import BodysizeError
from .template import N_VERTICES

X_AXIS = np.array([1.0, 0.0, 0.0])
Z_AXIS = np.array([0.0, 0.0, 1.0])


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal vectors spanning the plane perpendicular to ``normal``.

    u = n x (x axis, or the y axis when n is near x), then n x u.
    """
    # scalar arithmetic: np.cross and np.stack on 3-vectors cost ~0.2 ms a call here, and a
    # refined body asks for a basis thousands of times
    nx, ny, nz = (float(c) for c in normal)
    s = math.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / s, ny / s, nz / s
    ux, uy, uz = (0.0, nz, -ny) if abs(nx) < 0.9 else (-nz, 0.0, nx)
    s = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / s, uy / s, uz / s
    return np.array([[ux, uy, uz], [ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux]])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3,) a x b of two 3-vectors: np.cross's arithmetic without its ~80 us of argument handling."""
    ax, ay, az = (float(c) for c in a)
    bx, by, bz = (float(c) for c in b)
    return np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def convex_hull(points2d: np.ndarray, what: str = "a measurement section is degenerate"):
    """scipy ConvexHull of (m, 2) points (``.vertices`` counter-clockwise, ``.area`` the perimeter)."""
    try:
        return ConvexHull(points2d)
    except (QhullError, ValueError):
        raise BodysizeError(f"{what} (too few points for a tape loop)") from None


def hull_perimeter(points: np.ndarray, normal: np.ndarray) -> float:
    """Perimeter (metres) of the convex hull of (m, 3) points projected on the plane of ``normal``."""
    return convex_hull(points @ plane_basis(normal).T).area


# radians: directions this close seen from a point are one (collinear points on a hull side)
COLLINEAR = 1e-12
# larger sets go to Qhull: the pairwise array grows as n^2 (a limb loop has ~20 points, a torso one 50-80)
SMALL_SET = 40


def hull_perimeters(loops: list[np.ndarray], what: str = "a measurement section is degenerate") -> np.ndarray:
    """(L,) metres: the convex-hull perimeter of each of L small 2-D point sets (m_i, 2), at once.

    Seen from a hull vertex every other point lies within less than half a turn (seen
    from any other point, they surround it), and its counter-clockwise successor on the
    hull is the most clockwise of the other vertices.  Both are
    read off the directions between all pairs of points: one (L, n, n) array for all
    sets (n the largest m_i) instead of a Qhull call each; the 48 loops of a body's limb
    sweeps (~20 points each) cost a fraction of their Qhull calls.  Directions are
    measured from the one towards the set's centroid, so no angle wraps.  Sets with
    coincident points or fewer than three hull vertices go to :func:`convex_hull` (which
    raises for degenerate ones), and so do sets of more than ``SMALL_SET`` points.
    """
    counts = np.array([len(q) for q in loops])
    out = np.empty(len(loops))
    small = np.flatnonzero(counts <= SMALL_SET)
    if len(small):
        out[small] = _hull_perimeters([loops[i] for i in small], counts[small], what)
    for i in np.flatnonzero(counts > SMALL_SET):
        out[i] = convex_hull(loops[i], what).area
    return out


def _hull_perimeters(loops: list[np.ndarray], counts: np.ndarray, what: str) -> np.ndarray:
    """:func:`hull_perimeters` of sets of at most ``SMALL_SET`` points."""
    n = int(counts.max())
    inside = np.arange(n) < counts[:, None]  # (L, n)
    flat = np.concatenate(loops)
    # x and y apart: on (..., 2) arrays every operation runs an inner loop of length 2 (3 x the time)
    px, py = np.zeros((len(loops), n)), np.zeros((len(loops), n))
    px[inside], py[inside] = flat[:, 0], flat[:, 1]
    count = np.maximum(counts, 1)  # an empty set goes to Qhull below
    cx, cy = (px.sum(axis=1) / count)[:, None], (py.sum(axis=1) / count)[:, None]
    dx, dy = px[:, None, :] - px[:, :, None], py[:, None, :] - py[:, :, None]  # (L, i, k): p_k - p_i
    rx, ry = (cx - px)[:, :, None], (cy - py)[:, :, None]  # i -> centroid
    # the direction of p_k - p_i from the direction i -> centroid as a pseudo-angle in [-2, 2]
    # ordered as the angle in [-pi, pi] (np.arctan2, 20 ns a pair, was a third of the time)
    ang = _pseudo_angle(rx * dy - ry * dx, rx * dx + ry * dy)
    other = inside[:, :, None] & inside[:, None, :] & ~np.eye(n, dtype=bool)
    k_lo = np.argmin(np.where(other, ang, np.inf), axis=2)[..., None]
    k_hi = np.argmax(np.where(other, ang, -np.inf), axis=2)[..., None]
    # the turn from the most clockwise of the others to the most counter-clockwise, in (-pi, pi]:
    # negative where it is more than half a turn (the others surround p_i)
    lo_x, lo_y, hi_x, hi_y = (np.take_along_axis(a, k, axis=2)[..., 0] for k in (k_lo, k_hi) for a in (dx, dy))
    turn = np.arctan2(lo_x * hi_y - lo_y * hi_x, lo_x * hi_x + lo_y * hi_y)
    # a point at the centroid is inside the hull (its directions, all from a zero vector, say nothing)
    vertex = inside & (turn >= 0.0) & (turn < np.pi - COLLINEAR) & ((rx[..., 0] != 0.0) | (ry[..., 0] != 0.0))
    # the successor among the hull vertices only: a point on a side (not a vertex) is passed
    # over, and a vertex just off the line of a side is not (one rule for both)
    succ = np.argmin(np.where(other & vertex[:, None, :], ang, np.inf), axis=2)
    # lengths of the hull sides only (np.hypot costs as much as the angles)
    side = np.hypot(*(np.take_along_axis(a, succ[..., None], axis=2)[..., 0] for a in (dx, dy)))
    out = np.where(vertex, side, 0.0).sum(axis=1)
    odd = (other & (dx == 0.0) & (dy == 0.0)).any(axis=(1, 2)) | (vertex.sum(axis=1) < 3)
    for i in np.flatnonzero(odd):
        out[i] = convex_hull(loops[i], what).area
    return out


def _pseudo_angle(s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """A strictly increasing function of ``np.arctan2(s, c)`` (the same sign, -2 at -pi, 2 at pi,
    signed zeros alike), without its cost; +-1 where s = c = 0 (coincident points: Qhull's case)."""
    r = np.abs(s) + np.abs(c)
    return np.where(np.signbit(s), -1.0, 1.0) * (1.0 - c / np.where(r > 0.0, r, 1.0))


def back_tape(q: np.ndarray) -> np.ndarray:
    """Indices of the profile points q (m, 2: posterior, up; first = top, last = bottom) a tape touches.

    A tape laid down the back bridges hollows: it follows the back (+posterior)
    side of the points' convex hull.  Returned top to bottom.
    """
    hull = convex_hull(q).vertices
    a, b = q[0], q[-1]
    side = (b[0] - a[0]) * (q[hull, 1] - a[1]) - (b[1] - a[1]) * (q[hull, 0] - a[0])
    keep = np.union1d(hull[side >= -1e-12], [0, len(q) - 1])
    return keep[np.argsort(-q[keep, 1])]


def align_about_z(v: np.ndarray, ref_xy: np.ndarray, ref_centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move ``v`` (n, 3) onto a reference about Z (least squares over all vertices).

    ref_xy: (n, 2) the reference's x, y minus their mean; ref_centre: (2,) that mean.
    Returns (aligned (n, 3), orthogonal (3, 3) ``rot``) with aligned = v @ rot.T + shift.

    ``rot`` is a rotation about Z, or a rotation times the mirror x -> -x when
    that fits better: a body mirrored in Blender (negative scale applied) keeps
    its vertex order, so vertex i sits on the other side.  Without the mirror
    the best rotation of such a body turns it by 180 degrees (its arms span
    more than its depth) and every "posterior" landmark lands on the front.
    Measurements are invariant under the mirror, so measuring the
    mirrored-back body gives the original's numbers; gauges map through
    ``rot`` like for a rotation.
    """
    mean = v[:, :2].mean(axis=0)
    x, y = v[:, 0] - mean[0], v[:, 1] - mean[1]
    rx, ry = ref_xy[:, 0], ref_xy[:, 1]
    # the four sums both candidates need, once (the mirror only flips x's sign); einsum, not a
    # BLAS dot: OpenBLAS threads dots this long, and a threaded BLAS on a busy machine is slower
    xx, yy, xy, yx = (np.einsum("i,i->", a, b) for a, b in ((x, rx), (y, ry), (x, ry), (y, rx)))
    best = None
    for flip in (1.0, -1.0):  # rotation, or mirror x -> -x then rotation
        # rotation by theta maximising sum(ref . R q), q = (flip x, y): closed-form 2-D Kabsch
        dot = flip * xx + yy
        crs = flip * xy - yx
        fit = np.hypot(dot, crs)
        if best is None or fit > best[0] * (1.0 + 1e-9):
            best = (fit, np.arctan2(crs, dot), flip)
    _, th, flip = best
    c, s = np.cos(th), np.sin(th)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([flip, 1.0, 1.0])
    # by columns: the rotation is about Z (a 13380 x 3 by 3 x 3 einsum was most of the time)
    shift = ref_centre - rot[:2, :2] @ mean
    out = np.empty_like(v, dtype=np.float64)
    out[:, 0] = rot[0, 0] * v[:, 0] + rot[0, 1] * v[:, 1] + shift[0]
    out[:, 1] = rot[1, 0] * v[:, 0] + rot[1, 1] * v[:, 1] + shift[1]
    out[:, 2] = v[:, 2]
    return out, rot


class Mesh:
    """Edges and quad->edge table of a set of template vertices (all, or one body part).

    edges (e, 2) and quads (q, 4) hold template vertex ids; ``verts`` (the
    part's vertex ids, None for all) with ``local_quads`` / ``local_edges`` index
    into them, so a section of a part only reads that part's vertices.
    """

    def __init__(self, edges: np.ndarray, quads: np.ndarray, keep: np.ndarray | None = None):
        if keep is not None:
            edges = edges[keep[edges].all(axis=1)]
            quads = quads[keep[quads].all(axis=1)]
        self.edges = edges
        self.quads = quads
        code = edges[:, 0] * N_VERTICES + edges[:, 1]
        self.edge_codes = code  # sorted (the template's edges are)
        sides = np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1)
        sides.sort(axis=-1)
        qcode = sides[..., 0] * N_VERTICES + sides[..., 1]
        self.quad_edges = np.searchsorted(code, qcode)  # (q, 4) into self.edges
        if keep is None:
            self.verts, self.local_quads, self.local_edges = None, quads, edges
        else:
            self.verts, inv = np.unique(np.concatenate([quads.ravel(), edges.ravel()]), return_inverse=True)
            self.local_quads = np.ascontiguousarray(inv[: quads.size].reshape(quads.shape))
            self.local_edges = inv[quads.size :].reshape(edges.shape)

    @cached_property
    def edge_quads(self) -> np.ndarray:
        """(e, 2) the (at most two) quads on each edge, -1 for none: a loop's quads without a pass over all.

        Built on first use (only the neck's cut needs it, on the whole-body mesh).
        """
        qe = self.quad_edges.ravel()
        order = np.argsort(qe, kind="stable")
        first = np.r_[True, qe[order][1:] != qe[order][:-1]]
        rank = np.arange(len(qe)) - np.maximum.accumulate(np.where(first, np.arange(len(qe)), 0))
        two = rank < 2
        out = np.full((len(self.edges), 2), -1)
        out[qe[order][two], rank[two]] = order[two] // 4
        return out


@dataclass
class Section:
    """Plane section: crossing edges (k, 2) vertex ids, parameters t (k,), component label (k,)."""

    edges: np.ndarray
    t: np.ndarray
    comp: np.ndarray
    n_comp: int

    def rows(self, select: np.ndarray) -> sparse.csr_matrix:
        """(k', 13380) CSR for the points of the selected crossings."""
        e, t = self.edges[select], self.t[select]
        k = len(t)
        data = np.empty(2 * k)
        data[0::2], data[1::2] = 1.0 - t, t
        # built as CSR directly (two entries a row, edges sorted): no COO conversion; int32 indices,
        # as scipy stores them (int64 ones cost a scan and a cast, half the construction)
        indptr = np.arange(0, 2 * k + 1, 2, dtype=np.int32)
        return csr(data, e.ravel().astype(np.int32), indptr, (k, N_VERTICES))

    def combined_rows(self, select: np.ndarray, coeffs: np.ndarray) -> sparse.csr_matrix:
        """(k, 13380) CSR of points that are combinations ``coeffs`` (k, m) of the m crossings ``select`` (indices)."""
        i, j = np.nonzero(coeffs)
        w = coeffs[i, j]
        e, t = self.edges[select][j], self.t[select][j]
        data = np.r_[w * (1.0 - t), w * t]
        return sparse.csr_matrix((data, (np.r_[i, i], np.r_[e[:, 0], e[:, 1]])), shape=(len(coeffs), N_VERTICES))

    def points(self, v: np.ndarray, select) -> np.ndarray:
        """(k', 3) metres: the selected crossing points on vertices ``v``."""
        e, t = self.edges[select], self.t[select][:, None]
        return (1.0 - t) * v[e[:, 0]] + t * v[e[:, 1]]

    def pick_by_label(self, mask: np.ndarray) -> np.ndarray:
        """Selection of the loop with the most crossings on vertices of ``mask`` (a body part)."""
        if self.n_comp == 0:
            raise BodysizeError("a measurement plane misses the body")
        score = np.bincount(self.comp, weights=mask[self.edges[:, 0]], minlength=self.n_comp)
        return self.comp == np.argmax(score)

    def pick_nearest(self, v: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """Selection of the loop whose centroid is nearest ``centre`` (limb axis point)."""
        if self.n_comp == 0:
            raise BodysizeError("a limb measurement plane misses the limb")
        p = self.points(v, slice(None))
        cnt = np.bincount(self.comp, minlength=self.n_comp)
        cen = np.stack([np.bincount(self.comp, p[:, i], self.n_comp) for i in range(3)], axis=1) / cnt[:, None]
        return self.comp == np.argmin(np.linalg.norm(cen - centre, axis=1))


def nearest_loops(v: np.ndarray, secs: list[Section], centres: list[np.ndarray]) -> list[np.ndarray]:
    """Per section, the selection of its loop whose centroid is nearest its centre (limb axis point).

    The same as :meth:`Section.pick_nearest` on each, with one pass over all crossings."""
    if any(s.n_comp == 0 for s in secs):
        raise BodysizeError("a limb measurement plane misses the limb")
    first = np.cumsum([0] + [s.n_comp for s in secs])
    comp = np.concatenate([s.comp for s in secs]) + np.repeat(first[:-1], [len(s.t) for s in secs])
    edges = np.concatenate([s.edges for s in secs])
    t = np.concatenate([s.t for s in secs])[:, None]
    p = (1.0 - t) * v[edges[:, 0]] + t * v[edges[:, 1]]
    n = first[-1]
    cnt = np.bincount(comp, minlength=n)
    cen = np.stack([np.bincount(comp, p[:, i], n) for i in range(3)], axis=1) / cnt[:, None]
    of = np.repeat(np.arange(len(secs)), np.diff(first))
    dist = np.linalg.norm(cen - np.repeat(np.asarray(centres), np.diff(first), axis=0), axis=1)
    order = np.lexsort((dist, of))  # stable: ties go to the lower label, as argmin
    best = order[first[:-1]] - first[:-1]
    return [s.comp == b for s, b in zip(secs, best)]


def loop_order(sec: Section, select: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Indices into ``sec`` of the crossings of ``select`` (one loop of it), in order along the loop.

    Two crossings follow each other where they cross sides of one quad of ``mesh`` (the
    mesh ``sec`` was cut from).  A quad crossed on all four sides (a saddle) links its
    first crossed side with the others, as :func:`sections` does.
    """
    idx = np.flatnonzero(select)
    e = np.sort(sec.edges[idx], axis=1)
    eid = np.searchsorted(mesh.edge_codes, e[:, 0] * N_VERTICES + e[:, 1])  # the crossed edges
    quads = np.unique(mesh.edge_quads[eid])
    qe = mesh.quad_edges[quads[quads >= 0]]
    sorter = np.argsort(eid)
    at = sorter[np.searchsorted(eid, qe, sorter=sorter).clip(max=len(eid) - 1)]
    hit = np.where(eid[at] == qe, at, -1)  # (q, 4): the loop's crossing on each quad side, or -1
    hit = hit[(hit >= 0).sum(axis=1) >= 2]
    first = hit[np.arange(len(hit)), np.argmax(hit >= 0, axis=1)]
    a, b = np.repeat(first, 4), hit.ravel()
    ok = (b >= 0) & (b != a)
    a, b = a[ok], b[ok]
    both = sparse.csr_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(len(idx), len(idx)))
    return idx[depth_first_order(both, 0, directed=True, return_predecessors=False)]


def cut_polygon(points: np.ndarray, coeffs: np.ndarray, a: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray]:
    """The closed polygon ``points`` (m, 3) cut to the half-space ``a . p <= b`` (Sutherland-Hodgman).

    coeffs (m, c): each point as a combination of c base points; the points where a side
    crosses the plane are added, with their combinations.  Returns (points (k, 3), coeffs
    (k, c)) in polygon order.  A point crossing the plane moves the cut polygon
    continuously; dropping the points outside does not.
    """
    f = points @ a - b
    nxt = np.roll(np.arange(len(f)), -1)
    inside = f <= 0.0
    cr = np.flatnonzero(inside != inside[nxt])
    s = (f[cr] / (f[cr] - f[nxt[cr]]))[:, None]
    keys = np.r_[2 * np.flatnonzero(inside), 2 * cr + 1]  # a side's crossing follows its first point
    order = np.argsort(keys)
    pts = np.vstack([points[inside], (1 - s) * points[cr] + s * points[nxt[cr]]])
    cfs = np.vstack([coeffs[inside], (1 - s) * coeffs[cr] + s * coeffs[nxt[cr]]])
    return pts[order], cfs[order]


def _components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
    """(count, (n,) labels) of the connected components of the undirected graph with edges a[i]-b[i].

    The CSR matrix is built directly: scipy's COO -> CSR conversion and checks
    cost more than the search itself on these ~100-node graphs (half of a
    section's time, and a refined body cuts ~800 sections).  It holds both
    directions, and its strong components are the undirected ones: the
    undirected search transposes the graph first, which costs more again.
    """
    a, b = np.concatenate([a, b]), np.concatenate([b, a])
    order = np.argsort(a, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(a, minlength=n), out=indptr[1:])
    graph = csr(np.ones(len(a)), b[order].astype(np.int32), indptr, (n, n))
    return connected_components(graph, directed=True, connection="strong")


def section(v: np.ndarray, normal: np.ndarray, point: np.ndarray, mesh: Mesh) -> Section:
    """Plane section of ``mesh`` by the plane through ``point`` with ``normal``, split into connected loops."""
    return sections(v, normal, np.array([float(point @ normal)]), mesh)[0]


def sections(v: np.ndarray, normal: np.ndarray, offsets: np.ndarray, mesh: Mesh) -> list[Section]:
    """Sections of ``mesh`` by the parallel planes ``x . normal = offset`` for each of ``offsets`` (L,), metres.

    The same as one :func:`section` per plane, at about the cost of one or two: a sweep
    along a limb cuts five parallel planes, and per plane nearly all the time went to
    numpy's and scipy's per-call overhead on ~100 crossings.
    """
    return plane_sections(v, [(normal, offsets, mesh)])[0]


def plane_sections(v: np.ndarray, groups: list) -> list[list[Section]]:
    """:func:`sections` of several groups ``(normal (3,), offsets (L,) metres, mesh)`` in one pass.

    Returns one list of sections per group, each the same (crossings, points, loops and
    their labels) as that group's :func:`sections`.  The eight limb sweeps of a body (four
    girths, two sides, each along its own axis on its own part) are cut together: one
    ``unique`` and one connected-components search serve all of them.  Crossing edges are
    numbered level by level over all groups (level * edges + edge), so no loop spans two
    planes, and the crossings come out group by group, level by level.
    """
    n_edges = max(len(mesh.edges) for _, _, mesh in groups)
    per_group, qes, crosses = [], [], []
    base = 0  # the group's first level among all groups' levels
    for normal, offsets, mesh in groups:
        vv = v if mesh.verts is None else np.take(v, mesh.verts, axis=0)
        nx, ny, nz = (float(c) for c in normal)
        offsets = np.asarray(offsets, dtype=np.float64)
        # per column, not BLAS: a threaded BLAS makes this tiny product 100x slower on a busy machine
        d = (vv[:, 0] * nx + vv[:, 1] * ny + vv[:, 2] * nz)[None, :] - offsets[:, None]  # (L, n)
        corner = np.take(d > 0, mesh.local_quads, axis=1)  # (L, q, 4); np.take: 1/5 of indexing's time
        # the four corner flags of a quad read as one 32-bit word: some but not all above the plane
        word = corner.view(np.uint32)[..., 0]
        level, quad = np.nonzero((word != 0) & (word != 0x01010101))
        corner = corner[level, quad]
        # quad side k joins corners k and k+1; the plane crosses it where their signs differ
        crosses.append(corner != corner[:, [1, 2, 3, 0]])
        qes.append(np.take(mesh.quad_edges, quad, axis=0) + ((base + level) * n_edges)[:, None])
        per_group.append((d, mesh, base, len(offsets)))
        base += len(offsets)
    cross, qe = np.concatenate(crosses), np.concatenate(qes)
    ids, inv = np.unique(qe[cross], return_inverse=True)
    local = np.full(qe.shape, -1, dtype=np.int64)
    local[cross] = inv
    # the plane enters a quad through one side and leaves through another: link them
    first = np.repeat(local[np.arange(len(local)), np.argmax(cross, axis=1)], 4)
    other = local.ravel()
    ok = other >= 0
    _, comp = _components(len(ids), first[ok], other[ok])
    lev, edge = np.divmod(ids, n_edges)
    bounds = np.searchsorted(lev, np.arange(base + 1))
    out = []
    for d, mesh, b0, n_levels in per_group:
        lo, hi = bounds[b0], bounds[b0 + n_levels]
        le = mesh.local_edges[edge[lo:hi]]
        g_lev = lev[lo:hi] - b0
        d0, d1 = d[g_lev, le[:, 0]], d[g_lev, le[:, 1]]
        t = d0 / (d0 - d1)
        edges = mesh.edges[edge[lo:hi]]
        secs = []
        for a, b in zip(bounds[b0 : b0 + n_levels] - lo, bounds[b0 + 1 : b0 + n_levels + 1] - lo):
            if a == b:
                secs.append(Section(np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0, np.int64), 0))
                continue
            # the search labels loops in the order of their first crossing, so one plane's labels
            # are a run of integers: shifted to start at 0 they are what a search of that plane gives
            c = comp[lo + a : lo + b] - comp[lo + a : lo + b].min()
            secs.append(Section(edges[a:b], t[a:b], c, int(c.max()) + 1))
        out.append(secs)
    return out
