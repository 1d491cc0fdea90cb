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
from pathlib import Path

from ..bodysize_addon.errors import BodysizeError, Cancelled
from ..bodysize_addon.training import MIN_MESHES, train_from_meshes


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
