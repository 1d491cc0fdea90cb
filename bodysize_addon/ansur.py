"""ANSUR II survey reader and the seeded train/test split (training: CLI and Blender Training sub-panel).

Reads the US Army ANSUR II 2012 public CSVs, or any "ANSUR II-style" CSV
whose header names the 26 measurements either by their ANSUR column names
(``keys.ANSUR_COLUMN``) or by our own keys (``keys.KEYS``), into an
``(n, 26)`` float64 matrix in millimetres, columns in ``keys.KEYS`` order.

Quirks of the public files that this module absorbs: the male file is
Latin-1 and the female one UTF-8; lines end in CRLF; the subject id column
is ``subjectid`` (male) but ``SubjectId`` (female), so header names are
matched case-insensitively; ``weightkg`` is stored in units of 0.1 kg.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import BodysizeError
from .keys import ANSUR_COLUMN, KEYS, check_sex

DEFAULT_DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "ansur2"
ANSUR_FILES = {"female": "ANSUR II FEMALE Public.csv", "male": "ANSUR II MALE Public.csv"}
ANSUR_ROWS = {"female": 1986, "male": 4082}

_ID_COLUMN = "subjectid"
_WEIGHT_COLUMN = "weightkg"


@dataclass(frozen=True)
class Survey:
    """One survey file.

    values:      (n, 26) float64, millimetres, columns in ``keys.KEYS`` order.
    subject_ids: (n,) int64 subject ids, or None when the file has no id column.
    weight_kg:   (n,) float64 body mass in kg (ANSUR ``weightkg`` / 10), or None.
    path:        the file it was read from.
    """

    values: np.ndarray
    subject_ids: np.ndarray | None
    weight_kg: np.ndarray | None
    path: Path


def ansur_path(sex: str, data_dir: str | Path | None = None) -> Path:
    """Path of the ANSUR II CSV for ``sex`` in ``data_dir`` (default: ../shared/data/ansur2)."""
    check_sex(sex)
    path = Path(data_dir if data_dir is not None else DEFAULT_DATA_DIR) / ANSUR_FILES[sex]
    if not path.is_file():
        raise BodysizeError(f"ANSUR II file not found: {path}")
    return path


def _decode(raw: bytes) -> str:
    # UTF-8 first (the female file, and most hand-made CSVs); the male file has
    # one Latin-1 byte ("Métis"), and Latin-1 decodes any byte string.
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _column_map(header: list[str], path: Path) -> list[int]:
    """Indices in ``header`` of the 26 measurements, in KEYS order."""
    lower = {name.strip().lower(): i for i, name in enumerate(header)}
    ansur = [lower.get(ANSUR_COLUMN[k].lower()) for k in KEYS]
    if all(i is not None for i in ansur):
        return ansur
    ours = [lower.get(k) for k in KEYS]
    if all(i is not None for i in ours):
        return ours
    # Report against whichever naming the file follows more closely.
    n_ansur = sum(i is not None for i in ansur)
    n_ours = sum(i is not None for i in ours)
    if n_ansur >= n_ours:
        missing = [ANSUR_COLUMN[k] for k, i in zip(KEYS, ansur) if i is None]
    else:
        missing = [k for k, i in zip(KEYS, ours) if i is None]
    raise BodysizeError(
        f"{path}: missing column {missing[0]!r}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
    )


def _numeric_column(rows: list[list[str]], col: int, name: str, path: Path) -> np.ndarray:
    """Column ``col`` of ``rows`` as float64; a bad cell names its row and column."""
    cells = [row[col] if col < len(row) else "" for row in rows]
    try:
        out = np.array(cells, dtype=np.float64)
    except ValueError:
        out = None
    if out is not None and np.isfinite(out).all():
        return out
    for line, cell in enumerate(cells, start=2):
        try:
            ok = np.isfinite(float(cell))
        except ValueError:
            ok = False
        if not ok:
            raise BodysizeError(f"{path}: row {line}, column {name!r}: {cell!r} is not a number")
    raise AssertionError("unreachable")  # pragma: no cover


def read_survey(path: str | Path) -> Survey:
    """Read an ANSUR II-style CSV into a :class:`Survey`.

    The header must name the 26 measurements (ANSUR columns or our keys, any
    case); other columns are ignored.  Row numbers in errors count the header
    as row 1, as a spreadsheet does.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise BodysizeError(f"cannot read survey file {path}: {exc.strerror or exc}") from None
    rows = list(csv.reader(io.StringIO(_decode(raw), newline="")))
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise BodysizeError(f"{path}: empty file, expected a CSV header naming the 26 measurements")
    header, body = rows[0], rows[1:]
    if not body:
        raise BodysizeError(f"{path}: no data rows")
    cols = _column_map(header, path)
    values = np.column_stack([_numeric_column(body, c, header[c].strip(), path) for c in cols])
    if (values <= 0).any():
        r, c = np.argwhere(values <= 0)[0]
        raise BodysizeError(
            f"{path}: row {r + 2}, column {header[cols[c]].strip()!r}: " f"{values[r, c]:g} mm must be positive"
        )

    lower = {name.strip().lower(): i for i, name in enumerate(header)}
    ids = weight = None
    if _ID_COLUMN in lower:
        ids = _numeric_column(body, lower[_ID_COLUMN], header[lower[_ID_COLUMN]], path).astype(np.int64)
    if _WEIGHT_COLUMN in lower:
        weight = _numeric_column(body, lower[_WEIGHT_COLUMN], _WEIGHT_COLUMN, path) / 10.0
    return Survey(values=values, subject_ids=ids, weight_kg=weight, path=path)


def read_survey_csv(path: str | Path) -> np.ndarray:
    """The 26 measurements of an ANSUR II-style CSV: (n, 26) float64 mm, KEYS order."""
    return read_survey(path).values


def read_ansur(sex: str, data_dir: str | Path | None = None) -> np.ndarray:
    """ANSUR II measurements for ``sex``: (n, 26) float64 mm (n = 1986 female, 4082 male)."""
    return read_survey(ansur_path(sex, data_dir)).values


def read_ansur_survey(sex: str, data_dir: str | Path | None = None) -> Survey:
    """The full :class:`Survey` (values, subject ids, weight) of the ANSUR II file for ``sex``."""
    return read_survey(ansur_path(sex, data_dir))


def split_indices(n: int, seed: int = 0, test_fraction: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic random train/test split of ``n`` rows.

    Returns (train_idx, test_idx), each sorted int64, disjoint, covering
    0..n-1; the test part has round(n * test_fraction) rows (at least one).
    The same (n, seed, test_fraction) always gives the same split.
    """
    if int(n) != n or n < 2:
        raise BodysizeError(f"cannot split {n!r} rows: need an integer of at least 2")
    if not 0.0 < test_fraction < 1.0:
        raise BodysizeError(f"test_fraction {test_fraction!r} must be between 0 and 1 (exclusive)")
    n = int(n)
    n_test = min(max(int(round(n * test_fraction)), 1), n - 1)
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


# The ANSUR II held-out test set (issue 9): a seeded 10 % of each sex's file
# rows, never used for training shape models, fitting MakeHuman weights or
# fitting the measurement models.  Seed 0 is the split evaluate's Figure 4 and
# recovery_report already used, so their published ANSUR numbers stay held-out.
HOLDOUT_SEED = 0
HOLDOUT_FRACTION = 0.1


def holdout_split(sex: str) -> tuple[np.ndarray, np.ndarray]:
    """(train_idx, test_idx) over the rows of the ANSUR II file of ``sex``, in file order.

    Deterministic (:func:`split_indices` with ``HOLDOUT_SEED`` and
    ``HOLDOUT_FRACTION`` over ``ANSUR_ROWS[sex]`` rows): female 1787 / 199,
    male 3674 / 408.  Everything fitted to ANSUR II uses only train_idx;
    test_idx are the real people every result is measured on.
    """
    check_sex(sex)
    return split_indices(ANSUR_ROWS[sex], seed=HOLDOUT_SEED, test_fraction=HOLDOUT_FRACTION)


def read_ansur_split(sex: str, part: str, data_dir: str | Path | None = None) -> np.ndarray:
    """(n, 26) mm of the ANSUR II rows of ``part`` = 'train' or 'test' (:func:`holdout_split`)."""
    if part not in ("train", "test"):
        raise BodysizeError(f"unknown ANSUR II part {part!r}: expected 'train' or 'test'")
    rows = read_ansur(sex, data_dir)
    if len(rows) != ANSUR_ROWS[sex]:
        raise BodysizeError(
            f"ANSUR II {sex} file has {len(rows)} rows, expected {ANSUR_ROWS[sex]}: "
            "the held-out split is defined over the public file's rows"
        )
    train, test = holdout_split(sex)
    return rows[train if part == "train" else test]
