"""The armature object of a generated body, built with the data API (no ``bpy.ops`` but the edit-mode switch).

Bone heads/tails/rolls/parents come from :func:`bodysize_addon.rig.bone_positions`
(numpy, no bpy); this module only creates the Blender objects:

* an armature object ``"<body> Rig"`` at the body's transform, linked to the
  body's collections, with one edit bone per rig bone;
* on the body, one vertex group per bone (same name) with the rig's skin
  weights (the 16 region groups stay), an ``Armature`` modifier, and the
  armature as parent (identity parent inverse: the body keeps its place).

glTF and FBX exporters write the armature as a skin with joints when the mesh
is parented to the armature and has an Armature modifier.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.rig import RIG_NAMES, bone_positions, load_rig

RIG_PROP = "bodysize_rig"  # custom property on the armature object: the rig name
MODIFIER_NAME = "Armature"
RIG_ITEMS = [
    ("default", "Default", "MakeHuman's default rig (163 bones, face and fingers)"),
    ("game_engine", "Game Engine", "MakeHuman's game-engine rig (53 bones, Unreal-style names)"),
    ("none", "None", "Mesh only, no skeleton"),
]
MIN_BONE_LENGTH = 1e-4  # m; Blender deletes zero-length edit bones on leaving edit mode


def add_rig(body_obj: bpy.types.Object, vertices: np.ndarray, rig_name: str = "default") -> bpy.types.Object:
    """Create and return the armature for ``body_obj`` (a body mesh), ``vertices`` (13380, 3) local metres."""
    if rig_name not in RIG_NAMES:
        raise BodysizeError(f"unknown rig {rig_name!r}: choose one of {', '.join(RIG_NAMES)}")
    rig = load_rig(rig_name)
    heads, tails, rolls, parents = bone_positions(vertices, rig)
    # a degenerate bone (head == tail) would vanish in edit mode and break the parent chain
    d = tails - heads
    short = np.linalg.norm(d, axis=1) < MIN_BONE_LENGTH
    tails[short] = heads[short] + np.array([0.0, 0.0, 0.01])

    arm = bpy.data.armatures.new(f"{body_obj.name} Rig")
    arm_obj = bpy.data.objects.new(f"{body_obj.name} Rig", arm)
    arm_obj[RIG_PROP] = rig_name
    colls = list(body_obj.users_collection) or [bpy.context.scene.collection]
    try:
        for c in colls:
            c.objects.link(arm_obj)
        arm_obj.matrix_world = body_obj.matrix_world.copy()
        _build_bones(arm_obj, rig.names, heads, tails, rolls, parents, rig.use_connect)
        _add_skin(body_obj, rig)
        mod = body_obj.modifiers.new(MODIFIER_NAME, "ARMATURE")
        mod.object = arm_obj
        mod.use_vertex_groups = True
        mw = body_obj.matrix_world.copy()
        body_obj.parent = arm_obj
        body_obj.matrix_parent_inverse = arm_obj.matrix_world.inverted()
        body_obj.matrix_world = mw
    except BaseException:
        remove_rig(body_obj, arm_obj)
        raise
    return arm_obj


def _build_bones(arm_obj, names, heads, tails, rolls, parents, use_connect) -> None:
    view_layer = bpy.context.view_layer
    prev_active = view_layer.objects.active
    prev_mode = bpy.context.mode
    if prev_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = arm_obj
    bpy.ops.object.mode_set(mode="EDIT")  # edit bones exist only in edit mode
    try:
        eb = arm_obj.data.edit_bones
        bones = []
        for i, n in enumerate(names):
            b = eb.new(n)
            b.head = heads[i].tolist()
            b.tail = tails[i].tolist()
            b.roll = float(rolls[i])
            bones.append(b)
        for i, p in enumerate(parents):
            if p >= 0:
                bones[i].parent = bones[p]
                bones[i].use_connect = bool(use_connect[i])
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = prev_active


def _add_skin(body_obj, rig) -> None:
    for b, name in enumerate(rig.names):
        vg = body_obj.vertex_groups.get(name) or body_obj.vertex_groups.new(name=name)
        idx, w = rig.bone_weights(b)
        if len(idx) == 0:
            continue
        # VertexGroup.add takes one weight per call: group the vertices by value
        values, inv = np.unique(w, return_inverse=True)
        order = np.argsort(inv, kind="stable")
        splits = np.cumsum(np.bincount(inv, minlength=len(values)))[:-1]
        for value, group in zip(values, np.split(idx[order], splits)):
            vg.add(group.tolist(), float(value), "REPLACE")


def rig_of(body_obj):
    p = body_obj.parent
    return p if p is not None and p.type == "ARMATURE" and RIG_PROP in p else None


def remove_rig(body_obj, arm_obj=None) -> None:
    """Undo :func:`add_rig` (on failure): modifier, bone groups, parent and the armature."""
    arm_obj = arm_obj or rig_of(body_obj)
    if arm_obj is None:
        return
    for m in [m for m in body_obj.modifiers if m.type == "ARMATURE" and m.object == arm_obj]:
        body_obj.modifiers.remove(m)
    bone_names = {b.name for b in arm_obj.data.bones} | set(load_rig(arm_obj[RIG_PROP]).names)
    for vg in [vg for vg in body_obj.vertex_groups if vg.name in bone_names]:
        body_obj.vertex_groups.remove(vg)
    if body_obj.parent == arm_obj:
        mw = body_obj.matrix_world.copy()
        body_obj.parent = None
        body_obj.matrix_world = mw
    data = arm_obj.data
    bpy.data.objects.remove(arm_obj)
    if data.users == 0:
        bpy.data.armatures.remove(data)
