"""One BLAS thread while the core makes, reshapes or measures a body in Blender.

Blender's Python loads numpy (and the extension's scipy) with OpenBLAS pools of a thread per
core.  A body's products are small, and two threads take twice the CPU of one for the same
body and more wall time too (a refined body 272 -> 250 ms, its CPU 537 -> 308 ms on this
2-core machine; docs/performance.md, "BLAS threads").  The command line sets the pool size
before numpy loads (:mod:`bodysize_addon.threads`); in Blender numpy is already loaded, so
the pools are resized for the duration of each call with threadpoolctl (bundled with the
extension as a wheel) and put back afterwards, leaving every other add-on's numpy as it was.
Without threadpoolctl (a development checkout that lacks it) the pools are left alone.
"""

from __future__ import annotations

import functools
from contextlib import nullcontext

_controller: list = []  # the ThreadpoolController, once (it scans the loaded libraries)


def one_thread():
    """A context manager holding every BLAS pool of this process at one thread."""
    if not _controller:
        try:
            import scipy.linalg  # noqa: F401  (its OpenBLAS must be loaded for the scan to see it)
            from threadpoolctl import ThreadpoolController
        except ImportError:
            return nullcontext()
        _controller.append(ThreadpoolController())
    return _controller[0].limit(limits=1, user_api="blas")


def single_threaded(fn):
    """Decorator: ``fn`` runs inside :func:`one_thread`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with one_thread():
            return fn(*args, **kwargs)

    return wrapper
