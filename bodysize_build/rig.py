"""Rebuild ``assets/rig_{default,game_engine}.npz`` from MakeHuman's rigs (``rig --build``).

Every bone end of MakeHuman's ``rigs/standard/rig.*.json`` becomes a fixed
sparse combination of body vertices through the joint regressor (see
:mod:`bodysize_addon.rig` for the asset's arrays); skin weights are kept for
the body vertices.  Needs the ``anny`` data (:mod:`.makehuman`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bodysize_addon.errors import BodysizeError
from bodysize_addon.joints import load_regressor
from bodysize_addon.regions import load_regions
from bodysize_addon.rig import _CACHE, N_BODY, RIG_NAMES, bone_positions, load_rig, rig_file
from bodysize_addon.template import load_template

from . import makehuman


def _end_combination(end: dict, reg, bone: str) -> dict[int, float]:
    """One bone end of the JSON -> {body vertex: weight} (weights sum to 1)."""

    def point(name: str) -> dict[int, float]:
        r = reg.index(name)
        return {int(i): float(w) for i, w in zip(reg.indices[r], reg.weights[r]) if w > 0}

    def vertex(i: int) -> dict[int, float]:
        return {int(i): 1.0} if i < N_BODY else point(f"vertex-{int(i)}")

    strategy = end.get("strategy")
    if strategy == "CUBE":
        parts = [point(end["cube_name"])]
    elif strategy == "VERTEX":
        parts = [vertex(end["vertex_index"])]
    elif strategy == "MEAN":
        parts = [vertex(i) for i in end["vertex_indices"]]
    else:
        raise BodysizeError(f"bone {bone}: unsupported placement strategy {strategy!r}")
    out: dict[int, float] = {}
    for part in parts:
        for i, w in part.items():
            out[i] = out.get(i, 0.0) + w / len(parts)
    return out


def bone_name(name: str, reserved) -> str:
    """The bone's name in Blender: MakeHuman's, unless a region vertex group has it.

    Bone and vertex-group names share one namespace for the Armature modifier,
    and the 16 region groups stay (``foot.L``, ``pelvis`` ...): a clashing bone
    becomes ``foot_bone.L`` / ``pelvis_bone`` (the side suffix kept last so
    Blender's mirror tools still pair it).
    """
    if name not in reserved:
        return name
    for side in (".L", ".R", "_l", "_r"):
        if name.endswith(side):
            return name[: -len(side)] + "_bone" + side
    return name + "_bone"


def convert(rig_json: dict, weights_json: dict, reg, reserved=()) -> dict[str, np.ndarray]:
    names = sorted(rig_json)  # any fixed order works; parents are indices into it
    pos = {n: i for i, n in enumerate(names)}
    parents = np.array([pos[rig_json[n]["parent"]] if rig_json[n].get("parent") else -1 for n in names])
    if np.any(parents == np.arange(len(names))):
        raise BodysizeError("rig has a bone that is its own parent")
    combos = [[_end_combination(rig_json[n][e], reg, n) for e in ("head", "tail")] for n in names]
    m = max(len(c) for pair in combos for c in pair)
    idx = np.zeros((len(names), 2, m), np.int32)
    wts = np.zeros((len(names), 2, m), np.float64)
    for b, pair in enumerate(combos):
        for e, c in enumerate(pair):
            idx[b, e, : len(c)] = list(c)
            wts[b, e, : len(c)] = list(c.values())
    wb, wv, ww = [], [], []
    for bone, pairs in weights_json["weights"].items():
        if bone not in pos:
            raise BodysizeError(f"weights name bone {bone!r} that the rig does not have")
        arr = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
        keep = arr[:, 0] < N_BODY  # helper geometry is not part of the body mesh
        wb.append(np.full(keep.sum(), pos[bone]))
        wv.append(arr[keep, 0])
        ww.append(arr[keep, 1])
    return {
        "names": np.array([bone_name(n, reserved) for n in names]),
        "parents": parents.astype(np.int32),
        "rolls": np.array([float(rig_json[n].get("roll", 0.0)) for n in names]),
        "use_connect": np.array([bool(rig_json[n].get("use_connect", False)) for n in names]),
        "end_indices": idx,
        "end_weights": wts,
        "weight_bone": np.concatenate(wb).astype(np.int32),
        "weight_vertex": np.concatenate(wv).astype(np.int32),
        "weight_value": np.concatenate(ww).astype(np.float32),
    }


def build_rigs(progress=print) -> list[Path]:
    reg = load_regressor()
    template = load_template()
    src = makehuman.data_dir() / "rigs/standard"
    out = []
    for name in RIG_NAMES:
        rig_json = json.loads((src / f"rig.{name}.json").read_text())
        weights_json = json.loads((src / f"weights.{name}.json").read_text())
        arrays = convert(rig_json, weights_json, reg, reserved=set(load_regions().names))
        path = rig_file(name)
        np.savez_compressed(path, **arrays)
        _CACHE.pop(path, None)
        rig = load_rig(name)
        heads, tails, _, _ = bone_positions(template.vertices, rig)
        # frame check: the JSON's default positions (MPFB2, Blender frame) vs ours on the template
        ref = np.array([[rig_json[n][e]["default_position"] for e in ("head", "tail")] for n in sorted(rig_json)])
        dev = np.linalg.norm(np.stack([heads, tails], 1) - ref, axis=-1)
        progress(
            f"wrote {path}: {len(rig.names)} bones, {len(rig.weight_value)} weights; "
            f"template ends vs JSON default_position: median {np.median(dev) * 1000:.1f} mm, "
            f"max {dev.max() * 1000:.1f} mm"
        )
        out.append(path)
    return out


def run_cli(args) -> int:
    """``rig --build``."""
    build_rigs()
    return 0
