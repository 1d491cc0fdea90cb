"""The command line's body commands run with one BLAS thread unless the user chose a count; in Blender,
services/blas.py holds the pools at one thread for a call and gives them back."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# what the entry point left in the environment, printed as the process exits (after main() returns)
PROBE = (
    "import atexit, os, runpy, sys; "
    "atexit.register(lambda: print('BLAS=' + str(os.environ.get('OPENBLAS_NUM_THREADS')), file=sys.stderr)); "
    "sys.argv = ['bodysize_addon'] + sys.argv[1:]; "
    "runpy.run_module('bodysize_addon', run_name='__main__', alter_sys=True)"
)


def _blas_env(args, **env):
    base = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS") and k != "VECLIB_MAXIMUM_THREADS"}
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        cwd=ROOT,
        env={**base, "PYTHONPATH": str(ROOT), **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("BLAS=")]
    return proc.returncode, line[-1].removeprefix("BLAS=") if line else None


@pytest.mark.parametrize(
    "args, want",
    [
        (["predict", "--sex", "male", "--set", "stature=1800"], "1"),
        (["--debug", "predict", "--sex", "female", "--set", "stature=1600"], "1"),  # an option first
        (["regions"], "None"),  # not a body command: the library's pools stay as they are
    ],
)
def test_body_commands_run_with_one_blas_thread(args, want):
    code, blas = _blas_env(args)
    assert code == 0 and blas == want, (args, code, blas)


def test_the_build_packages_alias_of_the_command_line_does_the_same():
    probe = PROBE.replace("'bodysize_addon'", "'bodysize_build'")
    base = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    proc = subprocess.run(
        [sys.executable, "-c", probe, "predict", "--sex", "male", "--set", "stature=1800"],
        cwd=ROOT,
        env={**base, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0 and "BLAS=1" in proc.stderr, proc.stderr[-300:]


def test_a_thread_count_the_user_set_is_kept():
    assert _blas_env(["predict", "--sex", "male", "--set", "stature=1800"], OPENBLAS_NUM_THREADS="2")[1] == "2"


def test_the_thread_module_loads_before_numpy():
    # the pool size is read when numpy loads: the entry point must get there first
    out = subprocess.run(
        [sys.executable, "-c", "import sys, bodysize_addon.threads; print('numpy' in sys.modules)"],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.stdout.strip() == "False"


BLAS_PROBE = r"""
import json, sys
import numpy as np
import scipy.linalg
import threadpoolctl
sys.path.insert(0, sys.argv[1])
from services import blas

REAL = threadpoolctl.ThreadpoolController

def pools():
    return [p["num_threads"] for p in REAL().info() if p["user_api"] == "blas"]

out = {"before": pools()}
with blas.one_thread():
    out["inside"] = pools()
out["after"] = pools()
if sys.argv[2] == "broken":  # a host where threadpoolctl's scan fails: the body is made all the same
    blas._controller.clear()
    threadpoolctl.ThreadpoolController = lambda: 1 / 0
    with blas.one_thread():
        out["broken"] = pools()
print(json.dumps(out))
"""


@pytest.mark.parametrize("case", ["normal", "broken"])
def test_blenders_one_thread_limit_holds_and_gives_the_pools_back(case):
    # services/blas.py (bpy-free) in a process whose pools start at two threads, as Blender's do
    pytest.importorskip("threadpoolctl")
    if (os.cpu_count() or 1) < 2:
        pytest.skip("OpenBLAS caps its pools at the core count: one core cannot show a two-thread pool")
    import json

    base = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS") and k != "VECLIB_MAXIMUM_THREADS"}
    proc = subprocess.run(
        [sys.executable, "-c", BLAS_PROBE, str(ROOT), case],
        env={**base, "OPENBLAS_NUM_THREADS": "2"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["before"] == [2, 2] and out["inside"] == [1, 1] and out["after"] == [2, 2]
    if case == "broken":
        assert out["broken"] == [2, 2]  # left alone, and no error
