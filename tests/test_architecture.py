"""Imports point down only: each module of ``src/l2g`` imports modules of its own layer or
of the layers below it, never above (docs/architecture.md draws the layers).

Every ``import`` and ``from ... import`` statement counts, those inside functions (the lazy
imports of heavy libraries' users) and under ``if TYPE_CHECKING`` included; the text is
parsed with ``ast``, nothing is imported.  (``importlib.import_module`` of a name held in
a string, as ``l2g.train.method_module`` does, is not seen.)
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "l2g"

#: The layers, bottom first: a module may import its own layer and those below it.  A
#: subpackage (``l2g.objects``, ``l2g.models``, ``l2g.report`` ...) is in one layer with
#: all its modules; the longest matching prefix decides.
LAYERS = [
    ("foundation", ("l2g.geometry", "l2g.atomic", "l2g.machine")),
    ("parameters", ("l2g.config", "l2g.study")),
    ("objects", ("l2g.objects",)),
    ("simulation", ("l2g.sim",)),
    ("data", ("l2g.data",)),
    ("models", ("l2g.models",)),
    ("scoring and drawing", ("l2g.metrics", "l2g.viz", "l2g.convergence")),
    ("training", ("l2g.train", "l2g.parallel", "l2g.pretraining", "l2g.release")),
    ("evaluation", ("l2g.evaluate", "l2g.inference", "l2g.diagnostics", "l2g.digest")),
    ("analysis", ("l2g.curve", "l2g.learning_curve", "l2g.claims")),
    ("report", ("l2g.report", "l2g.readme", "l2g.headline")),
    ("entry points", ("l2g.cli", "l2g.__main__", "l2g.pipeline")),
]
LAYER = {prefix: number for number, (_, prefixes) in enumerate(LAYERS) for prefix in prefixes}
ROOT = "l2g"   # l2g/__init__.py: empty, in no layer


def layer_of(module: str) -> int | None:
    """The layer of a dotted module name (None for the root package and outside names)."""
    matches = [p for p in LAYER if module == p or module.startswith(p + ".")]
    return LAYER[max(matches, key=len)] if matches else None


def modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def _is_module(name: str) -> bool:
    path = PACKAGE.parent.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def imports(module: str, path: Path) -> list[tuple[str, int]]:
    """(imported l2g module, line) for every import statement of ``module``: ``from a
    import b`` names ``a.b`` where that is a module, else ``a``; relative imports resolved."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1])
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            for alias in node.names:
                name = f"{base}.{alias.name}"
                found.append((name if _is_module(name) else base, node.lineno))
    return sorted({(name, line) for name, line in found if name == ROOT or name.startswith(ROOT + ".")})


def test_every_module_has_a_layer():
    """A new module is placed in a layer (here and in docs/architecture.md) before it lands."""
    unplaced = [m for m in modules() if m != ROOT and layer_of(m) is None]
    assert not unplaced, f"modules in no layer of LAYERS: {unplaced}"


def test_imports_point_down_only():
    upward = []
    for module, path in modules().items():
        own = layer_of(module)
        for target, line in imports(module, path):
            theirs = layer_of(target)
            if own is not None and theirs is not None and theirs > own:
                upward.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {module} ({LAYERS[own][0]}) "
                              f"imports {target} ({LAYERS[theirs][0]})")
    assert not upward, "imports that point up the layers:\n" + "\n".join(upward)


def test_the_document_names_every_layer_in_order():
    """docs/architecture.md lists the layers as LAYERS does, bottom first."""
    text = (PACKAGE.parents[1] / "docs" / "architecture.md").read_text(encoding="utf-8")
    positions = []
    for name, prefixes in LAYERS:
        heading = f"### {len(positions)}. {name}"
        assert heading in text, f"docs/architecture.md lacks the heading {heading!r}"
        positions.append(text.index(heading))
        section = text[positions[-1]:].split("\n### ", 1)[0]
        for prefix in prefixes:
            assert f"`{prefix.removeprefix('l2g.')}" in section, f"{heading!r} does not name {prefix}"
    assert positions == sorted(positions)


@pytest.mark.parametrize("module, target, expected", [
    ("l2g.objects.catalog", "l2g.data.layout", False),     # the bottom reaching into the data
    ("l2g.config", "l2g.models.l2g", False),               # the parameters reaching into a model
    ("l2g.models.gpnet.heads", "l2g.data.views", True),    # a module of a package, downwards
    ("l2g.report.tables", "l2g.claims", True),
    ("l2g.data.prepare", "l2g.sim.backend", True),
])
def test_the_order_decides(module, target, expected):
    assert (layer_of(target) <= layer_of(module)) is expected
