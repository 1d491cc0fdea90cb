"""Median timings and accuracy of bodysize_addon.refine on population bodies.

Usage: .venv/bin/python scripts/bench_refine.py [--repeat N] [--energy smooth|paper]
Prints, per case, the median wall time and the re-measured errors (mm); then how often a
girth's hull was reused between least-squares evaluations, and what the check costs against
a new qhull on the template's tapes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bodysize_addon.refine as refine_module  # noqa: E402
from bodysize_addon.gauges import hull_order  # noqa: E402
from bodysize_addon.geometry import plane_basis  # noqa: E402
from bodysize_addon.keys import KEYS  # noqa: E402
from bodysize_addon.measure import locate, measure  # noqa: E402
from bodysize_addon.refine import get_refiner, refine  # noqa: E402
from bodysize_addon.template import load_template  # noqa: E402
from bodysize_build.population import synthesise  # noqa: E402


def _count_hull_reuse() -> dict:
    """Wrap refine's hull_order to count evaluations that kept the previous hull."""
    count = {"kept": 0, "new": 0}

    def counted(q, guess=None):
        h = hull_order(q, guess)
        if guess is not None:
            count["kept" if h is guess else "new"] += 1
        return h

    refine_module.hull_order = counted
    return count


def _hull_timings(n: int = 300) -> None:
    v = load_template().vertices
    gauges = locate(v)
    for key in ("chest_girth", "waist_girth", "neck_base_girth", "calf_girth"):
        leaf = gauges[key].parts[0] if gauges[key].parts else gauges[key]
        q = (leaf.P @ v) @ plane_basis(leaf.normal).T
        h = hull_order(q)
        fresh, kept = [], []
        for _ in range(n):
            t = time.perf_counter()
            hull_order(q)
            fresh.append(time.perf_counter() - t)
            t = time.perf_counter()
            hull_order(q, h)
            kept.append(time.perf_counter() - t)
        print(
            f"hull of {key} ({len(q)} points): qhull {1e6 * statistics.median(fresh):.0f} us, "
            f"checked reuse {1e6 * statistics.median(kept):.0f} us"
        )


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
    reuse = _count_hull_reuse()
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
    evals = reuse["kept"] + reuse["new"]
    print(f"girth hulls kept from the previous evaluation: {reuse['kept']} of {evals}")
    _hull_timings()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
