"""Batch throughput: bodies/s for 1 and 2 local workers and a Dask LocalCluster, with and without refinement.

    .venv/bin/python scripts/bench_batch.py [--rows 48] [--refined-rows 16] [--workers 2]

The CSV is real people: a seeded sample of ANSUR II (female and male in the
survey's proportions), each row giving stature, chest, waist and hip girth
as a sizing survey would; the other 22 are predicted.  Every configuration
writes OBJ files into a temporary folder.  Printed per run: wall time and
bodies/s including start-up (spawning workers, loading the models), the
steady rate after the first finished task (its speed-up over the first
configuration), the workers' CPU seconds per body (wCPU: the work itself,
independent of how loaded the machine is), this process's CPU seconds per
body (cCPU: writing files and the manifest), and the workers' peak resident
memory.  Also checks that every configuration wrote the same bytes.
A benchmark that prints numbers, not a test.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bodysize_addon import batch  # noqa: E402
from bodysize_addon.ansur import read_ansur  # noqa: E402
from bodysize_addon.keys import INDEX  # noqa: E402

GIVEN = ("stature", "chest_girth", "waist_girth", "hip_girth")


def survey_csv(path: Path, n: int, seed: int = 13) -> Path:
    """``n`` ANSUR II people (both sexes, survey proportions) with four given values each."""
    people = [(sex, row) for sex in ("female", "male") for row in read_ansur(sex)]
    pick = np.random.default_rng(seed).permutation(len(people))[:n]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "sex", *GIVEN])
        for i in sorted(pick):
            sex, values = people[i]
            w.writerow([f"{sex[0]}{i:05d}", sex, *(f"{values[INDEX[k]]:.0f}" for k in GIVEN)])
    return path


def digest(out: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(out.glob("*.obj")):
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()[:16]


def steady_rate(res) -> float:
    """Rows/s between the first and the last finished task (start-up excluded)."""
    if len(res.finished) < 2:
        return float("nan")
    (t0, _), rest = res.finished[0], res.finished[1:]
    return sum(n for _, n in rest) / (rest[-1][0] - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=48, help="rows of the unrefined runs")
    ap.add_argument("--refined-rows", type=int, default=16, help="rows of the refined runs")
    ap.add_argument("--workers", type=int, default=2, help="workers of the parallel runs")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args(argv)
    configs = [("local", 1), ("local", args.workers)] + ([] if args.no_dask else [("dask", args.workers)])
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        tmp = Path(tmp)
        print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())} ({os.cpu_count()} cores)")
        print(
            f"{'refine':>6} {'engine':>6} {'workers':>7} {'rows':>5} {'wall s':>7} {'bodies/s':>8} "
            f"{'steady/s':>8} {'speed-up':>8} {'wCPU s/b':>9} {'cCPU s/b':>9} {'worker MB':>9}  files"
        )
        for refine, n in ((False, args.rows), (True, args.refined_rows)):
            src = survey_csv(tmp / f"people_{n}.csv", n)
            base = None
            for engine, workers in configs:
                out = tmp / f"{'r' if refine else 'n'}_{engine}_{workers}"
                cpu0 = time.process_time()
                res = batch.run_batch(
                    src, out, workers=workers, engine=engine, refine=refine, progress=False, stream=io.StringIO()
                )
                client_cpu = time.process_time() - cpu0
                worker_cpu = sum(v for v in res.worker_cpu_s.values() if v)
                assert not res.failed, res.failed[:3]
                rate = res.total / res.seconds
                steady = steady_rate(res)
                base = base or steady
                rss = max((v for v in res.worker_rss_mb.values() if v), default=float("nan"))
                print(
                    f"{'yes' if refine else 'no':>6} {engine:>6} {workers:>7} {res.total:>5} {res.seconds:7.1f} "
                    f"{rate:8.2f} {steady:8.2f} {steady / base:7.2f}x {worker_cpu / res.total:9.2f} "
                    f"{client_cpu / res.total:9.3f} {rss:9.0f}  {digest(out)}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
