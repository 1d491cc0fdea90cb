"""A generated, rigged body in a pose, rendered with Workbench for docs/rig.md.

    .venv/bin/python scripts/render_posed.py --out docs/img/posed.png

The body (female, stature 1650, waist 740 mm) gets the default rig through
``services.rig_object.add_rig``; a few pose bones are rotated, the deformed mesh
is read from the evaluated depsgraph (Armature modifier applied) and drawn
with ``scripts/render.py`` together with the posed skeleton (red lines on
top; face and finger bones left out for legibility).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
PKG = "bodysize_render_ext"

# bone -> XYZ Euler (degrees) in the bone's local frame
POSE = {
    "lowerarm01.L": (90, 0, 0),
    "upperarm01.R": (0, 0, -50),
    "lowerarm01.R": (60, 0, 0),
    "upperleg01.L": (-45, 0, 0),
    "lowerleg01.L": (60, 0, 0),
    "neck02": (0, 20, 0),
}
FACE = (
    "levator",
    "oculi",
    "orbicularis",
    "oris",
    "risorius",
    "temporalis",
    "tongue",
    "special",
    "eye",
    "jaw",
    "finger",
    "metacarpal",
    "toe",
    "breast",
)


def main(argv=None) -> int:
    import bpy
    import numpy as np
    import render

    from bodysize_addon.generate import Generator
    from bodysize_addon.template import load_template

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs/img/posed.png"))
    args = ap.parse_args(argv)

    spec = importlib.util.spec_from_file_location(PKG, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PKG] = module
    spec.loader.exec_module(module)
    rig_ops = importlib.import_module(f"{PKG}.services.rig_object")
    body_object = importlib.import_module(f"{PKG}.services.body_object")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    body = Generator("female").generate({"stature": 1650.0, "waist_girth": 740.0}, refine=True)
    obj = body_object.create_body_object(bpy.context.scene.collection, body, name="Posed", select=False)
    arm = rig_ops.add_rig(obj, body.vertices, "default")
    for name, deg in POSE.items():
        pb = arm.pose.bones[name]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = [math.radians(d) for d in deg]
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    v = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", v)
    ev.to_mesh_clear()
    v = v.reshape(-1, 3).astype(np.float64)
    lines = [
        dict(
            points=np.array([pb.head, pb.tail], dtype=np.float64),
            closed=False,
            color=(0.85, 0.1, 0.1, 1.0),
            width=0.008,
        )
        for pb in arm.pose.bones
        if not pb.name.startswith(FACE)
    ]
    out = render.render(
        args.out,
        meshes=[dict(vertices=v, quads=load_template().quads)],
        polylines=lines,
        views=("front", 45, "side"),
        size=(1500, 900),
        title="default rig, posed: left forearm 90°, right arm, left leg, neck",
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
