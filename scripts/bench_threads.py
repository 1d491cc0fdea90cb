"""Refined and unrefined ``generate`` with a one-thread and a multi-thread BLAS, alternated.

numpy's BLAS (OpenBLAS here) starts its threads on the first large product and keeps them
spinning between calls.  Blender's own numpy runs that way; the batch command's workers and
the command line's body commands (``threads.BODY_COMMANDS``) run with one thread.  This
script starts one child process per thread count and round (the count must be set before
numpy loads), alternating, each generating the same held-out ANSUR II people (all 26 given)
after a warm-up body, and prints per thread count the median wall time and CPU time (all
threads) of a body.

Usage: .venv/bin/python scripts/bench_threads.py [--sex male] [--n 20] [--rounds 2] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
sys.path.insert(0, ".")
from bodysize_addon.ansur import read_ansur_split
from bodysize_addon.generate import Generator
from bodysize_addon.keys import KEYS
sex, n, refine = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
people = [dict(zip(KEYS, map(float, row))) for row in read_ansur_split(sex, "test")[: n + 1]]
gen = Generator(sex)
gen.generate(people[0], refine=refine)
wall, cpu = [], []
for p in people[1:]:
    w, c = time.perf_counter(), time.process_time()
    gen.generate(p, refine=refine)
    wall.append(time.perf_counter() - w)
    cpu.append(time.process_time() - c)
print(json.dumps({"wall": wall, "cpu": cpu}))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sex", default="male", choices=("female", "male"))
    ap.add_argument("--n", type=int, default=20, help="held-out people a child generates")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    got = {(t, r): {"wall": [], "cpu": []} for t in args.threads for r in (False, True)}
    for rnd in range(args.rounds):
        for refine in (False, True):
            for t in args.threads if rnd % 2 == 0 else args.threads[::-1]:
                env = {**os.environ, "OPENBLAS_NUM_THREADS": str(t), "OMP_NUM_THREADS": str(t)}
                out = subprocess.run(
                    [sys.executable, "-c", CHILD, args.sex, str(args.n), "1" if refine else "0"],
                    cwd=ROOT,
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                )
                times = json.loads(out.stdout.strip().splitlines()[-1])
                for k in ("wall", "cpu"):
                    got[t, refine][k] += times[k]
        print(f"round {rnd + 1}/{args.rounds} done", file=sys.stderr)
    print(f"{args.sex}, {args.n} held-out people x {args.rounds} rounds, all 26 given; ms per body (median / mean)")
    print("| BLAS threads | unrefined wall | unrefined CPU | refined wall | refined CPU |")
    print("|---:|---:|---:|---:|---:|")
    for t in args.threads:
        cells = []
        for refine in (False, True):
            for k in ("wall", "cpu"):
                v = 1000 * np.array(got[t, refine][k])
                cells.append(f"{np.median(v):.0f} / {v.mean():.0f}")
        print(f"| {t} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
