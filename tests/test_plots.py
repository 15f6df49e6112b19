"""`dvc plots show` as a reader opens it: the page draws every chart with no network.

The repository's `plots:` section (its paths under reports/${benchmark}/, which DVC
resolves from params.yaml), its templates (.dvc/plots) and its page template (.dvc/config
`plots.html_template`) are copied into a scratch DVC repository with a params.yaml naming
the benchmark, and training, precision-coverage and learning-curve CSVs: the repository's
own where the pipeline has written them, else synthetic ones, and always one run more than
that (an added run must appear in every plot without naming it).  `dvc plots show` writes
the page there; headless Chromium, with every host name made unresolvable, renders it.
The test asserts that each chart drew its lines (Vega's SVG marks in the rendered DOM, and
pixels on the screenshot) with named axes, each method's loss on its own chart, every run
in the precision-coverage legend, and every run and option set of the learning curve in
its legend, worded as learning_curve.png words it.  A control renders DVC's own page (Vega
from the CDN) the same way and asserts it stays blank, so the check would catch a page that
needs the network.  Another check resolves the section for each benchmark of params.yaml:
the plots follow `benchmark:`.
"""
from __future__ import annotations

import html
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from PIL import Image

from l2g.viz import find_chromium

ROOT = Path(__file__).resolve().parents[1]
ADDED_RUN = "zz_added_run"  # a run no part of the plots section names
EPOCHS = 12

pytestmark = pytest.mark.skipif(
    find_chromium() is None,
    reason="no chromium on PATH: the dvc plots test needs Debian's chromium (scripts/setup.sh installs it as root)")


def _section() -> list[dict]:
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())["plots"]


def _benchmark() -> str:
    return yaml.safe_load((ROOT / "params.yaml").read_text())["benchmark"]


def _plots(benchmark: str | None = None) -> list[tuple[str, dict]]:
    """(target, properties) of each plot, its path resolved for ``benchmark`` (params.yaml's)."""
    benchmark = benchmark or _benchmark()
    return [(target.replace("${benchmark}", benchmark), props)
            for target, props in (next(iter(item.items())) for item in _section())]


def _history(columns: list[str], seed: int) -> pd.DataFrame:
    """A training CSV as the training stages write it: validation every third epoch."""
    rng = np.random.default_rng(seed)
    epoch = np.arange(1, EPOCHS + 1)
    frame = {"epoch": epoch}
    for col in columns:
        curve = (0.6 + 0.3 * (1 - np.exp(-epoch / 4)) if "accuracy" in col
                 else 1.0 + 2.0 * np.exp(-epoch / 3)) + rng.normal(0, 0.02, EPOCHS)
        if col.startswith("val_"):
            curve[epoch % 3 != 0] = np.nan
        frame[col] = curve
    return pd.DataFrame(frame)


def _precision_coverage(runs: list[str]) -> pd.DataFrame:
    rows = []
    for i, run in enumerate(runs):
        for t in np.arange(0.5, 0.951, 0.05):
            rows.append({"run": run, "score_threshold": round(t, 2),
                         "coverage_pct": round(40 * (1 - t) + 5 * i, 2), "precision_pct": round(60 + 40 * t - 3 * i, 2)})
    return pd.DataFrame(rows)


def _learning_curve(runs: list[tuple[str, str, str]]) -> pd.DataFrame:
    """learning_curve.csv rows (as l2g.learning_curve writes them) for (run, name, options):
    budgets 1, 3 and 10, two seeds each."""
    rows = []
    for i, (run, name, options) in enumerate(runs):
        for budget in (1, 3, 10):
            for seed in (0, 1):
                rows.append({"run": run, "name": name, "options": options, "budget": budget, "seed": seed,
                             "epochs": 12 * budget, "train_views": 1200 * budget,
                             "sim_top10": 40 + 10 * np.log10(budget) * (i + 1) + 2 * seed,
                             "sim_top100": 30 + 8 * np.log10(budget) + seed})
    return pd.DataFrame(rows)


def _series(table: pd.DataFrame) -> list[str]:
    """The learning curve's legend labels: run name and options, as learning_curve.png's."""
    from l2g.learning_curve import option_label
    options = table["options"].fillna("")
    return list(dict.fromkeys(n + (f" ({option_label(o)})" if o else "") for n, o in zip(table["name"], options)))


def _scratch_repo(base: Path) -> dict[str, list[str]]:
    """A DVC repository in `base` with the project's plots and data for them; returns, per
    plot target, the runs it holds (CSV stems of a folder target, `run` names of a
    precision-coverage file, legend labels of the learning curve)."""
    (base / ".dvc").mkdir(parents=True)
    shutil.copy(ROOT / ".dvc" / "config", base / ".dvc" / "config")
    shutil.copytree(ROOT / ".dvc" / "plots", base / ".dvc" / "plots")
    (base / "dvc.yaml").write_text(yaml.safe_dump({"plots": _section()}, sort_keys=False))
    (base / "params.yaml").write_text(yaml.safe_dump({"benchmark": _benchmark()}))
    subprocess.run(["git", "init", "-q", str(base)], check=True)
    runs = {}
    for target, props in _plots():
        source, dest = ROOT / target, base / target
        if props["template"] == "learning_curve":
            dest.parent.mkdir(parents=True, exist_ok=True)
            own = pd.read_csv(source) if source.is_file() else _learning_curve(
                [("l2g_deco", "L2G-DeCo", ""), ("gpnet_pointnet2", "GPNet-PointNet++", "")])
            added = _learning_curve([(ADDED_RUN, ADDED_RUN, "l2g.init=kaiming,train.lr=0.001")])
            table = pd.concat([own, added])
            table.to_csv(dest, index=False)
            runs[target] = _series(table)
        elif target.endswith(".csv"):
            dest.parent.mkdir(parents=True, exist_ok=True)
            own = pd.read_csv(source) if source.is_file() else _precision_coverage(["L2G-DeCo", "GPNet-PointNet++"])
            names = list(own["run"].unique())
            added = _precision_coverage(names + [ADDED_RUN]).query("run == @ADDED_RUN")
            pd.concat([own, added]).to_csv(dest, index=False)
            runs[target] = names + [ADDED_RUN]
        else:
            dest.mkdir(parents=True)
            own = sorted(source.glob("*.csv")) if source.is_dir() else []
            for csv in own:
                shutil.copy(csv, dest / csv.name)
            stems = [c.stem for c in own] or ["run_a", "run_b"]
            for i, stem in enumerate(stems[len(own):] + [ADDED_RUN]):
                _history(props["y"], seed=i).to_csv(dest / f"{stem}.csv", index=False)
            runs[target] = stems + [ADDED_RUN]
    return runs


def _show(repo: Path, out: Path, *extra: str) -> str:
    env = dict(os.environ, DVC_NO_ANALYTICS="1")
    r = subprocess.run([sys.executable, "-m", "dvc", "plots", "show", "-o", str(out), *extra],
                       cwd=repo, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "failed to load" not in (r.stdout + r.stderr), r.stdout + r.stderr
    return (out / "index.html").read_text(encoding="utf-8")


def _render(page: Path, png: Path) -> str:
    """The DOM of `page` after headless Chromium ran its scripts, no host name resolving."""
    with tempfile.TemporaryDirectory(prefix="l2g-chromium-") as profile:
        r = subprocess.run(
            [find_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND",
             "--window-size=1400,2400", "--hide-scrollbars", "--virtual-time-budget=5000",
             f"--screenshot={png}", "--dump-dom", page.resolve().as_uri()],
            capture_output=True, text=True, timeout=120)
    assert png.is_file(), f"chromium wrote no screenshot (exit {r.returncode}): {r.stderr[-500:]}"
    return r.stdout


def _drawn(png: Path) -> float:
    """Share of the screenshot's pixels that are not the page's white."""
    return float((np.asarray(Image.open(png).convert("L")) < 240).mean())


def _charts(dom: str) -> dict[str, str]:
    """The rendered DOM of each chart, by its div id (DVC's: the plot id, punctuation as _)."""
    parts = re.split(r'<div id="([^"]+)"[^>]*>', dom)
    return dict(zip(parts[1::2], parts[2::2]))


def _div_id(name: str) -> str:
    return name.translate({ord(c): "_" for c in r"!@#$%^&*()[]{};,<>?\/:.|`~=_+ "})


def _lines(chart: str) -> list[str]:
    """Path data of the chart's drawn line marks."""
    return re.findall(r'<path[^>]*\bd="(M[^"]+)"', "".join(re.findall(r'class="mark-line[^"]*".*?</g>', chart, re.S)))


def _texts(chart: str) -> set[str]:
    return {html.unescape(t) for t in re.findall(r"<text[^>]*>([^<]*)</text>", chart)}


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    base = tmp_path_factory.mktemp("dvc_plots")
    return base / "repo", _scratch_repo(base / "repo")


def test_dvc_plots_page_draws_every_chart_offline(scratch, tmp_path):
    repo, runs = scratch
    page = _show(repo, tmp_path / "plots")
    assert not re.search(r"<script[^>]*\bsrc=", page), "the page loads a script from elsewhere"
    assert "cdn.jsdelivr" not in page
    dom = _render(tmp_path / "plots" / "index.html", tmp_path / "plots.png")
    charts = _charts(dom)

    loss_labels = {props["y_label"] for target, props in _plots() if not target.endswith(".csv")}
    for target, props in _plots():
        files = [target] if target.endswith(".csv") else [f"{target}/{run}.csv" for run in runs[target]]
        for name in files:
            chart = charts.get(_div_id(name))
            assert chart is not None, f"no chart for {name}; charts: {sorted(charts)}"
            assert '<svg' in chart and 'class="marks"' in chart, f"{name}: Vega drew nothing"
            lines = _lines(chart)
            texts = _texts(chart)
            assert {props["x_label"], props["y_label"]} <= texts, f"{name}: axes not named as in dvc.yaml"
            if props["template"] == "learning_curve":   # a line per run and option set, each in the legend
                assert props["title"] in texts
                assert set(runs[target]) <= texts, f"{name}: legend lacks {set(runs[target]) - texts}"
                assert len(lines) == len(runs[target]), f"{name}: {len(lines)} lines for {runs[target]}"
                assert max(d.count("L") for d in lines) >= 2, f"{name}: the added run's three budgets not joined"
                continue
            if target.endswith(".csv"):     # one line per run, each named in the legend
                assert len(lines) == len(runs[target]), f"{name}: {len(lines)} lines for {runs[target]}"
                assert set(runs[target]) <= texts, f"{name}: legend lacks runs {set(runs[target]) - texts}"
                assert props["title"] in texts
            else:                           # a run's own loss only, training and validation drawn
                assert name in texts, f"{name}: chart does not say which run it draws"
                assert not (loss_labels - {props["y_label"]}) & texts, f"{name}: another method's loss axis"
                assert {"training", "validation"} <= texts
                assert len(lines) == len(props["y"]), f"{name}: {len(lines)} lines for {props['y']}"
            assert all(d.count("L") >= 2 for d in lines), f"{name}: a line of fewer than three points"
    assert _drawn(tmp_path / "plots.png") > 0.01, "the screenshot is blank"


def test_the_plots_follow_the_benchmark(tmp_path):
    """DVC resolves the section's ${benchmark} from params.yaml: for each benchmark of
    params.yaml, every plot is under reports/<benchmark>/, the learning curve among them."""
    from dvc.dvcfile import load_file
    from dvc.repo import Repo
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert all("${benchmark}" in target for target, _ in (next(iter(i.items())) for i in _section()))
    for benchmark in params["benchmarks"]:
        repo = tmp_path / benchmark
        Repo.init(str(repo), no_scm=True)
        (repo / "dvc.yaml").write_text(yaml.safe_dump({"plots": _section()}, sort_keys=False))
        (repo / "params.yaml").write_text(yaml.safe_dump({"benchmark": benchmark}))
        with Repo(str(repo)) as r:
            resolved = [next(iter(item)) for item in load_file(r, str(repo / "dvc.yaml")).plots]
        assert resolved == [t for t, _ in _plots(benchmark)], resolved
        assert f"reports/{benchmark}/learning_curve.csv" in resolved


def test_control_dvc_default_page_needs_the_network_and_stays_blank(scratch, tmp_path):
    """DVC's own page loads Vega from the CDN: rendered as above, it must stay blank, or
    the test above could not tell a page that needs the network from one that does not."""
    from dvc_render.html import PAGE_HTML
    repo, _ = scratch
    default = tmp_path / "default.html"
    default.write_text(PAGE_HTML)
    page = _show(repo, tmp_path / "plots", "--html-template", str(default))
    assert "cdn.jsdelivr" in page
    dom = _render(tmp_path / "plots" / "index.html", tmp_path / "plots.png")
    assert 'class="marks"' not in dom and not _lines(dom)
    assert _drawn(tmp_path / "plots.png") < 0.001
