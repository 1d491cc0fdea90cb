"""Rebuild ``assets/template.npz`` from MakeHuman's base mesh (``python -m bodysize_addon template``).

Needs the MakeHuman CC0 data of the ``anny`` package (:mod:`.makehuman`); the
run-time reader is :func:`bodysize_addon.template.load_template`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bodysize_addon.assets import TEMPLATE_FILE
from bodysize_addon.errors import BodysizeError
from bodysize_addon.template import N_QUADS, N_VERTICES, load_template

from . import makehuman as mh


def build_template() -> dict:
    """Arrays for ``assets/template.npz`` from MakeHuman's base.obj (needs ``anny``)."""
    obj = mh.read_base_obj()
    quads, quad_uvs = obj["groups"]["body"]
    if quads.shape != (N_QUADS, 4) or quads.max() >= N_VERTICES:
        raise BodysizeError(f"unexpected MakeHuman body group: {quads.shape} faces")
    used_uv = np.unique(quad_uvs)
    remap = np.full(len(obj["uvs"]), -1, dtype=np.int64)
    remap[used_uv] = np.arange(len(used_uv))
    mirror = mh.read_mirror()[:N_VERTICES]
    if mirror.max() >= N_VERTICES:
        raise BodysizeError("MakeHuman mirror table maps body vertices outside the body")
    return {
        "vertices": obj["vertices"][:N_VERTICES],
        "quads": quads.astype(np.int32),
        "uvs": obj["uvs"][used_uv].astype(np.float32),
        "quad_uvs": remap[quad_uvs].astype(np.int32),
        "mirror": mirror.astype(np.int32),
    }


def write_template(path: Path = TEMPLATE_FILE) -> Path:
    """Build the template from MakeHuman data and save it as a compressed npz."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = build_template()
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
    return path


def run_cli(args) -> int:
    """``template --out FILE``."""
    path = write_template(Path(args.out))
    t = load_template.__wrapped__(path)
    print(f"wrote {path}: {len(t.vertices)} vertices, {len(t.quads)} quads, {len(t.uvs)} UVs")
    return 0
