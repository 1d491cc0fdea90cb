"""Register this checkout's Blender extension in the running ``bpy`` under a private package name.

For the tests and benchmarks that drive the extension with the ``bpy`` module
(``tests/test_blender_ui.py``, ``tests/test_live.py``, ``scripts/bench_live.py``):
loading the checkout as a package named ``pkg`` keeps its modules apart from
an installed copy and from each other's test modules.  Not shipped.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def register(pkg: str):
    """Factory settings (empty scene), then import the checkout as ``pkg``, add it as an add-on and register it.

    Returns (the package module, the add-on preferences entry) for :func:`unregister`.
    """
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    spec = importlib.util.spec_from_file_location(pkg, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[pkg] = module
    spec.loader.exec_module(module)
    addon = bpy.context.preferences.addons.new()
    addon.module = pkg
    module.register()
    return module, addon


def unregister(module, addon) -> None:
    """Undo :func:`register`: unregister, drop the add-on entry and every ``pkg`` module from sys.modules."""
    import bpy

    pkg = module.__name__
    module.unregister()
    bpy.context.preferences.addons.remove(addon)
    for name in [m for m in sys.modules if m == pkg or m.startswith(pkg + ".")]:
        del sys.modules[name]
