"""Rebuild ``assets/landmarks.json`` from the MakeHuman assets (``python -m bodysize_addon landmarks``).

Landmark vertices are the hand-picked ``LANDMARK_VERTICES`` (mirrored to
``.R``) plus the computed radiale/stylion; joint centres are MakeHuman's
``joint-*`` cubes re-expressed as weights over a ring of body vertices; body
parts come from the default rig's skinning weights.  The run-time reader is
:func:`bodysize_addon.landmarks.load_landmarks`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from bodysize_addon.assets import LANDMARKS_FILE
from bodysize_addon.errors import BodysizeError
from bodysize_addon.landmarks import CANDIDATE_RULES, JOINT_CUBES, LANDMARK_VERTICES, PART_NAMES, mirror_name
from bodysize_addon.template import N_VERTICES, load_template

from . import makehuman as mh


def _part_labels(template) -> np.ndarray:
    """Body part per vertex from the bone of largest skinning weight (MakeHuman default rig)."""
    with open(mh.data_dir() / "rigs" / "standard" / "weights.default.json", encoding="utf-8") as fh:
        weights = json.load(fh)["weights"]
    best = np.full(N_VERTICES, -1.0)
    labels = np.zeros(N_VERTICES, np.int64)

    def part_of(bone: str) -> str:
        side = bone[-2:] if bone[-2:] in (".L", ".R") else ""
        if bone.startswith(("upperarm", "lowerarm", "wrist", "finger", "metacarpal")):
            return "arm" + side
        if bone.startswith(("upperleg", "lowerleg", "foot", "toe")):
            return "leg" + side
        if bone.startswith(("spine", "pelvis", "breast", "clavicle", "shoulder", "root")):
            return "torso"
        return "head"  # head, neck, jaw and the facial bones

    for bone, pairs in weights.items():
        a = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
        idx, w = a[:, 0].astype(np.int64), a[:, 1]
        keep = idx < N_VERTICES
        idx, w = idx[keep], w[keep]
        better = w > best[idx]
        best[idx[better]] = w[better]
        labels[idx[better]] = PART_NAMES.index(part_of(bone))
    if (best < 0).any():
        raise BodysizeError("MakeHuman skinning weights leave body vertices unassigned")
    return labels


def _fit_joint(v, centre, labels, part, axis=None, k=60):
    """Weights over body vertices around a joint whose combination is the joint centre on the template.

    With a limb ``axis`` the vertices are the ring of the limb part within 1.2 cm
    of the plane through ``centre`` perpendicular to the axis, so the weights
    stay close to the ring's centroid (the limb axis); otherwise the k nearest
    vertices of the part.  Weights are the uniform ones plus the least-norm
    correction that makes them sum to 1 and reproduce ``centre`` exactly.
    Returns (vertex indices (n,), weights (n,)).
    """
    rel = v - centre
    dist = np.linalg.norm(rel, axis=1)
    in_part = labels == part
    if axis is not None:
        axis = axis / np.linalg.norm(axis)
        near = np.where(in_part & (np.abs(rel @ axis) < 0.012) & (dist < 0.12))[0]
    else:
        cand = np.where(in_part)[0]
        near = cand[np.argsort(dist[cand])[:k]]
    a = np.vstack([v[near].T, np.ones(len(near))])  # (4, n)
    b = np.append(centre, 1.0)
    u = np.full(len(near), 1.0 / len(near))
    w = u + a.T @ np.linalg.solve(a @ a.T, b - a @ u)
    return near, w


def build_landmarks() -> dict:
    """The content of ``assets/landmarks.json`` (needs the MakeHuman assets of ``anny``)."""
    t = load_template()
    v = t.vertices
    base = mh.read_base_obj()["vertices"]
    groups = mh.read_vertex_groups()
    labels = _part_labels(t)
    cube = {name: base[groups[c]].mean(axis=0) for name, c in JOINT_CUBES.items()}
    arm, leg = PART_NAMES.index("arm.L"), PART_NAMES.index("leg.L")
    axes = {  # limb direction at the joint, for the ring of vertices around it
        "shoulder.L": None,
        "elbow.L": cube["wrist.L"] - cube["shoulder.L"],
        "wrist.L": cube["wrist.L"] - cube["elbow.L"],
        "hip.L": None,
        "knee.L": cube["ankle.L"] - cube["hip.L"],
        "ankle.L": cube["ankle.L"] - cube["knee.L"],
        "thumb.L": None,
    }
    joints = {}
    for name in JOINT_CUBES:
        part = arm if name in ("shoulder.L", "elbow.L", "wrist.L", "thumb.L") else leg
        near, w = _fit_joint(v, cube[name], labels, part, axes[name])
        joints[name] = {"vertices": near.tolist(), "weights": np.round(w, 10).tolist()}
    x, y, z = v.T
    midline = np.abs(x) < 1e-5
    torso = labels == PART_NAMES.index("torso")
    head = labels == PART_NAMES.index("head")
    candidates = {
        "crotch": np.where(midline & (z < -0.01) & (y > -0.07) & (y < 0.01))[0],
        "buttock": np.where(torso & (y > 0.03) & (z < 0.10) & (z > -0.04) & (np.abs(x) < 0.13))[0],
        "head_back": np.where(midline & head & (y > 0) & (z > 0.70))[0],
    }
    verts = {k: i for k, i in LANDMARK_VERTICES.items() if i is not None}
    verts.update(_arm_landmarks(v, joints, groups, base))
    for name in list(verts):
        if name.endswith(".L"):
            verts[mirror_name(name)] = int(t.mirror[verts[name]])
    return {
        "format": "bodysize-landmarks-1",
        "note": "vertex indices and joint weights over the MakeHuman hm08 body (13380 vertices)",
        "vertices": {k: int(i) for k, i in verts.items()},
        "candidates": {k: c.tolist() for k, c in candidates.items()},
        "candidate_rules": CANDIDATE_RULES,
        "joints": joints,
        "part_names": list(PART_NAMES),
        "labels": labels.tolist(),
    }


def _arm_landmarks(v, joints, groups, base) -> dict:
    """radiale.L and stylion.L: the arm surface vertex at the elbow / wrist joint level on the right side.

    radiale: lateral (away from the body, perpendicular to the upper arm) at the elbow.
    stylion: thumb side at the wrist (towards the thumb's first joint).
    """

    def centre(name):
        j = joints[name]
        return v[j["vertices"]].T @ np.asarray(j["weights"])

    sh, el, wr = centre("shoulder.L"), centre("elbow.L"), centre("wrist.L")
    thumb = base[groups[JOINT_CUBES["thumb.L"]]].mean(axis=0)

    def ring_extreme(point, axis, direction):
        axis = axis / np.linalg.norm(axis)
        direction = direction - direction @ axis * axis
        direction /= np.linalg.norm(direction)
        rel = v - point
        near_plane = (np.abs(rel @ axis) < 0.008) & (np.linalg.norm(rel, axis=1) < 0.08)
        cand = np.where(near_plane)[0]
        return int(cand[np.argmax(rel[cand] @ direction)])

    upper = el - sh
    return {
        "radiale.L": ring_extreme(el, upper, np.array([1.0, 0.0, 0.0])),
        "stylion.L": ring_extreme(wr, wr - el, thumb - wr),
    }


def write_landmarks(path: Path = LANDMARKS_FILE) -> Path:
    """Build and write the landmarks asset atomically."""
    path = Path(path)
    data = build_landmarks()
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, separators=(",", ":"))
    os.replace(tmp, path)
    return path


def run_cli(args) -> int:
    """``landmarks --out FILE``."""
    path = write_landmarks(Path(args.out))
    raw = json.loads(Path(path).read_text(encoding="utf-8"))
    print(f"wrote {path}: {len(raw['vertices'])} landmark vertices, {len(raw['joints'])} joints per side")
    return 0
