"""Train a shape model inside Blender from a folder of OBJ meshes in the template topology.

The numeric work (read, measure, encode, fit) is pure numpy/scipy and runs in
a worker thread (:class:`TrainJob`) that never touches ``bpy``; the modal
operator polls it on a timer, drives the window-manager progress bar and the
status line in the panel, and cancels it on Esc (checked between meshes and
between the fitting regions; a cancelled job's result is discarded).  Run
without a window (``EXEC_DEFAULT``, the bpy module, ``blender -b``) the
operator does the same work synchronously.

The model is saved as ``<name>.<sex>.npz`` in the extension's user directory
and appears in the add-on preferences next to the shipped default.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import bpy
import numpy as np
from bpy.props import EnumProperty, StringProperty

from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.keys import KEYS, SEXES
from ..bodysize_addon.template import N_VERTICES
from . import engine

MIN_MESHES = 10  # fewer cannot support a per-region PCA; a useful model needs hundreds


class Cancelled(Exception):
    pass


class TrainJob:
    """One training run; ``run()`` may execute in a thread.  State read by the operator: fraction, message, done, error, path."""

    def __init__(self, sex, directory, measurements_csv, out_path):
        self.sex, self.directory, self.csv, self.out_path = sex, Path(directory), measurements_csv, Path(out_path)
        self.fraction = 0.0
        self.message = "starting"
        self.done = False
        self.error = None
        self.path = None
        self.cancel = threading.Event()
        self._lock = threading.Lock()

    def _say(self, fraction, message):
        with self._lock:
            self.fraction, self.message = fraction, message
        if self.cancel.is_set():
            raise Cancelled()

    def files(self) -> list[Path]:
        if not self.directory.is_dir():
            raise BodysizeError(f"{self.directory}: not a folder")
        files = sorted(p for p in self.directory.iterdir() if p.suffix.lower() == ".obj" and p.is_file())
        if len(files) < MIN_MESHES:
            raise BodysizeError(f"{self.directory}: {len(files)} OBJ meshes, need at least {MIN_MESHES}")
        return files

    def run(self):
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
        from ..bodysize_addon.ansur import read_survey_csv
        from ..bodysize_addon.encoding import encode_many
        from ..bodysize_addon.measure import measure
        from ..bodysize_addon.meshio import read_mesh
        from ..bodysize_addon.recovery import MeasurementModel, load_measurement_model
        from ..bodysize_addon.shape_model import train_shape_model
        from ..bodysize_addon.training import region_triangles

        t0 = time.perf_counter()
        files = self.files()
        n = len(files)
        rows = None
        if self.csv:  # read first: a bad CSV should fail before minutes of work
            self._say(0.0, f"reading {Path(self.csv).name}")
            rows = read_survey_csv(self.csv)
        vertices = np.empty((n, N_VERTICES, 3), dtype=np.float64)
        measurements = np.empty((n, len(KEYS)))
        for i, f in enumerate(files):
            self._say(0.4 * i / n, f"measuring {f.name} ({i + 1}/{n})")
            vertices[i] = read_mesh(f)
            m = measure(vertices[i])
            measurements[i] = [m[k] for k in KEYS]
        self._say(0.4, f"encoding {n} meshes")
        codes = encode_many(vertices)
        del vertices
        regions = region_triangles()
        done = [0]

        def progress(msg):
            done[0] += 1
            self._say(0.5 + 0.45 * done[0] / len(regions), msg.split(":")[0])

        self._say(0.5, "fitting regions")
        model = train_shape_model(self.sex, codes, measurements, regions, progress=progress)
        del codes
        if rows is not None:
            mm = MeasurementModel.fit(rows, label=f"survey {Path(self.csv).name}")
        elif n >= len(KEYS) + 2:
            mm = MeasurementModel.fit(measurements, label=f"meshes {self.directory.name}")
        else:
            # too few meshes for a 26 x 26 covariance: embed the ANSUR II statistics instead
            mm = load_measurement_model(self.sex, "ansur")
        model.measurement_arrays = mm.to_arrays(prefix="mm_")
        model.meta = {"meshes": self.directory.name, "n_train": n, "measurement_model": mm.label,
                      "train_seconds": round(time.perf_counter() - t0, 1), "trained_in": "blender"}
        self._say(0.97, "saving")
        self.out_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.out_path.with_name(self.out_path.name + ".tmp.npz")
        model.save(tmp)
        tmp.replace(self.out_path)  # never leave a half-written model where the preferences look
        self._say(1.0, f"saved {self.out_path.name}")
        return self.out_path


def _safe_name(name: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_" else "_" for c in name.strip())
    return keep or "custom"


class BODYSIZE_OT_train_model(bpy.types.Operator):
    """Train a shape model from a folder of OBJ meshes in the template topology (Esc cancels)"""

    bl_idname = "bodysize.train_model"
    bl_label = "Train Shape Model"
    bl_options = {"REGISTER"}  # writes a file in the user directory; nothing in the scene to undo

    directory: StringProperty(name="Meshes", subtype="DIR_PATH")
    measurements_csv: StringProperty(name="Measurements CSV", subtype="FILE_PATH")
    sex: EnumProperty(name="Sex", items=[(s, s.capitalize(), "") for s in SEXES])
    name: StringProperty(name="Model Name", default="custom")

    _job = None
    _thread = None
    _timer = None

    def _fill_from_scene(self, context):
        s = context.scene.bodysize
        if not self.properties.is_property_set("directory"):
            self.directory = s.train_dir
        if not self.properties.is_property_set("measurements_csv"):
            self.measurements_csv = s.train_csv
        if not self.properties.is_property_set("sex"):
            self.sex = s.train_sex
        if not self.properties.is_property_set("name"):
            self.name = s.train_name

    def _make_job(self):
        if not self.directory:
            raise BodysizeError("choose a folder of OBJ meshes to train from")
        out = engine.models_dir() / f"{_safe_name(self.name)}.{self.sex}.npz"
        job = TrainJob(self.sex, bpy.path.abspath(self.directory),
                       bpy.path.abspath(self.measurements_csv) if self.measurements_csv else None, out)
        job.files()  # fail now, not in the thread, for a missing folder or too few meshes
        return job

    def _finish(self, context, job):
        state = context.window_manager.bodysize_training
        state.running = False
        state.progress = job.fraction
        if job.error:
            state.status = f"training: {job.error}"
            if job.error == "cancelled":
                self.report({"WARNING"}, "training cancelled")
                return {"CANCELLED"}
            self.report({"ERROR"}, job.error)
            return {"CANCELLED"}
        from .. import preferences

        engine.forget_models()
        preferences.refresh_model_items()
        state.status = f"trained {job.path.name}: pick it in the preferences"
        self.report({"INFO"}, f"saved {job.path}; choose it in Preferences > Add-ons > Body Size")
        return {"FINISHED"}

    def execute(self, context):
        self._fill_from_scene(context)
        try:
            job = self._make_job()
        except BodysizeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        context.window_manager.bodysize_training.running = True
        job.run()
        return self._finish(context, job)

    def invoke(self, context, event):
        self._fill_from_scene(context)
        state = context.window_manager.bodysize_training
        if state.running:
            self.report({"ERROR"}, "a training run is already in progress")
            return {"CANCELLED"}
        if context.window is None:  # no UI (background): run synchronously
            return self.execute(context)
        try:
            job = self._make_job()
        except BodysizeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._job = job
        self._thread = threading.Thread(target=job.run, name="bodysize-train", daemon=True)
        state.running, state.progress, state.status = True, 0.0, "training: starting"
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        self._thread.start()
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        wm = context.window_manager
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel.set()
            wm.bodysize_training.status = "training: cancelling..."
            return {"RUNNING_MODAL"}  # Esc is ours while training
        if event.type == "TIMER":
            state = wm.bodysize_training
            state.progress = job.fraction
            state.status = f"training: {job.message}"
            wm.progress_update(int(job.fraction * 1000))
            for area in context.screen.areas if context.screen else ():
                if area.type == "VIEW_3D":
                    area.tag_redraw()
            if job.done:
                wm.event_timer_remove(self._timer)
                wm.progress_end()
                return self._finish(context, job)
        return {"PASS_THROUGH"}


class BODYSIZE_OT_refresh_models(bpy.types.Operator):
    """Rescan the extension's user folder for trained shape models"""

    bl_idname = "bodysize.refresh_models"
    bl_label = "Refresh Models"
    bl_options = {"REGISTER"}

    def execute(self, context):
        from .. import preferences

        preferences.refresh_model_items()
        engine.forget_models()
        n = sum(len(engine.trained_models(s)) for s in SEXES)
        self.report({"INFO"}, f"{n} trained models in {engine.models_dir()}")
        return {"FINISHED"}


class BODYSIZE_OT_open_models_folder(bpy.types.Operator):
    """Open the folder with the trained shape models in the file browser of the system"""

    bl_idname = "bodysize.open_models_folder"
    bl_label = "Open Models Folder"
    bl_options = {"REGISTER"}

    def execute(self, context):
        bpy.ops.wm.path_open(filepath=str(engine.models_dir()))
        return {"FINISHED"}


classes = (BODYSIZE_OT_train_model, BODYSIZE_OT_refresh_models, BODYSIZE_OT_open_models_folder)
