"""Run independent tasks in spawned worker processes, results as they finish.

Spawned, not forked: the parent may hold threads (a progress bar, BLAS).  Used by
the command-line tools (``train --workers``, the real-people sweep); inside
Blender work stays in one process.
"""

from __future__ import annotations


def in_processes(fn, tasks: list[tuple], workers: int):
    """Yield ``(i, fn(*tasks[i]))`` as each task finishes, computed by ``workers`` processes.

    ``fn`` must be a module-level function (it is pickled by name); a task's
    exception is raised here when its result is reached.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(fn, *args): i for i, args in enumerate(tasks)}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
