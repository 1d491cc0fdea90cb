"""How much the neck base girth's side clip binds on the training bodies.

Usage: .venv/bin/python scripts/neck_clip.py [--width 0.9] [--every 14]
Measures neck_base_girth on every ``--every``-th synthetic body and every
``--every // 2``-th fitted person of ``build/population_mix_{sex}.npz`` (``make
model`` builds them) with today's clip (``definitions.NECK_HALF_WIDTH``), with
``--width`` and with no clip, and prints per sex and kind how many bodies
change and by how much (mm).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import bodysize_addon.definitions as definitions  # noqa: E402
from bodysize_addon.measure import locate  # noqa: E402

N_SYNTHETIC = 1120  # population_mix: the synthetic bodies first, then the fitted people


def neck(v: np.ndarray, width: float) -> float:
    definitions.NECK_HALF_WIDTH = width
    return locate(v, upright=False)["neck_base_girth"].evaluate(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=float, default=0.9)
    ap.add_argument("--every", type=int, default=14)
    args = ap.parse_args()
    today = definitions.NECK_HALF_WIDTH
    for sex in ("female", "male"):
        vertices = np.load(ROOT / f"build/population_mix_{sex}.npz", allow_pickle=False)["vertices"]
        for kind, idx in (
            ("synthetic", np.arange(0, N_SYNTHETIC, args.every)),
            ("fitted", np.arange(N_SYNTHETIC, len(vertices), max(args.every // 2, 1))),
        ):
            rows = np.array([[neck(vertices[i].astype(np.float64), w) for w in (today, args.width, 1e3)] for i in idx])
            wider, free = rows[:, 1] - rows[:, 0], rows[:, 2] - rows[:, 0]
            print(
                f"{sex} {kind}: {len(idx)} bodies; clip {args.width} vs {today}: {(np.abs(wider) > 0.1).sum()} change, "
                f"mean {wider.mean():+.1f} max {wider.max():+.1f} mm; no clip: {(np.abs(free) > 0.1).sum()} change, "
                f"mean {free.mean():+.1f} max {free.max():+.1f} mm"
            )
    definitions.NECK_HALF_WIDTH = today
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
