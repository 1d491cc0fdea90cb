"""Compare the synthetic population's 26 measurements with ANSUR II, per sex.

Usage (from the repository root):

    .venv/bin/python scripts/population_report.py --n 300 --seed 0 > /tmp/report.md

Prints a Markdown table per sex (mean and SD of each measurement in the
population and in ANSUR II, and the difference of means in ANSUR SDs) and
the synthesis speed; progress goes to stderr.  The table in
``docs/population.md`` is this output.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bodysize_addon.ansur import read_ansur  # noqa: E402
from bodysize_addon.keys import KEYS, SEXES  # noqa: E402
from bodysize_addon.measure import measure  # noqa: E402
from bodysize_build import population  # noqa: E402


def measure_population(vertices: np.ndarray) -> np.ndarray:
    """(N, 26) float64 mm, columns in KEYS order, for (N, 13380, 3) bodies."""
    rows = []
    for i, v in enumerate(vertices):
        m = measure(v.astype(np.float64))
        rows.append([m[k] for k in KEYS])
        if (i + 1) % 50 == 0:
            print(f"measured {i + 1}/{len(vertices)}", file=sys.stderr, flush=True)
    return np.array(rows)


def table(sex: str, pop: np.ndarray, ansur: np.ndarray) -> str:
    lines = [
        f"#### {sex.capitalize()} (population n = {len(pop)}, ANSUR II n = {len(ansur)})",
        "",
        "| measurement | population mean ± SD | ANSUR II mean ± SD | Δ mean / ANSUR SD | SD ratio |",
        "|---|---:|---:|---:|---:|",
    ]
    pm, ps = pop.mean(axis=0), pop.std(axis=0, ddof=1)
    am, asd = ansur.mean(axis=0), ansur.std(axis=0, ddof=1)
    for i, k in enumerate(KEYS):
        z = (pm[i] - am[i]) / asd[i]
        cell = f"**{z:+.2f}**" if abs(z) >= 1.0 else f"{z:+.2f}"  # bold: off by an SD or more
        lines.append(
            f"| {k} | {pm[i]:.0f} ± {ps[i]:.0f} | {am[i]:.0f} ± {asd[i]:.0f} | {cell} |" f" {ps[i] / asd[i]:.2f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=300, help="bodies per sex (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data-dir", default=None, help="folder of the ANSUR II CSVs")
    args = parser.parse_args(argv)
    out = []
    population.load_target_matrix(lambda msg: print(msg, file=sys.stderr))
    for sex in SEXES:
        t0 = time.perf_counter()
        pop = population.synthesise(sex, args.n, args.seed)
        dt = time.perf_counter() - t0
        print(f"{sex}: {args.n} bodies in {dt:.2f} s ({args.n / dt:.0f} bodies/s)", file=sys.stderr)
        out.append(f"<!-- {sex}: synthesised {args.n} bodies at {args.n / dt:.0f} bodies/s -->")
        out.append(table(sex, measure_population(pop.vertices), read_ansur(sex, args.data_dir)))
        out.append("")
    print(f"Command: `.venv/bin/python scripts/population_report.py --n {args.n} --seed {args.seed}`\n")
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
