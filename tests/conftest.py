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


#: The learning curve of the smoke repro (tests/test_pipeline.py): one point of budget 2
#: for one run of each method.  DVC builds the curve's matrices from params.yaml's
#: top-level `curve` group as it stands (it resolves no scale, and `scales.<s>.curve` is
#: refused), so the smoke repro sets it there, beside `scale: smoke`.
SMOKE_CURVE_BUDGETS = "  budgets: [2]"


def smoke_params_text(text: str) -> str:
    """params.yaml's text as the smoke repro runs it: the smoke scale and its curve."""
    assert text.count("scale: default") >= 1 and text.count("\n  budgets: []") == 1, "params.yaml's layout changed"
    text = text.replace("scale: default", "scale: smoke", 1)
    return text.replace("\n  budgets: []", "\n" + SMOKE_CURVE_BUDGETS, 1)


@pytest.fixture
def smoke_params():
    """The edit the smoke repro makes to its copy of params.yaml (:func:`smoke_params_text`)."""
    return smoke_params_text
