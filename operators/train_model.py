"""Train a shape model inside Blender from a folder of OBJ meshes in the template topology.

The work is the core's ``train_from_meshes`` (pure numpy/scipy), run by a
:class:`..services.training.TrainJob` in a worker thread that never touches
``bpy``; the modal operator polls the job on a timer, drives the
window-manager progress bar and the status line in the panel, and cancels it
on Esc (the core checks between meshes and between the fitting regions; a
cancelled job's result is discarded).  Run without a window
(``EXEC_DEFAULT``, the bpy module, ``blender -b``) the operator does the same
work synchronously.

The model is saved as ``<name>.<sex>.npz`` in the extension's user directory
and appears in the add-on preferences next to the shipped default.
"""

from __future__ import annotations

import threading

import bpy
from bpy.props import EnumProperty, StringProperty

from .. import preferences
from ..bodysize_addon.errors import BodysizeError
from ..bodysize_addon.keys import SEXES
from ..services import session
from ..services.training import TrainJob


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
        out = session.models_dir() / f"{_safe_name(self.name)}.{self.sex}.npz"
        job = TrainJob(
            self.sex,
            bpy.path.abspath(self.directory),
            bpy.path.abspath(self.measurements_csv) if self.measurements_csv else None,
            out,
        )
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
        session.forget_models()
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
        preferences.refresh_model_items()
        session.forget_models()
        n = sum(len(session.trained_models(s)) for s in SEXES)
        self.report({"INFO"}, f"{n} trained models in {session.models_dir()}")
        return {"FINISHED"}


class BODYSIZE_OT_open_models_folder(bpy.types.Operator):
    """Open the folder with the trained shape models in the file browser of the system"""

    bl_idname = "bodysize.open_models_folder"
    bl_label = "Open Models Folder"
    bl_options = {"REGISTER"}

    def execute(self, context):
        bpy.ops.wm.path_open(filepath=str(session.models_dir()))
        return {"FINISHED"}


classes = (BODYSIZE_OT_train_model, BODYSIZE_OT_refresh_models, BODYSIZE_OT_open_models_folder)
