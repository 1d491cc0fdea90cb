"""Refined ``generate`` under several settings of its refinement, interleaved on the same held-out people.

A setting is a set of values for generate's and refine's module constants (the fit weights,
``HINGE_WEIGHT``, refine's round tolerance ``tol_mm``, ...).  For every held-out ANSUR II person (all 26 given),
each setting makes the refined body in turn, in one process, so the machine's drifting speed
touches all settings alike.  Prints per setting: median and mean process time of ``generate``
(ms), refine calls a body (the first plus generate's further passes), mean absolute error of
the 26 (mm), bodies with every value within 2 mm, the worst miss (mm), and the median
smoothness energy of the refinement displacements (summed over a body's calls).

"before" is the settings of 2026-12-17 (fit weights 1.0 / 0.5, ``tol_mm`` 0.5); "now" is the
code's defaults.  ``--setting NAME='{"GIVEN_WEIGHT": 2, "tol_mm": 1.0}'`` adds one (generate's
or else refine's constants by name; ``tol_mm`` and ``max_rounds`` are refine's keyword defaults).

Usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_passes.py --sex female [--first 1] [--n 60]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bodysize_addon.generate as generate_module  # noqa: E402
import bodysize_addon.refine as refine_module  # noqa: E402
from bodysize_addon.ansur import read_ansur_split  # noqa: E402
from bodysize_addon.keys import KEYS  # noqa: E402

BEFORE = {"GIVEN_WEIGHT": 1.0, "PREDICTED_WEIGHT": 0.5, "GIVEN_ONLY_PREDICTED_WEIGHT": 0.02, "tol_mm": 0.5}
REFINE_KWARGS = ("tol_mm", "max_rounds")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sex", default="female", choices=("female", "male"))
    ap.add_argument("--first", type=int, default=1, help="first held-out person (0 is the warm-up)")
    ap.add_argument("--n", type=int, default=60, help="held-out people")
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=JSON")
    args = ap.parse_args()
    settings = {"before": BEFORE, "now": {}}
    for s in args.setting:
        name, _, spec = s.partition("=")
        settings[name] = json.loads(spec)
    real_refine = refine_module.refine

    def module_of(name):
        return generate_module if hasattr(generate_module, name) else refine_module

    defaults = {k: getattr(module_of(k), k) for v in settings.values() for k in v if k not in REFINE_KWARGS}
    kw_defaults = dict(real_refine.__kwdefaults__)
    tally = {"calls": 0, "smooth": 0.0}

    def counted(*a, **kw):
        out = real_refine(*a, **kw)
        tally["calls"] += 1
        tally["smooth"] += kw["info"].get("smooth_energy", 0.0)
        return out

    refine_module.refine = counted
    people = [{k: float(v) for k, v in zip(KEYS, row)} for row in read_ansur_split(args.sex, "test")]
    gen = generate_module.Generator(args.sex)
    gen.generate(people[0])  # warm every cache
    rows = {name: {"t": [], "calls": [], "err": [], "worst": [], "smooth": []} for name in settings}
    for p in people[args.first : args.first + args.n]:
        for name, setting in settings.items():
            for k, v in defaults.items():
                setattr(module_of(k), k, setting.get(k, v))
            for k in REFINE_KWARGS:
                real_refine.__kwdefaults__[k] = setting.get(k, kw_defaults[k])
            tally.update(calls=0, smooth=0.0)
            t = time.process_time()
            body = gen.generate(p)
            r = rows[name]
            r["t"].append(time.process_time() - t)
            e = np.array([abs(body.measured[k] - p[k]) for k in KEYS])
            r["err"].append(e.mean())
            r["worst"].append(e.max())
            r["calls"].append(tally["calls"])
            r["smooth"].append(tally["smooth"])
    print(f"{args.sex}, held-out people {args.first}..{args.first + args.n - 1}, all 26 given, refined; process time")
    print("| setting | median ms | mean ms | refine calls | mean abs error mm | within 2 mm | worst mm | smoothness |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        worst = np.array(r["worst"])
        print(
            f"| {name} | {1000 * np.median(r['t']):.0f} | {1000 * np.mean(r['t']):.0f} | {np.mean(r['calls']):.2f} "
            f"| {np.mean(r['err']):.3f} | {100 * np.mean(worst <= 2.0):.1f} % | {worst.max():.2f} "
            f"| {np.median(r['smooth']):.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
