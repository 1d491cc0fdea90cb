"""The panel's measurement set as JSON or CSV files (millimetres), and the CSV reader of the batch script.

Pure Python (no ``bpy``): the operators and ``scripts/batch_generate.py``
call it, and tests run it without Blender.

JSON (:func:`write_json`) is ``{key: mm}`` (``weight`` in kg) of the locked keys, the file
``python -m bodysize_addon generate --measurements`` reads; with
``include_predicted`` it is the ``predict`` format ``{key: {"value", "sd",
"source"}}`` of all 26 and weight (reading it back locks only the ``"source": "input"``
ones).  The sex is not written into the JSON, because the core reader rejects
unknown keys; :func:`read_json` accepts an optional ``"sex"`` entry anyway.

CSV (:func:`write_csv`) is a header and one row: ``sex``, then the keys
(locked ones, or all 26 and weight with ``include_predicted``), the column layout of the
batch script's people CSV.  :func:`read_csv` takes the first data row of such a
file; empty cells are not inputs.  :func:`read_table`, :func:`check_columns`
and :func:`parse_row` are the pieces both readers share.  All readers are
those of the core's input layer (:mod:`bodysize_addon.inputs`: size limits,
ASCII numbers, duplicate keys/columns refused, sex in any case).

Every problem is a :class:`bodysize_addon.errors.BodysizeError` with a
one-line message naming the file; writers never leave a half-written file.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..bodysize_addon import inputs
from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.keys import ALL_KEYS

__all__ = [
    "BodysizeError",
    "MeasurementSet",
    "Row",
    "check_columns",
    "json_payload",
    "parse_row",
    "read_csv",
    "read_json",
    "read_table",
    "write_csv",
    "write_json",
]


@dataclass
class MeasurementSet:
    """The panel's state as plain data.

    values: {key: mm; weight kg}, in ``ALL_KEYS`` order (the panel holds all 26
    and weight: inputs and predictions); locked: the keys that are the user's
    own inputs; sd: {key: mm; weight kg} the SD of each prediction (0 for
    inputs); sex: "female"/"male".
    """

    sex: str
    values: dict
    locked: frozenset = frozenset()
    sd: dict = field(default_factory=dict)

    def inputs(self) -> dict:
        """{key: mm; weight kg} of the locked keys, ALL_KEYS order."""
        return {k: self.values[k] for k in ALL_KEYS if k in self.locked and k in self.values}


# ----------------------------------------------------------------------------- writing


def _write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file: a failure leaves no half-written file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8", newline="")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def json_payload(mset: MeasurementSet, include_predicted: bool = False) -> dict:
    """The JSON object :func:`write_json` writes (values rounded to 0.001 mm)."""
    if not include_predicted:
        return {k: round(v, 3) for k, v in mset.inputs().items()}
    return {
        k: {
            "value": round(mset.values[k], 3),
            "sd": round(mset.sd.get(k, 0.0), 3),
            "source": "input" if k in mset.locked else "predicted",
        }
        for k in ALL_KEYS
        if k in mset.values
    }


def write_json(path, mset: MeasurementSet, include_predicted: bool = False) -> None:
    """Write the measurement set as JSON (see the module docstring).  OSError when the file cannot be written."""
    _write_text(path, json.dumps(json_payload(mset, include_predicted), indent=1) + "\n")


def write_csv(path, mset: MeasurementSet, include_predicted: bool = False) -> None:
    """Write ``sex`` and the values as a header line and one row (values to 0.001 mm)."""
    values = {k: mset.values[k] for k in ALL_KEYS if k in mset.values} if include_predicted else mset.inputs()
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["sex", *values])
    w.writerow([mset.sex, *(f"{v:.3f}" for v in values.values())])
    _write_text(path, buf.getvalue())


# ----------------------------------------------------------------------------- reading
# One input layer: the readers are the core's (bodysize_addon.inputs), so a file the panel
# loads, the batch script reads and ``generate --measurements`` takes obey the same rules.

read_json = inputs.read_measurement_json
read_csv = inputs.read_measurement_csv
Row = inputs.CsvRow
read_table = inputs.read_csv_table
check_columns = inputs.check_csv_columns
parse_row = inputs.parse_csv_row
