"""Where every shipped file lives, and the one checked way to read an npz asset.

Shipped files are under ``assets/`` next to this package (the extension zip
keeps that layout): the template, the regions, the landmarks, the joint
regressor, the two rigs, the ANSUR II measurement models and the default shape
models ``models/{sex}.npz`` (built by ``make model``).  Every ``.npz`` is read
by :func:`load_npz`: checked by :func:`.inputs.check_npz_file` first,
``allow_pickle=False``, one-line errors naming the file and what it should
have been.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import BodysizeError
from .keys import check_sex

ASSETS = Path(__file__).resolve().parent.parent / "assets"
TEMPLATE_FILE = ASSETS / "template.npz"
REGIONS_FILE = ASSETS / "regions.npz"
LANDMARKS_FILE = ASSETS / "landmarks.json"
REGRESSOR_FILE = ASSETS / "joint_regressor.npz"
DENSITY_FILE = ASSETS / "density.json"  # fitted body densities (volume.py)
RIG_NAMES = ("default", "game_engine")


def default_model_path(sex: str) -> Path:
    """``assets/models/{sex}.npz``: where ``make model`` puts the default shape model."""
    return ASSETS / "models" / f"{check_sex(sex)}.npz"


def measurement_model_path(sex: str, name: str = "ansur") -> Path:
    """The file of a named measurement model: "ansur" -> ``assets/measurement_model_{sex}.npz``,
    "population" -> the default shape model (the model is embedded there under ``mm_``)."""
    check_sex(sex)
    if name == "ansur":
        return ASSETS / f"measurement_model_{sex}.npz"
    if name == "population":
        return default_model_path(sex)
    raise BodysizeError(f"unknown measurement model {name!r}: expected 'ansur', 'population' or a file path")


def rig_path(name: str) -> Path:
    """``assets/rig_{name}.npz`` for one of ``RIG_NAMES``."""
    if name not in RIG_NAMES:
        raise BodysizeError(f"unknown rig {name!r}: choose one of {', '.join(RIG_NAMES)}")
    return ASSETS / f"rig_{name}.npz"


def load_npz(path, what: str = "file", required=(), missing_hint: str = "") -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, read with ``allow_pickle=False``.

    what: a few words naming the file in messages ("shape model");
    required: array names that must be present; missing_hint: appended to the
    "not found" message (how to make the file).  Before numpy reads anything,
    :func:`.inputs.check_npz_file` refuses a folder, a non-zip, members that
    are not arrays and a declared uncompressed size over its cap (zip bombs).
    A missing file, an unreadable one (truncated, pickled objects) or a
    missing array raises a one-line :class:`BodysizeError`.
    """
    from .inputs import check_npz_file

    path = Path(path)
    if not path.exists():
        raise BodysizeError(f"{what} not found: {path}{missing_hint}")
    check_npz_file(path, what)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zip, zlib, format or OS errors all mean "not a readable file"
        raise BodysizeError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise BodysizeError(f"{path}: not a {what} (missing {', '.join(missing)})")
    return arrays
