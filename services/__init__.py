"""Blender services: the floor between the UI and the bpy-free core.

Everything here may use ``bpy`` but defines no UI classes (no operators,
panels, menus or property groups), so the operators, the panel and the
headless ``scripts/batch_generate.py`` share one implementation:

- :mod:`.session`: the session cache of shape models, measurement models and
  Generators, the model choice from the preferences, units, user folders;
- :mod:`.body_object`: the body mesh object (data API only) and tape lines;
- :mod:`.rig_object`: the armature with skin weights for a body object;
- :mod:`.generate`: one Generate, from measurements to a linked, rigged object;
- :mod:`.update` and :mod:`.live`: reshape an existing body in place (its rig
  following), and Live's coalescing timers;
- :mod:`.export`: the one glTF/FBX/OBJ/.blend export call;
- :mod:`.training`: the training job the Training operator runs in a thread;
- :mod:`.summary` and :mod:`.settings_io`: pure Python (no ``bpy``): the
  "hit within" line and the JSON/CSV measurement files.

Imports go downward only: UI (``operators``, ``panels``, ``properties``,
``preferences``) -> ``services`` -> ``bodysize_addon``.  This ``__init__``
imports nothing, so the pure-Python modules load without ``bpy``.
"""
