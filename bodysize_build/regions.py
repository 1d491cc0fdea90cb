"""Rebuild ``assets/regions.npz``: cut the template into the 16 regions (``regions --build``).

Limb cuts are planes perpendicular to the limb axis through MakeHuman's joint
centres (read from the ``anny`` data, :mod:`.makehuman`); trunk cuts are
horizontal or tilted planes.  Every cut is widened into an overlap band of
``BAND_RINGS`` edge rings on each side with smoothstep weights.  The run-time
reader is :func:`bodysize_addon.regions.load_regions`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from bodysize_addon.assets import REGIONS_FILE
from bodysize_addon.errors import BodysizeError
from bodysize_addon.regions import (
    ADJACENT,
    BAND_RINGS,
    INDEX,
    MIRROR_REGION,
    N_REGIONS,
    REGION_NAMES,
)
from bodysize_addon.template import Template, load_template

from . import makehuman as mh

# Depth of the armpit below the shoulder joint, in upper-arm lengths (measured
# on the template: the arm and torso part 7-8 cm below the joint).
ARMPIT_DROP = 0.33

# Forward tilt of the neck-base cut from the neck axis: the base-of-neck girth
# runs over the cervicale at the back and the jugular notch in front, lower.
NECK_TILT_DEG = 20.0

_ADJ = np.zeros((N_REGIONS, N_REGIONS), dtype=bool)
for _a, _b in ADJACENT:
    _ADJ[INDEX[_a], INDEX[_b]] = _ADJ[INDEX[_b], INDEX[_a]] = True


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _joints() -> dict[str, np.ndarray]:
    """Joint centres {name without 'joint-': (3,) metres} from MakeHuman's joint cubes."""
    verts = mh.read_base_obj()["vertices"]
    return {
        name[len("joint-") :]: verts[idx].mean(axis=0)
        for name, idx in mh.read_vertex_groups().items()
        if name.startswith("joint-") and len(idx)
    }


def _armpit(v: np.ndarray, shoulder: np.ndarray, upper_arm_length: float) -> np.ndarray:
    """The left armpit: the template vertex nearest to the point ``ARMPIT_DROP`` upper-arm
    lengths straight below the shoulder joint (the top of the gap between arm and
    torso on this A-pose template).  (3,) metres."""
    target = shoulder - np.array([0.0, 0.0, ARMPIT_DROP * upper_arm_length])
    cand = np.flatnonzero(v[:, 0] > 0)
    return v[cand[np.argmin(np.linalg.norm(v[cand] - target, axis=1))]]


def _side(v: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(n,) bool: vertices on the side of the plane the normal points to."""
    return (v - point) @ normal > 0


def _left_labels(t: Template, j: dict) -> tuple[np.ndarray, dict]:
    """Raw core labels from the cut planes, using the body's left (+X) geometry for
    every vertex with x >= 0.  Returns (labels (n,) int, -1 for x < 0; cut parameters)."""
    v = t.vertices
    left = v[:, 0] >= 0
    lab = np.full(len(v), -1, dtype=np.int64)

    shoulder, elbow, wrist = j["l-shoulder"], j["l-elbow"], j["l-hand"]
    hip, knee, ankle = j["l-upper-leg"], j["l-knee"], j["l-ankle"]
    upper_axis, fore_axis = _unit(elbow - shoulder), _unit(wrist - elbow)
    thigh_axis, shank_axis = _unit(knee - hip), _unit(ankle - knee)

    # Armscye: a wedge around the arm.  The underarm plane bisects the arm's
    # direction and straight down, so the torso side below the armpit stays torso;
    # the shoulder plane bisects +X and the arm, so it rises outward over the shoulder.
    down = _unit(upper_axis + np.array([0.0, 0.0, -1.0]))
    pit = _armpit(v, shoulder, float(np.linalg.norm(elbow - shoulder)))
    under_n = _unit(np.cross(np.array([0.0, 1.0, 0.0]), down))  # outward-up, normal to the bisector
    if under_n[0] < 0:
        under_n = -under_n
    shoulder_n = _unit(np.array([1.0, 0.0, 0.0]) + upper_axis)
    arm = left & _side(v, pit, under_n) & _side(v, pit, shoulder_n)

    # Legs: plane through the crotch perpendicular to the thigh axis.
    mid = np.flatnonzero(t.mirror == np.arange(len(v)))
    below_hip = mid[v[mid, 2] < hip[2]]
    crotch = v[below_hip[np.argmin(v[below_hip, 2])]]
    leg = left & ~arm & (v[:, 0] > 0) & _side(v, crotch, thigh_axis)

    elbow_n = _unit(upper_axis + fore_axis)
    knee_n = _unit(thigh_axis + shank_axis)
    lab[arm] = INDEX["upper_arm.L"]
    lab[arm & _side(v, elbow, elbow_n)] = INDEX["forearm.L"]
    lab[arm & _side(v, elbow, elbow_n) & _side(v, wrist, fore_axis)] = INDEX["hand.L"]
    lab[leg] = INDEX["thigh.L"]
    lab[leg & _side(v, knee, knee_n)] = INDEX["shank.L"]
    lab[leg & _side(v, knee, knee_n) & _side(v, ankle, shank_axis)] = INDEX["foot.L"]

    # Trunk: neck base (tilted forward), under the chest, waist (navel level).
    torso = left & ~arm & ~leg
    neck_axis = _unit(j["head"] - j["neck"])
    tilt = np.radians(NECK_TILT_DEG)
    neck_n = _unit(np.cos(tilt) * neck_axis + np.sin(tilt) * np.array([0.0, -1.0, 0.0]))
    up = np.array([0.0, 0.0, 1.0])
    under_chest, waist = j["spine-2"], j["spine-3"]
    lab[torso] = INDEX["pelvis"]
    lab[torso & _side(v, waist, up)] = INDEX["abdomen"]
    lab[torso & _side(v, under_chest, up)] = INDEX["chest"]
    lab[torso & _side(v, j["neck"], neck_n)] = INDEX["head_neck"]

    cuts = {"armpit": pit, "crotch": crotch, "shoulder_normal": shoulder_n, "underarm_normal": under_n}
    return lab, cuts


def _mirror_labels(lab: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Fill the right half (-1 entries) with the mirror image of the left half."""
    out = lab.copy()
    right = out < 0
    out[right] = MIRROR_REGION[lab[mirror[right]]]
    return out


def _make_connected(lab: np.ndarray, adj: sparse.csr_matrix) -> np.ndarray:
    """Give every stray piece of a region (not its largest component) to the region
    it borders most, until every region is one connected piece."""
    lab = lab.copy()
    coo = adj.tocoo()
    for _ in range(20):
        changed = False
        for r in range(N_REGIONS):
            idx = np.flatnonzero(lab == r)
            if len(idx) == 0:
                raise BodysizeError(f"region {REGION_NAMES[r]} is empty")
            n_comp, comp = csgraph.connected_components(adj[idx][:, idx], directed=False)
            if n_comp == 1:
                continue
            keep = np.argmax(np.bincount(comp))
            stray = np.zeros(len(lab), dtype=bool)
            stray[idx[comp != keep]] = True
            # Vote of the labels across the stray pieces' borders.
            edge = stray[coo.row] & ~stray[coo.col]
            votes = np.bincount(lab[coo.col[edge]], minlength=N_REGIONS)
            lab[stray] = np.argmax(votes)
            changed = True
        if not changed:
            break
    return lab


def _ring_distances(lab: np.ndarray, adj: sparse.csr_matrix, rings: int) -> np.ndarray:
    """(n, 16) int: edge-ring distance from each vertex to each region's core,
    capped at ``rings + 1`` (meaning "farther")."""
    n = len(lab)
    dist = np.full((n, N_REGIONS), rings + 1, dtype=np.int64)
    reached = np.zeros((n, N_REGIONS), dtype=bool)
    reached[np.arange(n), lab] = True
    dist[reached] = 0
    for step in range(1, rings + 1):
        grown = (adj @ reached.astype(np.float64)) > 0
        new = grown & ~reached
        dist[new] = step
        reached |= grown
    return dist


def _bands(lab: np.ndarray, dist: np.ndarray, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Membership (n, 16) bool and weights (n, 16) float32 from core labels and ring distances."""
    n = len(lab)
    rows = np.arange(n)
    # Candidate second region: adjacent to the core label and within ``rings``.
    cand = (dist <= rings) & _ADJ[lab]
    dmin = np.where(cand, dist, rings + 1).min(axis=1)
    best = cand & (dist == dmin[:, None])
    # A vertex equally near two neighbours (a pelvis vertex at the crotch) keeps
    # only its own region, so that no vertex is in three regions.
    single = best.sum(axis=1) == 1
    other = np.where(single, np.argmax(best, axis=1), -1)
    membership = np.zeros((n, N_REGIONS), dtype=bool)
    membership[rows, lab] = True
    in_band = other >= 0
    membership[rows[in_band], other[in_band]] = True
    # Signed position across the cut in rings: -0.5 and +0.5 are the two rings
    # touching it; the other region's weight is a smoothstep over the band.
    weights = np.zeros((n, N_REGIONS), dtype=np.float64)
    x = np.clip((rings - (dmin - 0.5)) / (2 * rings), 0.0, 1.0)
    w_other = np.where(in_band, x * x * (3 - 2 * x), 0.0)
    weights[rows, lab] = 1.0 - w_other
    weights[rows[in_band], other[in_band]] = w_other[in_band]
    return membership, weights.astype(np.float32)


def build_regions(template: Template | None = None, rings: int = BAND_RINGS) -> dict:
    """Arrays for ``assets/regions.npz`` (needs the MakeHuman data of ``anny``).

    Returns ``names`` (16,) '<U16', ``membership`` (13380, 16) bool,
    ``weights`` (13380, 16) float32, ``label`` (13380,) int16,
    ``band_rings`` () int.
    """
    t = template if template is not None else load_template()
    if rings < 1:
        raise BodysizeError(f"band width must be at least 1 ring, got {rings}")
    raw, _ = _left_labels(t, _joints())
    lab = _make_connected(_mirror_labels(raw, t.mirror), t.adjacency)
    # The cleanup treats both halves alike; re-mirroring guards against vote ties.
    lab[t.vertices[:, 0] < 0] = -1
    lab = _mirror_labels(lab, t.mirror)
    membership, weights = _bands(lab, _ring_distances(lab, t.adjacency, rings), rings)
    return {
        "names": np.array(REGION_NAMES, dtype="<U16"),
        "membership": membership,
        "weights": weights,
        "label": lab.astype(np.int16),
        "band_rings": np.array(rings, dtype=np.int16),
    }


def write_regions(path: Path = REGIONS_FILE, rings: int = BAND_RINGS) -> Path:
    """Build the regions and save them atomically as a compressed npz."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = build_regions(rings=rings)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path
