"""Benchmark and accuracy check of the deformation codec (encoding + Decoder).

Prints median wall times of the Decoder set-up, encode, and decode (an exact
code, a blend of two bodies' codes, a code with noise), the Gauss-Newton
iterations, and round-trip errors after rigid alignment, for bodies made from
MakeHuman targets.  Usage::

    .venv/bin/python scripts/bench_codec.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bodysize_addon.decoding import Decoder  # noqa: E402
from bodysize_addon.encoding import encode, encode_many, rigid_align  # noqa: E402
from bodysize_addon.template import load_template  # noqa: E402
from bodysize_build import makehuman  # noqa: E402

BODIES = {
    "male": ("caucasian-male-young",),
    "female": ("caucasian-female-young",),
    "male heavy": ("caucasian-male-young", "universal-male-young-maxmuscle-maxweight"),
    "female thin": ("caucasian-female-young", "universal-female-young-averagemuscle-minweight"),
    "tall": ("caucasian-male-young", "height/male-young-averagemuscle-averageweight-maxheight"),
    "short": ("caucasian-female-young", "height/female-young-averagemuscle-averageweight-minheight"),
    "old heavy": ("caucasian-female-old", "universal-female-old-averagemuscle-maxweight"),
}


def make_body(template, names) -> np.ndarray:
    v = template.vertices.copy()
    for name in names:
        idx, off = makehuman.read_target(f"macrodetails/{name}.target.gz")
        keep = idx < len(v)
        v[idx[keep]] += off[keep]
    return v


def median_time(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def error_mm(x: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    d = np.linalg.norm(rigid_align(x, ref) - ref, axis=1) * 1e3
    return float(d.max()), float(d.mean())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)
    r = args.repeat
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    template = load_template()
    t_setup, dec = median_time(lambda: Decoder(template), max(3, r // 2))
    print(
        f"Decoder set-up             {t_setup * 1e3:8.1f} ms  (factorisations: {dec.factorizations}, "
        f"tree depth {dec.tree_depth})"
    )
    bodies = {k: make_body(template, v) for k, v in BODIES.items()}
    codes = {k: encode(v) for k, v in bodies.items()}

    t_enc, _ = median_time(lambda: encode(bodies["male"]), r)
    print(f"encode                     {t_enc * 1e3:8.1f} ms")
    batch = np.stack(list(bodies.values()))
    t_many, _ = median_time(lambda: encode_many(batch), max(1, r // 3))
    print(f"encode_many                {t_many / len(batch) * 1e3:8.1f} ms per body ({len(batch)} bodies)")

    print("\nround trip (exact codes): max / mean vertex error after rigid alignment")
    for name, code in codes.items():
        t, x = median_time(lambda code=code: dec.decode(code), r)
        mx, mean = error_mm(x, bodies[name])
        print(
            f"  {name:12s} decode {t * 1e3:6.1f} ms  GN steps {dec.last_iterations}  " f"error {mx:.2e} / {mean:.2e} mm"
        )

    print("\nblends: decode(mean of two codes) vs the vertex mean of the two bodies")
    for a, b in [
        ("male", "tall"),
        ("female", "short"),
        ("male", "male heavy"),
        ("female", "female thin"),
        ("male", "female"),
    ]:
        code = 0.5 * (codes[a] + codes[b])
        ref = 0.5 * (bodies[a] + bodies[b])
        t, x = median_time(lambda code=code: dec.decode(code), r)
        mx, mean = error_mm(x, ref)
        costs = ", ".join(f"{c:.3g}" for c in dec.last_costs)
        print(
            f"  {a} + {b:12s} decode {t * 1e3:6.1f} ms  GN steps {dec.last_iterations} "
            f"(last step {dec.last_step:.1e} rad; cost {costs})  error {mx:.2f} / {mean:.2f} mm"
        )

    print("\nnoise: code of 'male' + N(0, sigma) on every entry")
    rng = np.random.default_rng(0)
    for sigma in (0.001, 0.01, 0.05):
        code = codes["male"] + rng.normal(0.0, sigma, codes["male"].shape)
        t, x = median_time(lambda code=code: dec.decode(code), r)
        mx, mean = error_mm(x, bodies["male"])
        print(
            f"  sigma {sigma:<6} decode {t * 1e3:6.1f} ms  GN steps {dec.last_iterations}  "
            f"error {mx:.2f} / {mean:.2f} mm  finite {bool(np.isfinite(x).all())}"
        )

    print("\nconvergence of one blend (male + female) with a fixed number of Gauss-Newton steps")
    code = 0.5 * (codes["male"] + codes["female"])
    ref = Decoder(template, tol=0.0, max_iter=20).decode(code)
    for steps in (0, 1, 2, 3, 4):
        d = Decoder.__new__(Decoder)
        d.__dict__.update(dec.__dict__)
        d.tol, d.max_iter = 0.0, steps
        t, x = median_time(lambda d=d: d.decode(code), r)
        print(
            f"  {steps} steps: {t * 1e3:6.1f} ms, max distance to the converged body "
            f"{np.abs(x - ref).max() * 1e3:.4f} mm"
        )

    many = np.stack([codes["male"], codes["female"], 0.5 * (codes["male"] + codes["female"])])
    t, _ = median_time(lambda: dec.decode_many(many), max(1, r // 3))
    print(f"\ndecode_many                {t / len(many) * 1e3:8.1f} ms per body ({len(many)} bodies)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
