"""Add-on preferences: which shape model per sex, which measurement model.

``bl_idname = __package__`` (the extension's root package) as Blender's
extension system requires.  Trained models live in the extension's user
directory (``bpy.utils.extension_path_user(__package__, path="models")``) as
``<name>.<sex>.npz``; the enum lists them next to the shipped default.  The
list is cached (rebuilt by :func:`refresh_model_items` after training and by
the Refresh button) because enum item callbacks run while drawing.
"""

from __future__ import annotations

import zlib

import bpy
from bpy.props import EnumProperty

from . import properties
from .bodysize_addon.keys import SEXES
from .services import session

# Enum items must stay referenced from Python while Blender shows them.
_items: dict = {s: [] for s in SEXES}


def _number(name: str) -> int:
    # Dynamic enums store the item's number, not its name: derive it from the file name so
    # the choice survives models being added or removed (the default is 0).
    return zlib.crc32(name.encode("utf-8")) % (2**31 - 1) + 1


def refresh_model_items() -> None:
    for sex in SEXES:
        items = [(session.DEFAULT, "Shipped default", f"assets/models/{sex}.npz shipped with the extension", 0)]
        for p in session.trained_models(sex):
            items.append((p.name, p.name[: -len(f".{sex}.npz")], f"Trained model {p}", _number(p.name)))
        _items[sex] = items


def _female_items(self, context):
    return _items["female"] or [(session.DEFAULT, "Shipped default", "", 0)]


def _male_items(self, context):
    return _items["male"] or [(session.DEFAULT, "Shipped default", "", 0)]


def _on_change(self, context):
    session.forget_models()
    scene = getattr(context, "scene", None)
    if scene is not None and hasattr(scene, "bodysize"):
        properties.refresh(scene.bodysize, context)


class BODYSIZE_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    female_model: EnumProperty(
        name="Female Shape Model",
        items=_female_items,
        update=_on_change,
        description="Shape model used for female bodies",
    )
    male_model: EnumProperty(
        name="Male Shape Model", items=_male_items, update=_on_change, description="Shape model used for male bodies"
    )
    measurement_model: EnumProperty(
        name="Measurement Model",
        items=[
            ("ANSUR", "ANSUR II", "Predict missing measurements from the ANSUR II survey statistics"),
            (
                "POPULATION",
                "Population",
                "Predict from the statistics embedded in the shape model (its training population or survey CSV)",
            ),
        ],
        default="ANSUR",
        update=_on_change,
    )

    def draw(self, context):
        layout = self.layout
        col = layout.column()
        col.prop(self, "female_model")
        col.prop(self, "male_model")
        col.prop(self, "measurement_model")
        row = layout.row()
        row.operator("bodysize.refresh_models", icon="FILE_REFRESH")
        row.operator("bodysize.open_models_folder", icon="FILE_FOLDER")


classes = (BODYSIZE_AP_preferences,)


def register():
    refresh_model_items()
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
