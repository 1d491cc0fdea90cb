"""Rig and export: regressed joints, bone placement, skinning, posing and GLB round trip.

The core half (bones inside the body) is numpy only; the Blender half uses
the ``bpy`` module in this process, loading the repository root as a private
package (``bodysize_rig_ext``, as ``tests/test_blender_ui.py`` does) without
registering the add-on: ``services.rig_object.add_rig`` only needs the data API.
"""

from __future__ import annotations

import importlib.util
import json
import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from bodysize_addon import rig as core_rig
from bodysize_addon.errors import BodysizeError
from bodysize_addon.joints import load_regressor
from bodysize_addon.template import load_template

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build"

# bones of the spine and limbs whose heads must lie inside the body
INSIDE = {
    "default": [
        "spine01",
        "spine02",
        "spine03",
        "spine04",
        "spine05",
        "neck01",
        "neck02",
        "neck03",
        "head",
        *[
            f"{b}.{s}"
            for s in "LR"
            for b in (
                "clavicle",
                "upperarm01",
                "upperarm02",
                "lowerarm01",
                "lowerarm02",
                "wrist",
                "upperleg01",
                "upperleg02",
                "lowerleg01",
                "lowerleg02",
                "foot_bone",
            )
        ],
    ],
    "game_engine": [
        "pelvis_bone",
        "spine_01",
        "spine_02",
        "spine_03",
        "neck_01",
        "head",
        *[f"{b}_{s}" for s in "lr" for b in ("clavicle", "upperarm", "lowerarm", "hand", "thigh", "calf", "foot")],
    ],
}


def winding_number(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013) of points (P, 3) w.r.t. a triangle mesh: ~1 inside."""
    a, b, c = (vertices[triangles[:, i]][None] - points[:, None] for i in range(3))  # (P, T, 3)
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("ptd,ptd->pt", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("ptd,ptd->pt", a, b) * lc
        + np.einsum("ptd,ptd->pt", b, c) * la
        + np.einsum("ptd,ptd->pt", c, a) * lb
    )
    return np.abs(np.arctan2(det, den).sum(axis=1) / (2 * np.pi))


def extreme_bodies() -> dict[str, np.ndarray]:
    """Shortest, tallest, thinnest and heaviest body of each sex's population (by height and mean waist radius)."""
    from bodysize_build.population import load_population

    out = {}
    for sex in ("female", "male"):
        path = BUILD / f"population_{sex}.npz"
        if not path.is_file():
            pytest.skip(f"{path} missing (make model)")
        v = load_population(path).vertices
        height = v[:, :, 2].max(1)
        # girth proxy: mean horizontal distance of the vertices from the body axis
        bulk = np.linalg.norm(v[:, :, :2], axis=-1).mean(1) / height
        for tag, i in (
            ("short", height.argmin()),
            ("tall", height.argmax()),
            ("thin", bulk.argmin()),
            ("heavy", bulk.argmax()),
        ):
            out[f"{sex}-{tag}"] = v[i].astype(np.float64)
    return out


def test_regressor_asset_shape_and_translation_equivariance():
    reg = load_regressor()
    assert reg.indices.shape == reg.weights.shape and np.all(reg.weights >= 0)
    assert np.allclose(reg.weights.sum(1), 1.0, atol=1e-4)
    v = load_template().vertices
    shift = np.array([0.3, -1.0, 2.0])
    assert np.allclose(reg(v + shift), reg(v) + shift, atol=1e-5)


@pytest.mark.parametrize("rig_name", core_rig.RIG_NAMES)
def test_bone_heads_inside_body_across_population(rig_name):
    rig = core_rig.load_rig(rig_name)
    tris = load_template().triangles
    sel = [rig.names.index(n) for n in INSIDE[rig_name]]
    for tag, v in extreme_bodies().items():
        heads, tails, rolls, parents = core_rig.bone_positions(v, rig)
        assert heads.shape == tails.shape == (len(rig.names), 3) and np.all(np.isfinite(heads))
        w = winding_number(heads[sel], v, tris)
        outside = [rig.names[i] for i, wi in zip(sel, w) if wi < 0.5]
        assert not outside, f"{rig_name} on {tag}: heads outside the body: {outside}"


def test_bone_positions_rejects_bad_vertices():
    rig = core_rig.load_rig("default")
    with pytest.raises(BodysizeError):
        core_rig.bone_positions(np.zeros((10, 3)), rig)
    with pytest.raises(BodysizeError):
        core_rig.load_rig("mixamo")


# ------------------------------------------------------------------ Blender

bpy = pytest.importorskip("bpy")
PKG = "bodysize_rig_ext"


@pytest.fixture(scope="module")
def ext():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    spec = importlib.util.spec_from_file_location(PKG, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PKG] = module
    spec.loader.exec_module(module)
    import importlib as il

    yield {
        "rig": il.import_module(f"{PKG}.services.rig_object"),
        "body": il.import_module(f"{PKG}.services.body_object"),
    }
    for name in [m for m in sys.modules if m == PKG or m.startswith(PKG + ".")]:
        del sys.modules[name]


@pytest.fixture(scope="module")
def generator():
    from bodysize_addon.generate import Generator

    try:
        return Generator("female")
    except BodysizeError as exc:
        pytest.skip(f"no shape model: {exc}")


def evaluated_vertices(obj) -> np.ndarray:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


def make_rigged(ext, generator, given, rig_name="default", name="Body"):
    body = generator.generate(given, refine=False)
    obj = ext["body"].create_body_object(bpy.context.scene.collection, body, name=name, sex="female", select=False)
    arm = ext["rig"].add_rig(obj, body.vertices, rig_name)
    return body, obj, arm


def test_pose_forearm_moves_only_the_arm_and_rest_restores(ext, generator):
    from bodysize_addon.measure import measure
    from bodysize_addon.regions import load_regions

    body, obj, arm = make_rigged(ext, generator, {"stature": 1650.0, "waist_girth": 760.0}, name="PoseBody")
    assert obj.parent == arm and any(m.type == "ARMATURE" and m.object == arm for m in obj.modifiers)
    assert len(arm.data.bones) == 163
    assert all(obj.vertex_groups.get(n) for n in load_regions().names)  # the 16 region groups stay
    rest = evaluated_vertices(obj)
    assert np.abs(rest - body.vertices).max() < 1e-5

    pb = arm.pose.bones["lowerarm01.L"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (math.pi / 2, 0.0, 0.0)
    posed = evaluated_vertices(obj)
    move = np.linalg.norm(posed - rest, axis=1)
    reg = load_regions()
    core = {n: np.flatnonzero(reg.weights[:, j] >= 0.999) for j, n in enumerate(reg.names)}
    assert np.median(move[core["hand.L"]]) > 0.05, "hand moved less than 5 cm"
    assert np.median(move[core["forearm.L"]]) > 0.01
    still = np.concatenate(
        [core[n] for n in ("head_neck", "thigh.L", "thigh.R", "shank.L", "shank.R", "foot.L", "foot.R", "hand.R")]
    )
    assert move[still].max() < 1e-6

    pb.rotation_euler = (0.0, 0.0, 0.0)
    back = evaluated_vertices(obj)
    assert np.abs(back - rest).max() < 1e-5  # 0.01 mm
    m0, m1 = measure(rest), measure(back)
    assert all(abs(m0[k] - m1[k]) < 0.01 for k in m0)


def _glb_json(path: Path) -> dict:
    data = path.read_bytes()
    length, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A  # "JSON"
    return json.loads(data[20 : 20 + length])


@pytest.mark.parametrize("rig_name", ["default", "game_engine"])
def test_glb_round_trip_has_skin(ext, generator, tmp_path, rig_name):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    body, obj, arm = make_rigged(ext, generator, {"stature": 1800.0}, rig_name, name="ExportBody")
    n_bones = len(arm.data.bones)
    path = tmp_path / "body.glb"
    assert "FINISHED" in bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB", export_materials="NONE")
    skins = _glb_json(path).get("skins", [])
    assert len(skins) == 1 and len(skins[0]["joints"]) == n_bones

    bpy.ops.wm.read_factory_settings(use_empty=True)  # a fresh scene
    assert "FINISHED" in bpy.ops.import_scene.gltf(filepath=str(path))
    # (the importer adds an unparented Icosphere as the bones' display shape)
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(meshes) == 1 and len(arms) == 1
    assert len(arms[0].data.bones) == n_bones
    assert meshes[0].modifiers[0].object == arms[0] and meshes[0].parent == arms[0]
    co = np.empty(len(meshes[0].data.vertices) * 3, np.float32)
    meshes[0].data.vertices.foreach_get("co", co)
    distinct = np.unique(np.round(co.reshape(-1, 3), 5), axis=0)
    assert len(distinct) == 13380
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_fbx_round_trip_has_armature(ext, generator, tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    body, obj, arm = make_rigged(ext, generator, {"stature": 1600.0}, "game_engine", name="FbxBody")
    path = tmp_path / "body.fbx"
    assert "FINISHED" in bpy.ops.export_scene.fbx(
        filepath=str(path), object_types={"MESH", "ARMATURE"}, add_leaf_bones=False
    )
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert "FINISHED" in bpy.ops.import_scene.fbx(filepath=str(path))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    assert len(arms) == 1 and len(arms[0].data.bones) == 53 and len(meshes) == 1
    assert any(m.type == "ARMATURE" and m.object == arms[0] for m in meshes[0].modifiers)
    assert len(meshes[0].data.vertices) == 13380
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_extreme_body_gets_a_valid_rig(ext, generator):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    body, obj, arm = make_rigged(ext, generator, {"stature": 1450.0, "waist_girth": 1200.0}, name="Extreme")
    rig = core_rig.load_rig("default")
    assert len(arm.data.bones) == len(rig.names)
    assert all(b.length > 1e-4 for b in arm.data.bones)
    heads = np.array([arm.data.bones[n].head_local for n in INSIDE["default"]])
    w = winding_number(heads, body.vertices, load_template().triangles)
    assert np.all(w > 0.5)
    # parents survived edit mode
    for i, n in enumerate(rig.names):
        p = rig.parents[i]
        assert (arm.data.bones[n].parent.name if arm.data.bones[n].parent else None) == (
            rig.names[p] if p >= 0 else None
        )
    bpy.ops.wm.read_factory_settings(use_empty=True)
