"""Fixtures shared by several test files."""
import importlib.util
import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).parents[1]
#: Under pytest-xdist (the README's `-n 2`) each of the two workers has one core: one thread
#: each, in this process and in what it starts, or OpenMP's spinning threads stall each other.
XDIST = bool(os.environ.get("PYTEST_XDIST_WORKER"))
if XDIST:
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch
    torch.set_num_threads(1)


@pytest.fixture
def load_script():
    """A loader for the repository's files outside the package (benchmarks/, examples/):
    ``load_script("benchmarks/proposal_labels.py")`` gives that file as a module."""
    def load(relative: str):
        path = REPO / relative
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load


def smoke_params_text(text: str) -> str:
    """params.yaml's text as the smoke repro runs it: the smoke scale.  Its learning curve
    is the study's runs alone (budget 1): a budget-2 point of each method would add about
    3 min to the suite, which the curve's unit and dvc.yaml tests (tests/test_curve.py)
    cover without training."""
    assert text.count("scale: default") >= 1 and text.count("\n  budgets: []") == 1, "params.yaml's layout changed"
    text = text.replace("scale: default", "scale: smoke", 1)
    if XDIST:                   # the stages' torch threads (pretrain and train), as above
        assert text.count("\n  threads: 2 ") == 2, "params.yaml's layout changed"
        text = text.replace("\n  threads: 2 ", "\n  threads: 1 ")
    return text


@pytest.fixture
def smoke_params():
    """The edit the smoke repro makes to its copy of params.yaml (:func:`smoke_params_text`)."""
    return smoke_params_text


def pytest_collection_modifyitems(items):
    """Under mutmut (docs/mutation.md), a mutant's tests run fastest first (by the times of
    mutmut's stats run): the run stops at the first failing test (-x), so a killed
    mutant's cost is mostly that of the fastest test that kills it."""
    if XDIST:   # the end-to-end runs first: one worker runs the longest while the other does the rest
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)
        return
    stats = Path("mutmut-stats.json")           # mutmut runs the tests from mutants/
    if "__mutmut_" not in os.environ.get("MUTANT_UNDER_TEST", "") or not stats.is_file():
        return
    seconds = json.loads(stats.read_text())["duration_by_test"]
    items.sort(key=lambda item: seconds.get(item.nodeid, 0.0))
