"""Picture of the 16 body regions and their overlap bands on the template.

    .venv/bin/python scripts/render_regions.py --out docs/img/regions.png

Each region gets its own colour; inside a band the colour is the weighted
blend of the two regions' colours, lightened towards white so the bands
stand out as pale stripes between the regions.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import render  # noqa: E402

from bodysize_addon.regions import REGION_NAMES, load_regions  # noqa: E402
from bodysize_addon.template import load_template  # noqa: E402

# One colour per region (sRGB), neighbours clearly different.
PALETTE = {
    "head_neck": (0.95, 0.80, 0.25),
    "chest": (0.20, 0.45, 0.80),
    "abdomen": (0.90, 0.35, 0.30),
    "pelvis": (0.35, 0.70, 0.35),
    "upper_arm.L": (0.60, 0.35, 0.75),
    "upper_arm.R": (0.60, 0.35, 0.75),
    "forearm.L": (0.95, 0.55, 0.15),
    "forearm.R": (0.95, 0.55, 0.15),
    "hand.L": (0.30, 0.75, 0.80),
    "hand.R": (0.30, 0.75, 0.80),
    "thigh.L": (0.85, 0.40, 0.65),
    "thigh.R": (0.85, 0.40, 0.65),
    "shank.L": (0.45, 0.35, 0.25),
    "shank.R": (0.45, 0.35, 0.25),
    "foot.L": (0.55, 0.60, 0.20),
    "foot.R": (0.55, 0.60, 0.20),
}
BAND_LIGHTEN = 0.55


def region_colors(regions) -> np.ndarray:
    """(13380, 4) RGBA per vertex: blended region colours, bands lightened."""
    pal = np.array([PALETTE[n] for n in REGION_NAMES])
    rgb = regions.weights.astype(np.float64) @ pal
    band = regions.membership.sum(axis=1) == 2
    rgb[band] = rgb[band] + BAND_LIGHTEN * (1.0 - rgb[band])
    return np.column_stack([rgb, np.ones(len(rgb))])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE.parent / "docs" / "img" / "regions.png"))
    parser.add_argument("--size", nargs=2, type=int, default=[1500, 800], metavar=("W", "H"))
    parser.add_argument("--views", nargs="+", default=["front", "side", "back"])
    args = parser.parse_args(argv)
    t = load_template()
    r = load_regions()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    render.render(
        args.out,
        meshes=[dict(vertices=t.vertices, quads=t.quads, vertex_colors=region_colors(r))],
        views=args.views,
        size=tuple(args.size),
        title="bodysize: 16 regions, overlap bands pale (front, left side, back)",
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
