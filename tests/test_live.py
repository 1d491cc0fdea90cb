"""Editing a body in place: Live, Update Body, Add as Shape Key, the rig following, Measure Selected's loop.

Driven through ``bpy.ops.bodysize.*`` and the panel's properties with the
``bpy`` module, the add-on registered as in ``tests/test_blender_ui.py`` (a
private package name here).  Without a window Blender's timers never fire,
so after a property change the tests call ``services.live.flush()`` (what the
one-shot timer calls) and ``services.live.settle_now()`` (the settle timer).

The tests share one body (``Body``, generated unrefined, default rig) and run
in file order; objects are looked up by name because undo (last test) renews
every datablock.
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

if importlib.util.find_spec("bpy") is None:
    pytest.skip("needs the bpy module", allow_module_level=True)

ROOT = Path(__file__).resolve().parent.parent
PKG = "bodysize_live_ext"

import bpy  # noqa: E402  (Blender's user folders: a temporary one, tests/conftest.py)

from bodysize_build import checkout_extension  # noqa: E402

GIVEN = {"stature": 1720.0, "chest_girth": 960.0, "hip_girth": 1010.0}
POSED = "lowerarm01.L"
QUAT = (0.8, 0.6, 0.0, 0.0)


@pytest.fixture(scope="module")
def ext():
    module, addon = checkout_extension.register(PKG)
    yield module
    checkout_extension.unregister(module, addon)
    bpy.ops.wm.read_factory_settings(use_empty=True)


def svc(name):
    return importlib.import_module(f"{PKG}.services.{name}")


def settings():
    return bpy.context.scene.bodysize


def set_inputs(values, sex="female"):
    s = settings()
    s.live = False
    bpy.ops.bodysize.reset()
    s.sex = sex
    for k, mm in values.items():
        setattr(s, k, mm / 1000.0)  # typing a value locks it


def rest(obj) -> np.ndarray:
    return svc("update").rest_vertices(obj)


def height(obj) -> float:
    z = rest(obj)[:, 2]
    return float(z.max() - z.min())


def bone_heads(arm) -> np.ndarray:
    return np.array([b.head_local for b in arm.data.bones])


def body_obj():
    return bpy.data.objects["Body"]


def activate(obj):
    for o in bpy.context.view_layer.objects:
        o.select_set(o == obj)
    bpy.context.view_layer.objects.active = obj


@pytest.fixture(scope="module")
def body(ext):
    """The shared body: unrefined, default rig, dressed with what an update must keep."""
    set_inputs(GIVEN)
    assert bpy.ops.bodysize.generate(refine=False, rig="default", name="Body") == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.name == "Body"
    arm = obj.parent
    mat = bpy.data.materials.new("Skin")
    obj.data.materials.append(mat)
    sub = obj.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = sub.render_levels = 0
    obj["note"] = "keep me"
    prop = bpy.data.objects.new("Prop", None)
    bpy.context.scene.collection.objects.link(prop)
    prop.parent = obj
    root = bpy.data.objects.new("Root", None)
    bpy.context.scene.collection.objects.link(root)
    arm.parent = root
    pb = arm.pose.bones[POSED]
    pb.rotation_mode = "QUATERNION"
    pb.rotation_quaternion = QUAT
    pb.keyframe_insert("rotation_quaternion", frame=1)
    activate(obj)
    return obj.name


# --------------------------------------------------------------------------- registration, panel


def test_registration_and_panel(ext):
    for name, label in (("update_body", "Update Body"), ("add_shape_key", "Add as Shape Key")):
        cls = getattr(bpy.types, f"BODYSIZE_OT_{name}")
        assert cls.bl_label == label and {"REGISTER", "UNDO"} <= set(cls.bl_options)
        assert "INTERNAL" not in cls.bl_options
    prop = settings().bl_rna.properties["live"]
    assert prop.type == "BOOLEAN" and prop.name == "Live" and not settings().live
    drawn = []

    class Layout:
        def __getattr__(self, name):
            return lambda *a, **k: Layout()

        def prop(self, data, name, **kw):
            assert name in data.bl_rna.properties, name
            drawn.append(name)

        def operator(self, idname, **kw):
            mod, _, op = idname.partition(".")
            getattr(getattr(bpy.ops, mod), op).get_rna_type()
            drawn.append(idname)
            return type("Props", (), {})()

    panel = type("Panel", (), {"layout": Layout()})()
    bpy.types.BODYSIZE_PT_main.draw(panel, bpy.context)
    bpy.types.BODYSIZE_MT_object.draw(panel, bpy.context)
    assert "live" in drawn
    assert drawn.count("bodysize.update_body") == 2 and drawn.count("bodysize.add_shape_key") == 2


def test_update_needs_a_body(ext):
    bpy.context.view_layer.objects.active = None
    with pytest.raises(RuntimeError):  # poll fails
        bpy.ops.bodysize.update_body()
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    try:
        with pytest.raises(RuntimeError):
            bpy.ops.bodysize.update_body()
        # Live ignores a mesh that is not a body
        settings().live = True
        settings().stature = 1.75
        assert not svc("live").pending()
        assert settings().status == "Live: Cube has 8 vertices; a body in the template topology has 13380"
        bpy.context.view_layer.objects.active = None
        settings().stature = 1.76
        assert settings().status == "Live: select a body mesh first (no active object)"
    finally:
        settings().live = False
        mesh = cube.data
        bpy.data.objects.remove(cube)
        bpy.data.meshes.remove(mesh)


# --------------------------------------------------------------------------- live


def test_live_reshapes_the_active_body_in_place(body):
    live = svc("live")
    obj = body_obj()
    arm = obj.parent
    s = settings()
    activate(obj)
    s.stature = 1.73  # Live off: nothing is scheduled
    assert not live.pending()
    s.stature = GIVEN["stature"] / 1000.0
    before = {
        "pointer": obj.as_pointer(),
        "arm": arm.as_pointer(),
        "objects": len(bpy.data.objects),
        "meshes": len(bpy.data.meshes),
        "matrix": np.array(obj.matrix_world),
        "modifiers": [(m.name, m.type) for m in obj.modifiers],
        "groups": [g.name for g in obj.vertex_groups],
        "action": arm.animation_data.action.name,
    }
    z0, head0 = height(obj), arm.data.bones["head"].head_local.z
    s.live = True
    s.stature = 1.80
    s.stature = 1.81
    s.stature = 1.82  # a burst: one pending request, one timer, the last value wins
    assert live.pending() and bpy.app.timers.is_registered(live._run)
    timings = live.flush()
    assert timings is not None and not live.pending() and not bpy.app.timers.is_registered(live._run)
    assert live.flush() is None  # nothing left to run
    assert s.status == ""
    dz = (height(obj) - z0) * 1000
    assert abs(dz - 100.0) < 10.0, dz
    obj = bpy.data.objects["Body"]
    assert obj.as_pointer() == before["pointer"] and obj.parent.as_pointer() == before["arm"]
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == (before["objects"], before["meshes"])
    assert np.allclose(np.array(obj.matrix_world), before["matrix"])
    assert [(m.name, m.type) for m in obj.modifiers] == before["modifiers"]
    assert [g.name for g in obj.vertex_groups] == before["groups"]
    assert obj.material_slots[0].material.name == "Skin" and obj["note"] == "keep me"
    assert bpy.data.objects["Prop"].parent == obj and arm.parent.name == "Root"
    assert abs(rest(obj)[:, 2].min()) < 1e-6  # still on its floor
    # the rig followed: the head bone moved up with the head, the pose and its action stayed
    dhead = (arm.data.bones["head"].head_local.z - head0) * 1000
    assert 0.8 * dz < dhead < 1.1 * dz, (dz, dhead)
    pb = arm.pose.bones[POSED]
    assert np.allclose(tuple(pb.rotation_quaternion), QUAT, atol=1e-6)
    assert arm.animation_data.action.name == before["action"]
    assert len(bpy.data.armatures) == 1 and len(arm.data.bones) == 163


def test_settle_updates_measurement_set_and_tape_lines(body):
    live = svc("live")
    obj = body_obj()
    activate(obj)
    assert bpy.ops.bodysize.tape_lines() == {"FINISHED"}
    tapes = {c["bodysize_tape"]: c for c in obj.children if "bodysize_tape" in c}
    top = max(p.co.z for p in tapes["stature"].data.splines[0].points)
    settings().stature = 1.85
    live.flush()
    assert live.settle_now() and not live.settle_now()
    props = obj["bodysize"].to_dict()
    assert props["target"]["stature"] == pytest.approx(1850.0, abs=1e-3)
    # at rest: Generate's unrefined body, the feedback's (the shape-model body alone is ~5 mm off)
    for k in GIVEN:
        assert abs(props["achieved"][k] - props["target"][k]) < 0.5, (k, props["achieved"][k], props["target"][k])
    tapes = {c["bodysize_tape"]: c for c in obj.children if "bodysize_tape" in c}
    assert len(tapes) == 26
    new_top = max(p.co.z for p in tapes["stature"].data.splines[0].points)
    assert 0.015 < new_top - top < 0.045, (top, new_top)  # the stature tape went up with the body
    bpy.ops.bodysize.tape_lines(remove=True)
    # a locked weight conditions the live prediction: 40 kg more at the same stature, a much bigger waist
    waists = {}
    for kg in (60.0, 100.0):
        settings().weight = kg  # typing it locks it
        live.flush()
        assert live.settle_now()
        props = obj["bodysize"].to_dict()
        assert props["weight"]["source"] == "input" and props["weight"]["target"] == pytest.approx(kg)
        waists[kg] = props["target"]["waist_girth"]
        assert abs(props["achieved"]["waist_girth"] - waists[kg]) < 2.0  # predicted, fed back with half the weight
    assert waists[100.0] - waists[60.0] > 150, waists
    settings().weight_lock = False
    live.flush()
    live.settle_now()


def test_a_drag_is_previewed_and_settles_on_the_unrefined_body(body):
    live, obj, s = svc("live"), body_obj(), settings()
    keys = importlib.import_module(f"{PKG}.bodysize_addon.keys").KEYS
    activate(obj)
    s.live = True
    exact = []
    for mm in (1760, 1765, 1770, 1775, 1780, 1785):
        s.stature = mm / 1000.0
        exact.append(live.flush()["exact"])
    # every body of the drag is the vertex regression's own (one product), none a linearisation
    assert exact == [1.0] * 6, exact
    previewed = rest(obj)
    assert live.settle_now()
    settled = rest(obj)
    props = obj["bodysize"].to_dict()
    gen = svc("session").generator(bpy.context, "female")
    given = {k: props["target"][k] for k in keys if props["source"][k] == "input"}
    want = gen.generate(given, refine=False).vertices
    plain = gen.shape.vertex_regression.body(np.array([props["target"][k] for k in keys]))

    def centred(v):
        return v - v.mean(axis=0)

    assert np.abs(centred(settled) - centred(want)).max() < 1e-5  # at rest: Generate's unrefined body
    d = np.linalg.norm(centred(previewed) - centred(want), axis=1).max()
    # the drag's last body was the regression's carrying the feedback of the last body at rest (1850 mm,
    # 65 mm away): 1.2 mm from the body at rest at its worst vertex, where the regression's body alone
    # is 2.4 mm off
    d_plain = np.linalg.norm(centred(plain) - centred(want), axis=1).max()
    assert 0.0 < d < 2e-3 and d < 0.7 * d_plain, (d, d_plain)
    s.live = False


def test_update_body_refines_in_place(body):
    from bodysize_addon.measure import measure
    from bodysize_addon.rig import bone_positions, load_rig

    obj = body_obj()
    arm = obj.parent
    s = settings()
    s.live = False
    s.stature = 1.82
    activate(obj)
    pointer = obj.as_pointer()
    assert bpy.ops.bodysize.update_body() == {"FINISHED"}
    assert obj.as_pointer() == pointer and len([o for o in bpy.data.objects if o.type == "MESH"]) == 1
    v = rest(obj)
    got = measure(v)
    for k, target in {**GIVEN, "stature": 1820.0}.items():
        assert abs(got[k] - target) < 2.0, (k, got[k])
    props = obj["bodysize"].to_dict()
    assert props["target"]["stature"] == pytest.approx(1820.0, abs=1e-3) and props["source"]["stature"] == "input"
    assert abs(props["achieved"]["stature"] - 1820.0) < 2.0
    heads, tails, _, _ = bone_positions(v, load_rig("default"))
    names = load_rig("default").names
    assert np.abs(bone_heads(arm) - heads[[names.index(b.name) for b in arm.data.bones]]).max() < 1e-5
    assert np.allclose(tuple(arm.pose.bones[POSED].rotation_quaternion), QUAT, atol=1e-6)
    assert [m.type for m in obj.modifiers] == ["ARMATURE", "SUBSURF"] and obj.modifiers[0].object == arm
    assert obj["note"] == "keep me" and bpy.data.objects["Prop"].parent == obj


def test_rig_follows_in_the_armature_frame(body):
    """A moved armature, and a body moved under it: the bones still sit on the mesh's joints."""
    from bodysize_addon.rig import bone_positions, load_rig

    obj = body_obj()
    arm = obj.parent
    s = settings()
    activate(obj)
    arm.location, arm.rotation_euler = (1.0, 2.0, 0.0), (0.0, 0.0, 0.7)
    obj.location = (0.1, 0.0, 0.05)  # in the armature's frame
    bpy.context.view_layer.update()
    try:
        s.live = True
        s.stature = 1.79
        assert svc("live").flush() is not None
        m = np.array(obj.matrix_parent_inverse @ obj.matrix_basis)
        heads, _, _, _ = bone_positions(rest(obj), load_rig("default"))
        head = heads[load_rig("default").names.index("head")]
        expect = m[:3, :3] @ head + m[:3, 3]
        assert np.abs(np.array(arm.data.bones["head"].head_local) - expect).max() < 1e-5
    finally:
        s.live = False
        arm.location, arm.rotation_euler, obj.location = (0, 0, 0), (0, 0, 0), (0, 0, 0)
        bpy.context.view_layer.update()


def test_update_body_with_the_rig_hidden_every_way(body):
    """Update Body re-places the bones of a rig hidden with H, disabled in viewports, or in a hidden
    or excluded collection ("Cannot edit hidden object"), and leaves it hidden as it was."""
    obj = body_obj()
    arm = obj.parent
    s = settings()
    s.live = False
    coll = bpy.data.collections.new("Rigs")
    bpy.context.scene.collection.children.link(coll)
    homes = list(arm.users_collection)
    layer = bpy.context.view_layer.layer_collection.children["Rigs"]
    ways = {
        "hide_set": (lambda: arm.hide_set(True), lambda: arm.hide_get(), lambda: arm.hide_set(False)),
        "hide_viewport": (
            lambda: setattr(arm, "hide_viewport", True),
            lambda: arm.hide_viewport,
            lambda: setattr(arm, "hide_viewport", False),
        ),
        "collection hidden": (
            lambda: setattr(layer, "hide_viewport", True),
            lambda: layer.hide_viewport,
            lambda: setattr(layer, "hide_viewport", False),
        ),
        "collection excluded": (
            lambda: setattr(layer, "exclude", True),
            lambda: layer.exclude,
            lambda: setattr(layer, "exclude", False),
        ),
    }
    try:
        for stature, (way, (hide, still_hidden, unhide)) in zip((1.70, 1.74, 1.78, 1.82), ways.items()):
            if way.startswith("collection"):
                for c in list(arm.users_collection):
                    c.objects.unlink(arm)
                coll.objects.link(arm)
            hide()
            try:
                s.stature = stature
                activate(obj)
                assert bpy.ops.bodysize.update_body(refine=False) == {"FINISHED"}, way
                assert still_hidden(), way
                if way.startswith("collection"):  # not left linked elsewhere for the edit
                    assert [c.name for c in arm.users_collection] == ["Rigs"], way
                top = max(b.tail_local.z for b in arm.data.bones)
                assert abs(top - height(obj)) < 0.01, (way, top, height(obj))
                assert abs(height(obj) - stature) < 0.01, way
            finally:
                unhide()
    finally:
        for c in list(arm.users_collection):
            c.objects.unlink(arm)
        for c in homes:
            c.objects.link(arm)
        bpy.data.collections.remove(coll)


def test_live_from_pose_mode_returns_to_pose_mode(body):
    """An animator posing the rig (armature active, Pose Mode) reshapes the body and stays posing."""
    obj = body_obj()
    arm = obj.parent
    activate(arm)
    bpy.ops.object.mode_set(mode="POSE")
    s = settings()
    try:
        s.live = True
        h0 = height(obj)
        s.stature = 1.76
        assert svc("live").flush() is not None and s.status == ""
        assert height(obj) < h0 - 0.01
        assert bpy.context.view_layer.objects.active == arm and arm.mode == "POSE"
        assert np.allclose(tuple(arm.pose.bones[POSED].rotation_quaternion), QUAT, atol=1e-6)
        # Measure Selected with the rig active measures its body
        assert bpy.ops.bodysize.measure_selected() == {"FINISHED"}
        from bodysize_addon.measure import measure

        assert s.stature_lock and abs(s.stature * 1000 - measure(rest(obj))["stature"]) < 0.01
    finally:
        s.live = False
        bpy.ops.object.mode_set(mode="OBJECT")
        activate(obj)


# --------------------------------------------------------------------------- nothing half-done


def test_failed_update_leaves_the_object_as_it_was(body, monkeypatch):
    from bodysize_live_ext import properties

    update = svc("update")
    obj = body_obj()
    arm = obj.parent
    activate(obj)
    v0, b0 = rest(obj), bone_heads(arm)
    # an invalid value forced past the panel's limits
    monkeypatch.setattr(properties, "locked_values", lambda s: {"stature": 9000.0})
    with pytest.raises(RuntimeError, match="outside"):
        bpy.ops.bodysize.update_body(refine=False)
    monkeypatch.undo()
    assert np.array_equal(rest(obj), v0) and np.array_equal(bone_heads(arm), b0)

    # the bones fail half-way: one bone already moved, then an error
    def broken(eb, bones):
        eb["head"].head.z += 0.3
        raise RuntimeError("simulated failure while placing bones")

    monkeypatch.setattr(update, "_place_edit_bones", broken)
    settings().stature = 1.70
    with pytest.raises(RuntimeError, match="simulated failure"):
        bpy.ops.bodysize.update_body(refine=False)
    assert np.array_equal(rest(obj), v0) and np.abs(bone_heads(arm) - b0).max() < 1e-6
    assert obj.mode == "OBJECT" and arm.mode == "OBJECT" and bpy.context.view_layer.objects.active == obj
    # the same failure in Live: the status line says so, the body is unchanged
    s = settings()
    s.live = True
    s.stature = 1.71
    assert svc("live").flush() is None
    assert s.status.startswith("Live: ") and "simulated" in s.status
    assert np.array_equal(rest(obj), v0) and np.abs(bone_heads(arm) - b0).max() < 1e-6
    s.live = False
    s.status = ""


# --------------------------------------------------------------------------- measure -> tweak -> update


def test_measure_tweak_update_loop(body):
    from bodysize_addon.keys import KEYS
    from bodysize_addon.measure import measure

    live = svc("live")
    obj = body_obj()
    activate(obj)
    s = settings()
    s.live = True
    v0 = rest(obj)
    assert bpy.ops.bodysize.measure_selected() == {"FINISHED"}
    assert not live.pending()  # filling the panel from the body does not reshape it
    assert np.array_equal(rest(obj), v0)
    measured = measure(svc("body_object").world_vertices(obj))
    for k in KEYS:
        assert getattr(s, f"{k}_lock"), k
        assert abs(getattr(s, k) * 1000 - measured[k]) < 0.01, k
    # tweak one value: Live reshapes (unrefined), Update Body hits it
    waist = s.waist_girth * 1000 + 40.0
    s.waist_girth = waist / 1000
    assert live.pending()
    live.flush()
    assert measure(rest(obj))["waist_girth"] > measured["waist_girth"] + 20
    s.live = False
    assert bpy.ops.bodysize.update_body() == {"FINISHED"}
    assert abs(measure(rest(obj))["waist_girth"] - waist) < 2.0


# --------------------------------------------------------------------------- other meshes, shape keys


def test_any_template_mesh_is_reshaped(body):
    update = svc("update")
    src = body_obj()
    plain = bpy.data.objects.new("Plain", src.data.copy())
    bpy.context.scene.collection.objects.link(plain)
    plain.location = (2.0, 0.0, 0.0)
    other = rest(src)
    try:
        activate(plain)
        s = settings()
        s.live = True
        h0 = height(plain)
        s.stature = 1.60
        assert svc("live").flush() is not None
        assert height(plain) < h0 - 0.1 and np.array_equal(rest(src), other)
        assert "bodysize" not in plain and tuple(plain.location) == (2.0, 0.0, 0.0)
        # the same vertex count with other faces is refused with a reason
        loops = np.empty(len(plain.data.loops), np.int32)
        plain.data.loops.foreach_get("vertex_index", loops)
        loops[:4] = loops[[1, 2, 3, 0]]
        plain.data.loops.foreach_set("vertex_index", loops)
        assert "not the template's faces" in update.topology_problem(plain)
    finally:
        settings().live = False
        mesh = plain.data
        bpy.data.objects.remove(plain)
        bpy.data.meshes.remove(mesh)
        activate(src)


def test_add_shape_key_and_keys_follow_updates(body):
    update = svc("update")
    session = svc("session")
    obj = body_obj()
    activate(obj)
    s = settings()
    set_inputs({"stature": 1650.0, "waist_girth": 740.0})
    assert obj.data.shape_keys is None
    assert bpy.ops.bodysize.add_shape_key(refine=False) == {"FINISHED"}
    kb = obj.data.shape_keys.key_blocks
    assert [k.name for k in kb] == ["Basis", "bodysize stature 1650 waist_girth 740"]
    key = kb[1]
    assert key.value == 0.0 and key.relative_key == kb["Basis"]
    basis = update._key_co(kb["Basis"].data)
    want = session.generator(bpy.context, "female").generate({"stature": 1650.0, "waist_girth": 740.0}, refine=False)
    assert np.abs(update._key_co(key.data) - update.place_like(want.vertices, basis)).max() < 1e-5
    assert bpy.ops.bodysize.add_shape_key(name="Short", refine=False) == {"FINISHED"}
    assert kb[-1].name == "Short"
    # an update writes the Basis (what the viewport shows) and keeps each key's offset from it
    offset = update._key_co(key.data) - basis
    s.live = True
    s.stature = 1.55  # shorter than every body before in this module (1.72-1.85 m)
    assert svc("live").flush() is not None
    s.live = False
    new_basis = update._key_co(kb["Basis"].data)
    assert basis[:, 2].max() - new_basis[:, 2].max() > 0.1
    assert np.abs(update._key_co(key.data) - new_basis - offset).max() < 1e-5
    assert np.abs(svc("body_object").local_vertices(obj) - new_basis).max() < 1e-6
    obj.modifiers["Armature"].show_viewport = False  # the evaluated mesh without the pose
    try:
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = ev.to_mesh()
        co = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        assert np.abs(co.reshape(-1, 3) - new_basis).max() < 1e-5
    finally:
        obj.modifiers["Armature"].show_viewport = True


def test_shape_key_name():
    name = importlib.import_module(f"{PKG}.services.update").shape_key_name
    given = {"stature": 1650.0, "waist_girth": 740.0, "hip_girth": 1000.0}
    assert name(given) == "bodysize stature 1650 waist_girth 740 hip_girth 1000"
    assert name(given, {**given, "stature": 1600.0}) == "bodysize stature 1650"
    assert name({}) == "bodysize average"
    assert name({**given, "neck_girth": 350.0, "chest_girth": 900.0}).endswith("+2")


# --------------------------------------------------------------------------- undo (last: renews every datablock)


def test_undo_after_update_body_restores_the_shape(body):
    """Update Body is one undo step (bl_options UNDO); undoing it gives back the previous shape and bones.

    In the bpy module (background mode) an operator called from Python does not
    push its undo step itself; the test pushes what Blender's UI pushes for an
    UNDO operator: a step before and one named after it.
    """
    obj = body_obj()
    activate(obj)
    v0, b0 = rest(obj), bone_heads(obj.parent)
    set_inputs({"stature": 1900.0})
    activate(obj)
    bpy.ops.ed.undo_push(message="before Update Body")
    assert bpy.ops.bodysize.update_body(refine=False) == {"FINISHED"}
    bpy.ops.ed.undo_push(message=bpy.types.BODYSIZE_OT_update_body.bl_label)
    assert height(obj) > v0[:, 2].max() + 0.05
    try:
        bpy.ops.ed.undo()
    except RuntimeError as exc:
        pytest.skip(f"undo is not available in this bpy module: {exc}")
    obj = body_obj()  # undo renews the datablocks
    assert np.abs(rest(obj) - v0).max() < 1e-6
    assert np.abs(bone_heads(obj.parent) - b0).max() < 1e-6


def test_undo_steps_back_through_a_live_edit(body):
    """A settled live reshape is an undo step of its own: undo gives back the body at rest before
    it, then the value (the reshape was in no step: undo put the value back and kept the new body).

    The test pushes the step Blender's UI pushes for a field edit, right after the value changes."""
    obj = body_obj()
    activate(obj)
    s = settings()
    s.live = False
    v0, before = rest(obj), s.stature
    bpy.ops.ed.undo_push(message="before")
    try:
        s.live = True
        s.stature = before + 0.06
        bpy.ops.ed.undo_push(message="Stature")
        assert svc("live").flush() is not None and svc("live").settle_now()
        assert abs(height(obj) - (before + 0.06)) < 0.005
        try:
            bpy.ops.ed.undo()
        except RuntimeError as exc:
            pytest.skip(f"undo is not available in this bpy module: {exc}")
        obj = body_obj()
        assert np.abs(rest(obj) - v0).max() < 1e-6  # the body before the reshape, the value still new
        bpy.ops.ed.undo()
        obj, s = body_obj(), settings()
        assert np.abs(rest(obj) - v0).max() < 1e-6 and abs(s.stature - before) < 1e-6
        bpy.ops.ed.redo()
        bpy.ops.ed.redo()
        obj, s = body_obj(), settings()
        assert abs(height(obj) - (before + 0.06)) < 0.005 and abs(s.stature - before - 0.06) < 1e-6
    finally:
        settings().live = False


def test_a_live_edit_starts_from_the_body_generate_made(ext):
    """The first live step after Generate (unrefined or refined) or Update Body moves the body by
    about the step, not onto the shape-model body (~20 mm at a vertex for +1 mm of stature), and
    an edit of another body starts from that body, not from the last one at rest."""
    s = settings()
    s.live = False
    made = []
    try:
        for name, refine in (("A", False), ("B", True)):
            set_inputs({"stature": 1650.0, "chest_girth": 900.0, "waist_girth": 740.0, "hip_girth": 1000.0})
            assert bpy.ops.bodysize.generate(refine=refine, rig="none", name=name) == {"FINISHED"}
            made.append(bpy.context.active_object)
        for obj in (made[0], made[1], made[0]):  # A's settle in between: B, then A again, carry their own
            activate(obj)
            v0 = rest(obj)
            s.live = True
            s.stature += 0.001
            assert svc("live").flush() is not None
            step = np.linalg.norm(rest(obj) - v0, axis=1).max()
            assert step < 0.003, (obj.name, step)
            svc("live").settle_now()
            s.live = False
        activate(made[1])
        s.stature = 1.70
        assert bpy.ops.bodysize.update_body(refine=True) == {"FINISHED"}
        v0 = rest(made[1])
        s.live = True
        s.stature += 0.001
        assert svc("live").flush() is not None
        assert np.linalg.norm(rest(made[1]) - v0, axis=1).max() < 0.003
    finally:
        s.live = False
        svc("live").cancel()
        for obj in made:
            bpy.data.objects.remove(obj)
        activate(body_obj())


def test_a_body_renamed_while_a_request_waits_is_still_reshaped(body):
    obj = body_obj()
    activate(obj)
    s = settings()
    before = height(obj)
    try:
        s.live = True
        s.stature = before + 0.03
        assert svc("live").pending()
        obj.name = "Alice"
        assert svc("live").flush() is not None and s.status == ""
        assert abs(height(obj) - (before + 0.03)) < 0.005
    finally:
        s.live = False
        svc("live").cancel()
        obj.name = "Body"


def test_update_body_keeps_a_turn_and_scale_applied_to_the_mesh(ext):
    """A body laid down and halved, then Ctrl+A (rotation and scale applied to the mesh): Update Body
    gave it back upright at full size.  It stays lying, half size, and the shape follows the values."""
    s = settings()
    s.live = False
    set_inputs({"stature": 1650.0})
    assert bpy.ops.bodysize.generate(refine=False, rig="none", name="Lying") == {"FINISHED"}
    obj = bpy.context.active_object
    try:
        obj.rotation_euler = (np.pi / 2, 0.0, 0.0)  # up becomes +Y
        obj.scale = (0.5, 0.5, 0.5)
        activate(obj)
        bpy.ops.object.transform_apply(location=False, rotation=True, scale=True)
        assert tuple(obj.scale) == (1.0, 1.0, 1.0)
        s.stature = 1.75
        assert bpy.ops.bodysize.update_body(refine=False) == {"FINISHED"}
        v = rest(obj)
        extent = np.ptp(v, axis=0)
        assert abs(extent[1] - 0.875) < 0.01 and extent[2] < 0.3, extent  # 1750 mm along +Y, halved
        # an upright body that was not turned or scaled stays exactly upright
        s.stature = 1.70
        bpy.ops.object.transform_apply(location=False, rotation=True, scale=True)
    finally:
        bpy.data.objects.remove(obj)
        activate(body_obj())
    set_inputs({"stature": 1650.0})
    assert bpy.ops.bodysize.generate(refine=False, rig="none", name="Upright") == {"FINISHED"}
    up = bpy.context.active_object
    try:
        s.stature = 1.70
        assert bpy.ops.bodysize.update_body(refine=False) == {"FINISHED"}
        v = rest(up)
        assert abs(np.ptp(v[:, 2]) - 1.70) < 0.005 and abs(v[:, 2].min()) < 1e-6
    finally:
        bpy.data.objects.remove(up)
        activate(body_obj())
