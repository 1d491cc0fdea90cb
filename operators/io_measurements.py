"""Import/export of the panel's measurement set as JSON or CSV (millimetres).

JSON export writes ``{key: mm}`` of the locked keys, the file the command line
``python -m bodysize_addon generate --measurements`` reads; with "Include
Predicted" it writes the ``predict`` format ``{key: {"value", "sd", "source"}}``
for all 26 (importing it locks only the ``"source": "input"`` ones).  The sex
is not written into the JSON, because the core reader rejects unknown keys;
the importer accepts an optional ``"sex"`` entry anyway.

CSV export writes a header and one row: ``sex`` then the keys (locked keys
only, or all 26 with "Include Predicted"), the column layout of the batch
script's people CSV.  Import reads the first data row; empty cells are
unlocked.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.keys import KEYS
from . import engine


def _props():
    from .. import properties

    return properties


def write_json(path, settings, include_predicted=False) -> None:
    props = _props()
    if include_predicted:
        data = {k: {"value": round(engine.to_mm(getattr(settings, k)), 3),
                    "sd": round(engine.to_mm(getattr(settings, f"{k}_sd")), 3),
                    "source": "input" if getattr(settings, f"{k}_lock") else "predicted"} for k in KEYS}
    else:
        data = {k: round(v, 3) for k, v in props.locked_values(settings).items()}
    Path(path).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def read_json(path) -> tuple[dict, str | None]:
    """({key: mm} inputs, sex or None) from a measurement JSON file."""
    from ..bodysize_addon.inputs import read_measurement_json

    return read_measurement_json(path)


def write_csv(path, settings, include_predicted=False) -> None:
    props = _props()
    values = props.all_values(settings) if include_predicted else props.locked_values(settings)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["sex", *values])
        w.writerow([settings.sex, *(f"{v:.3f}" for v in values.values())])


def read_csv(path) -> tuple[dict, str | None]:
    """({key: mm}, sex or None) from the first data row of a CSV with a header of keys (and optionally sex, id)."""
    from ..bodysize_addon.inputs import read_measurement_csv

    return read_measurement_csv(path)


class _ExportBase(ExportHelper):
    bl_options = {"REGISTER"}  # writes a file, changes nothing in the scene to undo

    include_predicted: BoolProperty(name="Include Predicted", default=False,
                                    description="Also write the unlocked (predicted) values")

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
        _props().apply_values(context.scene.bodysize, values, sex=sex, context=context)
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
