"""bodysize core: personalised human bodies from body measurements.

numpy and scipy only (never bpy), relative imports only, so the same package
runs as ``python -m bodysize_addon`` and inside Blender as
``bl_ext.<repo>.bodysize.bodysize_addon``.  Build tools (population synthesis,
asset rebuilding, evaluation) live in ``bodysize_build``, which this package
imports only when one of those commands is run (``docs/architecture.md``).
"""

__version__ = "0.1.0"
