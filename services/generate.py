"""One Generate, from given measurements to a linked (and rigged) body object.

:func:`add_body` turns a core ``GeneratedBody`` into the Blender objects
(mesh with region groups and measurement set, then the armature); the batch
script calls it for each CSV row.  :func:`generate_body` is the panel's
Generate: the session's cached Generator for the chosen models, then
:func:`add_body` at the 3D cursor.  Either the whole body (and its rig)
exists afterwards or, on an error, nothing new does.
"""

from __future__ import annotations

import bpy

from . import body_object, rig_object, session
from .blas import single_threaded


def add_body(
    target,
    body,
    *,
    name: str = "Body",
    sex: str | None = None,
    rig: str = "default",
    select: bool = True,
    location=None,
) -> bpy.types.Object:
    """Link a body object for ``body`` (a GeneratedBody) into ``target`` and rig it; returns the mesh object.

    target: a ``bpy.types.Context`` (its active collection; the object is
    selected and made active) or a ``bpy.types.Collection``.  location: the
    object's location (metres, e.g. the 3D cursor) or None for the origin.
    rig: a name of :data:`bodysize_addon.rig.RIG_NAMES` or ``"none"``.
    """
    view_layer = None if isinstance(target, bpy.types.Collection) else getattr(target, "view_layer", None)
    obj = body_object.create_body_object(target, body, name=name, sex=sex, select=select)
    try:
        if location is not None:
            obj.location = location
        if rig != "none":
            if location is not None:  # the armature copies the body's matrix_world: make it current
                (view_layer or bpy.context.view_layer).update()
            rig_object.add_rig(obj, body.vertices, rig)  # removes its own parts when it fails
            if select and view_layer is not None:
                view_layer.objects.active = obj  # the body, not its new armature, is the active object
    except BaseException:
        body_object.remove_body(obj)  # no half-made body
        raise
    return obj


@single_threaded
def generate_body(context, sex: str, given: dict, *, refine: bool = True, rig: str = "default", name: str = "Body"):
    """(object, GeneratedBody): the panel's Generate for ``given`` ({key: mm}) at the 3D cursor.

    Raises :class:`bodysize_addon.errors.BodysizeError` for bad input (nothing is created).
    """
    body = session.generator(context, sex).generate(given, refine=refine)
    obj = add_body(context, body, name=name, sex=sex, rig=rig, location=context.scene.cursor.location)
    return obj, body
