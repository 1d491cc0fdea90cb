"""The slow cases of issue 10 (``make fuzz``): valid extreme inputs make bodies, misses are named,
concurrent runs do not collide, failures leave nothing, batch ids and symlinks are handled.

Every test here is marked ``fuzz_slow`` (``make test`` deselects them).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodysize_addon.assets import default_model_path
from bodysize_addon.cli import main
from bodysize_addon.keys import KEYS

pytestmark = pytest.mark.fuzz_slow
ROOT = Path(__file__).resolve().parent.parent

# Issue 9: a short, wide woman from real survey data ("the body is not upright" before).
SHORT_WIDE_WOMAN = dict(
    zip(
        KEYS,
        [
            1475,
            1262,
            1166,
            1071,
            871,
            742,
            664,
            419,
            274,
            220,
            417,
            534,
            315,
            796,
            768,
            872,
            519,
            314,
            184,
            260,
            229,
            140,
            342,
            244,
            277,
            314,
        ],
    )
)


@pytest.fixture(scope="module", autouse=True)
def shipped_models():
    for sex in ("female", "male"):
        if not default_model_path(sex).is_file():
            pytest.fail(f"{default_model_path(sex)} missing: run `make model`")


def tree(path: Path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*")}


def generate(tmp_path, sex, given: dict, *extra):
    out, rep = tmp_path / "b.obj", tmp_path / "r.json"
    argv = ["generate", "--sex", sex, "--out", str(out), "--report", str(rep), *extra]
    for k, v in given.items():
        argv += ["--set", f"{k}={v}"]
    return main(argv), out, rep


def check_warnings_name_every_miss(report: dict):
    named = " ".join(report["warnings"])
    for k, m in report["measurements"].items():
        if m["source"] == "input":
            missed = abs(m["measured"] - m["target"]) > 2.0
            assert (f"{k} missed by" in named) == missed, (k, m, report["warnings"])


@pytest.mark.parametrize(
    "sex, given",
    [
        ("female", {"stature": 500}),
        ("male", {"stature": 500}),
        ("female", {"waist_height": 250}),
        ("female", {"chest_height": 300}),
        ("male", {"upper_arm_girth": 700}),
        ("female", {"stature": 2600}),
        ("female", {"stature": 500, "waist_girth": 2200}),
        ("female", SHORT_WIDE_WOMAN),
        ("male", {"ankle_girth": 500, "calf_girth": 510}),
    ],
)
def test_valid_extreme_inputs_make_a_body(tmp_path, capsys, sex, given):
    code, out, rep = generate(tmp_path, sex, given)
    err = capsys.readouterr().err
    assert code == 0, err
    assert "Traceback" not in err and "error" not in err, err
    # read without the user-mesh checks: a 500 mm person with a 2200 mm waist is deeper than tall
    v = np.array([ln.split()[1:4] for ln in out.read_text().splitlines() if ln.startswith("v ")], dtype=float)
    assert v.shape == (13380, 3) and np.isfinite(v).all()
    report = json.loads(rep.read_text())
    check_warnings_name_every_miss(report)
    for w in report["warnings"]:
        if "missed by" in w:
            assert f"warning: {w}" in err  # the CLI line says the same
    if given is SHORT_WIDE_WOMAN:
        # a real person: every value within a few mm after refinement
        errs = [abs(m["measured"] - m["target"]) for m in report["measurements"].values()]
        assert max(errs) < 10.0, errs


@pytest.mark.parametrize("sex", ["female", "male"])
def test_every_key_at_both_range_edges_yields_a_body(sex):
    """52 single-value inputs per sex at the documented limits: a body each, never an error."""
    from bodysize_addon.generate import Generator
    from bodysize_addon.keys import RANGES

    gen = Generator(sex)
    for k in KEYS:
        for v in RANGES[k]:
            body = gen.generate({k: v}, refine=False)
            assert body.vertices.shape == (13380, 3) and np.isfinite(body.vertices).all(), (k, v)


def test_large_waist_miss_is_named(tmp_path, capsys):
    code, out, rep = generate(tmp_path, "female", {"waist_girth": 2200})
    assert code == 0
    report = json.loads(rep.read_text())
    check_warnings_name_every_miss(report)
    m = report["measurements"]["waist_girth"]
    assert abs(m["measured"] - 2200) < 60  # the issue saw a 47 mm miss go unreported


def test_panel_status_lines(tmp_path):
    from bodysize_addon.generate import Generator, miss_warnings

    body = Generator("female").generate({"waist_girth": 2200, "stature": 1500})
    lines = miss_warnings(body)
    assert lines == [w for w in body.warnings if "missed by" in w]
    assert all(ln.split()[0] in KEYS for ln in lines)


def test_failed_write_leaves_neither_file(tmp_path, capsys, monkeypatch):
    import bodysize_addon.meshio as meshio

    def broken_writer(path, vertices, template=None):
        def write(fh):
            fh.write(b"v 0 0 0\n" * 1000)
            raise OSError(28, "No space left on device")

        return write

    monkeypatch.setattr(meshio, "mesh_writer", broken_writer)
    (tmp_path / "sub").mkdir()
    before = tree(tmp_path)
    code = main(
        [
            "generate",
            "--sex",
            "female",
            "--set",
            "stature=1700",
            "--no-refine",
            "--out",
            str(tmp_path / "sub" / "new" / "b.obj"),
            "--report",
            str(tmp_path / "sub" / "r.json"),
        ]
    )
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("warning: ")]
    assert code == 2 and len(err) == 1 and "No space left on device" in err[0], err
    assert tree(tmp_path) == before


def _cli(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "bodysize_addon", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_two_runs_with_the_same_report_never_collide(tmp_path):
    runs = [
        _cli(
            [
                "generate",
                "--sex",
                "female",
                "--set",
                f"stature={s}",
                "--no-refine",
                "--out",
                f"b{s}.obj",
                "--report",
                "report.json",
            ],
            tmp_path,
        )
        for s in (1600, 1700)
    ]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in runs]
    for code, err in results:
        assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b1600.obj", "b1700.obj", "report.json"]
    stature = json.loads((tmp_path / "report.json").read_text())["measurements"]["stature"]["target"]
    assert stature in (1600, 1700)


def test_report_a_folder_is_refused_before_any_work(tmp_path):
    (tmp_path / "rep").mkdir()
    p = _cli(["generate", "--sex", "female", "--set", "stature=1600", "--out", "b.obj", "--report", "rep"], tmp_path)
    code, err = p.wait(timeout=120), p.stderr.read()
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert tree(tmp_path) == {"rep"}


# ---------------------------------------------------------------- batch rows
needs_bpy = pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module")


@needs_bpy
def test_batch_ids_symlinks_and_log_lines(tmp_path):
    out_dir, outside = tmp_path / "out", tmp_path / "outside"
    out_dir.mkdir()
    outside.mkdir()
    (out_dir / "eve.obj").symlink_to(outside / "victim.obj")  # a symlink already in --out-dir
    long_id = "x" * 260
    csv = (
        "id,sex,stature\n"
        "Ada,female,1650\n"
        "ada,Female,1660\n"
        f"{long_id},male,1800\n"
        '"mal\nFAKE ok line",male,1700\n'
        "eve,female,1600\n"
    )
    (tmp_path / "people.csv").write_text(csv)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"))
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "batch_generate.py"),
            "--",
            "--csv",
            "people.csv",
            "--out-dir",
            "out",
            "--format",
            "obj",
            "--no-refine",
            "--rig",
            "none",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = proc.stdout
    progress = [ln for ln in out.splitlines() if ln.startswith("[")]
    assert len(progress) == 5, out  # the newline in an id forged no line
    assert not any(ln.startswith("FAKE") for ln in out.splitlines()), out
    assert "mal\\nFAKE ok line" in progress[3]
    assert proc.returncode == 1, out + proc.stderr  # only the symlinked row fails
    assert "FAILED" in progress[4] and "symlink" in progress[4]
    assert list(outside.iterdir()) == []  # nothing written through the symlink
    written = sorted(p.name for p in out_dir.iterdir() if not p.is_symlink())
    assert len(written) == 4 and len({n.casefold() for n in written}) == 4, written
    assert "Ada.obj" in written and any(n.startswith("ada-") for n in written)
    assert all(len(n.encode()) < 200 for n in written)
    assert not [n for n in written if n.startswith(".")]  # no temporary file left
