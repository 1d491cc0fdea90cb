"""`bench`: it runs on today's models (weight included) and rewrites only its own table of performance.md."""

from __future__ import annotations

import re

from bodysize_build.bench import END_MARKER, run

BELOW = END_MARKER + "\n\nReading of this run: by hand.\n\n## Live update\n| step | 1 |\n"


def test_bench_times_every_step_and_keeps_the_hand_written_sections(tmp_path, ansur_dir):
    path = tmp_path / "performance.md"
    path.write_text("# Performance\n\n| old table of older models | 1 |\n\n" + BELOW, encoding="utf-8")
    run(repeats=1, train=False, out=path, sexes=("female",), people=2)
    text = path.read_text(encoding="utf-8")
    assert "old table" not in text
    assert text.endswith(BELOW)
    rows = dict(re.findall(r"^\| (.+?), ms \| ([0-9.]+) \|  \|$", text, flags=re.M))
    for step in (
        "decode code -> vertices",
        "measure 26 measurements",
        "generate without refinement (4 given)",
        "generate with refinement (26 given, held-out ANSUR II people)",
        "the same with refinement, one BLAS thread (command line, Blender)",
    ):
        assert float(rows[step]) > 0, step
    assert "the first 2 held-out ANSUR II people" in text


def test_bench_refuses_no_people(capsys):
    from bodysize_addon.cli import main

    assert main(["bench", "--people", "0", "--no-train"]) == 2
    assert "--people must be at least 1, got 0" in capsys.readouterr().err
