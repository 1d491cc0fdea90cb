"""Anatomical landmarks, joint centres and body parts defined once on the template.

Everything here is topological: a landmark is a template vertex index, a joint
centre is a fixed linear combination of body vertices, a body part is a label
per vertex.  So the same definition applies to every body in the template
topology.  :func:`load_landmarks` reads ``assets/landmarks.json`` (shipped);
``bodysize_build.landmarks`` makes it from the MakeHuman assets.

Landmark vertices were chosen by looking at the template (see
``docs/measurements.md``); the ``.R`` ones are the mirror images of ``.L``.
Joint centres come from MakeHuman's ``joint-*`` helper cubes, which are not
part of the body mesh (and which MakeHuman's targets do not move consistently
with the skin): each is re-expressed as weights over a ring of body vertices
around the limb, close to uniform, exact on the template and summing to 1 so
that the joint moves rigidly with the body.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import sparse

from .assets import LANDMARKS_FILE
from .errors import BodysizeError
from .template import N_VERTICES, load_template

# Template vertex indices (left side / midline), picked on the template mesh.
LANDMARK_VERTICES = {
    "cervicale": 857,  # back midline at the neck base (C7), z 0.611
    "suprasternale": 815,  # front midline, jugular notch, z 0.564
    "omphalion": 4121,  # navel: the dent in the front midline profile, z 0.184
    "forehead": 5192,  # front midline just above the brow ridges, z 0.777
    "nipple.L": 8471,  # most anterior point of the left breast
    "acromion.L": 8236,  # lateral edge of the shoulder top
    "radiale.L": None,  # lateral elbow at the elbow joint (computed, see _arm_landmarks)
    "stylion.L": None,  # thumb side of the wrist at the wrist joint
    "patella.L": 11223,  # front of the knee at the knee joint level
}

# Vertex sets in which a landmark is located per body (argmin/argmax).
CANDIDATE_RULES = {
    "crotch": "midline vertices below z -0.01 with -0.07 < y < 0.01 (lowest is the crotch)",
    "buttock": "back torso vertices with 0.10 > z > -0.04, |x| < 0.13 (most posterior is max protrusion)",
    "head_back": "back midline head vertices above z 0.70 (most posterior is the opisthocranion)",
}

PART_NAMES = ("torso", "head", "arm.L", "arm.R", "leg.L", "leg.R")

# MakeHuman joint cube -> our name
JOINT_CUBES = {
    "shoulder.L": "joint-l-shoulder",
    "elbow.L": "joint-l-elbow",
    "wrist.L": "joint-l-hand",
    "hip.L": "joint-l-upper-leg",
    "knee.L": "joint-l-knee",
    "ankle.L": "joint-l-ankle",
    "thumb.L": "joint-l-finger-1-1",
}


@dataclass(frozen=True, eq=False)
class Landmarks:
    """Landmark definitions on the template topology.

    vertices:   {name: vertex index} incl. mirrored ``.R`` names.
    candidates: {name: (k,) int vertex indices} searched per body.
    joints:     {name: (13380,) sparse row weights, sum 1} incl. ``.R``.
    labels:     (13380,) int index into ``part_names`` per vertex.
    """

    vertices: dict
    candidates: dict
    joints: dict
    labels: np.ndarray
    part_names: tuple

    def joint_matrix(self, names) -> sparse.csr_matrix:
        """(len(names), 13380) CSR: ``M @ vertices`` gives the joint centres (metres)."""
        return sparse.vstack([self.joints[n] for n in names]).tocsr()

    def part(self, name: str) -> int:
        """Label value of a body part name."""
        return self.part_names.index(name)


def mirror_name(name: str) -> str:
    return name[:-2] + ".R" if name.endswith(".L") else name


@lru_cache(maxsize=4)
def load_landmarks(path: str | Path = LANDMARKS_FILE) -> Landmarks:
    """The shipped landmark definitions (cached)."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            raw = json.load(fh)
    except FileNotFoundError:
        raise BodysizeError(f"landmarks file not found: {path}") from None
    except (OSError, ValueError) as exc:
        raise BodysizeError(f"landmarks file {path} is not valid JSON ({exc})") from None
    if raw.get("format") != "bodysize-landmarks-1" or len(raw.get("labels", ())) != N_VERTICES:
        raise BodysizeError(f"landmarks file {path} is not a bodysize landmarks file for {N_VERTICES} vertices")
    mirror = load_template().mirror
    joints = {}
    for name, j in raw["joints"].items():
        idx = np.asarray(j["vertices"], dtype=np.int64)
        w = np.asarray(j["weights"], dtype=np.float64)
        joints[name] = sparse.csr_matrix((w, (np.zeros(len(idx), int), idx)), shape=(1, N_VERTICES))
        if name.endswith(".L"):
            # the right joint is the mirror image: same weights on mirrored vertices
            joints[mirror_name(name)] = sparse.csr_matrix(
                (w, (np.zeros(len(idx), int), mirror[idx])), shape=(1, N_VERTICES)
            )
    return Landmarks(
        vertices={k: int(i) for k, i in raw["vertices"].items()},
        candidates={k: np.asarray(c, dtype=np.int64) for k, c in raw["candidates"].items()},
        joints=joints,
        labels=np.asarray(raw["labels"], dtype=np.int64),
        part_names=tuple(raw["part_names"]),
    )
