"""A row of generated bodies, regions coloured and tape lines on, for the docs.

    .venv/bin/python scripts/render_bodies.py --out docs/img/bodies.png

Each body is generated with refinement from a few given measurements (the
rest predicted from ANSUR II), then all are rendered side by side with
Blender's Workbench engine (through the ``bpy`` module, headless).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

PEOPLE = [
    ("female", {"stature": 1540, "chest_girth": 820, "waist_girth": 660, "hip_girth": 900}),
    ("female", {"stature": 1720, "chest_girth": 1080, "waist_girth": 980, "hip_girth": 1180}),
    ("male", {"stature": 1700, "chest_girth": 1150, "waist_girth": 1080, "hip_girth": 1080}),
    ("male", {"stature": 1900, "chest_girth": 960, "waist_girth": 800, "hip_girth": 940}),
]
PALETTE = [
    [0.85, 0.75, 0.3],
    [0.25, 0.45, 0.8],
    [0.85, 0.35, 0.3],
    [0.3, 0.65, 0.35],
    [0.6, 0.35, 0.75],
    [0.6, 0.35, 0.75],
    [0.9, 0.55, 0.2],
    [0.9, 0.55, 0.2],
    [0.2, 0.7, 0.7],
    [0.2, 0.7, 0.7],
    [0.75, 0.35, 0.55],
    [0.75, 0.35, 0.55],
    [0.45, 0.35, 0.25],
    [0.45, 0.35, 0.25],
    [0.55, 0.65, 0.25],
    [0.55, 0.65, 0.25],
]


def main(argv=None) -> int:
    import numpy as np
    import render

    from bodysize_addon.generate import Generator
    from bodysize_addon.keys import KIND
    from bodysize_addon.measure import measure_with_contours
    from bodysize_addon.regions import load_regions
    from bodysize_addon.template import load_template

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "bodies.png"))
    args = ap.parse_args(argv)
    colours = load_regions().weights @ np.array(PALETTE)
    quads = load_template().quads
    meshes, lines, labels, x = [], [], [], 0.0
    gens = {}
    for sex, given in PEOPLE:
        gen = gens.setdefault(sex, Generator(sex))
        body = gen.generate(given, refine=True)
        v = body.vertices.copy()
        v[:, 0] += x - v[:, 0].min()
        meshes.append(dict(vertices=v, quads=quads, vertex_colors=colours))
        _, contours = measure_with_contours(v)
        for key, c in contours.items():
            if KIND[key] == "girth":
                lines += [dict(points=p, closed=True, color=(0.8, 0.1, 0.1), width=0.004) for p in c.polylines]
        labels.append(f"{sex} {given['stature']:g}")
        print(f"{sex}: " + ", ".join(f"{k} {body.measured[k]:.0f} (target {v_:g})" for k, v_ in given.items()))
        x = v[:, 0].max() + 0.15
    png = render.render(
        args.out,
        meshes=meshes,
        polylines=lines,
        views=("front",),
        size=(1800, 900),
        title="bodysize: " + " | ".join(labels) + " mm (regions coloured, girth tapes red)",
    )
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
