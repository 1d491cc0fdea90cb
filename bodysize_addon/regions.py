"""The 16 body regions of the block-optimization method, with overlap bands.

The template is cut along girth-like boundaries (neck base, under the chest,
waist, hips/crotch, armscye, elbows, wrists, knees, ankles).  Limb cuts are
planes perpendicular to the limb axis through MakeHuman's joint centres.
Every cut is then widened into an overlap band of ``BAND_RINGS`` edge rings
on each side: a band vertex belongs to the two regions that meet there,
with weights blending smoothly from one to the other.

:func:`load_regions` reads the shipped ``assets/regions.npz``;
``bodysize_build.regions`` makes its arrays from the template and the MakeHuman
joint cubes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .assets import REGIONS_FILE, load_npz
from .errors import BodysizeError
from .template import N_VERTICES, Template

REGION_NAMES = (
    "head_neck",
    "chest",
    "abdomen",
    "pelvis",
    "upper_arm.L",
    "upper_arm.R",
    "forearm.L",
    "forearm.R",
    "hand.L",
    "hand.R",
    "thigh.L",
    "thigh.R",
    "shank.L",
    "shank.R",
    "foot.L",
    "foot.R",
)
N_REGIONS = len(REGION_NAMES)
INDEX = {name: i for i, name in enumerate(REGION_NAMES)}

# Pairs of regions that share a cut (and so an overlap band).
ADJACENT = (
    ("head_neck", "chest"),
    ("chest", "abdomen"),
    ("abdomen", "pelvis"),
    ("chest", "upper_arm.L"),
    ("chest", "upper_arm.R"),
    ("upper_arm.L", "forearm.L"),
    ("upper_arm.R", "forearm.R"),
    ("forearm.L", "hand.L"),
    ("forearm.R", "hand.R"),
    ("pelvis", "thigh.L"),
    ("pelvis", "thigh.R"),
    ("thigh.L", "shank.L"),
    ("thigh.R", "shank.R"),
    ("shank.L", "foot.L"),
    ("shank.R", "foot.R"),
)

# Edge rings on each side of a cut that belong to both regions: 2 + 2 rings
# make bands of about 3 cm (wrist) to 9 cm (hips) on this mesh, wide enough for
# a smooth blend of deformations and narrow enough that each region keeps its shape.
BAND_RINGS = 2


def _mirror_name(name: str) -> str:
    if name.endswith(".L"):
        return name[:-2] + ".R"
    if name.endswith(".R"):
        return name[:-2] + ".L"
    return name


MIRROR_REGION = np.array([INDEX[_mirror_name(n)] for n in REGION_NAMES])


@dataclass(eq=False)
class Regions:
    """Region assignment of the template vertices.

    names:      (16,) str, ``REGION_NAMES``.
    membership: (13380, 16) bool; one True per row, two (an adjacent pair) in a band.
    weights:    (13380, 16) float32, rows sum to 1; 1.0 outside bands.
    label:      (13380,) int, core region of each vertex (bands split at the cut).
    adjacent:   tuple of (name, name) pairs that share a band (``ADJACENT``).
    """

    names: tuple
    membership: np.ndarray
    weights: np.ndarray
    label: np.ndarray
    adjacent: tuple = ADJACENT

    def index(self, name: str) -> int:
        """Column of region ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise BodysizeError(f"unknown region {name!r}; known: {', '.join(self.names)}") from None

    def vertices_of(self, name: str) -> np.ndarray:
        """(k,) int indices of all vertices of ``name``, bands included."""
        return np.flatnonzero(self.membership[:, self.index(name)])

    def core_of(self, name: str) -> np.ndarray:
        """(k,) int indices of the vertices whose core label is ``name``."""
        return np.flatnonzero(self.label == self.index(name))

    def band(self, a: str, b: str) -> np.ndarray:
        """(k,) int indices of the vertices in both ``a`` and ``b`` (empty if not adjacent)."""
        m = self.membership
        return np.flatnonzero(m[:, self.index(a)] & m[:, self.index(b)])


def _from_npz(path: Path) -> Regions:
    z = load_npz(
        path,
        "bodysize regions file",
        required=("names", "membership", "weights", "label"),
        missing_hint=" (run 'python -m bodysize_addon regions --build')",
    )
    names = tuple(str(s) for s in z["names"])
    r = Regions(
        names=names,
        membership=z["membership"].astype(bool),
        weights=z["weights"].astype(np.float32),
        label=z["label"].astype(np.int64),
    )
    if names != REGION_NAMES:
        raise BodysizeError(f"regions file {path} has regions {names}, expected {REGION_NAMES}")
    if r.membership.shape != (N_VERTICES, N_REGIONS) or r.weights.shape != r.membership.shape:
        raise BodysizeError(
            f"regions file {path} has membership {r.membership.shape}, expected ({N_VERTICES}, {N_REGIONS})"
        )
    return r


@lru_cache(maxsize=4)
def load_regions(path: str | Path = REGIONS_FILE) -> Regions:
    """The shipped regions (cached: one instance per path)."""
    return _from_npz(Path(path))


def triangle_membership(template: Template, regions: Regions | None = None) -> np.ndarray:
    """(26756, 16) bool: a triangle of ``template.triangles`` is in a region when all
    three of its vertices are; a triangle whose corners share no region (possible
    only where a tie kept a vertex out of a band) gets the majority core label.
    Every row has one True, or two for an adjacent pair."""
    r = regions if regions is not None else load_regions()
    tris = template.triangles
    tm = r.membership[tris].all(axis=1)
    none = ~tm.any(axis=1)
    if none.any():
        labs = r.label[tris[none]]
        counts = np.stack([(labs == k).sum(axis=1) for k in range(N_REGIONS)], axis=1)
        tm[np.flatnonzero(none), np.argmax(counts, axis=1)] = True
    return tm
