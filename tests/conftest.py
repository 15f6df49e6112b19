"""Fixtures shared by several test files."""
import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).parents[1]


@pytest.fixture
def load_script():
    """A loader for the repository's files outside the package (scripts/, examples/):
    ``load_script("scripts/compare_runs.py")`` gives that file as a module."""
    def load(relative: str):
        path = REPO / relative
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load
