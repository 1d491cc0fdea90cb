"""The extension package: manifest validation, build and install with Blender's own tooling.

Everything Blender-side runs in subprocesses: ``blender_ext.py`` (shipped in the
``bpy`` wheel) for ``validate``/``build``, and a fresh ``bpy`` process with
``BLENDER_USER_RESOURCES`` pointing into a temporary folder for the install, so
the config, the user extension repository (``extensions/user_default``) and
the wheels' ``site-packages`` (``extensions/.local``) are isolated and nothing
leaks between tests or into the developer's own Blender.

The build here is for the current platform and Python only (one scipy wheel,
~35 MB, downloaded into ``wheels/`` once and reused, as ``make wheels`` does);
``make extension`` builds all four platforms with the real manifest.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
WHEELS = ROOT / "wheels"
EXT_ID = "bodysize"
# modules of the build tools that must not be in the zip under any folder
BUILD_ONLY = ("population.py", "makehuman.py", "evaluate.py", "bench.py", "baselines.py")
# Buttons named in issue 4 (operators/body_ops.py); every bodysize.* operator is checked too.
REQUIRED_OPERATORS = ("generate", "measure_selected", "tape_lines", "reset")


def _bpy_dir() -> Path:
    spec = importlib.util.find_spec("bpy")  # located, not imported: bpy loads once per process
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("needs the bpy module", allow_module_level=True)
    return Path(list(spec.submodule_search_locations)[0])


BPY_DIR = _bpy_dir()
_tools = sorted(BPY_DIR.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
if not _tools:
    pytest.fail(f"blender_ext.py not found in the bpy wheel at {BPY_DIR}", pytrace=False)
BLENDER_EXT = _tools[-1]


def blender_ext(*args, timeout=120) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, str(BLENDER_EXT), *map(str, args)], capture_output=True, text=True, timeout=timeout
    )
    return proc


def _tool_and_platform():
    sys.path.insert(0, str(BLENDER_EXT.parent))
    try:
        import blender_ext as tool  # plain-Python module (no bpy), as Blender's own CLI uses it
    finally:
        sys.path.pop(0)
    return tool, tool.platform_from_this_system()


def _wheels_for(tool, platform: str) -> list[str]:
    """The manifest's wheels that Blender would install here: this platform, this Python."""
    wheels = tomllib.loads(MANIFEST.read_text())["wheels"]
    tag = f"cp{sys.version_info.major}{sys.version_info.minor}"
    return [
        w
        for w in wheels
        if tool.blender_platform_compatible_with_wheel_platform_from_filepath(platform, w)
        and Path(w).name.split("-")[2] in (tag, "py3")
    ]


def _ensure_wheel(rel: str) -> Path:
    """wheels/<name> from `make wheels`, else download just this one (same command as the Makefile)."""
    path = ROOT / rel
    if path.is_file():
        return path
    name, version, py, abi, plat = path.name[: -len(".whl")].split("-")
    WHEELS.mkdir(exist_ok=True)
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps"]
    if abi != "none":  # a pure-Python wheel (threadpoolctl) fits every platform
        cmd += ["--implementation", "cp", "--python-version", f"{py[2]}.{py[3:]}", "--abi", abi]
        cmd += ["--platform", plat.split(".")[0]]
    cmd += ["--dest", str(WHEELS), f"{name}=={version}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0 or not path.is_file():
        pytest.fail(
            f"could not download {path.name} (run `make wheels` with network to PyPI):\n" f"{proc.stdout}{proc.stderr}",
            pytrace=False,
        )
    return path


def test_manifest_validates():
    proc = blender_ext("validate", ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success" in proc.stdout


def test_manifest_wheels_and_platforms_agree():
    tool, _ = _tool_and_platform()
    manifest = tomllib.loads(MANIFEST.read_text())
    platforms = manifest["platforms"]
    assert sorted(platforms) == ["linux-x64", "macos-arm64", "macos-x64", "windows-x64"]
    names = [Path(w).name for w in manifest["wheels"]]
    # numpy comes with Blender; scipy per platform and Python, threadpoolctl (pure Python) for all
    assert [n for n in names if not n.startswith("scipy-")] == ["threadpoolctl-3.6.0-py3-none-any.whl"]
    names = [n for n in names if n.startswith("scipy-")]
    for platform in platforms:
        for py in ("cp311", "cp313"):
            hits = [
                n
                for n in names
                if n.split("-")[2] == py
                and tool.blender_platform_compatible_with_wheel_platform_from_filepath(platform, n)
            ]
            assert len(hits) == 1, (platform, py, hits)
    excludes = manifest["build"]["paths_exclude_pattern"]
    matcher = tool.PathPatternMatch(excludes)
    for shipped in (
        "assets/models/female.npz",
        "assets/models/",
        "scripts/batch_generate.py",
        "__init__.py",
        "bodysize_addon/generate.py",
        "services/body_object.py",
    ):
        assert not matcher.test_path(shipped), shipped
    for dropped in (
        "tests/",
        "docs/",
        "scripts/demo.py",
        ".venv/",
        "build/",
        "Makefile",
        ".git/",
        "bodysize_addon/__pycache__/",
        "dist/",
        "requirements.txt",
        "pyproject.toml",
        "bodysize_build/",
        "bodysize_build/population.py",
    ):
        assert matcher.test_path(dropped), dropped


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    """Build the extension for this platform/Python with blender_ext.py, from a staged copy
    whose manifest lists only the local wheel (the real one lists all eight)."""
    for model in ("female", "male"):
        if not (ROOT / "assets" / "models" / f"{model}.npz").is_file():
            pytest.fail("default shape models missing: run `make model`", pytrace=False)
    tool, platform = _tool_and_platform()
    wheels = _wheels_for(tool, platform)
    assert len(wheels) == 2, f"not one scipy wheel and threadpoolctl for {platform} / Python {sys.version_info[:2]}"
    for w in wheels:
        _ensure_wheel(w)

    tmp = tmp_path_factory.mktemp("ext")
    stage = tmp / "src"  # deliberately not named "bodysize": the build must not depend on the folder name
    ignore = shutil.ignore_patterns(".git", ".venv", "build", "dist", "wheels", "__pycache__", ".pytest_cache")
    shutil.copytree(ROOT, stage, ignore=ignore)
    (stage / "wheels").mkdir()
    for w in wheels:
        os.symlink(ROOT / w, stage / w)
    text = MANIFEST.read_text()
    wheel_list = "wheels = [\n" + "".join(f'  "{w}",\n' for w in wheels) + "]"
    text, n_w = re.subn(r"(?ms)^wheels = \[.*?^\]", wheel_list, text)
    text, n_p = re.subn(r"(?m)^platforms = \[.*\]$", f'platforms = ["{platform}"]', text)
    assert (n_w, n_p) == (1, 1), "manifest layout changed: update the staging in this test"
    (stage / "blender_manifest.toml").write_text(text)

    dist = tmp / "dist"
    dist.mkdir()
    proc = blender_ext("build", "--source-dir", stage, "--output-dir", dist, "--split-platforms")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = list(dist.glob("*.zip"))
    version = tomllib.loads(text)["version"]
    assert [z.name for z in zips] == [f"{EXT_ID}-{version}-{platform.replace('-', '_')}.zip"], proc.stdout
    return zips[0], wheels, tmp


def test_zip_contents(built_zip):
    path, wheels, _ = built_zip
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        manifest = zf.read("blender_manifest.toml").decode()
    for required in (
        "blender_manifest.toml",
        "__init__.py",
        "assets/models/female.npz",
        "assets/models/male.npz",
        "assets/template.npz",
        "assets/regions.npz",
        "bodysize_addon/generate.py",
        "assets/rig_default.npz",
        "assets/rig_game_engine.npz",
        "bodysize_addon/rig.py",
        "services/rig_object.py",
        "services/body_object.py",
        "scripts/batch_generate.py",
        *(w.lstrip("./") for w in wheels),
    ):
        assert required in names, required
    for name in names:
        assert not name.startswith(("tests/", "docs/", ".venv/", "build/", ".git", "dist/")), name
        assert "__pycache__" not in name and not name.endswith(".pyc"), name
        assert not (name.startswith("scripts/") and name != "scripts/batch_generate.py"), name
        # build tools never ship: no population synthesis, MakeHuman reading, evaluation, benchmark, baseline
        assert not name.startswith("bodysize_build/"), name
        assert name.rsplit("/", 1)[-1] not in BUILD_ONLY, name
    assert "[build.generated]" in manifest  # written by --split-platforms


def test_no_shipped_file_imports_matplotlib(built_zip):
    path, _, _ = built_zip
    with zipfile.ZipFile(path) as zf:
        sources = {n: zf.read(n).decode("utf-8") for n in zf.namelist() if n.endswith(".py") and ".whl" not in n}
    assert "bodysize_addon/generate.py" in sources
    for name, text in sources.items():
        assert "matplotlib" not in text, name


def test_core_unpacked_from_the_zip_generates_a_body(built_zip):
    """``PYTHONPATH`` = the unpacked zip: the core runs on its own (numpy + scipy of this Python)."""
    path, _, tmp = built_zip
    unpacked = tmp / "unpacked"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(unpacked)
    out = tmp / "zip_body.obj"
    env = {**os.environ, "PYTHONPATH": str(unpacked)}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bodysize_addon",
            "generate",
            "--sex",
            "male",
            "--set",
            "stature=1800",
            "--set",
            "chest_girth=1000",
            "--out",
            str(out),
        ],
        cwd=unpacked,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "given measurements hit within" in proc.stderr
    assert sum(line.startswith("v ") for line in out.read_text().splitlines()) == 13380


INSTALL = textwrap.dedent("""
    import json, os, sys
    import bpy
    zip_path, phase = sys.argv[1], sys.argv[2]
    mod_name = "bl_ext.user_default.bodysize"
    out = {}
    if phase == "install":
        out["repos"] = {r.module: r.directory for r in bpy.context.preferences.extensions.repos}
        res = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                       enable_on_install=True)
        out["install"] = sorted(res)
    else:
        # The bpy module always starts with factory preferences (creator.cc sets
        # G.factory_startup under WITH_PYTHON_MODULE); a Blender binary would load
        # userpref.blend at start-up. Load it explicitly, as Blender would.
        out["enabled_at_start"] = mod_name in bpy.context.preferences.addons
        out["read_userpref"] = sorted(bpy.ops.wm.read_userpref())
    def registered():
        names = []
        for name in sorted(dir(bpy.ops.bodysize)):
            try:
                getattr(bpy.ops.bodysize, name).get_rna_type()
                names.append(name)
            except KeyError:
                pass
        return names
    out["enabled"] = mod_name in bpy.context.preferences.addons
    mod = sys.modules.get(mod_name)
    out["module_file"] = getattr(mod, "__file__", None)
    out["operators"] = sorted(dir(bpy.ops.bodysize))
    out["registered"] = registered()
    if mod is not None:
        out["user_dir"] = bpy.utils.extension_path_user(mod_name, create=True)
    import scipy
    out["scipy"] = scipy.__file__
    import threadpoolctl
    out["threadpoolctl"] = threadpoolctl.__file__
    if mod is not None:
        # the pools while the add-on makes a body, and after it
        import importlib
        one_thread = importlib.import_module(mod_name + ".services.blas").one_thread
        def pools():
            return [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
        out["blas_before"] = pools()
        with one_thread():
            out["blas_inside"] = pools()
        out["blas_after"] = pools()
    if phase == "install":
        bpy.ops.wm.save_userpref()
    else:
        bpy.ops.preferences.addon_disable(module=mod_name)
        out["enabled_after_disable"] = mod_name in bpy.context.preferences.addons
        out["registered_after_disable"] = registered()
    print("RESULT " + json.dumps(out))
""")


def _run_bpy(code: str, user: Path, *args, timeout=120) -> dict:
    env = dict(os.environ)
    for var in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS", "BLENDER_USER_DATAFILES"):
        env.pop(var, None)
    env["BLENDER_USER_RESOURCES"] = str(user)  # config/, scripts/, extensions/, datafiles/ all under here
    env["PYTHONNOUSERSITE"] = "1"
    proc = subprocess.run(
        [sys.executable, "-c", code, *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, proc.stdout + proc.stderr
    return json.loads(lines[-1][7:])


@pytest.fixture(scope="module")
def installed(built_zip):
    path, _wheels, tmp = built_zip
    user = tmp / "blender_user"
    return user, _run_bpy(INSTALL, user, path, "install")


def test_install_enables_in_isolated_repo(installed):
    user, res = installed
    assert res["install"] == ["FINISHED"], res
    assert res["repos"]["user_default"] == str(user / "extensions" / "user_default")
    assert res["enabled"], res
    assert res["module_file"] == str(user / "extensions" / "user_default" / EXT_ID / "__init__.py")
    assert Path(res["user_dir"]).is_relative_to(user / "extensions"), res["user_dir"]
    # The wheel was unpacked by Blender into the isolated extensions site-packages.
    site = user / "extensions" / ".local" / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    assert (site / "site-packages" / "scipy" / "__init__.py").is_file()
    assert (user / "config" / "userpref.blend").is_file()


def test_install_registers_operators(installed):
    _user, res = installed
    for name in REQUIRED_OPERATORS:
        assert name in res["registered"], (name, res["operators"])
    assert res["registered"] == res["operators"]


def test_enabled_on_next_start_with_bundled_scipy(installed, built_zip):
    """A new session with the same user directories: the add-on comes back enabled from the
    saved preferences, and scipy is imported from the bundled wheel (Blender puts the
    extensions site-packages before the interpreter's own, even before the venv's scipy)."""
    user, _ = installed
    res = _run_bpy(INSTALL, user, built_zip[0], "restart")
    assert res["enabled_at_start"] is False  # bpy-module specific, see INSTALL
    assert res["read_userpref"] == ["FINISHED"]
    assert res["enabled"], res
    assert set(REQUIRED_OPERATORS) <= set(res["registered"]), res
    assert Path(res["scipy"]).is_relative_to(user / "extensions" / ".local"), res["scipy"]
    # and threadpoolctl: while the add-on makes a body, numpy's and scipy's BLAS run one thread;
    # afterwards they are back at a thread per core
    assert Path(res["threadpoolctl"]).is_relative_to(user / "extensions" / ".local"), res["threadpoolctl"]
    assert len(res["blas_inside"]) == 2 and set(res["blas_inside"]) == {1}, res
    assert res["blas_after"] == res["blas_before"], res
    if "OPENBLAS_NUM_THREADS" not in os.environ and "OMP_NUM_THREADS" not in os.environ:
        assert res["blas_before"] == [os.cpu_count()] * 2, res
    assert res["enabled_after_disable"] is False
    assert res["registered_after_disable"] == []
