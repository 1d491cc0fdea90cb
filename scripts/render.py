"""Headless Workbench renderer for meshes and polylines (shared picture maker).

Runs with the project interpreter, which has the ``bpy`` 5.0.1 module::

    .venv/bin/python scripts/render.py BODY.obj --out body.png --views front side

From another script::

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import render
    render.render("out.png",
                  meshes=[dict(vertices=v, quads=q, face_colors=None, vertex_colors=None)],
                  polylines=[dict(points=p, closed=True, color=(1, 0, 0, 1), width=0.004)],
                  views=("front", "side"), size=(1200, 900), title="My body")

Every call starts from an empty factory scene, so calls are independent.
Each view is rendered by its own orthographic camera; all views share one
scale (a metre is the same number of pixels in every panel) and are
composed side by side, over white, into one PNG.  Colours are sRGB in 0..1;
alpha is ignored (Workbench draws opaque surfaces).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

# Camera azimuth about +Z in degrees; 0 looks at the body's front (camera on -Y).
VIEW_AZIMUTH = {"front": 0.0, "left": 90.0, "side": 90.0, "back": 180.0, "right": 270.0}
DEFAULT_GREY = (0.80, 0.80, 0.80, 1.0)
MARGIN = 0.04  # fraction of the panel left empty around the framed objects


def _bpy():
    import bpy  # imported lazily so ``--help`` works without the module

    return bpy


def _azimuth(view) -> float:
    """View name (see VIEW_AZIMUTH) or a number of degrees -> radians."""
    if isinstance(view, str):
        if view not in VIEW_AZIMUTH:
            raise ValueError(f"unknown view {view!r}; use one of {sorted(VIEW_AZIMUTH)} or degrees")
        return math.radians(VIEW_AZIMUTH[view])
    return math.radians(float(view))


def _rgba(colors, n: int, what: str) -> np.ndarray:
    """(n, 3|4) or one (3|4,) colour -> (n, 4) float32 RGBA."""
    c = np.asarray(colors, dtype=np.float32)
    if c.ndim == 1:
        c = np.broadcast_to(c, (n, c.shape[0]))
    if c.shape[0] != n or c.shape[1] not in (3, 4):
        raise ValueError(f"{what} has shape {c.shape}, expected ({n}, 3) or ({n}, 4)")
    if c.shape[1] == 3:
        c = np.concatenate([c, np.ones((n, 1), np.float32)], axis=1)
    return np.ascontiguousarray(np.clip(c, 0.0, 1.0))


def _set_corner_colors(mesh, corner_rgba: np.ndarray) -> None:
    """Store (n_loops, 4) sRGB colours as the mesh's active face-corner colour attribute."""
    attr = mesh.color_attributes.new(name="Col", type="BYTE_COLOR", domain="CORNER")
    attr.data.foreach_set("color_srgb", corner_rgba.ravel())
    mesh.color_attributes.active_color = attr
    mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index


def _add_mesh(scene, name: str, spec: dict):
    """One mesh dict -> a linked object carrying a corner colour attribute."""
    bpy = _bpy()
    v = np.asarray(spec["vertices"], dtype=np.float64)
    f = np.asarray(spec.get("quads", spec.get("faces")), dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{name}: vertices must be (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] not in (3, 4) or (f.size and (f.min() < 0 or f.max() >= len(v))):
        raise ValueError(f"{name}: quads must be (m, 4) (or (m, 3)) indices into the vertices")
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(v.tolist(), [], f.tolist())
    if spec.get("smooth", True):
        mesh.shade_smooth()
    mesh.update()
    loops = f.ravel()  # from_pydata keeps face and corner order
    if spec.get("face_colors") is not None:
        fc = _rgba(spec["face_colors"], len(f), f"{name}: face_colors")
        corner = np.repeat(fc, f.shape[1], axis=0)
    elif spec.get("vertex_colors") is not None:
        corner = _rgba(spec["vertex_colors"], len(v), f"{name}: vertex_colors")[loops]
    else:
        corner = np.broadcast_to(np.asarray(spec.get("color", DEFAULT_GREY), np.float32), (len(loops), 4))
    _set_corner_colors(mesh, np.ascontiguousarray(corner, dtype=np.float32))
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


def _add_polyline(scene, name: str, spec: dict):
    """A polyline as a bevelled curve, converted to a coloured mesh (colour by attribute)."""
    bpy = _bpy()
    p = np.asarray(spec["points"], dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise ValueError(f"{name}: points must be (k >= 2, 3), got {p.shape}")
    curve = bpy.data.curves.new(name, type="CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = 0.5 * float(spec.get("width", 0.004))
    curve.bevel_resolution = 2
    curve.use_fill_caps = True
    spline = curve.splines.new("POLY")
    spline.points.add(len(p) - 1)
    spline.points.foreach_set("co", np.column_stack([p, np.ones(len(p))]).ravel())
    spline.use_cyclic_u = bool(spec.get("closed", False))
    cobj = bpy.data.objects.new(name + "_curve", curve)
    scene.collection.objects.link(cobj)
    # Workbench colours every object by attribute when any is, so the tube becomes a mesh too.
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(cobj.evaluated_get(depsgraph))
    bpy.data.objects.remove(cobj)
    bpy.data.curves.remove(curve)
    color = _rgba(spec.get("color", (0.9, 0.1, 0.1, 1.0)), 1, f"{name}: color")[0]
    _set_corner_colors(mesh, np.ascontiguousarray(np.broadcast_to(color, (len(mesh.loops), 4))))
    obj = bpy.data.objects.new(name, mesh)
    obj.show_in_front = bool(spec.get("in_front", True))
    scene.collection.objects.link(obj)
    return obj


def _setup_scene(width: int, height: int, light: str):
    bpy = _bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True  # composed over white in numpy
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.display.render_aa = "8"
    scene.view_settings.view_transform = "Standard"  # colours come out as given
    sh = scene.display.shading
    sh.light = light
    sh.color_type = "VERTEX"  # Workbench "Attribute": the active colour attribute
    sh.show_backface_culling = False
    if light == "STUDIO":
        sh.show_cavity = False
        sh.show_specular_highlight = False
    cam_data = bpy.data.cameras.new("camera")
    cam_data.type = "ORTHO"
    cam_data.sensor_fit = "HORIZONTAL"
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene, cam


def _view_axes(az: float):
    """Camera back direction (towards the camera), right and up vectors for azimuth ``az``."""
    back = np.array([math.sin(az), -math.cos(az), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(up, back)  # (-back) x up: right-handed camera frame
    return back, right, up


def _aim(cam, centre: np.ndarray, az: float, distance: float, ortho_scale: float) -> None:
    back, right, up = _view_axes(az)
    cam.location = tuple(centre + distance * back)
    # Camera looks down its -Z with +Y up: columns of its rotation are right, up, back.
    from mathutils import Matrix

    rot = Matrix(np.column_stack([right, up, back]).tolist())
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = rot.to_quaternion()
    cam.data.ortho_scale = ortho_scale
    cam.data.clip_start = 0.01
    cam.data.clip_end = 4.0 * distance


def _render_pixels(scene, path: str) -> np.ndarray:
    """Render the scene's camera to ``path`` and return (h, w, 4) float32 (top row first)."""
    bpy = _bpy()
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[::-1]


def _over_white(rgba: np.ndarray) -> np.ndarray:
    a = rgba[..., 3:4]
    return np.concatenate([rgba[..., :3] * a + (1.0 - a), np.ones_like(a)], axis=-1)


def _title_strip(scene, cam, text: str, width: int, height: int, tmpdir: str) -> np.ndarray:
    """The title rendered as black text on white, (height, width, 4)."""
    bpy = _bpy()
    for o in scene.collection.objects:
        o.hide_render = o is not cam
    curve = bpy.data.curves.new("title", type="FONT")
    curve.body = text
    curve.align_x, curve.align_y = "CENTER", "CENTER"
    tobj = bpy.data.objects.new("title", curve)
    scene.collection.objects.link(tobj)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(tobj.evaluated_get(depsgraph))
    bpy.data.objects.remove(tobj)
    _set_corner_colors(
        mesh, np.ascontiguousarray(np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0], np.float32), (len(mesh.loops), 4)))
    )
    obj = bpy.data.objects.new("title_mesh", mesh)
    scene.collection.objects.link(obj)
    # Text lies in the XY plane; stand it up facing -Y, far from everything else.
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    obj.location = (0.0, 0.0, 1000.0)
    scene.render.resolution_x, scene.render.resolution_y = width, height
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    tw, th = np.ptp(co[:, 0]), np.ptp(co[:, 1])
    scene.display.shading.light = "FLAT"
    _aim(cam, np.array([0.0, 0.0, 1000.0]), 0.0, 10.0, max(tw * 1.1, th * 1.6 * width / height))
    return _over_white(_render_pixels(scene, os.path.join(tmpdir, "title.png")))


def _save_png(pixels: np.ndarray, out_png: Path) -> None:
    """(h, w, 4) float in 0..1, top row first -> PNG written atomically."""
    bpy = _bpy()
    h, w = pixels.shape[:2]
    img = bpy.data.images.new("composite", width=w, height=h, alpha=True)
    img.pixels.foreach_set(np.ascontiguousarray(pixels[::-1], dtype=np.float32).ravel())
    tmp = out_png.with_name(out_png.name + ".tmp.png")
    img.filepath_raw = str(tmp)
    img.file_format = "PNG"
    img.save()
    bpy.data.images.remove(img)
    os.replace(tmp, out_png)


def render(
    out_png, meshes=(), polylines=(), views=("front", "side"), size=(1200, 900), title=None, light="STUDIO"
) -> Path:
    """Render meshes and polylines from several views into one PNG.

    out_png:   output path (written atomically).
    meshes:    dicts with ``vertices`` (n, 3) metres, ``quads`` (m, 4) int (or
               ``faces`` (m, 3)), optional ``face_colors`` (m, 3|4) or
               ``vertex_colors`` (n, 3|4) sRGB in 0..1, or one ``color``.
               Without colours the mesh is light grey.  ``smooth`` (default
               True) shades smoothly across faces.
    polylines: dicts with ``points`` (k, 3) metres, ``closed`` bool, ``color``
               (r, g, b[, a]), ``width`` tube diameter in metres, ``in_front``
               (default True: drawn on top of the meshes, also where hidden).
    views:     names ("front", "side" = "left", "back", "right") or camera
               azimuths in degrees (0 = front, 90 = from the body's left, +X).
    size:      (width, height) in pixels of the whole picture; each of the
               n views gets width // n, the title (if any) a strip on top.
    light:     "STUDIO" (shaded) or "FLAT" (pure colours).
    Returns the output path.
    """
    out_png = Path(out_png)
    views = list(views) if not isinstance(views, str) else [views]
    if not views:
        raise ValueError("need at least one view")
    azimuths = [_azimuth(v) for v in views]
    meshes, polylines = list(meshes), list(polylines)
    if not meshes and not polylines:
        raise ValueError("nothing to render: no meshes and no polylines")
    total_w, total_h = int(size[0]), int(size[1])
    title_h = max(28, total_h // 16) if title else 0
    panel_w, panel_h = total_w // len(views), total_h - title_h
    if panel_w < 16 or panel_h < 16:
        raise ValueError(f"size {size} is too small for {len(views)} views")

    scene, cam = _setup_scene(panel_w, panel_h, light)
    points = []
    for i, spec in enumerate(meshes):
        _add_mesh(scene, f"mesh{i}", spec)
        points.append(np.asarray(spec["vertices"], dtype=np.float64))
    for i, spec in enumerate(polylines):
        _add_polyline(scene, f"polyline{i}", spec)
        r = 0.5 * float(spec.get("width", 0.004))
        p = np.asarray(spec["points"], dtype=np.float64)
        points += [p - r, p + r]
    pts = np.concatenate(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    # One ortho scale for every view, big enough for the widest projection of the box.
    scale = 1e-3
    for az in azimuths:
        _, right, up = _view_axes(az)
        d = corners - centre
        half_u, half_v = np.abs(d @ right).max(), np.abs(d @ up).max()
        scale = max(scale, 2 * half_u, 2 * half_v * panel_w / panel_h)
    scale *= 1.0 + 2 * MARGIN
    distance = 2.0 * float(np.linalg.norm(hi - lo)) + 1.0

    with tempfile.TemporaryDirectory(prefix="bodysize_render_") as tmpdir:
        panels = []
        for k, az in enumerate(azimuths):
            _aim(cam, centre, az, distance, scale)
            panels.append(_over_white(_render_pixels(scene, os.path.join(tmpdir, f"view{k}.png"))))
        picture = np.concatenate(panels, axis=1)
        if title:
            strip = _title_strip(scene, cam, str(title), picture.shape[1], title_h, tmpdir)
            picture = np.concatenate([strip, picture], axis=0)
        _save_png(picture, out_png)
    return out_png


def _read_body(path: str):
    """(vertices, quads) of an OBJ/PLY body via the project's reader, quads from the template."""
    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root))
    from bodysize_addon.meshio import read_mesh
    from bodysize_addon.template import load_template

    return read_mesh(path), load_template().quads


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Render a body mesh (OBJ/PLY, template topology) with Workbench.")
    parser.add_argument("body", nargs="?", help="OBJ or PLY body (default: the template)")
    parser.add_argument("--out", required=True, help="output PNG")
    parser.add_argument(
        "--views",
        nargs="+",
        default=["front", "side"],
        help="front, side/left, back, right or azimuth degrees (default: front side)",
    )
    parser.add_argument("--size", nargs=2, type=int, default=[1200, 900], metavar=("W", "H"))
    parser.add_argument("--title", default=None)
    parser.add_argument("--flat", action="store_true", help="flat lighting instead of studio")
    args = parser.parse_args(argv)
    if args.body:
        v, q = _read_body(args.body)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from bodysize_addon.template import load_template

        t = load_template()
        v, q = t.vertices, t.quads
    views = [float(x) if x.lstrip("-").replace(".", "", 1).isdigit() else x for x in args.views]
    out = render(
        args.out,
        meshes=[dict(vertices=v, quads=q)],
        views=views,
        size=tuple(args.size),
        title=args.title,
        light="FLAT" if args.flat else "STUDIO",
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
