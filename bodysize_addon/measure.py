"""The 26 body measurements of a body in the template topology (ANSUR II conventions, mm).

Measuring is two steps, so that a fixed definition can be differentiated:

1. :func:`locate` finds, on this body, the geometric definition of every
   measurement: a :class:`Gauge` holding points that are fixed linear
   combinations of the vertices (sparse ``P``, m x 13380: landmark vertices,
   joint centres, points on template edges where a plane cuts them) and how
   to reduce them to a number.  Levels defined by a maximum or minimum
   (hip, calf, ankle, forearm, biceps, hip breadth) are found here by a sweep.
2. :meth:`Gauge.evaluate` turns vertices into millimetres with that fixed
   definition (height, distance, polyline, convex-hull perimeter, breadth).

The body may stand anywhere with any heading about Z: it is first aligned to
the template by a rigid motion (rotation about Z + translation, least squares
over all vertices); gauges are expressed in the input's own frame.  Left and
right limb measurements are the mean of both sides.  Definitions are listed
in ``docs/measurements.md``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from .errors import BodysizeError
from .keys import KEYS
from .landmarks import load_landmarks
from .meshio import check_vertices
from .template import N_VERTICES, load_template

KINDS = ("height", "distance", "polyline", "hull", "breadth")
X_AXIS = np.array([1.0, 0.0, 0.0])
Z_AXIS = np.array([0.0, 0.0, 1.0])

# Sweep ranges: fraction along the limb axis between the two joint centres.
UPPER_ARM_SWEEP = (0.40, 0.65)  # shoulder -> elbow, maximum (biceps)
FOREARM_SWEEP = (0.12, 0.50)  # elbow -> wrist, maximum
CALF_SWEEP = (0.20, 0.60)  # knee -> ankle, maximum (below the knee bulge)
ANKLE_SWEEP = (0.60, 0.90)  # knee -> ankle, minimum above the malleoli
THIGH_LEVEL = 0.97  # thigh girth level as a fraction of crotch height (just below the gluteal fold)
N_SWEEP = 5  # + one parabolic refinement: within 0.5 mm of a 25-level sweep on the test bodies
# neck loop points farther from the midline than this times the neck depth
# (cervicale to suprasternale, front-back) are trapezius, not neck
NECK_HALF_WIDTH = 0.75


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal vectors spanning the plane perpendicular to ``normal``."""
    n = normal / np.linalg.norm(normal)
    helper = X_AXIS if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(n, u)])


def _hull(points2d: np.ndarray):
    try:
        return ConvexHull(points2d)
    except (QhullError, ValueError):
        raise BodysizeError("a measurement section is degenerate (too few points for a tape loop)") from None


def back_tape(q: np.ndarray) -> np.ndarray:
    """Indices of the profile points q (m, 2: posterior, up; first = top, last = bottom) a tape touches.

    A tape laid down the back bridges hollows: it follows the back (+posterior)
    side of the points' convex hull.  Returned top to bottom.
    """
    hull = _hull(q).vertices
    a, b = q[0], q[-1]
    side = (b[0] - a[0]) * (q[hull, 1] - a[1]) - (b[1] - a[1]) * (q[hull, 0] - a[0])
    keep = np.union1d(hull[side >= -1e-12], [0, len(q) - 1])
    return keep[np.argsort(-q[keep, 1])]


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
    """

    key: str
    kind: str
    P: sparse.csr_matrix
    normal: np.ndarray | None = None
    axis: np.ndarray | None = None
    parts: tuple = field(default=())

    @property
    def closed(self) -> bool:
        """True when the display contour is a closed loop (girths)."""
        return self.kind == "hull"

    def evaluate(self, vertices: np.ndarray) -> float:
        """The measurement in millimetres for (13380, 3) vertices in metres."""
        if self.parts:
            return float(np.mean([g.evaluate(vertices) for g in self.parts]))
        p = self.P @ vertices
        if self.kind == "height":
            return float(p[0, 2] - p[1:, 2].min()) * 1000.0
        if self.kind == "distance":
            return float(np.linalg.norm(p[1] - p[0])) * 1000.0
        if self.kind == "polyline":
            return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) * 1000.0
        if self.kind == "hull":
            # for 2-D input ConvexHull.area is the perimeter
            return float(_hull(p @ _plane_basis(self.normal).T).area) * 1000.0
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
            return p[_hull(p @ _plane_basis(self.normal).T).vertices]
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


@dataclass(frozen=True)
class Contour:
    """Display geometry of one measurement: polylines (k, 3) metres in the input frame, one per side."""

    key: str
    closed: bool
    polylines: tuple


def _row(cols, weights) -> sparse.csr_matrix:
    cols = np.atleast_1d(np.asarray(cols, dtype=np.int64))
    w = np.atleast_1d(np.asarray(weights, dtype=np.float64))
    return sparse.csr_matrix((w, (np.zeros(len(cols), np.int64), cols)), shape=(1, N_VERTICES))


def _vertex_row(i: int) -> sparse.csr_matrix:
    return _row([int(i)], [1.0])


class _Mesh:
    """Edges and quad->edge table of a set of template vertices (all, or one body part)."""

    def __init__(self, edges: np.ndarray, quads: np.ndarray, keep: np.ndarray | None = None):
        if keep is not None:
            edges = edges[keep[edges].all(axis=1)]
            quads = quads[keep[quads].all(axis=1)]
        self.edges = edges
        self.quads = quads
        code = edges[:, 0] * N_VERTICES + edges[:, 1]
        sides = np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1)
        sides.sort(axis=-1)
        qcode = sides[..., 0] * N_VERTICES + sides[..., 1]
        self.quad_edges = np.searchsorted(code, qcode)  # (q, 4) into self.edges


@dataclass
class _Section:
    """Plane section: crossing edges (k, 2) vertex ids, parameters t (k,), component label (k,)."""

    edges: np.ndarray
    t: np.ndarray
    comp: np.ndarray
    n_comp: int

    def rows(self, select: np.ndarray) -> sparse.csr_matrix:
        """(k', 13380) CSR for the points of the selected crossings."""
        e, t = self.edges[select], self.t[select]
        k = len(t)
        r = np.repeat(np.arange(k), 2)
        return sparse.csr_matrix(
            (np.stack([1.0 - t, t], axis=1).ravel(), (r, e.ravel())), shape=(k, N_VERTICES)
        )

    def points(self, v: np.ndarray, select) -> np.ndarray:
        e, t = self.edges[select], self.t[select][:, None]
        return (1.0 - t) * v[e[:, 0]] + t * v[e[:, 1]]


class _Measurer:
    """Per-template precomputed data (built once, see :func:`_measurer`)."""

    def __init__(self):
        t = load_template()
        self.template = t
        self.lm = load_landmarks()
        self.labels = self.lm.labels
        self.ref_xy = t.vertices[:, :2] - t.vertices[:, :2].mean(axis=0)
        self.ref_centre = t.vertices[:, :2].mean(axis=0)
        self.full = _Mesh(t.edges, t.quads)
        joints = ["shoulder", "elbow", "wrist", "hip", "knee", "ankle"]
        self.joint_names = [f"{j}.{s}" for s in "LR" for j in joints]
        self.joint_matrix = self.lm.joint_matrix(self.joint_names)
        tj = dict(zip(self.joint_names, self.joint_matrix @ t.vertices))

        def part(*names):
            return np.isin(self.labels, [self.lm.part(n) for n in names])

        def segment(name, a, b):
            # the limb part's vertices between two joints (with a margin): smaller sections, same loops
            axis = tj[b] - tj[a]
            f = (t.vertices - tj[a]) @ axis / (axis @ axis)
            return part(name) & (f > -0.2) & (f < 1.2)

        self.parts = {"torso": _Mesh(t.edges, t.quads, part("torso", "leg.L", "leg.R")),
                      "neck": _Mesh(t.edges, t.quads, part("torso", "head")),
                      "head": _Mesh(t.edges, t.quads, part("head"))}
        for s in "LR":
            self.parts[f"leg.{s}"] = _Mesh(t.edges, t.quads, part(f"leg.{s}"))
            self.parts[f"arm.{s}"] = _Mesh(t.edges, t.quads, part(f"arm.{s}"))
            for seg, limb, a, b in (("upperarm", "arm", "shoulder", "elbow"), ("forearm", "arm", "elbow", "wrist"),
                                    ("shank", "leg", "knee", "ankle")):
                self.parts[f"{seg}.{s}"] = _Mesh(t.edges, t.quads, segment(f"{limb}.{s}", f"{a}.{s}", f"{b}.{s}"))
        self.mask = {
            name: np.isin(self.labels, [self.lm.part(p) for p in parts])
            for name, parts in {
                "torso": ("torso", "leg.L", "leg.R"),
                "chest": ("torso",),
                "head": ("head",),
                "neck": ("head", "torso"),
                "leg.L": ("leg.L",),
                "leg.R": ("leg.R",),
            }.items()
        }

    # -- geometry helpers ----------------------------------------------------
    def align(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rigidly move ``v`` onto the template about Z. Returns (aligned (n,3), rotation (3,3))."""
        xy = v[:, :2] - v[:, :2].mean(axis=0)
        # rotation by theta maximising sum(ref . R xy): closed-form 2-D Kabsch
        dot = np.einsum("ij,ij->", xy, self.ref_xy)
        crs = np.sum(xy[:, 0] * self.ref_xy[:, 1] - xy[:, 1] * self.ref_xy[:, 0])
        th = np.arctan2(crs, dot)
        c, s = np.cos(th), np.sin(th)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out = np.einsum("ij,kj->ik", v, rot)
        out[:, :2] += self.ref_centre - v[:, :2].mean(axis=0) @ rot[:2, :2].T
        return out, rot

    def section(self, v, normal, point, mesh: _Mesh | None = None) -> _Section:
        """Plane section of ``mesh`` (default: whole body) split into connected loops."""
        mesh = mesh or self.full
        # einsum, not BLAS: a threaded BLAS makes this tiny product slower on a busy machine
        d = np.einsum("ij,j->i", v, normal) - point @ normal
        corner = (d > 0)[mesh.quads]
        hit = corner.any(axis=1) & ~corner.all(axis=1)
        corner = corner[hit]
        # quad side k joins corners k and k+1; the plane crosses it where their signs differ
        cross = corner != np.roll(corner, -1, axis=1)
        qe = mesh.quad_edges[hit]
        ids, inv = np.unique(qe[cross], return_inverse=True)
        if len(ids) == 0:
            return _Section(np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0, np.int64), 0)
        local = np.full(qe.shape, -1, dtype=np.int64)
        local[cross] = inv
        # the plane enters a quad through one side and leaves through another: link them
        first = np.repeat(local[np.arange(len(local)), np.argmax(cross, axis=1)], 4)
        other = local.ravel()
        ok = other >= 0
        graph = sparse.coo_matrix((np.ones(ok.sum()), (first[ok], other[ok])), shape=(len(ids), len(ids)))
        n_comp, comp = connected_components(graph, directed=False)
        ee = mesh.edges[ids]
        d0, d1 = d[ee[:, 0]], d[ee[:, 1]]
        return _Section(ee, d0 / (d0 - d1), comp, n_comp)

    def pick_by_label(self, sec: _Section, mask: np.ndarray) -> np.ndarray:
        """Selection of the loop with the most crossings on vertices of ``mask`` (a body part)."""
        if sec.n_comp == 0:
            raise BodysizeError("a measurement plane misses the body")
        score = np.bincount(sec.comp, weights=mask[sec.edges[:, 0]], minlength=sec.n_comp)
        return sec.comp == np.argmax(score)

    def pick_nearest(self, sec: _Section, v, centre) -> np.ndarray:
        """Selection of the loop whose centroid is nearest ``centre`` (limb axis point)."""
        if sec.n_comp == 0:
            raise BodysizeError("a limb measurement plane misses the limb")
        p = sec.points(v, slice(None))
        cnt = np.bincount(sec.comp, minlength=sec.n_comp)
        cen = np.stack([np.bincount(sec.comp, p[:, i], sec.n_comp) for i in range(3)], axis=1) / cnt[:, None]
        return sec.comp == np.argmin(np.linalg.norm(cen - centre, axis=1))

    @staticmethod
    def perimeter(p: np.ndarray, normal: np.ndarray) -> float:
        return _hull(p @ _plane_basis(normal).T).area

    # -- gauges ----------------------------------------------------------------
    def limb_plane(self, v, a, b, t, mesh):
        """Section perpendicular to the axis a->b at fraction t, loop nearest the axis."""
        axis = (b - a) / np.linalg.norm(b - a)
        centre = a + t * (b - a)
        sec = self.section(v, axis, centre, mesh)
        sel = self.pick_nearest(sec, v, centre)
        return sec, sel, axis

    def limb_sweep(self, v, a, b, lo_hi, mesh, best=np.argmax):
        """Maximum or minimum girth perpendicular to a->b over the fractions ``lo_hi``."""
        ts = np.linspace(*lo_hi, N_SWEEP)

        def girth(t):
            sec, sel, axis = self.limb_plane(v, a, b, t, mesh)
            return self.perimeter(sec.points(v, sel), axis), (sec, sel, axis)

        vals, secs = zip(*(girth(t) for t in ts))
        i = int(best(vals))
        if 0 < i < len(ts) - 1:
            # parabola through the best level and its neighbours
            f0, f1, f2 = vals[i - 1], vals[i], vals[i + 1]
            den = f0 - 2 * f1 + f2
            if den != 0:
                tt = ts[i] + 0.5 * (f0 - f2) / den * (ts[1] - ts[0])
                val, s = girth(tt)
                if best([vals[i], val]) == 1:
                    return s
        return secs[i]

    def hull_gauge(self, key, sec, sel, normal, rot):
        """Girth gauge of the selected section points; ``normal`` (aligned frame) mapped to the input frame."""
        return Gauge(key, "hull", sec.rows(sel), normal=normal @ rot)

    def locate(self, vertices: np.ndarray) -> dict:
        """{key: Gauge} for checked (13380, 3) vertices; gauges act on these vertices as given."""
        lm = self.lm
        v, rot = self.align(vertices)
        x, y, z = v.T
        V = lm.vertices
        jm = self.joint_matrix @ v
        J = dict(zip(self.joint_names, jm))
        floor = int(np.argmin(z))
        top = int(np.argmax(z))
        crotch = int(lm.candidates["crotch"][np.argmin(z[lm.candidates["crotch"]])])
        buttock = int(lm.candidates["buttock"][np.argmax(y[lm.candidates["buttock"]])])
        occiput = int(lm.candidates["head_back"][np.argmax(y[lm.candidates["head_back"]])])
        g = {}

        def height(key, row):
            return Gauge(key, "height", sparse.vstack([row, _vertex_row(floor)]).tocsr())

        def both(key, make):
            left, right = make("L"), make("R")
            return Gauge(key, left.kind, sparse.csr_matrix((0, N_VERTICES)), parts=(left, right))

        g["stature"] = height("stature", _vertex_row(top))
        g["cervicale_height"] = height("cervicale_height", _vertex_row(V["cervicale"]))
        def side_height(key, name):
            return both(key, lambda s: height(key, _vertex_row(V[f"{name}.{s}"])))

        g["acromion_height"] = side_height("acromion_height", "acromion")
        g["chest_height"] = side_height("chest_height", "nipple")
        g["waist_height"] = height("waist_height", _vertex_row(V["omphalion"]))
        g["buttock_height"] = height("buttock_height", _vertex_row(buttock))
        g["crotch_height"] = height("crotch_height", _vertex_row(crotch))
        g["knee_height"] = side_height("knee_height", "patella")

        def side_distance(key, a, b):
            def make(s):
                rows = sparse.vstack([_vertex_row(V[f"{a}.{s}"]), _vertex_row(V[f"{b}.{s}"])]).tocsr()
                return Gauge(key, "distance", rows)

            return both(key, make)

        g["upper_arm_length"] = side_distance("upper_arm_length", "acromion", "radiale")
        g["forearm_length"] = side_distance("forearm_length", "radiale", "stylion")
        g["waist_back_length"] = self.back_length(v, V)

        # tilted head and neck planes: contain the left-right axis and two landmarks.
        # The neck is cut on the whole body: arm-labelled skin can be part of its loop.
        def tilted(key, front, back, mesh, mask, max_half_width=np.inf):
            pf, pb = v[front], v[back]
            n = np.cross(X_AXIS, pb - pf)
            n = n / np.linalg.norm(n) * np.sign(n[2])
            sec = self.section(v, n, pf, self.parts.get(mesh))
            sel = self.pick_by_label(sec, mask)
            # a very muscular trapezius joins the neck loop: the tape stays on the neck
            sel &= np.abs(sec.points(v, slice(None))[:, 0]) <= max_half_width * abs(pb[1] - pf[1])
            return self.hull_gauge(key, sec, sel, n, rot)

        g["head_girth"] = tilted("head_girth", V["forehead"], occiput, "head", self.mask["head"])
        g["neck_base_girth"] = tilted(
            "neck_base_girth", V["suprasternale"], V["cervicale"], "full", self.mask["neck"], NECK_HALF_WIDTH
        )

        def level(zz, mask):
            sec = self.section(v, Z_AXIS, np.array([0.0, 0.0, zz]), self.parts["torso"])
            return sec, self.pick_by_label(sec, mask)

        chest_z = 0.5 * (z[V["nipple.L"]] + z[V["nipple.R"]])
        # The chest is cut on the whole body: near the armpit the torso part's section
        # splits into a front and a back arc at arm-labelled skin, and one arc alone is
        # no chest loop.  Arm-labelled crossings are then dropped (an arm touching the
        # side never enters the tape).
        sec = self.section(v, Z_AXIS, np.array([0.0, 0.0, chest_z]))
        chest = sec, self.pick_by_label(sec, self.mask["chest"]) & self.mask["chest"][sec.edges].any(axis=1)
        waist = level(z[V["omphalion"]], self.mask["torso"])
        hip = level(z[buttock], self.mask["torso"])
        g["chest_girth"] = self.hull_gauge("chest_girth", *chest, Z_AXIS, rot)
        g["waist_girth"] = self.hull_gauge("waist_girth", *waist, Z_AXIS, rot)
        g["hip_girth"] = self.hull_gauge("hip_girth", *hip, Z_AXIS, rot)

        thigh_z = z[floor] + THIGH_LEVEL * (z[crotch] - z[floor])

        def thigh(s):
            sec = self.section(v, Z_AXIS, np.array([0.0, 0.0, thigh_z]), self.parts[f"leg.{s}"])
            return self.hull_gauge("thigh_girth", sec, self.pick_by_label(sec, self.mask[f"leg.{s}"]), Z_AXIS, rot)

        g["thigh_girth"] = both("thigh_girth", thigh)

        def limb(key, a, b, lo_hi, part, best):
            def make(s):
                mesh = self.parts[f"{part}.{s}"]
                sec, sel, axis = self.limb_sweep(v, J[f"{a}.{s}"], J[f"{b}.{s}"], lo_hi, mesh, best)
                return self.hull_gauge(key, sec, sel, axis, rot)

            return both(key, make)

        g["calf_girth"] = limb("calf_girth", "knee", "ankle", CALF_SWEEP, "shank", np.argmax)
        g["ankle_girth"] = limb("ankle_girth", "knee", "ankle", ANKLE_SWEEP, "shank", np.argmin)
        g["upper_arm_girth"] = limb("upper_arm_girth", "shoulder", "elbow", UPPER_ARM_SWEEP, "upperarm", np.argmax)
        g["forearm_girth"] = limb("forearm_girth", "elbow", "wrist", FOREARM_SWEEP, "forearm", np.argmax)

        def wrist(s):
            el, wr = J[f"elbow.{s}"], J[f"wrist.{s}"]
            axis = (wr - el) / np.linalg.norm(wr - el)
            p = v[V[f"stylion.{s}"]]
            centre = el + ((p - el) @ axis) * axis
            sec = self.section(v, axis, p, self.parts[f"forearm.{s}"])
            return self.hull_gauge("wrist_girth", sec, self.pick_nearest(sec, v, centre), axis, rot)

        g["wrist_girth"] = both("wrist_girth", wrist)

        x_in = X_AXIS @ rot
        acromia = sparse.vstack([_vertex_row(V["acromion.L"]), _vertex_row(V["acromion.R"])]).tocsr()
        g["shoulder_breadth"] = Gauge("shoulder_breadth", "breadth", acromia, axis=x_in)
        g["chest_breadth"] = Gauge("chest_breadth", "breadth", chest[0].rows(chest[1]), axis=x_in)
        g["waist_breadth"] = Gauge("waist_breadth", "breadth", waist[0].rows(waist[1]), axis=x_in)
        g["hip_breadth"] = self.hip_breadth(v, z[crotch], z[V["omphalion"]], z[top] - z[floor], x_in)
        return {k: g[k] for k in KEYS}

    def back_profile(self, v, V) -> sparse.csr_matrix:
        """Rows (m, 13380) of the back-midline profile, cervicale first, down to a point at waist level.

        v: the aligned body (13380, 3) metres.  The rows are barycentric points
        on template edges, so they apply to the body in any rigid frame.
        """
        c7, om = v[V["cervicale"]], v[V["omphalion"]]
        sec = self.section(v, X_AXIS, np.zeros(3), self.parts["neck"])
        p = sec.points(v, slice(None))
        y_mid = 0.5 * (c7[1] + om[1])
        back = (p[:, 1] > y_mid) & (p[:, 2] < c7[2]) & (p[:, 2] > om[2])
        below = (p[:, 1] > y_mid) & (p[:, 2] <= om[2])
        if back.sum() < 2 or not below.any():
            raise BodysizeError("the back midline between cervicale and waist was not found")
        # end point: interpolate on the profile across the waist level
        i_in = np.flatnonzero(back)[np.argmin(p[back, 2])]
        i_out = np.flatnonzero(below)[np.argmax(p[below, 2])]
        s = (p[i_in, 2] - om[2]) / (p[i_in, 2] - p[i_out, 2])
        end = (1 - s) * sec.rows([i_in]) + s * sec.rows([i_out])
        return sparse.vstack([_vertex_row(V["cervicale"]), sec.rows(back), end]).tocsr()

    def back_length(self, v, V) -> Gauge:
        """Cervicale down the back midline to the waist (omphalion) level, as a tape bridging hollows."""
        rows = self.back_profile(v, V)
        return Gauge("waist_back_length", "polyline", rows[back_tape((rows @ v)[:, 1:])])

    def hip_breadth(self, v, z_crotch, z_waist, stature, x_in) -> Gauge:
        """Maximum torso (incl. upper thighs) width between just above the crotch and the waist."""
        best = None
        for zz in np.linspace(z_crotch + 0.01 * stature, z_waist, N_SWEEP + 2):
            sec = self.section(v, Z_AXIS, np.array([0.0, 0.0, zz]), self.parts["torso"])
            sel = self.pick_by_label(sec, self.mask["torso"])
            px = sec.points(v, sel)[:, 0]
            width = px.max() - px.min()
            if best is None or width > best[0]:
                best = (width, sec, sel)
        return Gauge("hip_breadth", "breadth", best[1].rows(best[2]), axis=x_in)


@lru_cache(maxsize=1)
def _measurer() -> _Measurer:
    return _Measurer()


def locate(vertices) -> dict:
    """Per key (``keys.KEYS`` order) the :class:`Gauge` of this body; vertices (13380, 3) metres."""
    v = check_vertices(vertices, "body")
    return _measurer().locate(v)


def measure(vertices) -> dict[str, float]:
    """The 26 measurements in millimetres, ``keys.KEYS`` order; vertices (13380, 3) metres."""
    v = check_vertices(vertices, "body")
    return {k: g.evaluate(v) for k, g in _measurer().locate(v).items()}


def measure_with_contours(vertices) -> tuple[dict[str, float], dict[str, Contour]]:
    """(values mm, {key: Contour}) with contours in the input's own frame (metres)."""
    v = check_vertices(vertices, "body")
    gauges = _measurer().locate(v)
    values = {k: g.evaluate(v) for k, g in gauges.items()}
    contours = {k: Contour(k, g.closed, g.polylines(v)) for k, g in gauges.items()}
    return values, contours


def register_cli(sub) -> None:
    """``measure BODY [--json]``: print the 26 measurements of a body file (mm)."""
    p = sub.add_parser("measure", help="print the 26 body measurements (mm) of an OBJ/PLY body")
    p.add_argument("body", help="body mesh in the template topology (.obj or .ply, metres, Z up)")
    p.add_argument("--json", action="store_true", help="print one JSON object {key: mm}")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    from .keys import KIND
    from .meshio import read_mesh

    values = measure(read_mesh(args.body))
    if args.json:
        print(json.dumps({k: round(val, 1) for k, val in values.items()}))
    else:
        for k, val in values.items():
            print(f"{k:18s} {KIND[k]:8s} {val:8.1f} mm")
    sys.stdout.flush()
    return 0
