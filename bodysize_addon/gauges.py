"""Gauges: the fixed definition of one measurement on one body, its value and its gradient.

A :class:`Gauge` holds points that are fixed linear combinations of the
vertices (sparse ``P``, m x 13380) and a kind saying how they reduce to a
number: ``height`` (landmark above the lowest floor point), ``distance``,
``polyline`` (length), ``hull`` (convex-hull perimeter in a plane: girths) or
``breadth`` (extent along an axis).  A left/right measurement is the mean of
two sub-gauges (``parts``).

Values are millimetres for vertices in metres; gradients are d value[mm] /
d point[mm] (dimensionless).  :mod:`.refine` takes every value and gradient
from here (:func:`leaf_value_grad`, :func:`height_value_grad`,
:func:`hull_value_grad`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

from .csr import csr
from .errors import BodysizeError
from .geometry import convex_hull, cross3, hull_perimeter, hull_perimeters, plane_basis
from .template import N_VERTICES

KINDS = ("height", "distance", "polyline", "hull", "breadth")
DEGENERATE = "a measurement section became degenerate during refinement"


def row(cols, weights) -> sparse.csr_matrix:
    """(1, 13380) CSR with ``weights`` at columns ``cols``."""
    cols = np.atleast_1d(np.asarray(cols, dtype=np.int64))
    w = np.atleast_1d(np.asarray(weights, dtype=np.float64))
    return sparse.csr_matrix((w, (np.zeros(len(cols), np.int64), cols)), shape=(1, N_VERTICES))


def vertex_row(i: int) -> sparse.csr_matrix:
    """(1, 13380) CSR selecting vertex ``i``."""
    return vertex_rows([int(i)])


def vertex_rows(ids) -> sparse.csr_matrix:
    """(n, 13380) CSR selecting vertices ``ids`` in order."""
    # int32 indices, as scipy stores them: int64 ones cost a scan and a cast, half the construction
    ids = np.asarray(ids, dtype=np.int32)
    n = len(ids)
    return csr(np.ones(n), ids, np.arange(n + 1, dtype=np.int32), (n, N_VERTICES))


@dataclass(frozen=True, eq=False)
class Plane:
    """The plane a section gauge was cut by, so that refinement can let its points follow it.

    A girth or breadth taken on a plane section is fixed as points on the crossed
    template edges; when a body moves, the re-located tape is cut by the plane
    through the moved landmarks.  :mod:`.refine` slides each point along its edge
    onto that plane (:func:`slide_value_grad`).

    edges:   (k, 2) int, the crossed template edges (vertex ids); crossing i is
             ``(1 - t_i) x[a_i] + t_i x[b_i]``.
    anchor:  ((j,) int, (j,) float): a point on the plane as a combination of vertices
             (a landmark, or a level between landmarks: 0.5 / 0.5 for the nipples).
    normal:  (3,) unit normal of a plane that keeps its direction (horizontal: Z), or None.
    toward:  vertex id of a second landmark on a tilted plane (None: horizontal).
    axis:    (3,) a direction a tilted plane contains besides toward - anchor (the
             left-right axis), in the frame of the located body; None for horizontal.
    combine: (m, k) the gauge's points as combinations of the k crossings (a loop cut at
             lines), or None: the points are the crossings.
    cut:     the lines a tilted loop was cut at, or None: ((r,) rows of ``combine`` that are
             cut points, (r,) and (r,) the crossings i, j of each one's side, (r,) the line's
             side +-1, half width h, (3,) depth axis d, offset o of the anchor from the
             midline along ``axis``): the lines are ``side * (axis . (p - anchor) + o) =
             h * |d . (toward - anchor)|``, as the loop is cut anew.
    """

    edges: np.ndarray
    anchor: tuple
    normal: np.ndarray | None = None
    toward: int | None = None
    axis: np.ndarray | None = None
    combine: np.ndarray | None = None
    cut: tuple | None = None


@dataclass(frozen=True, eq=False)
class Gauge:
    """Fixed geometric definition of one measurement on one body.

    kind:   one of ``KINDS``.
    P:      (m, 13380) scipy CSR; ``P @ vertices`` are the points, (m, 3) metres.
            height: row 0 the landmark, rows 1.. the floor point(s);
            distance: rows 0, 1; polyline: in order; hull: the section points;
            breadth: the points whose extent is taken.
    normal: (3,) unit plane normal (hull), in the frame of the located body.
    axis:   (3,) unit direction (breadth), same frame.
    parts:  sub-gauges (left, right): the value is their mean; ``P`` is then empty.
    plane:  the :class:`Plane` of a section gauge (hull, breadth), or None; ``P`` and
            the value do not depend on it.
    """

    key: str
    kind: str
    P: sparse.csr_matrix
    normal: np.ndarray | None = None
    axis: np.ndarray | None = None
    parts: tuple = field(default=())
    plane: Plane | None = None

    @property
    def closed(self) -> bool:
        """True when the display contour is a closed loop (girths)."""
        return self.kind == "hull"

    def evaluate(self, vertices: np.ndarray) -> float:
        """The measurement in millimetres for (13380, 3) vertices in metres."""
        if self.parts:
            return _mean([g.evaluate(vertices) for g in self.parts])
        p = self.P @ vertices
        if self.kind == "height":
            return float(p[0, 2] - p[1:, 2].min()) * 1000.0
        if self.kind == "distance":
            return float(np.linalg.norm(p[1] - p[0])) * 1000.0
        if self.kind == "polyline":
            return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) * 1000.0
        if self.kind == "hull":
            # for 2-D input ConvexHull.area is the perimeter
            return float(hull_perimeter(p, self.normal)) * 1000.0
        if self.kind == "breadth":
            s = p @ self.axis
            return float(s.max() - s.min()) * 1000.0
        raise BodysizeError(f"unknown gauge kind {self.kind!r}")

    def points(self, vertices: np.ndarray) -> np.ndarray:
        """(k, 3) metres display polyline (first part for a left/right mean): hull loop in order for girths."""
        if self.parts:
            return self.parts[0].points(vertices)
        p = self.P @ vertices
        if self.kind == "height":
            foot = p[0].copy()
            foot[2] = p[1:, 2].min()
            return np.stack([p[0], foot])
        if self.kind == "hull":
            return p[convex_hull(p @ plane_basis(self.normal).T).vertices]
        if self.kind == "breadth":
            s = p @ self.axis
            lo = p[np.argmin(s)]
            return np.stack([lo, lo + (s.max() - s.min()) * self.axis])
        return p

    def polylines(self, vertices: np.ndarray) -> tuple:
        """All display polylines: one per side for a left/right mean, else one."""
        if self.parts:
            return tuple(g.points(vertices) for g in self.parts)
        return (self.points(vertices),)


def _mean(values: list[float]) -> float:
    """np.mean of a left/right pair's values, without its ~50 us a call (the same sum and
    division: numpy adds fewer than eight numbers in order)."""
    return sum(values) / len(values)


def evaluate_all(gauges: dict, vertices: np.ndarray) -> dict:
    """{key: mm} of ``Gauge.evaluate`` for every gauge of ``gauges`` {key: Gauge}, on (13380, 3) metres.

    The girths' convex hulls are taken together (:func:`.geometry.hull_perimeters`; the twelve
    limb loops' Qhull calls were a third of measuring a located body: 2.9 -> 2.4 ms)."""
    hulls = [leaf for g in gauges.values() for leaf, _ in leaves(g) if leaf.kind == "hull"]
    loops = [(leaf.P @ vertices) @ plane_basis(leaf.normal).T for leaf in hulls]
    perimeter = dict(zip(map(id, hulls), hull_perimeters(loops).tolist() if loops else []))

    def value(g: Gauge) -> float:
        if g.parts:
            return _mean([value(part) for part in g.parts])
        if g.kind == "hull":
            return perimeter[id(g)] * 1000.0
        return g.evaluate(vertices)

    return {k: value(g) for k, g in gauges.items()}


# the P of every left/right mean: one shared empty matrix (a new one cost ~70 us, 11 a body)
_NO_ROWS = sparse.csr_matrix((0, N_VERTICES))


def both_sides(key: str, left: Gauge, right: Gauge) -> Gauge:
    """The mean of a left and a right gauge."""
    return Gauge(key, left.kind, _NO_ROWS, parts=(left, right))


def leaves(gauge: Gauge) -> list[tuple[Gauge, float]]:
    """(leaf gauge, factor) pairs: a left/right mean contributes each side with 1/2."""
    if gauge.parts:
        f = 1.0 / len(gauge.parts)
        return [(leaf, f * g) for part in gauge.parts for leaf, g in leaves(part)]
    return [(gauge, 1.0)]


# -- values and gradients at the points of a gauge ----------------------------------------


def height_value_grad(p: np.ndarray, n_top: int = 1, top: str = "max") -> tuple[float, np.ndarray]:
    """Height of the highest (``top="max"``) or lowest of the first ``n_top`` points above the
    lowest of the others: (value mm, gradient (m, 3))."""
    val, G_top, low = floored_height_value_grad(p[:n_top], p[n_top:], top)
    G = np.zeros_like(p)
    G[:n_top] = G_top
    G[n_top + low, 2] = -1.0
    return val, G


def floored_height_value_grad(tops: np.ndarray, floor: np.ndarray, top: str = "max") -> tuple[float, np.ndarray, int]:
    """Height of the highest (``top="max"``) or lowest of the points ``tops`` (n, 3) above the
    lowest of ``floor`` (f, 3), metres: (value mm, gradient (n, 3) at ``tops``, which floor point;
    its gradient is -1 in z)."""
    G = np.zeros_like(tops)
    zt = tops[:, 2]
    i = int(np.argmax(zt) if top == "max" else np.argmin(zt))
    low = int(np.argmin(floor[:, 2]))
    G[i, 2] = 1.0
    return float(tops[i, 2] - floor[low, 2]) * 1000.0, G, low


def breadth_value_grad(p: np.ndarray, axis: np.ndarray) -> tuple[float, np.ndarray]:
    """Extent of the points p (m, 3) metres along the unit ``axis``: (value mm, gradient (m, 3))."""
    G = np.zeros_like(p)
    s = p @ axis
    hi, lo = int(np.argmax(s)), int(np.argmin(s))
    G[hi] += axis
    G[lo] -= axis
    return float(s[hi] - s[lo]) * 1000.0, G


def polyline_value_grad(p: np.ndarray) -> tuple[float, np.ndarray]:
    """Length of the polyline through (m, 3) points: (value mm, gradient (m, 3))."""
    G = np.zeros_like(p)
    seg = np.diff(p, axis=0)
    n = np.linalg.norm(seg, axis=1)
    u = seg / n[:, None]
    G[:-1] -= u
    G[1:] += u
    return float(n.sum()) * 1000.0, G


def hull_order(q: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
    """Counter-clockwise convex-hull vertex indices of (m, 2) points ``q``.

    guess: the hull of the same points a moment ago (refinement moves them a
    little per step); it is returned when it still is the hull, i.e. every point
    lies on the inner side of every one of its edges (then the polygon is convex
    and contains all points), which costs about half a new Qhull
    (``scripts/bench_refine.py`` times both).
    """
    if guess is not None and len(guess) >= 3:
        a = q[guess]
        e = np.concatenate((a[1:], a[:1])) - a  # to the next vertex (np.roll costs 10 x on ~15 rows)
        # (hull edge, point) cross products: >= 0 on or left of the edge
        side = e[:, :1] * (q[:, 1] - a[:, 1:2]) - e[:, 1:] * (q[:, 0] - a[:, :1])
        if side.min() >= -1e-14:  # m^2: a point 1e-13 m outside a 0.1 m edge changes nothing
            return guess
    return convex_hull(q, DEGENERATE).vertices


def hull_value_grad(p: np.ndarray, basis: np.ndarray) -> tuple[float, np.ndarray]:
    """Convex-hull perimeter of (m, 3) points in the plane of the (2, 3) ``basis``: (value mm, gradient (m, 3))."""
    q = p @ basis.T
    return hull_value_grad_2d(q, hull_order(q), basis)


def hull_value_grad_2d(q: np.ndarray, h: np.ndarray, basis: np.ndarray) -> tuple[float, np.ndarray]:
    """(value mm, gradient (m, 3)) of the perimeter of hull ``h`` (:func:`hull_order`) of the points q (m, 2) = p @ basis.T.

    Only hull vertices move the perimeter; each moves both of its sides.
    """
    G = np.zeros((len(q), 3))
    qh = q[h]
    to_next = qh - np.concatenate((qh[1:], qh[:1]))  # not np.roll: ~10 x its cost on a hull's rows
    lengths = np.sqrt(np.einsum("ij,ij->i", to_next, to_next))
    # (two hull vertices can coincide: sliding points clamped to the end both their edges share)
    u_next = to_next / np.where(lengths > 0.0, lengths, 1.0)[:, None]
    # unit vectors from both neighbours
    G[h] = (u_next - np.concatenate((u_next[-1:], u_next[:-1]))) @ basis
    return float(lengths.sum()) * 1000.0, G


def slide_rows(plane: Plane) -> sparse.csr_matrix:
    """(2k + j (+ 1), 13380) CSR: the crossed edges' first ends, their second ends, the anchor's
    j vertices (and ``toward``): the points :func:`slide_value_grad` takes."""
    ids = [plane.edges[:, 0], plane.edges[:, 1], np.asarray(plane.anchor[0])]
    if plane.toward is not None:
        ids.append([plane.toward])
    return vertex_rows(np.concatenate(ids))


def slide_value_grad(
    p: np.ndarray, plane: Plane, kind: str, basis=None, axis=None, hull=None
) -> tuple[float, np.ndarray, np.ndarray | None]:
    """(value mm, gradient (n, 3), hull order) of a section gauge whose points slide along their edges.

    p: (n, 3) metres, the points of :func:`slide_rows`.  Each crossing is the point of its
    edge on the plane through the anchor (normal ``plane.normal``, or containing
    ``plane.axis`` and toward - anchor), clamped to the edge; the gauge's points are the
    crossings (or ``plane.combine`` of them).  kind "hull": the perimeter in the plane of
    the (2, 3) ``basis``, ``hull`` a previous hull order to try (:func:`hull_order`);
    "breadth": the extent along ``axis``.  Where no edge has left the plane's reach, the
    value is that of the section cut anew through the moved anchor.
    """
    k = len(plane.edges)
    ids, w = plane.anchor
    j = len(ids)
    xa, xb = p[:k], p[k : 2 * k]
    pa = np.asarray(w) @ p[2 * k : 2 * k + j]
    e = xb - xa
    if plane.toward is None:
        n, nu = plane.normal, None
    else:
        span = p[2 * k + j] - pa  # toward - anchor
        u = cross3(plane.axis, span)
        nu = float(np.linalg.norm(u))
        n = u / nu
    g = e @ n
    g = np.where(np.abs(g) > 1e-12, g, 1e-12)  # an edge turned parallel to the plane keeps its point at an end
    t_raw = ((pa - xa) @ n) / g
    inside = (t_raw > 0.0) & (t_raw < 1.0)
    t = np.clip(t_raw, 0.0, 1.0)
    c = xa + t[:, None] * e
    q = c if plane.combine is None else plane.combine @ c
    if plane.cut is not None:
        # the cut points where the loop crosses its lines now: c_i + s (c_j - c_i) on each line
        rows, ci, cj, side, half, dax, shift = plane.cut
        depth = dax @ span
        depth_sign = np.sign(depth)
        width = half * depth_sign * depth
        Li, Lj = side * ((c[ci] - pa) @ plane.axis + shift), side * ((c[cj] - pa) @ plane.axis + shift)
        D = np.where(np.abs(Lj - Li) > 1e-12, Lj - Li, 1e-12)
        s_cut = (width - Li) / D
        q = q.copy()
        q[rows] = c[ci] + s_cut[:, None] * (c[cj] - c[ci])
    if kind == "hull":
        q2 = q @ basis.T
        hull = hull_order(q2, hull)
        val, Gq = hull_value_grad_2d(q2, hull, basis)
    else:
        val, Gq = breadth_value_grad(q, axis)
    if plane.cut is None:
        Gc = Gq if plane.combine is None else plane.combine.T @ Gq
    else:
        static = np.ones(len(q), dtype=bool)
        static[rows] = False
        Gc = plane.combine[static].T @ Gq[static]
        gam = Gq[rows]
        beta = np.einsum("ij,ij->i", gam, c[cj] - c[ci]) / D  # d value / d s, over D
        # s = (width - L_i) / (L_j - L_i): through the crossings' positions and the width
        np.add.at(Gc, ci, (1.0 - s_cut)[:, None] * gam - ((1.0 - s_cut) * beta * side)[:, None] * plane.axis)
        np.add.at(Gc, cj, s_cut[:, None] * gam - (s_cut * beta * side)[:, None] * plane.axis)
        g_width = beta.sum() * half * depth_sign * dax  # d value / d (toward - anchor) through the width
        g_lines = (beta * side).sum() * plane.axis  # d value / d anchor through the lines' offset
    # d value / d t_i over g_i (an edge's point moves by e_i per unit t_i; t_i = n.(pa - a_i) / g_i)
    sg = np.where(inside, np.einsum("ij,ij->i", Gc, e) / g, 0.0)
    G = np.zeros_like(p)
    G[:k] = (1.0 - t)[:, None] * Gc + ((t - 1.0) * sg)[:, None] * n
    G[k : 2 * k] = t[:, None] * Gc - (t * sg)[:, None] * n
    g_anchor = sg.sum() * n
    if plane.toward is not None:
        # through the normal: n = u / |u|, u = axis x (toward - anchor)
        g_n = sg @ (pa - c)
        g_w = cross3((g_n - n * (n @ g_n)) / nu, plane.axis)
        if plane.cut is not None:
            g_w = g_w + g_width
            g_anchor = g_anchor + g_lines
        G[2 * k + j] = g_w
        g_anchor = g_anchor - g_w
    G[2 * k : 2 * k + j] = np.asarray(w)[:, None] * g_anchor
    return val, G, hull


def leaf_value_grad(leaf: Gauge, p: np.ndarray) -> tuple[float, np.ndarray]:
    """(value mm, gradient (m, 3)) of one leaf gauge at its points p (m, 3) metres."""
    kind = leaf.kind
    if kind == "height":
        return height_value_grad(p)
    if kind == "distance":
        G = np.zeros_like(p)
        diff = p[1] - p[0]
        n = np.linalg.norm(diff)
        u = diff / n
        G[0], G[1] = -u, u
        return float(n) * 1000.0, G
    if kind == "polyline":
        return polyline_value_grad(p)
    if kind == "hull":
        return hull_value_grad(p, plane_basis(leaf.normal))
    if kind == "breadth":
        return breadth_value_grad(p, leaf.axis)
    raise BodysizeError(f"unknown gauge kind {kind!r}")


def gauge_gradient(gauge: Gauge, vertices: np.ndarray) -> tuple[float, np.ndarray]:
    """(value mm, gradient (13380, 3)) of a gauge at vertices (13380, 3) metres.

    The gradient is d value[mm] / d vertex[mm] (dimensionless): unit vectors
    at landmarks and hull vertices chained through the gauge's ``P``.
    """
    value, grad = 0.0, np.zeros((N_VERTICES, 3))
    for leaf, f in leaves(gauge):
        val, G = leaf_value_grad(leaf, leaf.P @ vertices)
        value += f * val
        grad += f * (leaf.P.T @ G)
    return value, grad
