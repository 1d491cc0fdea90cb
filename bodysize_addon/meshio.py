"""Read and write body meshes (OBJ, PLY) in the template topology, keeping vertex order.

Readers return ``(13380, 3) float64`` vertices in metres and refuse, with a
one-line :class:`BodysizeError`, a missing file, another vertex count,
non-finite coordinates, or a body that is not upright (Z up).  Writers write
the template's quads (and UVs for OBJ) and replace the file atomically, so a
failed write never leaves half a file behind.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import BodysizeError
from .template import N_VERTICES, Template, load_template


def _read_obj_vertices(path: Path) -> np.ndarray:
    rows = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                rows.append(line.split()[1:4])
    try:
        return np.array(rows, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise BodysizeError(f"{path}: an OBJ vertex line is not three numbers") from None


def _read_ply_vertices(path: Path) -> np.ndarray:
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            raise BodysizeError(f"{path}: not a PLY file")
        fmt, n_vert, props, in_vertex = None, None, [], False
        while True:
            line = fh.readline()
            if not line:
                raise BodysizeError(f"{path}: PLY header has no end_header")
            words = line.decode("ascii", "replace").split()
            if not words:
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                in_vertex = words[1] == "vertex"
                if in_vertex:
                    n_vert = int(words[2])
            elif words[0] == "property" and in_vertex:
                props.append((words[-1], words[1]))
            elif words[0] == "end_header":
                break
        if n_vert is None or [p[0] for p in props[:3]] != ["x", "y", "z"]:
            raise BodysizeError(f"{path}: PLY has no x, y, z vertex element")
        if fmt == "ascii":
            rows = [fh.readline().split()[:3] for _ in range(n_vert)]
            return np.array(rows, dtype=np.float64)
        types = {
            "float": "f4",
            "float32": "f4",
            "double": "f8",
            "float64": "f8",
            "uchar": "u1",
            "uint8": "u1",
            "char": "i1",
            "int8": "i1",
            "short": "i2",
            "ushort": "u2",
            "int": "i4",
            "int32": "i4",
            "uint": "u4",
            "uint32": "u4",
        }
        order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
        if order is None or any(t not in types for _, t in props):
            raise BodysizeError(f"{path}: unsupported PLY format {fmt!r}")
        dtype = np.dtype([(name, order + types[t]) for name, t in props])
        data = np.frombuffer(fh.read(dtype.itemsize * n_vert), dtype=dtype, count=n_vert)
        return np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)


def check_vertices(vertices, what: str = "mesh") -> np.ndarray:
    """Validate a body in the template topology; returns (13380, 3) float64.

    Raises BodysizeError for a wrong shape, NaN/inf, or a body lying down
    (its largest extent must be vertical).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise BodysizeError(f"{what}: vertices must be an (n, 3) array, got shape {v.shape}")
    if len(v) != N_VERTICES:
        raise BodysizeError(
            f"{what}: {len(v)} vertices, but the template topology (MakeHuman hm08 body) has {N_VERTICES}"
        )
    if not np.isfinite(v).all():
        raise BodysizeError(f"{what}: coordinates contain NaN or infinity")
    extent = v.max(axis=0) - v.min(axis=0)
    if extent[2] < 1.2 * max(extent[0], extent[1]) or extent[2] <= 0:
        raise BodysizeError(f"{what}: the body is not upright (Z up, metres expected); extent {extent.round(3)} m")
    # The head and hands hold most vertices: their median lies above mid-height (0.62 on the template).
    z = v[:, 2]
    if np.median(z) < z.min() + 0.5 * extent[2]:
        raise BodysizeError(f"{what}: the body seems upside down (Z up expected)")
    return v


def read_mesh(path: str | os.PathLike) -> np.ndarray:
    """Vertices (13380, 3) float64 metres of an OBJ or PLY body file."""
    path = Path(path)
    if not path.is_file():
        raise BodysizeError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        v = _read_obj_vertices(path)
    elif suffix == ".ply":
        v = _read_ply_vertices(path)
    else:
        raise BodysizeError(f"{path}: unknown mesh format {suffix!r} (expected .obj or .ply)")
    return check_vertices(v, str(path))


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_obj(path, vertices, template: Template | None = None, header: str = "") -> Path:
    """Write an OBJ with the template's quads and UVs; vertex order preserved."""
    t = template or load_template()
    v = check_vertices(vertices, str(path))
    f = np.concatenate([t.quads[:, :, None] + 1, t.quad_uvs[:, :, None] + 1], axis=2)

    def write(fh):
        fh.write(b"# bodysize body, MakeHuman hm08 topology; metres, Z up, facing -Y\n")
        for line in header.splitlines():
            fh.write(f"# {line}\n".encode())
        np.savetxt(fh, v, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, t.uvs, fmt="vt %.6f %.6f")
        fh.write(b"g body\ns 1\n")
        np.savetxt(fh, f.reshape(len(f), 8), fmt="f %d/%d %d/%d %d/%d %d/%d")

    return _atomic_write(path, write)


def write_ply(path, vertices, template: Template | None = None) -> Path:
    """Write a binary little-endian PLY (float32 xyz, quads)."""
    t = template or load_template()
    v = check_vertices(vertices, str(path)).astype("<f4")
    faces = np.zeros(len(t.quads), dtype=[("n", "u1"), ("idx", "<i4", (4,))])
    faces["n"] = 4
    faces["idx"] = t.quads

    def write(fh):
        fh.write(
            (
                "ply\nformat binary_little_endian 1.0\n"
                f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
                f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
            ).encode()
        )
        fh.write(v.tobytes())
        fh.write(faces.tobytes())

    return _atomic_write(path, write)


def write_mesh(path, vertices, template: Template | None = None) -> Path:
    """Write by extension: .obj or .ply."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        return write_obj(path, vertices, template)
    if suffix == ".ply":
        return write_ply(path, vertices, template)
    raise BodysizeError(f"{path}: unknown mesh format {suffix!r} (expected .obj or .ply)")
