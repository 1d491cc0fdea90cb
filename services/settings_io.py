"""The panel's measurement set as JSON or CSV files (millimetres), and the CSV reader of the batch script.

Pure Python (no ``bpy``): the operators and ``scripts/batch_generate.py``
call it, and tests run it without Blender.

JSON (:func:`write_json`) is ``{key: mm}`` of the locked keys, the file
``python -m bodysize_addon generate --measurements`` reads; with
``include_predicted`` it is the ``predict`` format ``{key: {"value", "sd",
"source"}}`` of all 26 (reading it back locks only the ``"source": "input"``
ones).  The sex is not written into the JSON, because the core reader rejects
unknown keys; :func:`read_json` accepts an optional ``"sex"`` entry anyway.

CSV (:func:`write_csv`) is a header and one row: ``sex``, then the keys
(locked ones, or all 26 with ``include_predicted``), the column layout of the
batch script's people CSV.  :func:`read_csv` takes the first data row of such a
file; empty cells are not inputs.  :func:`read_table`, :func:`check_columns`
and :func:`parse_row` are the pieces both readers share.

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

from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.keys import KEYS, check_sex, check_value, check_values

META_COLUMNS = ("id", "sex")  # CSV columns that are not measurements


@dataclass
class MeasurementSet:
    """The panel's state as plain data.

    values: {key: mm}, in ``KEYS`` order (the panel holds all 26: inputs and
    predictions); locked: the keys that are the user's own inputs; sd:
    {key: mm} the SD of each prediction (0 for inputs); sex: "female"/"male".
    """

    sex: str
    values: dict
    locked: frozenset = frozenset()
    sd: dict = field(default_factory=dict)

    def inputs(self) -> dict:
        """{key: mm} of the locked keys, KEYS order."""
        return {k: self.values[k] for k in KEYS if k in self.locked and k in self.values}


@dataclass
class Row:
    """One CSV data row: its line number (1-based, as an editor shows it), the cells by column, extra cells."""

    line: int
    cells: dict
    extra: list = field(default_factory=list)

    def get(self, column: str) -> str:
        """The stripped cell of ``column`` ("" when the row has no such cell)."""
        return (self.cells.get(column) or "").strip()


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
        for k in KEYS
        if k in mset.values
    }


def write_json(path, mset: MeasurementSet, include_predicted: bool = False) -> None:
    """Write the measurement set as JSON (see the module docstring).  OSError when the file cannot be written."""
    _write_text(path, json.dumps(json_payload(mset, include_predicted), indent=1) + "\n")


def write_csv(path, mset: MeasurementSet, include_predicted: bool = False) -> None:
    """Write ``sex`` and the values as a header line and one row (values to 0.001 mm)."""
    values = {k: mset.values[k] for k in KEYS if k in mset.values} if include_predicted else mset.inputs()
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["sex", *values])
    w.writerow([mset.sex, *(f"{v:.3f}" for v in values.values())])
    _write_text(path, buf.getvalue())


# ----------------------------------------------------------------------------- reading


def read_json(path) -> tuple[dict, str | None]:
    """({key: mm} inputs, sex or None) from a measurement JSON file (either format of :func:`write_json`)."""
    from ..bodysize_addon.generate import read_measurement_set  # the CLI's reader: one JSON format

    values, sex = read_measurement_set(path)
    try:
        return check_values(values), sex
    except BodysizeError as exc:
        raise BodysizeError(f"{path}: {exc}") from None


def read_table(path) -> tuple[list[str], list[Row]]:
    """(column names, data rows) of a CSV file with a header line; UTF-8, a BOM is allowed.

    Column names are stripped; empty lines are skipped (row line numbers
    still count them); a row with fewer cells than columns has "" for the
    missing ones, more cells go to ``Row.extra``.  An unreadable file raises
    BodysizeError ``"cannot read <path>: <reason>"``; the columns are not
    checked here (:func:`check_columns`).
    """
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            columns = [c.strip() for c in header]
            rows = []
            for cells in reader:
                if not cells:
                    continue
                row = Row(reader.line_num, dict(zip(columns, cells)), cells[len(columns) :])
                for c in columns[len(cells) :]:
                    row.cells.setdefault(c, "")
                rows.append(row)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise BodysizeError(f"cannot read {path}: {exc}") from exc
    return columns, rows


def check_columns(path, columns: list[str], require_sex: bool = True) -> None:
    """Raise a one-line BodysizeError for an empty header, unknown or duplicate columns, or no ``sex`` column."""
    if not columns:
        raise BodysizeError(f"{path}: empty CSV (no header line)")
    unknown = [c for c in columns if c not in META_COLUMNS and c not in KEYS]
    if unknown:
        raise BodysizeError(
            f"{path}: unknown column(s) {', '.join(map(repr, unknown))}; "
            f"expected id, sex and measurement keys ({', '.join(KEYS)})"
        )
    if require_sex and "sex" not in columns:
        raise BodysizeError(f"{path}: no 'sex' column")
    if len(set(columns)) != len(columns):
        raise BodysizeError(f"{path}: duplicate column names")


def parse_row(row: Row, require_sex: bool = True) -> tuple[str | None, dict]:
    """(sex, {key: mm}) from a row of checked columns; every problem of the row in one BodysizeError.

    The sex is case-insensitive; an empty sex cell is an error only with
    ``require_sex``.  Empty measurement cells are not inputs.
    """
    problems = []
    if row.extra:
        problems.append(f"{len(row.extra)} cell(s) more than header columns")
    sex = row.get("sex").lower() or None
    if sex is not None or require_sex:
        try:
            check_sex(sex or "")
        except BodysizeError as exc:
            problems.append(str(exc))
    given = {}
    for key in KEYS:
        cell = row.get(key)
        if not cell:
            continue
        try:
            given[key] = check_value(key, cell)
        except BodysizeError as exc:
            problems.append(str(exc))
    if problems:
        raise BodysizeError("; ".join(problems))
    return sex, given


def read_csv(path) -> tuple[dict, str | None]:
    """({key: mm}, sex or None) from the first non-empty data row of a CSV with a header of keys (and sex, id)."""
    columns, rows = read_table(path)
    check_columns(path, columns, require_sex=False)
    rows = [r for r in rows if any(c.strip() for c in (*r.cells.values(), *r.extra))]
    if not rows:
        raise BodysizeError(f"{path}: expected a header row and one row of values")
    try:
        sex, given = parse_row(rows[0], require_sex=False)
    except BodysizeError as exc:
        raise BodysizeError(f"{path}: {exc}") from None
    return given, sex
