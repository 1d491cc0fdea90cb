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

UPRIGHT_RATIO = 0.8  # a user's body is upright when its vertical extent is >= this x its largest horizontal one


def check_vertices(vertices, what: str = "mesh", *, upright: bool = True) -> np.ndarray:
    """Validate a body in the template topology; returns (13380, 3) float64.

    Raises BodysizeError for a wrong shape, NaN/inf, a body upside down, or
    (``upright``, for user meshes) a body lying down: its largest extent must
    be vertical.  bodysize's own bodies pass ``upright=False``: they are Z up by
    construction, and a short body's arm span can exceed its height.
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
    # column by column: numpy's axis-0 max and min of an (n, 3) array cost 15 x as much (0.8 ms
    # against 0.05, and every measure of a body checks it)
    extent = np.array([v[:, i].max() - v[:, i].min() for i in range(3)])
    # lying down, the height is the horizontal extent and the vertical one is the body's depth (~0.2 of it);
    # standing, the arm span can reach the height (T pose) and exceed it on a short body (our own outputs)
    if extent[2] <= 0 or (upright and extent[2] < UPRIGHT_RATIO * max(extent[0], extent[1])):
        raise BodysizeError(f"{what}: the body is not upright (Z up, metres expected); extent {extent.round(3)} m")
    # The head and hands hold most vertices: their median lies above mid-height (0.62 on the template).
    z = v[:, 2]
    if np.median(z) < z.min() + 0.5 * extent[2]:
        raise BodysizeError(f"{what}: the body seems upside down (Z up expected)")
    return v


def read_mesh(path: str | os.PathLike, y_up: bool = False) -> np.ndarray:
    """Vertices (13380, 3) float64 metres of an OBJ or PLY body file (limits: :mod:`.inputs`);
    ``y_up``: the file is Y up, turned to Z up (:func:`.inputs.from_y_up`)."""
    from .inputs import read_mesh_vertices

    return read_mesh_vertices(path, y_up=y_up)


def _atomic_write(path: Path, write) -> Path:
    from .files import atomic_write

    return atomic_write(path, write)


def rows_text(array: np.ndarray, fmt: str) -> bytes:
    """The bytes ``np.savetxt(fh, array, fmt=fmt)`` writes for a 2-D ``array`` (one ``fmt`` line a row).

    One ``%`` over all rows: np.savetxt formats row by row, 47 ms for a body's 13,380 vertices
    against 14 ms, with the same ``%`` formatting of the same numbers."""
    a = np.asarray(array)
    return (((fmt + "\n") * len(a)) % tuple(a.ravel().tolist())).encode("latin-1")


def write_obj(path, vertices, template: Template | None = None, header: str = "") -> Path:
    """Write an OBJ with the template's quads and UVs; vertex order preserved."""
    return _atomic_write(path, obj_writer(vertices, template, header, what=str(path)))


def obj_writer(vertices, template: Template | None = None, header: str = "", what: str = "mesh"):
    """``write(fh)`` writing the OBJ of ``vertices`` to a binary file object (see :class:`.files.Outputs`)."""
    t = template or load_template()
    v = check_vertices(vertices, what, upright=False)
    f = np.concatenate([t.quads[:, :, None] + 1, t.quad_uvs[:, :, None] + 1], axis=2)

    def write(fh):
        fh.write(b"# bodysize body, MakeHuman hm08 topology; metres, Z up, facing -Y\n")
        for line in header.splitlines():
            fh.write(f"# {line}\n".encode())
        fh.write(rows_text(v, "v %.6f %.6f %.6f"))
        fh.write(rows_text(t.uvs, "vt %.6f %.6f"))
        fh.write(b"g body\ns 1\n")
        fh.write(rows_text(f.reshape(len(f), 8), "f %d/%d %d/%d %d/%d %d/%d"))

    return write


def write_ply(path, vertices, template: Template | None = None) -> Path:
    """Write a binary little-endian PLY (float32 xyz, quads)."""
    return _atomic_write(path, ply_writer(vertices, template, what=str(path)))


def ply_writer(vertices, template: Template | None = None, what: str = "mesh"):
    """``write(fh)`` writing the binary PLY of ``vertices`` to a binary file object."""
    t = template or load_template()
    v = check_vertices(vertices, what, upright=False).astype("<f4")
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

    return write


def mesh_writer(path, vertices, template: Template | None = None):
    """``write(fh)`` for the format of ``path``'s extension (.obj or .ply)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        return obj_writer(vertices, template, what=str(path))
    if suffix == ".ply":
        return ply_writer(vertices, template, what=str(path))
    raise BodysizeError(f"{path}: unknown mesh format {suffix!r} (expected .obj or .ply)")


def write_mesh(path, vertices, template: Template | None = None) -> Path:
    """Write by extension: .obj or .ply."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        return write_obj(path, vertices, template)
    if suffix == ".ply":
        return write_ply(path, vertices, template)
    raise BodysizeError(f"{path}: unknown mesh format {suffix!r} (expected .obj or .ply)")
