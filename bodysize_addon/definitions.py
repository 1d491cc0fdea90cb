"""The 26 measurement definitions (ANSUR II conventions), one small function each.

Each definition takes a :class:`Body` (one body aligned to the template, with
its landmarks, joint centres and sections) and returns the
:class:`.gauges.Gauge` of its measurement.  Levels defined by a maximum or
minimum (hip, calf, ankle, forearm, biceps, hip breadth) are found here by a
sweep.  The written definitions, with pictures, are in ``docs/measurements.md``.
:class:`Measurer` holds what is computed once per template (body-part meshes,
joint matrix); :func:`locate` is the entry point (via :func:`.measure.locate`).
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np
from scipy import sparse

from .errors import BodysizeError
from .gauges import Gauge, Plane, both_sides, vertex_row, vertex_rows
from .geometry import (
    X_AXIS,
    Z_AXIS,
    Mesh,
    Section,
    align_about_z,
    back_tape,
    cross3,
    cut_polygon,
    hull_perimeters,
    loop_order,
    nearest_loops,
    plane_basis,
    plane_sections,
    section,
    sections,
)
from .keys import KEYS
from .landmarks import load_landmarks
from .template import load_template

# Sweep ranges: fraction along the limb axis between the two joint centres.
UPPER_ARM_SWEEP = (0.40, 0.65)  # shoulder -> elbow, maximum (biceps)
FOREARM_SWEEP = (0.12, 0.50)  # elbow -> wrist, maximum
CALF_SWEEP = (0.20, 0.60)  # knee -> ankle, maximum (below the knee bulge)
ANKLE_SWEEP = (0.60, 0.90)  # knee -> ankle, minimum above the malleoli
THIGH_LEVEL = 0.97  # thigh girth level as a fraction of crotch height (just below the gluteal fold)
N_SWEEP = 5  # + one parabolic refinement: within 0.5 mm of a 25-level sweep on the test bodies
# the swept girths: key -> (joint a, joint b, range along a->b, body part, np.argmax / np.argmin)
LIMB_SWEEPS = {
    "calf_girth": ("knee", "ankle", CALF_SWEEP, "shank", np.argmax),
    "ankle_girth": ("knee", "ankle", ANKLE_SWEEP, "shank", np.argmin),
    "upper_arm_girth": ("shoulder", "elbow", UPPER_ARM_SWEEP, "upperarm", np.argmax),
    "forearm_girth": ("elbow", "wrist", FOREARM_SWEEP, "forearm", np.argmax),
}
# the neck loop farther from the midline than this times the neck depth (cervicale to
# suprasternale, front-back) is trapezius, not neck: the loop is cut there.  0.70 with the cut
# reads the fitted ANSUR II people's necks as 0.75 with the dropped points did (mean -0.4 mm men,
# -1.0 mm women; every 3rd fitted person of build/population_mix_*.npz), so the fits still hold
NECK_HALF_WIDTH = 0.70
# ... and farther than this times the neck depth in front of suprasternale or behind
# cervicale are chest or back (training bodies reach 0.06 behind, 0.015 in front but one)
NECK_DEPTH_MARGIN = 0.1
SIDES = ("L", "R")


class Measurer:
    """Per-template precomputed data (built once, see :func:`get_measurer`)."""

    def __init__(self):
        t = load_template()
        self.template = t
        self.lm = load_landmarks()
        self.labels = self.lm.labels
        self.ref_xy = t.vertices[:, :2] - t.vertices[:, :2].mean(axis=0)
        self.ref_centre = t.vertices[:, :2].mean(axis=0)
        self.full = Mesh(t.edges, t.quads)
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

        self.parts = {
            "torso": Mesh(t.edges, t.quads, part("torso", "leg.L", "leg.R")),
            "neck": Mesh(t.edges, t.quads, part("torso", "head")),
            "head": Mesh(t.edges, t.quads, part("head")),
        }
        for s in "LR":
            self.parts[f"leg.{s}"] = Mesh(t.edges, t.quads, part(f"leg.{s}"))
            self.parts[f"arm.{s}"] = Mesh(t.edges, t.quads, part(f"arm.{s}"))
            for seg, limb, a, b in (
                ("upperarm", "arm", "shoulder", "elbow"),
                ("forearm", "arm", "elbow", "wrist"),
                ("shank", "leg", "knee", "ankle"),
            ):
                self.parts[f"{seg}.{s}"] = Mesh(t.edges, t.quads, segment(f"{limb}.{s}", f"{a}.{s}", f"{b}.{s}"))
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

    def align(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Move ``v`` onto the template about Z (rotation, or mirror and rotation: :func:`.geometry.align_about_z`).

        Returns (aligned (n,3), orthogonal (3,3) rot)."""
        return align_about_z(v, self.ref_xy, self.ref_centre)

    def occiput(self, aligned: np.ndarray) -> int:
        """Vertex id of the opisthocranion on aligned vertices (n, 3): the most posterior head-back candidate."""
        c = self.lm.candidates["head_back"]
        return int(c[np.argmax(aligned[c, 1])])

    def section(self, v, normal, point, mesh: Mesh | None = None) -> Section:
        """Plane section of ``mesh`` (default: whole body) split into connected loops."""
        return section(v, normal, point, mesh or self.full)

    def locate(self, vertices: np.ndarray) -> dict:
        """{key: Gauge} in ``KEYS`` order for checked (13380, 3) vertices; gauges act on these vertices as given."""
        body = Body(self, vertices)
        return {k: DEFINITIONS[k](body) for k in KEYS}

    def back_profile(self, v, V, sec: Section | None = None) -> sparse.csr_matrix:
        """Rows (m, 13380) of the back-midline profile, cervicale first, down to a point at waist level.

        v: the aligned body (13380, 3) metres; V: landmark vertices; sec: the
        midline section :meth:`midline` of v, if already cut.  The rows are
        barycentric points on template edges, so they apply to the body in any
        rigid frame.
        """
        rows, ends, s = self.back_profile_parts(v, V, sec)
        return sparse.vstack([rows, (1 - s) * ends[0] + s * ends[1]]).tocsr()

    def midline(self) -> tuple[np.ndarray, np.ndarray, Mesh]:
        """(normal, point, mesh) of the back profile's section: the plane x = 0 of the neck part."""
        return X_AXIS, np.zeros(3), self.parts["neck"]

    def back_profile_parts(
        self, v, V, sec: Section | None = None
    ) -> tuple[sparse.csr_matrix, sparse.csr_matrix, float]:
        """(rows (m, 13380): cervicale and the profile above the waist level, rows (2, 13380): the
        profile points just above and just below it, s): :meth:`back_profile` before its end point
        (1 - s) * above + s * below is fixed, for a gauge whose end follows the waist level."""
        c7, om = v[V["cervicale"]], v[V["omphalion"]]
        sec = self.section(v, *self.midline()) if sec is None else sec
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
        return sparse.vstack([vertex_row(V["cervicale"]), sec.rows(back)]).tocsr(), sec.rows([i_in, i_out]), float(s)


@lru_cache(maxsize=1)
def get_measurer() -> Measurer:
    """The :class:`Measurer` of the bundled template (built on first use)."""
    return Measurer()


class Body:
    """One body as the definitions see it: aligned to the template, with its landmarks located.

    v: aligned (13380, 3) metres; rot: (3, 3) rotation from the input frame
    (gauges are mapped back to the input frame with it); V: landmark vertex
    ids; J: joint centres {name: (3,)}; floor/top/crotch/buttock/occiput:
    vertex ids of the landmarks located as extremes on this body.
    """

    def __init__(self, ms: Measurer, vertices: np.ndarray):
        lm = ms.lm
        self.ms = ms
        self.v, self.rot = ms.align(vertices)
        _, y, z = self.v.T
        self.z = z
        self.V = lm.vertices
        self.J = dict(zip(ms.joint_names, ms.joint_matrix @ self.v))
        self.floor = int(np.argmin(z))
        self.top = int(np.argmax(z))
        self.crotch = int(lm.candidates["crotch"][np.argmin(z[lm.candidates["crotch"]])])
        self.buttock = int(lm.candidates["buttock"][np.argmax(y[lm.candidates["buttock"]])])
        self.occiput = ms.occiput(self.v)
        self.x_in = X_AXIS @ self.rot  # the template's left-right axis in the input frame

    # -- building blocks ----------------------------------------------------------------
    def height(self, key: str, vertex: int) -> Gauge:
        """Height of a vertex above the floor (the lowest vertex)."""
        return Gauge(key, "height", vertex_rows([vertex, self.floor]))

    def side_height(self, key: str, name: str) -> Gauge:
        """Mean height of the landmarks ``name.L`` and ``name.R``."""
        return both_sides(key, *(self.height(key, self.V[f"{name}.{s}"]) for s in SIDES))

    def side_distance(self, key: str, a: str, b: str) -> Gauge:
        """Mean straight distance between landmarks ``a.S`` and ``b.S`` over both sides."""

        def one(s):
            rows = vertex_rows([self.V[f"{a}.{s}"], self.V[f"{b}.{s}"]])
            return Gauge(key, "distance", rows)

        return both_sides(key, one("L"), one("R"))

    def girth(self, key: str, sec: Section, sel: np.ndarray, normal: np.ndarray, plane: Plane | None = None) -> Gauge:
        """Girth gauge of the selected section points; ``normal`` (aligned frame) mapped to the input frame.

        plane: the section's :class:`.gauges.Plane` (for refinement), or None."""
        return Gauge(key, "hull", sec.rows(sel), normal=normal @ self.rot, plane=plane)

    def level_plane(self, sec: Section, sel: np.ndarray, anchor: tuple) -> Plane:
        """The :class:`.gauges.Plane` of a horizontal section whose level is the height of ``anchor``
        ((vertex ids), (weights)): a landmark, or a level between landmarks."""
        ids, w = anchor
        return Plane(sec.edges[sel], (np.asarray(ids, np.int64), np.asarray(w, np.float64)), normal=Z_AXIS @ self.rot)

    def level(self, zz: float, mask: np.ndarray) -> tuple[Section, np.ndarray]:
        """Horizontal torso section at height ``zz`` (aligned frame), the loop most on ``mask``."""
        return self.levels([zz], mask)[0]

    def levels(self, zs, mask: np.ndarray) -> list[tuple[Section, np.ndarray]]:
        """:meth:`level` at each height of ``zs``, cut together (:func:`.geometry.sections`)."""
        secs = sections(self.v, Z_AXIS, np.asarray(zs, dtype=np.float64), self.ms.parts["torso"])
        return [(sec, sec.pick_by_label(mask)) for sec in secs]

    def tilted(self, key, mask, max_half_width=None, depth_margin=None) -> Gauge:
        """Girth ``key`` in the plane that contains the left-right axis and two landmark vertices
        (:meth:`tilted_spec`), on the loop most on ``mask``.

        max_half_width: cut the loop at this times the front-back distance of the
        landmarks (their depth) on either side of the midline (the crossings join
        the tape); depth_margin: then keep only the points within this times the
        depth in front of ``front`` and behind ``back``.  None: no clip.
        """
        v = self.v
        front, back, mesh = self.tilted_spec(key)
        pf, pb = v[front], v[back]
        n = self.tilted_plane(front, back)[0]
        cut_mesh = self.ms.parts.get(mesh) or self.ms.full
        sec = self.plane_cuts[key]
        sel = sec.pick_by_label(mask)
        axis = X_AXIS @ self.rot
        anchor = (np.array([front]), np.array([1.0]))
        if max_half_width is None and depth_margin is None:
            return self.girth(key, sec, sel, n, Plane(sec.edges[sel], anchor, toward=int(back), axis=axis))
        # the loop in order, its points as combinations of the section's (coefficient rows)
        idx = loop_order(sec, sel, cut_mesh)
        p, c = sec.points(v, idx), np.eye(len(idx))
        depth = abs(pb[1] - pf[1])
        if max_half_width is not None:
            # a very muscular trapezius joins the neck loop: the tape stays on the neck.  The loop
            # is cut at the two lines, not its points beyond them dropped: a point crossing a line
            # then moves the tape continuously (dropped points flipped a muscular man's neck by
            # 10-30 mm from one refinement round to the next, and refinement could not settle)
            w = max_half_width * depth
            p, c = cut_polygon(p, c, X_AXIS, w)
            p, c = cut_polygon(p, c, -X_AXIS, w)
        keep = slice(None)
        if depth_margin is not None:
            # a chest rising above the plane in front of the notch carries the loop onto the
            # chest (a held-out ANSUR man's neck measured 349 mm long): the tape stays on the neck.
            # Here the points are dropped: a cut would add the loop's crossings on the chest,
            # far out to the sides (the template with its upper chest 6 cm forward: 386 mm, not 335)
            lo, hi = min(pf[1], pb[1]) - depth_margin * depth, max(pf[1], pb[1]) + depth_margin * depth
            keep = (p[:, 1] >= lo) & (p[:, 1] <= hi)
            c = c[keep]
        cut = None
        rows = np.flatnonzero((c != 0).sum(axis=1) == 2) if max_half_width is not None else []
        if len(rows):
            # the cut points (two crossings each), for refinement to cut the loop anew
            ij = np.array([np.flatnonzero(c[r]) for r in rows], dtype=np.int64)
            side = np.sign(p[keep][rows, 0])
            y_in = np.array([0.0, 1.0, 0.0]) @ self.rot
            cut = (rows, ij[:, 0], ij[:, 1], side, max_half_width, y_in, float(pf[0]))
        plane = Plane(sec.edges[idx], anchor, toward=int(back), axis=axis, combine=c, cut=cut)
        return Gauge(key, "hull", sec.combined_rows(idx, c), normal=n @ self.rot, plane=plane)

    def tilted_spec(self, key: str) -> tuple[int, int, str]:
        """(front vertex, back vertex, part name, "full" for the whole body) of the tilted girth ``key``."""
        V = self.V
        return {
            "head_girth": (V["forehead"], self.occiput, "head"),
            # cut on the whole body: arm-labelled skin can be on its loop
            "neck_base_girth": (V["suprasternale"], V["cervicale"], "full"),
        }[key]

    def tilted_plane(self, front: int, back: int) -> tuple[np.ndarray, np.ndarray]:
        """(unit normal pointing up, point): the plane containing the left-right axis and the
        vertices ``front`` and ``back``."""
        pf, pb = self.v[front], self.v[back]
        n = cross3(X_AXIS, pb - pf)
        return n / np.linalg.norm(n) * np.sign(n[2]), pf

    def wrist_plane(self, s: str) -> tuple[np.ndarray, np.ndarray]:
        """(unit elbow -> wrist axis, stylion) of side ``s``: the wrist girth's plane."""
        el, wr = self.J[f"elbow.{s}"], self.J[f"wrist.{s}"]
        return (wr - el) / np.linalg.norm(wr - el), self.v[self.V[f"stylion.{s}"]]

    @cached_property
    def plane_cuts(self) -> dict:
        """{name: Section}: the sections of the definitions with a plane of their own, cut together
        (:func:`.geometry.plane_sections`; each is the section its plane alone gives).

        "head_girth", "neck_base_girth" (:meth:`tilted`), "back" (:meth:`Measurer.midline`),
        "wrist.L", "wrist.R"; five calls were a tenth of measuring a body."""
        ms = self.ms
        planes = {}
        for key in ("head_girth", "neck_base_girth"):
            front, back, mesh = self.tilted_spec(key)
            planes[key] = (*self.tilted_plane(front, back), ms.parts.get(mesh) or ms.full)
        planes.update(
            {
                "back": ms.midline(),
                **{f"wrist.{s}": (*self.wrist_plane(s), ms.parts[f"forearm.{s}"]) for s in SIDES},
            }
        )
        cut = plane_sections(self.v, [(n, np.array([float(p @ n)]), mesh) for n, p, mesh in planes.values()])
        return {name: secs[0] for name, secs in zip(planes, cut)}

    def limb_planes(self, limbs) -> list[list[tuple[Section, np.ndarray, np.ndarray]]]:
        """Sections perpendicular to limb axes, all cut in one pass (:func:`.geometry.plane_sections`).

        limbs: (a (3,), b (3,), fractions ts along a->b, mesh) each.  Returns per limb one
        (section, loop nearest the axis, unit axis) for each fraction."""
        v = self.v
        groups, frames = [], []
        for a, b, ts, mesh in limbs:
            axis = (b - a) / np.linalg.norm(b - a)
            centres = [a + t * (b - a) for t in ts]
            groups.append((axis, np.array([float(c @ axis) for c in centres]), mesh))
            frames.append((axis, centres))
        cut = plane_sections(v, groups)
        sels = iter(nearest_loops(v, [s for secs in cut for s in secs], [c for _, cs in frames for c in cs]))
        return [[(sec, next(sels), axis) for sec in secs] for secs, (axis, _) in zip(cut, frames)]

    @cached_property
    def limb_sweeps(self) -> dict:
        """{(key, side): (section, loop, unit axis)}: the extreme girth of each :data:`LIMB_SWEEPS` limb.

        Per limb the girth perpendicular to its axis at ``N_SWEEP`` fractions of the range, then at
        the top of the parabola through the best level and its neighbours when that is better
        still.  Both passes cut every limb together (per-call overhead was most of a section's
        cost, and these are 24 of a body's 26 sections)."""
        v = self.v

        def girths(planes):
            # every loop's tape at once (:func:`.geometry.hull_perimeters`): 48 Qhull calls were
            # a fifth of a body's measuring
            return hull_perimeters([sec.points(v, sel) @ plane_basis(axis).T for sec, sel, axis in planes]).tolist()

        limbs, specs = [], []
        for key, (ja, jb, lo_hi, part, best) in LIMB_SWEEPS.items():
            ts = np.linspace(*lo_hi, N_SWEEP)
            for s in SIDES:
                limbs.append((self.J[f"{ja}.{s}"], self.J[f"{jb}.{s}"], ts, self.ms.parts[f"{part}.{s}"]))
                specs.append((key, s, ts, best))
        out, again, tops = {}, [], []
        swept = self.limb_planes(limbs)
        flat = iter(girths([pl for planes in swept for pl in planes]))
        for (key, s, ts, best), (a, b, _, mesh), planes in zip(specs, limbs, swept):
            vals = [next(flat) for _ in planes]
            i = int(best(vals))
            out[key, s] = planes[i]
            if 0 < i < len(ts) - 1:
                # parabola through the best level and its neighbours
                f0, f1, f2 = vals[i - 1], vals[i], vals[i + 1]
                den = f0 - 2 * f1 + f2
                if den != 0:
                    tt = ts[i] + 0.5 * (f0 - f2) / den * (ts[1] - ts[0])
                    again.append((a, b, [tt], mesh))
                    tops.append((key, s, vals[i], best))
        if again:
            planes = [p[0] for p in self.limb_planes(again)]
            for (key, s, val, best), plane, top in zip(tops, planes, girths(planes)):
                if best([val, top]) == 1:
                    out[key, s] = plane
        return out

    def limb_girth(self, key) -> Gauge:
        """Mean over both sides of the swept extreme girth ``key`` (:attr:`limb_sweeps`)."""

        def one(s):
            sec, sel, axis = self.limb_sweeps[key, s]
            return self.girth(key, sec, sel, axis)

        return both_sides(key, one("L"), one("R"))

    # -- the horizontal sections, all cut in one pass ------------------------------------
    @cached_property
    def level_cuts(self) -> dict:
        """{name: [Section]}: every horizontal section of the definitions, cut together
        (:func:`.geometry.plane_sections`; each is the section its plane alone gives).

        "chest" (whole body), "torso" (the torso part at the waist, hip and ``hip_sweep``
        levels, in that order), "thigh.L" / "thigh.R" (the leg parts).  Their levels are
        landmark heights, all known once the body is aligned."""
        z, V = self.z, self.V
        ms = self.ms
        torso = np.r_[z[V["omphalion"]], z[self.buttock], self.hip_sweep]
        thigh = np.array([z[self.floor] + THIGH_LEVEL * (z[self.crotch] - z[self.floor])])
        groups = {
            "chest": (Z_AXIS, np.array([0.5 * (z[V["nipple.L"]] + z[V["nipple.R"]])]), ms.full),
            "torso": (Z_AXIS, torso, ms.parts["torso"]),
            **{f"thigh.{s}": (Z_AXIS, thigh, ms.parts[f"leg.{s}"]) for s in SIDES},
        }
        return dict(zip(groups, plane_sections(self.v, list(groups.values()))))

    @cached_property
    def hip_sweep(self) -> np.ndarray:
        """(N_SWEEP + 2,) heights (aligned frame, metres) of the hip breadth's sweep: from 1 % of the
        stature above the crotch up to the hip-girth level."""
        z = self.z
        low = z[self.crotch] + 0.01 * (z[self.top] - z[self.floor])
        return np.linspace(low, max(z[self.buttock], low), N_SWEEP + 2)

    # -- sections shared by a girth and a breadth ---------------------------------------
    @cached_property
    def chest(self) -> tuple[Section, np.ndarray]:
        # Cut on the whole body, not the torso part: near the armpit the torso part's section
        # splits into a front and a back arc at arm-labelled skin, and one arc alone is no chest
        # loop (its hull bridges the back with a chord: 150 mm short on a muscular fitted man).
        # Arm crossings are then dropped, so an arm touching the side never enters the tape.
        m = self.ms.mask["chest"]
        sec = self.level_cuts["chest"][0]
        return sec, sec.pick_by_label(m) & m[sec.edges].any(axis=1)

    @cached_property
    def waist(self) -> tuple[Section, np.ndarray]:
        sec = self.level_cuts["torso"][0]
        return sec, sec.pick_by_label(self.ms.mask["torso"])

    # each level section's Plane, through the landmarks whose height is its level (shared by a
    # girth and the breadth taken on the same section)
    @cached_property
    def chest_plane(self) -> Plane:
        return self.level_plane(*self.chest, ((self.V["nipple.L"], self.V["nipple.R"]), (0.5, 0.5)))

    @cached_property
    def waist_plane(self) -> Plane:
        return self.level_plane(*self.waist, ((self.V["omphalion"],), (1.0,)))

    @cached_property
    def hip_plane(self) -> Plane:
        return self.level_plane(*self.hip, ((self.buttock,), (1.0,)))

    @cached_property
    def hip(self) -> tuple[Section, np.ndarray]:
        # Every loop of the torso part at that level, not the one most on the torso: at or below
        # the crotch (1.9 % of ANSUR II men have their buttock height below their crotch height) the
        # level cuts the thighs apart, and a tape there goes round both (one thigh alone read a
        # feedback body of a held-out man 348 mm short).  Above the crotch it is one loop anyway.
        sec = self.level_cuts["torso"][1]
        if sec.n_comp == 0:
            raise BodysizeError("a measurement plane misses the body")  # as the loop pick would
        return sec, np.ones(len(sec.t), dtype=bool)


# -- heights -----------------------------------------------------------------------------


def stature(b: Body) -> Gauge:
    """Crown (highest vertex) above the floor."""
    return b.height("stature", b.top)


def cervicale_height(b: Body) -> Gauge:
    return b.height("cervicale_height", b.V["cervicale"])


def acromion_height(b: Body) -> Gauge:
    return b.side_height("acromion_height", "acromion")


def chest_height(b: Body) -> Gauge:
    """Nipple height, both sides."""
    return b.side_height("chest_height", "nipple")


def waist_height(b: Body) -> Gauge:
    """Omphalion (navel) height."""
    return b.height("waist_height", b.V["omphalion"])


def buttock_height(b: Body) -> Gauge:
    """Height of the most posterior buttock point."""
    return b.height("buttock_height", b.buttock)


def crotch_height(b: Body) -> Gauge:
    return b.height("crotch_height", b.crotch)


def knee_height(b: Body) -> Gauge:
    """Mid-patella height, both sides."""
    return b.side_height("knee_height", "patella")


# -- lengths -----------------------------------------------------------------------------


def upper_arm_length(b: Body) -> Gauge:
    """Acromion to radiale, straight."""
    return b.side_distance("upper_arm_length", "acromion", "radiale")


def forearm_length(b: Body) -> Gauge:
    """Radiale to stylion, straight."""
    return b.side_distance("forearm_length", "radiale", "stylion")


def waist_back_length(b: Body) -> Gauge:
    """Cervicale down the back midline to the waist (omphalion) level, as a tape bridging hollows."""
    rows = b.ms.back_profile(b.v, b.V, b.plane_cuts["back"])
    return Gauge("waist_back_length", "polyline", rows[back_tape((rows @ b.v)[:, 1:])])


# -- girths ------------------------------------------------------------------------------


def head_girth(b: Body) -> Gauge:
    """Over the forehead and the most posterior point of the head (opisthocranion)."""
    return b.tilted("head_girth", b.ms.mask["head"])


def neck_base_girth(b: Body) -> Gauge:
    """Over suprasternale and cervicale; cut on the whole body (arm-labelled skin can be on its loop)."""
    return b.tilted("neck_base_girth", b.ms.mask["neck"], NECK_HALF_WIDTH, NECK_DEPTH_MARGIN)


def chest_girth(b: Body) -> Gauge:
    """Horizontal at nipple level."""
    return b.girth("chest_girth", *b.chest, Z_AXIS, b.chest_plane)


def waist_girth(b: Body) -> Gauge:
    """Horizontal at omphalion level."""
    return b.girth("waist_girth", *b.waist, Z_AXIS, b.waist_plane)


def hip_girth(b: Body) -> Gauge:
    """Horizontal at the level of the most posterior buttock point."""
    return b.girth("hip_girth", *b.hip, Z_AXIS, b.hip_plane)


def thigh_girth(b: Body) -> Gauge:
    """Horizontal just below the gluteal fold (``THIGH_LEVEL`` of crotch height), both legs."""
    anchor = (b.floor, b.crotch), (1.0 - THIGH_LEVEL, THIGH_LEVEL)

    def one(s):
        sec = b.level_cuts[f"thigh.{s}"][0]
        sel = sec.pick_by_label(b.ms.mask[f"leg.{s}"])
        return b.girth("thigh_girth", sec, sel, Z_AXIS, b.level_plane(sec, sel, anchor))

    return both_sides("thigh_girth", one("L"), one("R"))


def calf_girth(b: Body) -> Gauge:
    """Maximum perpendicular to the shank below the knee bulge."""
    return b.limb_girth("calf_girth")


def ankle_girth(b: Body) -> Gauge:
    """Minimum perpendicular to the shank above the malleoli."""
    return b.limb_girth("ankle_girth")


def upper_arm_girth(b: Body) -> Gauge:
    """Maximum perpendicular to the upper arm (biceps)."""
    return b.limb_girth("upper_arm_girth")


def forearm_girth(b: Body) -> Gauge:
    """Maximum perpendicular to the forearm."""
    return b.limb_girth("forearm_girth")


def wrist_girth(b: Body) -> Gauge:
    """Perpendicular to the forearm through the stylion."""

    def one(s):
        el = b.J[f"elbow.{s}"]
        axis, p = b.wrist_plane(s)
        centre = el + ((p - el) @ axis) * axis
        sec = b.plane_cuts[f"wrist.{s}"]
        return b.girth("wrist_girth", sec, sec.pick_nearest(b.v, centre), axis)

    return both_sides("wrist_girth", one("L"), one("R"))


# -- breadths ----------------------------------------------------------------------------


def shoulder_breadth(b: Body) -> Gauge:
    """Between the two acromia, along the left-right axis."""
    acromia = vertex_rows([b.V["acromion.L"], b.V["acromion.R"]])
    return Gauge("shoulder_breadth", "breadth", acromia, axis=b.x_in)


def chest_breadth(b: Body) -> Gauge:
    """Width of the chest-girth section."""
    sec, sel = b.chest
    return Gauge("chest_breadth", "breadth", sec.rows(sel), axis=b.x_in, plane=b.chest_plane)


def waist_breadth(b: Body) -> Gauge:
    """Width of the waist-girth section."""
    sec, sel = b.waist
    return Gauge("waist_breadth", "breadth", sec.rows(sel), axis=b.x_in, plane=b.waist_plane)


def hip_breadth(b: Body) -> Gauge:
    """Maximum torso (incl. upper thighs) width between just above the crotch and the hip-girth level.

    Not up to the waist: 15 % of ANSUR II men have a waist breadth above their hip
    breadth, which a sweep reaching the waist level could never measure.
    """
    z = b.z
    low = b.hip_sweep[0]
    best = None
    mask = b.ms.mask["torso"]
    for i, sec in enumerate(b.level_cuts["torso"][2:]):
        sel = sec.pick_by_label(mask)
        px = sec.points(b.v, sel)[:, 0]
        width = px.max() - px.min()
        if best is None or width > best[0]:
            best = (width, sec, sel, i)
    _, sec, sel, i = best
    # the level as vertex heights: low = crotch + 0.01 (top - floor), up a share f towards the buttock
    f = i / (N_SWEEP + 1) if z[b.buttock] > low else 0.0
    anchor = (b.crotch, b.top, b.floor, b.buttock), ((1 - f), 0.01 * (1 - f), -0.01 * (1 - f), f)
    return Gauge("hip_breadth", "breadth", sec.rows(sel), axis=b.x_in, plane=b.level_plane(sec, sel, anchor))


DEFINITIONS = {k: globals()[k] for k in KEYS}
