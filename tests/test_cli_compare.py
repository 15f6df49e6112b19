"""``l2g compare``: two evaluated runs from their committed CSVs, its one-line errors, and
its numbers against the report's claims on the committed reports."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from l2g.cli import main
from l2g.metrics import METRICS, PERCENT_COLUMNS

REPO = Path(__file__).parents[1]
SHAPES = [f"obj_{i:02d}" for i in range(12)]
BASE = np.random.default_rng(0).uniform(0.2, 0.7, size=len(SHAPES))


def _write_run(folder: Path, method: str, run: str, seed: int, values, epochs: int = 4, empty=()):
    """A run's per-view test CSV (two views per object; the views in ``empty``, (object,
    view) pairs, without a grasp: NaN) and its training CSV, where the pipeline writes them."""
    rows = [{"shape": s, "view": v, "metric": m,
             **{c: np.nan if (i, v) in empty else values[i] for c in PERCENT_COLUMNS}}
            for i, s in enumerate(SHAPES) for v in range(2) for m in METRICS]
    (folder / "eval").mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(folder / "eval" / f"{run}_seed{seed}_test.csv", index=False)
    (folder / "train" / method).mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"epoch": range(1, epochs + 1), "lr": 1e-3, "seconds": 1.0}).to_csv(
        folder / "train" / method / f"{run}_seed{seed}.csv", index=False)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A checkout's reports/: benchmark ``bench`` with run ``good`` (seed 0) 20 points above
    ``base`` (seeds 0 and 2, averaging to BASE) on every object, and a variant ``x3``."""
    root = tmp_path_factory.mktemp("checkout")
    reports = root / "reports" / "bench"
    _write_run(reports, "l2g", "good", 0, BASE + 0.2, epochs=6, empty={(0, 1), (3, 0)})
    _write_run(reports, "gpnet", "base", 0, BASE + 0.05)
    _write_run(reports, "gpnet", "base", 2, BASE - 0.05)
    _write_run(reports / "variants" / "x3", "gpnet", "base", 0, BASE + 0.3, epochs=12)
    (root / "params.yaml").write_text("benchmark: bench\nscale: default\n")
    return root


def _compare(capsys, *args):
    """``l2g compare ARGS`` run by l2g.cli.main here: (status, stdout, stderr)."""
    capsys.readouterr()
    try:
        code = main(["compare", *map(str, args)])
    except SystemExit as exc:          # argparse's own exits (--help)
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def _rows(out: str) -> list[list[str]]:
    """The table's rows: [k, A, B, A - B, low, high, side]."""
    words = [line.replace("[", " ").replace("]", " ").replace(",", " ").split()
             for line in out.splitlines() if line.startswith("  top ")]
    return [[w[1], *w[3:]] for w in words]


def _flat(out: str) -> str:
    return "\n".join(" ".join(line.split()) for line in out.splitlines())


def test_a_run_better_on_every_object_is_above_at_every_k(root, capsys):
    code, out, err = _compare(capsys, "--root", root, "--benchmark", "bench", "good", "base")
    assert code == 0, err
    assert "A good seed 0 6 epochs 2 of 24 views without a grasp (8.3 %)" in _flat(out)
    assert "B base seeds 0, 2 4 epochs 0 of 48 views without a grasp (0.0 %)" in _flat(out)
    rows = _rows(out)
    assert len(rows) == len(METRICS) * len(PERCENT_COLUMNS)
    for k, a, b, diff, low, high, side in rows:
        assert float(a) == pytest.approx(100 * (BASE.mean() + 0.2), abs=0.06)   # every object keeps a view
        assert float(b) == pytest.approx(100 * BASE.mean(), abs=0.06)           # the two seeds averaged
        assert (diff, side) == ("+20.0", "above") and float(low) > 0
    first = [line for line in out.splitlines() if line and not line.startswith(" ")][2:5]
    assert first == ["simulation success", "coverage", "rule based success"]
    code, out, _ = _compare(capsys, "--root", root, "--metric", "coverage", "base", "good")   # params.yaml's benchmark
    assert code == 0 and out.startswith("reports/bench, test objects (12):")
    assert "simulation success" not in out and {r[-1] for r in _rows(out)} == {"below"}


def test_one_seed_and_a_variant_are_named_in_the_run(root, capsys):
    code, out, err = _compare(capsys, "--root", root, "--benchmark", "bench", "x3/base", "base_seed2")
    assert code == 0, err
    assert "A x3/base seed 0 12 epochs" in _flat(out) and "B base seed 2 4 epochs" in _flat(out)
    assert {r[3] for r in _rows(out)} == {"+35.0"}
    assert _compare(capsys, "--root", root, "--benchmark", "bench", "variants/x3/base_seed0", "base")[0] == 0


def _assert_error(result, *words):
    code, out, err = result
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]


def test_bad_runs_and_missing_files_are_one_line_errors(root, capsys, tmp_path):
    def compare(*args, at=root):
        return _compare(capsys, "--root", at, "--benchmark", "bench", *args)

    _assert_error(compare("goood", "base"), "no run 'goood'", "did you mean 'good'?", "runs there: base, good")
    _assert_error(compare("good_seed1", "base"), "good_seed1_test.csv: missing", "seeds there: 0")
    _assert_error(compare("x4/base", "base"), "variants/x4: no such variant", "variants there: x3")
    _assert_error(compare("x3/good", "base"), "no run 'good'", "x3/eval")
    _assert_error(compare("good", "base", "--split", "shift"), "on the shift objects")
    _assert_error(_compare(capsys, "--root", root, "--benchmark", "other", "good", "base"),
                  "reports/other: no such benchmark folder", "there: bench")
    _assert_error(_compare(capsys, "--root", tmp_path, "good", "base"), "params.yaml: no such file", "--benchmark")
    _assert_error(compare("a/b/c/d", "base"), "not a run")
    # a run evaluated on other objects, a run whose training CSV is gone
    at = tmp_path / "copy"
    _write_run(at / "reports" / "bench", "l2g", "good", 0, BASE)
    _write_run(at / "reports" / "bench", "gpnet", "base", 0, BASE)
    few = at / "reports" / "bench" / "eval" / "base_seed0_test.csv"
    pd.read_csv(few).query("shape != 'obj_00'").to_csv(few, index=False)
    _assert_error(compare("good", "base", at=at), "different test objects", "1 only in A")
    (at / "reports" / "bench" / "train" / "l2g" / "good_seed0.csv").unlink()
    _assert_error(compare("good", "good", at=at), "good_seed0.csv: missing", "training CSV")


def test_on_the_committed_reports_it_gives_the_claims_intervals():
    """One real subprocess, on the committed reports/gpnet: L2G-DeCo against GPNet-PointNet++,
    three seeds each, is Table 5.1's claim's quantities in reports/gpnet/claims.csv."""
    proc = subprocess.run([sys.executable, "-m", "l2g", "compare", "--benchmark", "gpnet",
                           "l2g_deco", "gpnet_pointnet2"], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    claims = pd.read_csv(REPO / "reports" / "gpnet" / "claims.csv")
    claims = claims[(claims["claim"] == "table_5_1")
                    & claims["quantity"].str.startswith("L2G-DeCo - GPNet-PointNet++, ")].set_index("quantity")
    metric, checked = None, 0
    for line in proc.stdout.splitlines():
        if line in ("simulation success", "coverage", "rule based success"):
            metric = line
        elif line.startswith("  top "):
            (k, a, b, diff, low, high, _), = _rows(line)
            q = claims.loc[f"L2G-DeCo - GPNet-PointNet++, {metric}, top {k} %"]
            assert [float(diff), float(low), float(high)] == pytest.approx(
                [100 * q.estimate, 100 * q.ci_low, 100 * q.ci_high], abs=0.051)
            assert float(a) - float(b) == pytest.approx(float(diff), abs=0.11)
            checked += 1
    assert checked == 12
    assert "131 of 450 views without a grasp" in proc.stdout


def test_help_says_what_it_reads(capsys):
    code, out, _ = _compare(capsys, "--help")
    assert code == 0
    flat = " ".join(out.split())
    for words in ("eval/<run>_seed<k>_<split>.csv", "train/<method>/<run>_seed<k>.csv", "no model or data needed",
                  "95 % bootstrap interval", "VARIANT/"):
        assert words in flat, words


def test_its_means_are_the_report_tables_cells(tmp_path, capsys):
    """A run of two seeds, seed 2 leaving both views of obj_00 without a grasp: the mean
    compare prints is the report's table cell (l2g.metrics.summarize of both seeds' rows,
    the mean of the seeds' means), not the seeds' views pooled per object (mutation: those
    give 47.2 here, against 46.1)."""
    from l2g.metrics import summarize

    reports = tmp_path / "reports" / "bench"
    _write_run(reports, "l2g", "holed", 0, BASE + 0.1)
    _write_run(reports, "l2g", "holed", 2, BASE - 0.1, empty={(0, 0), (0, 1)})
    _write_run(reports, "gpnet", "base", 0, BASE)
    both = pd.concat([pd.read_csv(reports / "eval" / f"holed_seed{k}_test.csv").assign(seed=k) for k in (0, 2)])
    cell = 100 * summarize(both).loc["simulation_success", "top10"]
    pooled = 100 * both.query("metric == 'simulation_success'").groupby("shape")["top10"].mean().mean()
    code, out, err = _compare(capsys, "--root", tmp_path, "--benchmark", "bench", "--metric", "simulation_success",
                              "holed", "base")
    assert code == 0, err
    assert "A holed seeds 0, 2 4 epochs 2 of 48 views without a grasp (4.2 %)" in _flat(out)
    assert float(_rows(out)[0][1]) == pytest.approx(cell, abs=0.051)
    assert abs(cell - pooled) > 0.2                                # the fixture tells the two apart
