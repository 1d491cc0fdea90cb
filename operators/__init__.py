"""Blender operators: the ``bodysize.*`` operators, thin UI over :mod:`..services`.

Each module holds the operators of one job and its ``classes`` tuple; the
work (objects, export, training, files) is in ``services``, below this floor.
"""

from . import body_ops, export_body, io_measurements, presets, train_model, update_ops

classes = (
    *body_ops.classes,
    *update_ops.classes,
    *export_body.classes,
    *io_measurements.classes,
    *presets.classes,
    *train_model.classes,
)


def register():
    import bpy

    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    import bpy

    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
