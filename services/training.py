"""One training run of the panel's Training sub-panel, as a job a worker thread can run.

:class:`TrainJob` lists the OBJ meshes of a folder, calls the core's
``bodysize_addon.training.train_from_meshes`` with ``progress`` and
``cancel`` callbacks, and saves the model atomically.  It never touches
``bpy``: the modal operator (``operators/train_model.py``) reads its state on
a timer (``fraction``, ``message``, ``done``, ``error``, ``path``) and sets
``cancel`` on Esc.  A cancelled or failed job leaves no file behind.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.keys import KEYS

try:
    from ..bodysize_addon.errors import Cancelled
except ImportError:  # TEMP until arch-core merges: bodysize_addon.errors.Cancelled(BodysizeError)

    class Cancelled(BodysizeError):
        """A cancel callback said stop."""


MIN_MESHES = 10  # fewer cannot support a per-region PCA; a useful model needs hundreds


def _train_from_meshes():
    """The core's ``train_from_meshes(sex, mesh_paths, measurements_csv=None, *, progress=None, cancel=None)``."""
    try:
        from ..bodysize_addon.training import train_from_meshes
    except ImportError:  # TEMP until arch-core merges: the core function does not exist on this branch yet
        return _fallback_train_from_meshes
    return train_from_meshes


class TrainJob:
    """One training run; ``run()`` may execute in a thread.

    sex: "female"/"male"; directory: folder of OBJ meshes in the template
    topology; measurements_csv: optional ANSUR-style survey CSV (path or
    None); out_path: the ``.npz`` to write.
    """

    def __init__(self, sex, directory, measurements_csv, out_path):
        self.sex, self.directory, self.csv, self.out_path = sex, Path(directory), measurements_csv, Path(out_path)
        self.fraction = 0.0
        self.message = "starting"
        self.done = False
        self.error = None  # one line, "cancelled" when cancelled
        self.path = None  # the saved model
        self.cancel = threading.Event()
        self._lock = threading.Lock()

    def _progress(self, fraction: float, message: str) -> None:
        with self._lock:
            self.fraction, self.message = fraction, message

    def files(self) -> list[Path]:
        """The folder's OBJ files, sorted; BodysizeError for a missing folder or fewer than MIN_MESHES."""
        if not self.directory.is_dir():
            raise BodysizeError(f"{self.directory}: not a folder")
        files = sorted(p for p in self.directory.iterdir() if p.suffix.lower() == ".obj" and p.is_file())
        if len(files) < MIN_MESHES:
            raise BodysizeError(f"{self.directory}: {len(files)} OBJ meshes, need at least {MIN_MESHES}")
        return files

    def run(self) -> None:
        try:
            self.path = self._train()
        except Cancelled:
            self.error = "cancelled"
        except BodysizeError as exc:
            self.error = str(exc)
        except MemoryError:
            self.error = "out of memory: train from fewer meshes"
        except Exception as exc:  # in a thread nothing else would see it; the operator reports it
            self.error = f"training failed: {exc.__class__.__name__}: {exc}"
        finally:
            self.done = True

    def _train(self) -> Path:
        train_from_meshes = _train_from_meshes()
        model = train_from_meshes(self.sex, self.files(), self.csv, progress=self._progress, cancel=self.cancel.is_set)
        self._progress(0.97, "saving")
        if self.cancel.is_set():
            raise Cancelled("cancelled")
        self.out_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.out_path.with_name(self.out_path.name + ".tmp.npz")
        try:
            model.save(tmp)
            tmp.replace(self.out_path)  # never leave a half-written model where the preferences look
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        self._progress(1.0, f"saved {self.out_path.name}")
        return self.out_path


# TEMP until arch-core merges: the pipeline TrainJob._train ran before issue 8, kept (same steps, progress
# fractions and meta fields) only until bodysize_addon.training.train_from_meshes exists; then delete it.
def _fallback_train_from_meshes(sex, mesh_paths, measurements_csv=None, *, progress=None, cancel=None):
    from ..bodysize_addon.ansur import read_survey_csv
    from ..bodysize_addon.encoding import encode_many
    from ..bodysize_addon.measure import measure
    from ..bodysize_addon.meshio import read_mesh
    from ..bodysize_addon.recovery import MeasurementModel, load_measurement_model
    from ..bodysize_addon.shape_model import train_shape_model
    from ..bodysize_addon.template import N_VERTICES
    from ..bodysize_addon.train import region_triangles

    def say(fraction, message):
        if progress is not None:
            progress(fraction, message)
        if cancel is not None and cancel():
            raise Cancelled("cancelled")

    t0 = time.perf_counter()
    files = [Path(p) for p in mesh_paths]
    n = len(files)
    folder = files[0].parent.name if files else ""
    rows = None
    if measurements_csv:  # read first: a bad CSV should fail before minutes of work
        say(0.0, f"reading {Path(measurements_csv).name}")
        rows = read_survey_csv(measurements_csv)
    vertices = np.empty((n, N_VERTICES, 3), dtype=np.float64)
    measurements = np.empty((n, len(KEYS)))
    for i, f in enumerate(files):
        say(0.4 * i / n, f"measuring {f.name} ({i + 1}/{n})")
        vertices[i] = read_mesh(f)
        m = measure(vertices[i])
        measurements[i] = [m[k] for k in KEYS]
    say(0.4, f"encoding {n} meshes")
    codes = encode_many(vertices)
    del vertices
    regions = region_triangles()
    done = [0]

    def region_done(msg):
        done[0] += 1
        say(0.5 + 0.45 * done[0] / len(regions), msg.split(":")[0])

    say(0.5, "fitting regions")
    model = train_shape_model(sex, codes, measurements, regions, progress=region_done)
    del codes
    if rows is not None:
        mm = MeasurementModel.fit(rows, label=f"survey {Path(measurements_csv).name}")
    elif n >= len(KEYS) + 2:
        mm = MeasurementModel.fit(measurements, label=f"meshes {folder}")
    else:
        # too few meshes for a 26 x 26 covariance: embed the ANSUR II statistics instead
        mm = load_measurement_model(sex, "ansur")
    model.measurement_arrays = mm.to_arrays(prefix="mm_")
    model.meta = {
        "meshes": folder,
        "n_train": n,
        "measurement_model": mm.label,
        "train_seconds": round(time.perf_counter() - t0, 1),
        "trained_in": "blender",
    }
    return model
