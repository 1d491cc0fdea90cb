"""Shared fixtures: the template and paths to the ANSUR II survey files."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

ANSUR_DIR = ROOT.parent / "shared" / "data" / "ansur2"


def pytest_configure(config):
    config.addinivalue_line("markers", "fuzz_slow: slow bad/edge-input cases of issue 10, run by `make fuzz` "
                                       "(`make test` deselects them)")


@pytest.fixture(scope="session")
def template():
    from bodysize_addon.template import load_template

    return load_template()


@pytest.fixture(scope="session")
def ansur_dir():
    if not ANSUR_DIR.is_dir():
        pytest.fail(f"ANSUR II data not found at {ANSUR_DIR}")
    return ANSUR_DIR
