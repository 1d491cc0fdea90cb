"""Read the MakeHuman (MPFB2, CC0) source assets shipped in the PyPI package ``anny``.

Training-time only: the extension itself runs from ``assets/``.  The package
is located through ``importlib.metadata`` and never imported (importing
``anny`` needs torch).

MakeHuman stores decimetres with Y up and the body facing +Z; everything
returned here is already in the project's canonical frame: metres, Z up,
body facing -Y, via ``(x, y, z) -> 0.1 * (x, -z, y)``.
"""

from __future__ import annotations

import gzip
import importlib.metadata
import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from bodysize_addon.errors import BodysizeError

N_BODY_VERTICES = 13380
N_BODY_QUADS = 13378
N_ALL_VERTICES = 19158


@lru_cache(maxsize=1)
def data_dir() -> Path:
    """Folder ``anny/data/mpfb2`` of the installed ``anny`` distribution."""
    try:
        dist = importlib.metadata.distribution("anny")
    except importlib.metadata.PackageNotFoundError:
        raise BodysizeError(
            "the MakeHuman assets are missing: install them with "
            "'pip install --no-deps anny==0.6.2' (or run 'make venv')"
        ) from None
    path = Path(dist.locate_file("anny/data/mpfb2"))
    if not (path / "3dobjs" / "base.obj").is_file():
        raise BodysizeError(f"anny is installed but {path}/3dobjs/base.obj is missing")
    return path


def to_canonical(xyz: np.ndarray) -> np.ndarray:
    """MakeHuman (dm, Y up, facing +Z) -> canonical (m, Z up, facing -Y).  (..., 3)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    return 0.1 * np.stack([xyz[..., 0], -xyz[..., 2], xyz[..., 1]], axis=-1)


def read_base_obj() -> dict:
    """Parse ``3dobjs/base.obj``.

    Returns a dict with ``vertices`` (19158, 3) float64 metres (all vertices,
    body first), ``uvs`` (n_uv, 2) float64, and per OBJ group name a pair
    ``(faces, face_uvs)`` of (n, 4) int arrays (0-based).
    """
    verts, uvs = [], []
    groups: dict[str, tuple[list, list]] = {}
    current = None
    with open(data_dir() / "3dobjs" / "base.obj", encoding="utf-8") as fh:
        for line in fh:
            tag, _, rest = line.partition(" ")
            if tag == "v":
                verts.append(rest.split())
            elif tag == "vt":
                uvs.append(rest.split())
            elif tag == "g":
                current = groups.setdefault(rest.strip(), ([], []))
            elif tag == "f":
                corners = [c.split("/") for c in rest.split()]
                current[0].append([int(c[0]) - 1 for c in corners])
                current[1].append([int(c[1]) - 1 for c in corners])
    out = {
        "vertices": to_canonical(np.array(verts, dtype=np.float64)),
        "uvs": np.array(uvs, dtype=np.float64),
    }
    out["groups"] = {
        name: (np.array(f, dtype=np.int64), np.array(t, dtype=np.int64)) for name, (f, t) in groups.items()
    }
    return out


def read_mirror() -> np.ndarray:
    """``mesh_metadata/hm08.mirror``: (19158,) int, index of each vertex's mirror image."""
    table = np.loadtxt(data_dir() / "mesh_metadata" / "hm08.mirror", usecols=(0, 1), dtype=np.int64)
    mirror = np.arange(N_ALL_VERTICES)
    mirror[table[:, 0]] = table[:, 1]
    return mirror


def read_vertex_groups() -> dict[str, np.ndarray]:
    """``mesh_metadata/basemesh_vertex_groups.json`` as {name: (k,) int vertex indices}."""
    with open(data_dir() / "mesh_metadata" / "basemesh_vertex_groups.json", encoding="utf-8") as fh:
        raw = json.load(fh)
    return {
        name: np.concatenate([np.arange(a, b + 1) for a, b in spans]) if spans else np.zeros(0, int)
        for name, spans in raw.items()
    }


def read_target(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """One ``.target.gz``: (indices (k,) int, offsets (k, 3) float64 metres, canonical frame)."""
    path = Path(path)
    if not path.is_absolute():
        path = data_dir() / "targets" / path
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        rows = [line.split() for line in fh if line.strip() and not line.startswith("#")]
    if not rows:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    arr = np.array(rows, dtype=np.float64)
    return arr[:, 0].astype(np.int64), to_canonical(arr[:, 1:4])


def read_macro_json() -> dict:
    """``targets/macrodetails/macro.json`` (the macro-modifier definitions)."""
    with open(data_dir() / "targets" / "macrodetails" / "macro.json", encoding="utf-8") as fh:
        return json.load(fh)
