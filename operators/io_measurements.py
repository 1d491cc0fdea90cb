"""Import/export of the panel's measurement set as JSON or CSV (millimetres): the File menu operators.

The file formats and their readers/writers are :mod:`..services.settings_io`
(pure Python); these operators only move the panel's values in and out
(:func:`..properties.measurement_set`, :func:`..properties.apply_values`)
and report problems.
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .. import properties
from ..bodysize_addon.errors import BodysizeError
from ..services import settings_io


def write_json(path, settings, include_predicted=False) -> None:
    settings_io.write_json(path, properties.measurement_set(settings), include_predicted)


def write_csv(path, settings, include_predicted=False) -> None:
    settings_io.write_csv(path, properties.measurement_set(settings), include_predicted)


read_json = settings_io.read_json
read_csv = settings_io.read_csv


class _ExportBase(ExportHelper):
    bl_options = {"REGISTER"}  # writes a file, changes nothing in the scene to undo

    include_predicted: BoolProperty(
        name="Include Predicted", default=False, description="Also write the unlocked (predicted) values"
    )

    def execute(self, context):
        try:
            self.writer(self.filepath, context.scene.bodysize, self.include_predicted)
        except OSError as exc:
            self.report({"ERROR"}, f"{self.filepath}: {exc.strerror or exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {self.filepath}")
        return {"FINISHED"}


class _ImportBase(ImportHelper):
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            values, sex = self.reader(self.filepath)
        except BodysizeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        properties.apply_values(context.scene.bodysize, values, sex=sex, context=context)
        self.report({"INFO"}, f"{len(values)} measurements from {Path(self.filepath).name}")
        return {"FINISHED"}


class BODYSIZE_OT_export_json(_ExportBase, bpy.types.Operator):
    """Export the measurement set as JSON (millimetres)"""

    bl_idname = "bodysize.export_json"
    bl_label = "Export Measurements (JSON)"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})
    writer = staticmethod(write_json)


class BODYSIZE_OT_export_csv(_ExportBase, bpy.types.Operator):
    """Export the measurement set as a one-row CSV (millimetres)"""

    bl_idname = "bodysize.export_csv"
    bl_label = "Export Measurements (CSV)"
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})
    writer = staticmethod(write_csv)


class BODYSIZE_OT_import_json(_ImportBase, bpy.types.Operator):
    """Import a measurement set from JSON: its values become the locked inputs"""

    bl_idname = "bodysize.import_json"
    bl_label = "Import Measurements (JSON)"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})
    reader = staticmethod(read_json)


class BODYSIZE_OT_import_csv(_ImportBase, bpy.types.Operator):
    """Import a measurement set from the first row of a CSV: its values become the locked inputs"""

    bl_idname = "bodysize.import_csv"
    bl_label = "Import Measurements (CSV)"
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})
    reader = staticmethod(read_csv)


classes = (BODYSIZE_OT_export_json, BODYSIZE_OT_export_csv, BODYSIZE_OT_import_json, BODYSIZE_OT_import_csv)
