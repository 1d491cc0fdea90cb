"""Live mode: reshape the active body while the panel's values change, coalescing bursts.

The panel's update callbacks (a value, a lock, the sex) call :func:`request`
with the latest inputs.  It only records them and, when no run is pending,
registers a one-shot ``bpy.app.timers`` callback; a burst of callbacks (a
dragged field, a preset writing 26 values) therefore costs one reshape with
the last values, run when Blender is idle again, and the UI never queues work.

A live reshape is the model without refinement and without measuring: a
:class:`..bodysize_addon.preview.Preview` of the generator (the vertex
regression's body, one product; for a model without one, the shape-model body
decoded or linearised around the last decoded one; plus the last body at
rest's offset from that body), then :func:`.update.plan` / :func:`.update.apply`
(mesh, shape keys, rig).  The work that can wait is done once the values have
been still for :data:`SETTLE_S` seconds: the body at rest is the unrefined
body of Generate (``Generator.generate(refine=False)``: the vertex regression's
body moved onto its targets by the measurement feedback, ~0.07-0.1 s), and the
measurement set ``obj["bodysize"]`` (its measured values) and the tape lines
are brought up to date.  A locked weight (kg) conditions the prediction like
any locked value; without refinement the body is not pulled onto it, so the
stored mass is the unrefined body's (Update Body refines it onto the weight).

Without a window (``blender -b``, the ``bpy`` module) timers do not fire by
themselves: :func:`flush` and :func:`settle_now` run what the timers would.
"""

from __future__ import annotations

import time
import weakref

import bpy
import numpy as np

from ..bodysize_addon.errors import BodysizeError
from . import body_object, session, update
from .blas import single_threaded

SETTLE_S = 0.4  # s of stillness before the measurement set and tape lines are brought up to date

_pending: dict = {}  # the latest request: name, sex, given, done, t (perf_counter of the request)
_settle: dict = {}  # the last reshaped body awaiting its body at rest and measurement set: name, sex, given, due
_running = [False]
_previews = weakref.WeakKeyDictionary()  # Generator -> its Preview (dropped with the generator)
_made: dict = {}  # object name -> (sex, given, vertices) of the last body Generate or Update Body made it
MADE_KEPT = 8  # bodies remembered for a first live step (each 0.3 MB)
last_timings: dict = {}  # ms of the last live reshape: request, predict_decode, plan, mesh, rig, total; exact 1.0 or 0.0 (a linearisation)


def request(context, obj, sex: str, given: dict, done=None) -> bool:
    """Ask for a live reshape of ``obj`` (the active object: a body or its armature) to ``given`` ({key: mm}).

    Records the request (replacing an earlier one not yet run) and makes sure one
    timer will run it.  ``done(error)`` is called after the run with None or the
    one-line reason it changed nothing.  Returns False, scheduling nothing, when
    ``obj`` is not a mesh with the template's vertex count (``done`` is then told why at once).
    """
    problem = session.unit_problem(context)
    if problem:
        if done is not None:
            done(f"Live: {problem}")
        return False
    target = update.target_of(obj)
    if target is None:
        if done is not None:  # the status line says why nothing moved (a cube, nothing active)
            if obj is not None and obj.type == "ARMATURE":
                done(f"Live: {obj.name} has no body (a mesh made by Body Size) as its child")
            else:
                done(f"Live: {body_object.body_mesh_problem(obj) or 'not a body'}")
        return False
    _pending.clear()
    _pending.update(
        name=target.name, ptr=target.as_pointer(), sex=sex, given=dict(given), done=done, t=time.perf_counter()
    )
    if not bpy.app.timers.is_registered(_run):
        bpy.app.timers.register(_run, first_interval=0.0)
    return True


def pending() -> bool:
    """True while a request waits for its timer."""
    return bool(_pending)


def _run():
    flush()
    return None  # one-shot


def flush() -> dict | None:
    """Run the pending request now (what its timer does); returns its timings (ms), None if nothing ran."""
    if bpy.app.timers.is_registered(_run):
        bpy.app.timers.unregister(_run)
    if not _pending or _running[0]:
        return None
    req = dict(_pending)
    _pending.clear()
    _running[0] = True
    try:
        with bpy.context.temp_override(**update.ops_override()):
            error = _reshape(req)
    finally:
        _running[0] = False
    if req["done"] is not None:
        req["done"](error)
    return None if error else dict(last_timings)


@single_threaded
def _reshape(req) -> str | None:
    """The live reshape of one request; returns None or the error message (the object is then unchanged)."""
    obj = _object(req)
    if obj is None:
        return f"Live: {req['name']} no longer exists"
    try:
        t0 = time.perf_counter()
        gen = session.generator(bpy.context, req["sex"])
        pv = preview(gen)
        if pv.owner != obj.name:  # another body than the last one: carry this one's own shape
            sex, given, made = _made.get(obj.name, (None, None, None))
            if sex != req["sex"]:
                given = made = None
            pv.seed(given, made, owner=obj.name)
        vertices, _, exact = pv.body(req["given"])
        t1 = time.perf_counter()
        p = update.plan(obj, vertices, cached=True)
        t2 = time.perf_counter()
        steps = {}
        update.apply(p, timings=steps)
    except BodysizeError as exc:
        return f"Live: {exc}"
    t3 = time.perf_counter()
    last_timings.clear()
    last_timings.update(
        request=(t0 - req["t"]) * 1000,
        predict_decode=(t1 - t0) * 1000,
        exact=float(exact),
        plan=(t2 - t1) * 1000,
        mesh=steps.get("mesh", 0.0) * 1000,
        rig=steps.get("rig", 0.0) * 1000,
        total=(t3 - req["t"]) * 1000,
    )
    _settle.clear()
    _settle.update(
        name=obj.name, ptr=obj.as_pointer(), sex=req["sex"], given=req["given"], due=time.monotonic() + SETTLE_S
    )
    if not bpy.app.timers.is_registered(_settle_tick):
        bpy.app.timers.register(_settle_tick, first_interval=SETTLE_S)
    return None


def _settle_tick():
    if not _settle:
        return None
    left = _settle["due"] - time.monotonic()
    if left > 0 or _pending:  # still changing: wait for the burst to end
        return max(left, 0.05)
    settle_now()
    return None


@single_threaded
def settle_now() -> bool:
    """Bring the last live-reshaped body to rest now (Generate's unrefined body, with the measurement
    feedback), with its measurement set and tape lines; False if none waits."""
    if bpy.app.timers.is_registered(_settle_tick):
        bpy.app.timers.unregister(_settle_tick)
    if not _settle:
        return False
    job = dict(_settle)
    _settle.clear()
    obj = _object(job)
    if update.target_of(obj) is not obj:
        return False
    try:
        body = preview(session.generator(bpy.context, job["sex"])).settled(job["given"], owner=obj.name)
        update.apply(update.plan(obj, body.vertices, cached=True))
        body_object.store_measurements(obj, body, job["sex"])
        update.redraw_tape_lines(obj)
    except BodysizeError:
        return False  # values the generator refuses leave the body and its measurement set as they were
    _push_undo(f"Live: {obj.name}")
    return True


def _push_undo(message: str) -> None:
    """Record the settled body as an undo step.

    The edit of a value pushes its step before the timer reshapes the body, so without a step of
    its own the reshape was in none: undo then put the panel's value back and kept the new body
    (memfile undo reuses a mesh its steps hold unchanged).  With it, undo steps back through the
    body at rest, then the value."""
    if not bpy.context.preferences.edit.undo_steps:
        return
    try:
        with bpy.context.temp_override(**update.ops_override()):
            bpy.ops.ed.undo_push(message=message)
    except RuntimeError:  # no undo stack to push to
        pass


def remember(obj, sex: str, given: dict, vertices) -> None:
    """Keep the body Generate or Update Body just made ``obj`` ((13380, 3) metres, for ``given``
    {key: mm}) so that a live edit of it starts from that body, not the shape model's."""
    _made.pop(obj.name, None)
    _made[obj.name] = (sex, dict(given), np.array(vertices, dtype=np.float64))
    while len(_made) > MADE_KEPT:
        _made.pop(next(iter(_made)))
    for pv in _previews.values():
        if pv.owner == obj.name:
            pv.owner = None  # its offset is of the body before


def _object(job: dict):
    """The object a request or settle job is for: by name, or by its pointer when renamed since
    (a rename while a request waited said "Live: Alice no longer exists"); None when deleted."""
    obj = bpy.data.objects.get(job["name"])
    if obj is not None and obj.as_pointer() == job["ptr"]:
        return obj
    return next((o for o in bpy.data.objects if o.as_pointer() == job["ptr"]), None)


def preview(gen):
    """The live :class:`..bodysize_addon.preview.Preview` of a generator (one per generator)."""
    from ..bodysize_addon.preview import Preview

    if gen not in _previews:
        _previews[gen] = Preview(gen)
    return _previews[gen]


def cancel() -> None:
    """Drop a pending request and pending settle work (before Update Body, on unregister)."""
    _pending.clear()
    _settle.clear()
    for fn in (_run, _settle_tick):
        if bpy.app.timers.is_registered(fn):
            bpy.app.timers.unregister(fn)
