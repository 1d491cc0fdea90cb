"""BLAS thread pools: one thread for the commands that make or measure bodies.

numpy's BLAS (OpenBLAS in the wheels) starts a thread per core on the first large product and
keeps them spinning between calls.  A body's products are small: with a two-thread pool on
this 2-core machine a body took 2.0-2.3 x the CPU time of one thread, and a refined body 12-17 %
more wall time (``scripts/bench_threads.py``, docs/performance.md); the spinning threads also
take the cores other processes need.  The pool size is read from the environment when numpy loads,
so it is set before that, and only where the user has not set it.
"""

from __future__ import annotations

import os

# The variables of the thread pools numpy and scipy may load (OpenBLAS, MKL, OpenMP, Accelerate, BLIS).
THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "BLIS_NUM_THREADS",
)
# Command-line commands that make or measure bodies (training, evaluation and the benchmark keep
# the library's pools: training gains 2 % from a second thread, and the bench times both the
# library's pools and, in a child, one thread; in Blender, services/blas.py limits the pools)
BODY_COMMANDS = ("generate", "measure", "predict", "batch")


def command_of(argv: list[str]) -> str | None:
    """The command of a ``python -m bodysize_addon`` command line (its first non-option word), or None."""
    return next((a for a in argv[1:] if not a.startswith("-")), None)


def one_blas_thread() -> None:
    """One thread per pool for every variable of ``THREAD_ENV`` the environment leaves unset.

    Effective only before numpy is imported in this process (and in the processes it starts)."""
    for var in THREAD_ENV:
        os.environ.setdefault(var, "1")
