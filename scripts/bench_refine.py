"""Median timings and accuracy of bodysize_addon.refine on population bodies.

Usage: .venv/bin/python scripts/bench_refine.py [--repeat N] [--energy smooth|paper]
Prints, per case, the median wall time and the re-measured errors (mm).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bodysize_addon.keys import KEYS  # noqa: E402
from bodysize_addon.measure import measure  # noqa: E402
from bodysize_addon.refine import get_refiner, refine  # noqa: E402
from bodysize_build.population import synthesise  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--energy", default="smooth")
    args = ap.parse_args()
    pop = synthesise("female", 6, seed=3).vertices.astype(np.float64)
    t = time.perf_counter()
    get_refiner(args.energy)
    print(f"set-up (factorisation, once per process): {time.perf_counter() - t:.3f} s")
    v = pop[0]
    m0 = measure(v)
    cases = {"all 26 of another body": ({k: measure(pop[1])[k] for k in KEYS}, {k: 1.0 for k in KEYS})}
    for key, delta in (("waist_girth", 80.0), ("waist_girth", 150.0), ("stature", 200.0)):
        tg = dict(m0)
        tg[key] += delta
        w = {k: 0.5 for k in KEYS}
        w[key] = 1.0
        cases[f"{key} {delta:+.0f} mm, others held"] = (tg, w)
    for name, (tg, w) in cases.items():
        times, info = [], {}
        for _ in range(args.repeat):
            t = time.perf_counter()
            out = refine(v, tg, w, energy=args.energy, info=info)
            times.append(time.perf_counter() - t)
        got = measure(out)
        err = np.array([abs(got[k] - tg[k]) for k in KEYS])
        print(
            f"{name:36s} median {statistics.median(times):.3f} s  rounds {info['rounds']}  "
            f"solves {info['solve_s']:.3f} s  lsq {info['lsq_s']:.3f} s  locate {info['locate_s']:.3f} s  "
            f"| error mean {err.mean():.2f} max {err.max():.2f} mm ({KEYS[int(np.argmax(err))]})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
