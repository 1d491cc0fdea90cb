"""``bench``: median timings of the product's steps, written to ``docs/performance.md``.

Measures, per sex, on this machine: decoder set-up, predicting missing
measurements, decoding, refinement, a whole ``generate`` with and without
refinement (from 4 given measurements), and measuring a body; plus the time
and peak memory of training one sex's default model (run as a child process,
peak resident set from ``getrusage``).  A benchmark that prints numbers, not
a test.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bodysize_addon.keys import SEXES

DOCS = Path(__file__).resolve().parent.parent / "docs"
ROOT = Path(__file__).resolve().parent.parent
GIVEN = {
    "female": {"stature": 1650, "chest_girth": 900, "waist_girth": 740, "hip_girth": 1000},
    "male": {"stature": 1780, "chest_girth": 1010, "waist_girth": 880, "hip_girth": 990},
}


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


def bench_sex(sex: str, repeats: int) -> dict:
    from bodysize_addon.decoding import Decoder
    from bodysize_addon.generate import Generator
    from bodysize_addon.measure import measure
    from bodysize_addon.refine import refine

    t = time.perf_counter()
    Decoder()
    setup = time.perf_counter() - t
    gen = Generator(sex)
    given = GIVEN[sex]
    pred = gen.predict(given)
    values = np.array(list(pred.values.values()))
    code = gen.shape.code(values)
    body = gen.generate(given, refine=False)
    far = dict(pred.values)
    far["waist_girth"] += 40.0
    return {
        "decoder_setup_ms": 1000 * setup,
        "predict_ms": _median_ms(lambda: gen.predict(given), repeats),
        "shape_code_ms": _median_ms(lambda: gen.shape.code(values), repeats),
        "decode_ms": _median_ms(lambda: gen.decoder.decode(code), repeats),
        "measure_ms": _median_ms(lambda: measure(body.vertices), repeats),
        "refine_ms": _median_ms(lambda: refine(body.vertices, far, {k: 1.0 for k in far}), repeats),
        "generate_ms": _median_ms(lambda: gen.generate(given, refine=False), repeats),
        "generate_refined_ms": _median_ms(lambda: gen.generate(given, refine=True), repeats),
    }


def bench_training(sex: str) -> dict:
    """Train the default model of ``sex`` in a child process: wall time and peak RSS."""
    pop = ROOT / "build" / f"population_{sex}.npz"
    if not pop.is_file():
        return {}
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "bodysize_addon",
                "train",
                "--sex",
                sex,
                "--population",
                str(pop),
                "--out",
                os.path.join(tmp, "m.npz"),
            ],
            cwd=ROOT,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wall = time.perf_counter() - t
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"train_s": wall, "train_peak_mb": peak_kb / 1024}


def run(repeats: int = 15, train: bool = True, out: Path = DOCS / "performance.md") -> str:
    rows = {sex: bench_sex(sex, repeats) for sex in SEXES}
    if train:
        rows["female"].update(bench_training("female"))
    names = [
        ("decoder_setup_ms", "decoder set-up (once per process), ms"),
        ("predict_ms", "predict missing measurements, ms"),
        ("shape_code_ms", "block model: measurements -> code, ms"),
        ("decode_ms", "decode code -> vertices, ms"),
        ("measure_ms", "measure 26 measurements, ms"),
        ("refine_ms", "refine (26 targets, waist +40 mm), ms"),
        ("generate_ms", "generate without refinement (4 given), ms"),
        ("generate_refined_ms", "generate with refinement (4 given), ms"),
        ("train_s", "train one sex (1,008 bodies), s"),
        ("train_peak_mb", "train peak memory, MB"),
    ]
    lines = [
        "# Performance",
        "",
        f"Produced by `python -m bodysize_addon bench` on this machine ({os.cpu_count()} cores), "
        f"{time.strftime('%Y-%m-%d')}; medians of {repeats} runs. Training was timed for the female model only.",
        "",
        "| step | female | male |",
        "|---|---:|---:|",
    ]
    for key, label in names:
        vals = [rows[s].get(key) for s in SEXES]
        if all(v is None for v in vals):
            continue
        lines.append(f"| {label} | " + " | ".join("" if v is None else f"{v:.1f}" for v in vals) + " |")
    lines += [
        "",
        "Targets (issue 3): generate without refinement <= 100 ms, with refinement <= 500 ms; training",
        '1,000+ bodies of one sex <= 10 min within 8 GB. "generate" includes re-measuring the result for',
        "its report (one measure). Where refinement time goes: docs/refinement.md.",
    ]
    text = "\n".join(lines) + "\n"
    out.write_text(text, encoding="utf-8")
    return text


def run_cli(args) -> int:
    """``bench`` (see the module docstring)."""
    print(run(repeats=args.repeats, train=not args.no_train))
    return 0
