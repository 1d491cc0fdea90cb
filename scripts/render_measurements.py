"""Picture of the measurement contours on a body (Workbench, via the shared ``scripts/render.py``).

    .venv/bin/python scripts/render_measurements.py --out docs/img/measurements.png
    .venv/bin/python scripts/render_measurements.py \
        --target macrodetails/universal-male-young-maxmuscle-maxweight.target.gz \
        --out docs/img/measurements_male_heavy.png --views front side --size 1000 900

Without a body file the template is used, optionally deformed by MakeHuman
targets (weight 1 each, needs ``anny``).  The 26 values are printed too.  Girths are red loops, heights
blue verticals (offset beside the body), lengths green, breadths orange.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import render  # noqa: E402  (scripts/render.py)

from bodysize_addon.keys import KIND  # noqa: E402
from bodysize_addon.measure import measure_with_contours  # noqa: E402
from bodysize_addon.meshio import read_mesh  # noqa: E402
from bodysize_addon.template import load_template  # noqa: E402
from bodysize_build import makehuman as mh  # noqa: E402

COLORS = {
    "girth": (0.85, 0.1, 0.1, 1.0),
    "height": (0.1, 0.3, 0.9, 1.0),
    "length": (0.0, 0.6, 0.2, 1.0),
    "breadth": (0.95, 0.55, 0.0, 1.0),
}


def body_from_targets(targets) -> np.ndarray:
    """Template vertices (13380, 3) plus each MakeHuman target at weight 1."""
    v = load_template().vertices.copy()
    for rel in targets:
        idx, off = mh.read_target(rel)
        keep = idx < len(v)
        v[idx[keep]] += off[keep]
    return v


def polylines_for(vertices, contours) -> list[dict]:
    """render.py polylines for every contour; heights are drawn beside the body so they stay readable."""
    out = []
    x_min, y_max = vertices[:, 0].min(), vertices[:, 1].max()
    heights = [k for k in contours if KIND[k] == "height"]
    for key, c in contours.items():
        kind = KIND[key]
        for poly in c.polylines:
            p = np.array(poly, dtype=float)
            if kind == "height":
                p[:, 0] = x_min - 0.04 - 0.025 * heights.index(key)
                p[:, 1] = y_max + 0.04 + 0.025 * heights.index(key)
            out.append(dict(points=p, closed=c.closed, color=COLORS[kind], width=0.006))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("body", nargs="?", help="OBJ/PLY body (default: the template + --target)")
    ap.add_argument("--target", action="append", default=[], help="MakeHuman target relpath (repeatable)")
    ap.add_argument("--out", required=True, help="output PNG")
    ap.add_argument("--views", nargs="+", default=["front", "side", "back"])
    ap.add_argument("--size", nargs=2, type=int, default=[1500, 1000])
    ap.add_argument("--title", default=None)
    args = ap.parse_args(argv)
    v = read_mesh(args.body) if args.body else body_from_targets(args.target)
    values, contours = measure_with_contours(v)
    title = args.title or (
        f"bodysize measurements: stature {values['stature']:.0f} mm, chest {values['chest_girth']:.0f} mm"
    )
    render.render(
        args.out,
        meshes=[dict(vertices=v, quads=load_template().quads)],
        polylines=polylines_for(v, contours),
        views=args.views,
        size=tuple(args.size),
        title=title,
    )
    for key, val in values.items():
        print(f"{key:18s} {val:8.1f} mm")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
