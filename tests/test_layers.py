"""The two floors: the run-time core works without the build tools, and nothing shipped needs them.

``bodysize_addon`` is what the extension ships; ``bodysize_build`` (population
synthesis, MakeHuman reading, asset rebuilders, evaluate, bench) is not.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CORE = ROOT / "bodysize_addon"
BUILD_ONLY = ("population.py", "makehuman.py", "evaluate.py", "bench.py", "baselines.py")

# Imports every module of the core with bodysize_build made unimportable, then
# reports which of the forbidden packages got imported anyway.
IMPORT_ALL = """
import importlib, pkgutil, sys

class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("bodysize_build", "bpy", "matplotlib"):
            raise ImportError(f"{name} is blocked in this test")
        return None

sys.meta_path.insert(0, Block())
import bodysize_addon
names = sorted(m.name for m in pkgutil.iter_modules(bodysize_addon.__path__) if m.name != "__main__")
for name in names:
    importlib.import_module(f"bodysize_addon.{name}")
from bodysize_addon.cli import build_parser
build_parser()  # the wiring of every command, build commands included, needs no build module
print(" ".join(names))
print(" ".join(sorted(m for m in sys.modules if m.split(".")[0] in ("bodysize_build", "bpy", "matplotlib"))))
"""


def _run(args, cwd, pythonpath):
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_every_runtime_module_imports_with_the_build_package_blocked(tmp_path):
    proc = _run(["-c", IMPORT_ALL], tmp_path, ROOT)
    assert proc.returncode == 0, proc.stderr
    imported, forbidden = (proc.stdout.splitlines() + ["", ""])[:2]
    modules = set(imported.split())
    # the run-time modules named in docs/architecture.md, all found and imported
    assert {
        "assets",
        "cli",
        "definitions",
        "gauges",
        "geometry",
        "generate",
        "measure",
        "refine",
        "training",
        "recovery",
        "rig",
        "joints",
        "regions",
        "template",
        "landmarks",
    } <= modules
    assert not modules & {name[:-3] for name in BUILD_ONLY}
    assert forbidden == ""


def test_no_build_module_or_plotting_in_the_core():
    for name in BUILD_ONLY:
        assert not (CORE / name).exists(), name
    for path in CORE.glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""] if node.level == 0 else []
            else:
                continue
            for mod in mods:
                assert mod.split(".")[0] not in ("bodysize_build", "matplotlib", "bpy"), f"{path.name}: {mod}"


@pytest.fixture(scope="module")
def core_alone(tmp_path_factory):
    """bodysize_addon/ and assets/ (with the default models) copied alone, like the unpacked extension."""
    if not (ROOT / "assets" / "models" / "female.npz").is_file():
        pytest.fail("default shape model missing: run `make model`", pytrace=False)
    dest = tmp_path_factory.mktemp("core_alone")
    shutil.copytree(CORE, dest / "bodysize_addon", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "assets", dest / "assets")
    return dest


def test_core_copied_alone_generates_a_body(core_alone):
    out = core_alone / "body.obj"
    proc = _run(
        [
            "-m",
            "bodysize_addon",
            "generate",
            "--sex",
            "female",
            "--set",
            "stature=1650",
            "--set",
            "hip_girth=1000",
            "--out",
            str(out),
        ],
        core_alone,
        core_alone,
    )
    assert proc.returncode == 0, proc.stderr
    assert "given measurements hit within" in proc.stderr
    assert sum(line.startswith("v ") for line in out.read_text().splitlines()) == 13380
    proc = _run(["-m", "bodysize_addon", "measure", str(out), "--json"], core_alone, core_alone)
    assert proc.returncode == 0, proc.stderr
    measured = json.loads(proc.stdout)
    assert abs(measured["stature"] - 1650) < 2 and abs(measured["hip_girth"] - 1000) < 2


def test_a_build_command_without_the_build_package_is_one_line_exit_2(core_alone):
    proc = _run(
        ["-m", "bodysize_addon", "population", "--sex", "female", "--n", "2", "--out", str(core_alone / "pop.npz")],
        core_alone,
        core_alone,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "bodysize_build" in proc.stderr
    assert not (core_alone / "pop.npz").exists()
