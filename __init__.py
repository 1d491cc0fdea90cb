"""Body Size: a Blender extension that builds a personalised human body from measurements.

Registers the UI floor (scene properties, preferences, ``operators``,
``panels``) and the shipped presets folder.  Below it, ``services`` (bpy, no
UI classes) does the Blender-side work on top of the bpy-free core in
``bodysize_addon``; imports only go downward (docs/architecture.md).
"""

import os

from . import operators, panels, preferences, properties

_modules = (properties, preferences, operators, panels)
_HERE = os.path.dirname(__file__)  # holds presets/bodysize/ (shipped, read-only presets)


def register():
    import bpy

    for module in _modules:
        module.register()
    if hasattr(bpy.utils, "register_preset_path"):  # Blender 4.2+
        bpy.utils.register_preset_path(_HERE)


def unregister():
    import bpy

    if hasattr(bpy.utils, "unregister_preset_path"):
        bpy.utils.unregister_preset_path(_HERE)
    for module in reversed(_modules):
        module.unregister()
