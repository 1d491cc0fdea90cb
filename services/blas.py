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
    """A context manager holding every BLAS pool of this process at one thread.

    A pool it cannot reach (no threadpoolctl, or a library it fails on in some host) is
    left as it is: the body is made all the same, at the library's thread count."""
    if not _controller:
        try:
            import scipy.linalg  # noqa: F401  (its OpenBLAS must be loaded for the scan to see it)
            from threadpoolctl import ThreadpoolController

            _controller.append(ThreadpoolController())
        except Exception:  # noqa: BLE001  (ImportError, or a scan that fails in this host)
            _controller.append(None)
    if _controller[0] is None:
        return nullcontext()
    try:
        return _controller[0].limit(limits=1, user_api="blas")
    except Exception:  # noqa: BLE001  (a library that refuses the new count)
        return nullcontext()


def single_threaded(fn):
    """Decorator: ``fn`` runs inside :func:`one_thread`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with one_thread():
            return fn(*args, **kwargs)

    return wrapper
