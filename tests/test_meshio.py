"""Mesh files: OBJ/PLY round trips keep the vertex order; bad files get one-line errors (CLI exit 2)."""

from __future__ import annotations

import numpy as np
import pytest

from bodysize_addon.cli import main
from bodysize_addon.errors import BodysizeError
from bodysize_addon.meshio import read_mesh, write_obj, write_ply


@pytest.fixture(scope="module")
def body():
    from bodysize_build.population import synthesise

    return synthesise("male", 1, seed=5).vertices[0].astype(np.float64)


@pytest.mark.parametrize("suffix, tol", [(".obj", 1e-6), (".ply", 1e-6)])
def test_round_trip_keeps_vertex_order(tmp_path, body, suffix, tol):
    path = tmp_path / f"b{suffix}"
    (write_obj if suffix == ".obj" else write_ply)(path, body)
    back = read_mesh(path)
    assert back.shape == (13380, 3)
    assert np.abs(back - body).max() < tol  # same index, same position: order preserved


def test_obj_carries_the_template_quads_and_uvs(tmp_path, body, template):
    path = write_obj(tmp_path / "b.obj", body)
    lines = path.read_text().splitlines()
    faces = [ln for ln in lines if ln.startswith("f ")]
    assert len(faces) == 13378
    first = [int(c.split("/")[0]) - 1 for c in faces[0].split()[1:]]
    assert first == template.quads[0].tolist()
    assert sum(ln.startswith("vt ") for ln in lines) == len(template.uvs)


def _obj(path, v):
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v))
    return path


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda v: v[:-5], "13375 vertices"),
        (lambda v: np.where(np.arange(len(v))[:, None] == 7, np.nan, v), "NaN or infinity"),
        (lambda v: v[:, [0, 2, 1]], "not upright"),  # lying on its back (Y up)
        (lambda v: v * [1, 1, -1], "upside down"),
    ],
)
def test_bad_meshes_are_refused_by_name(tmp_path, body, make, message):
    path = _obj(tmp_path / "bad.obj", make(body))
    with pytest.raises(BodysizeError, match=message) as err:
        read_mesh(path)
    assert "bad.obj" in str(err.value) and "\n" not in str(err.value)


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(BodysizeError, match="no such file"):
        read_mesh(tmp_path / "none.obj")
    p = tmp_path / "b.stl"
    p.write_text("solid")
    with pytest.raises(BodysizeError, match="unknown mesh format"):
        read_mesh(p)
    garbage = tmp_path / "g.ply"
    garbage.write_bytes(b"not a ply")
    with pytest.raises(BodysizeError, match="not a PLY"):
        read_mesh(garbage)


def test_measure_cli_exit_2_on_a_bad_file(tmp_path, body, capsys):
    path = _obj(tmp_path / "short.obj", body[:100])
    assert main(["measure", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "100 vertices" in err and len(err.splitlines()) == 1


def test_failed_write_leaves_nothing(tmp_path, body):
    bad = body.copy()
    bad[0] = np.inf
    with pytest.raises(BodysizeError):
        write_obj(tmp_path / "out.obj", bad)
    assert list(tmp_path.iterdir()) == []


def test_obj_rows_are_the_bytes_numpy_savetxt_writes(template):
    # OBJ files are formatted in one % over all rows (3 x faster than np.savetxt's row loop); a
    # file must not change by a byte: tiny, negative-zero and large values, ints of the faces
    import io

    from bodysize_addon.meshio import rows_text

    rng = np.random.default_rng(5)
    faces = np.concatenate([template.quads[:, :, None] + 1, template.quad_uvs[:, :, None] + 1], axis=2).reshape(-1, 8)
    for array, fmt in (
        (template.vertices, "v %.6f %.6f %.6f"),
        (
            np.r_[-np.zeros((2, 3)), rng.uniform(-1e-6, 1e-6, (40, 3)), 1e4 * rng.standard_normal((40, 3))],
            "v %.6f %.6f %.6f",
        ),
        (template.uvs, "vt %.6f %.6f"),
        (faces, "f %d/%d %d/%d %d/%d %d/%d"),
    ):
        buf = io.BytesIO()
        np.savetxt(buf, array, fmt=fmt)
        assert rows_text(array, fmt) == buf.getvalue(), fmt
