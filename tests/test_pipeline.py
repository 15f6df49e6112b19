"""The stage notebooks, and the whole study end to end at the smoke scale in a temporary
copy of the repository."""
import base64
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest

from l2g.config import load_params
from l2g.study import Study
from l2g.pipeline import STYLESHEET, SUMMARY_PREFIX, relink, render_page, summary_line

ROOT = Path(__file__).resolve().parents[1]
TOPS = ["top10", "top30", "top50", "top100"]
METRICS = {"rule_based_success", "coverage", "simulation_success"}
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# What `dvc repro` printed before it was quiet (issue 11); none of it may come back.
NOISE = ["Kernel is running over TCP without encryption", "only got", "No handler found for comm target",
         "You can open the visualizer"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_its_own_clean_source(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [c for c in code if c.get("outputs") or c.get("execution_count")] == [], "committed with outputs"
    assert "parameters" in code[0].metadata.get("tags", []), "first code cell must be tagged `parameters`"


@pytest.mark.parametrize("name", ["01_data_preparation", "02_deco_pretraining", "03_l2g_training",
                                  "04_gpnet_training", "09_learning_curve"])
def test_stage_notebook_ends_on_its_summary_line(name):
    last = [c for c in nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4).cells
            if c.cell_type == "code"][-1]
    assert f'print(f"{SUMMARY_PREFIX}' in last.source


def test_summary_line_is_the_last_one_printed():
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(outputs=[nbformat.v4.new_output("stream", name="stdout",
                                                                          text="summary: first\nother\n")]),
                nbformat.v4.new_code_cell(outputs=[nbformat.v4.new_output("stream", name="stdout",
                                                                          text="x\nsummary: 3 objects\n")])]
    assert summary_line(nb) == "3 objects"
    assert summary_line(nbformat.v4.new_notebook()) is None


def test_missing_notebook_is_a_one_line_error(capsys):
    from l2g.pipeline import main
    assert main(["notebooks/no_such.ipynb", "x"]) == 2
    assert capsys.readouterr().err.strip() == "error: no notebook notebooks/no_such.ipynb"


def test_stage_shows_progress_real_warnings_and_its_summary_and_nothing_else(tmp_path):
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell("n = '2'", metadata={"tags": ["parameters"]}),
                nbformat.v4.new_code_cell("from tqdm.auto import tqdm\nimport open3d, warnings\n"
                                          "for i in tqdm(range(int(n)), desc='work'):\n    pass\n"
                                          "warnings.warn('a real warning')"),
                nbformat.v4.new_code_cell("print(f'summary: {n} things')")]
    nbformat.write(nb, tmp_path / "stage.ipynb")
    r = subprocess.run([sys.executable, "-m", "l2g.pipeline", "stage.ipynb", "stage", "-p", "n", "3"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1].startswith("stage stage: done in ")
    assert r.stdout.strip().endswith(" s | 3 things") and "summary:" not in r.stdout
    assert "work: 100%" in r.stderr and "UserWarning: a real warning" in r.stderr  # text bar; warnings kept
    assert [n for n in NOISE if n in r.stdout + r.stderr] == [] and "Open3D" not in r.stdout
    executed = nbformat.read(tmp_path / "reports/notebooks/stage.ipynb", as_version=4)
    assert summary_line(executed) == "3 things" and (tmp_path / "reports/notebooks/stage.html").is_file()


def test_kernel_is_not_interrupted_on_shutdown_but_still_on_request():
    """jupyter_client sends SIGINT before every shutdown request, which made a finished
    stage's kernel log 'KeyboardInterrupt caught in kernel'; the stage kernel skips it."""
    import asyncio
    import signal

    from l2g.pipeline import _engine

    async def signals_sent():
        km = _engine().kernel_manager_class(kernel_name="python3")
        sent = []
        original = km._async_signal_kernel

        async def record(signum):
            sent.append(signum)
            await original(signum)

        km._async_signal_kernel = record
        await km.start_kernel()
        try:
            await km._async_interrupt_kernel()       # an interrupt asked for: delivered
            before_shutdown = list(sent)
        finally:
            await km.shutdown_kernel()
        return before_shutdown, sent

    before_shutdown, sent = asyncio.run(signals_sent())
    assert before_shutdown == [signal.SIGINT] and sent == [signal.SIGINT]


def _png(colour: tuple[int, int, int], size=(120, 80)) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.new("RGB", size, colour).save(buf, format="PNG")
    return buf.getvalue()


RED, GREEN = (230, 20, 20), (20, 200, 20)


def _figure_notebook(*images: bytes, source: str = "show()"):
    """An executed notebook whose one code cell displays ``images`` (as a figure would)."""
    nb = nbformat.v4.new_notebook()
    outputs = [nbformat.v4.new_output("display_data", data={
        "image/png": base64.b64encode(data).decode() + "\n", "text/plain": "<Figure>"}) for data in images]
    nb.cells = [nbformat.v4.new_code_cell(source, execution_count=1, outputs=outputs)]
    return nb


def _imgs(page: Path) -> list[str]:
    from bs4 import BeautifulSoup
    return [img["src"] for img in BeautifulSoup(page.read_text(), "html.parser").find_all("img")]


@pytest.fixture
def benchmark_reports(tmp_path):
    """reports/<benchmark>/ with a figure the stage wrote (red) and one it did not."""
    reports = tmp_path / "reports" / "bench"
    (reports / "figures").mkdir(parents=True)
    (reports / "figures" / "red figure.png").write_bytes(_png(RED))
    return reports


def test_a_page_links_the_figure_it_shows_and_embeds_the_others(benchmark_reports):
    notebooks = benchmark_reports / "notebooks"
    page = render_page(_figure_notebook(_png(RED), _png(GREEN)), notebooks / "stage.html")
    red, green = _imgs(page)
    assert red == "../figures/red%20figure.png"
    assert (page.parent / "../figures/red figure.png").read_bytes() == _png(RED)   # resolves from the page
    assert base64.b64encode(_png(RED)).decode() not in page.read_text()             # no base64 copy left
    assert green.startswith("data:image/png;base64,")                                 # on no file: embedded
    assert np.array_equal(_pixels(base64.b64decode(green.split(",", 1)[1])), _pixels(_png(GREEN)))


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _plot_png() -> bytes:
    """A training page's kind of figure: antialiased curves on white, PNG as notebooks show it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    x = np.linspace(0, 10, 300)
    for i, ax in enumerate(axes.flat):
        ax.plot(x, np.exp(-x / (i + 1)), label="training")
        ax.plot(x, np.exp(-x / (i + 1)) + 0.05 * np.sin(5 * x), marker="o", ms=3, label="validation")
        ax.set_title(f"loss {i}")
        ax.legend()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def test_an_embedded_plot_is_kept_in_a_third_of_the_bytes_and_looks_the_same(benchmark_reports):
    from PIL import Image
    plot = _plot_png()
    page = render_page(_figure_notebook(plot), benchmark_reports / "notebooks" / "stage.html")
    (src,) = _imgs(page)
    kept = base64.b64decode(src.split(",", 1)[1])
    assert Image.open(io.BytesIO(kept)).mode == "P" and len(kept) < len(plot) / 2, (len(kept), len(plot))
    diff = np.abs(_pixels(kept) - _pixels(plot))
    assert diff.shape[:2] == (600, 1200) and diff.mean() < 1.0 and np.percentile(diff, 99.9) <= 24
    # Transparency (which a palette would lose) and what is not a PNG stay as they are.
    from l2g.pipeline import palette_png
    see_through = io.BytesIO()
    Image.new("RGBA", (50, 50), (255, 0, 0, 100)).save(see_through, format="PNG")
    assert palette_png(see_through.getvalue()) == see_through.getvalue()
    assert palette_png(b"not an image") == b"not an image"


def test_the_pages_of_a_folder_share_one_stylesheet(benchmark_reports):
    from bs4 import BeautifulSoup
    notebooks = benchmark_reports / "notebooks"
    pages = [render_page(_figure_notebook(_png(GREEN), source=f"cell({i})"), notebooks / f"stage_{i}.html")
             for i in range(2)]
    assert sorted(p.name for p in notebooks.iterdir()) == ["stage_0.html", "stage_1.html", STYLESHEET]
    css = (notebooks / STYLESHEET).read_text()
    assert ".jp-Notebook" in css and "--jp-cell-inprompt-font-color" in css and len(css) > 100_000
    for page in pages:
        head = BeautifulSoup(page.read_text(), "html.parser").head
        assert head.find_all("style") == []
        assert [link["href"] for link in head.find_all("link", rel="stylesheet")] == [STYLESHEET]
        assert page.stat().st_size < 50_000, "the page still holds the stylesheet"


def test_a_figure_from_before_the_stage_is_not_linked(benchmark_reports):
    """Only what the stage itself wrote is linked: an older file may be another stage's,
    rewritten later with other content."""
    import time
    later = time.time() + 60
    page = render_page(_figure_notebook(_png(RED)), benchmark_reports / "notebooks" / "stage.html", since=later)
    assert _imgs(page)[0].startswith("data:image/png;base64,")


def test_an_existing_page_relinks_to_what_the_renderer_writes(benchmark_reports, tmp_path):
    """relink() turns a page rendered before (stylesheet inlined, figures embedded) into the
    page render_page() writes; a second pass changes nothing."""
    import nbconvert
    nb = _figure_notebook(_png(RED), _png(GREEN))
    old = benchmark_reports / "notebooks" / "old.html"
    old.parent.mkdir()
    html, _ = nbconvert.HTMLExporter().from_notebook_node(nb)
    old.write_text(html)
    new = render_page(nb, benchmark_reports / "notebooks" / "new.html")
    relink(old)
    assert old.read_text() == new.read_text()
    relink(old)
    assert old.read_text() == new.read_text()
    assert sorted(p.name for p in old.parent.iterdir()) == ["new.html", "old.html", STYLESHEET]


def test_another_stylesheet_gets_its_own_file(benchmark_reports):
    """A page rendered with other CSS (another nbconvert) must not restyle the folder's
    pages under them: its stylesheet gets a name of its own."""
    notebooks = benchmark_reports / "notebooks"
    notebooks.mkdir()
    (notebooks / STYLESHEET).write_text("body { color: red; }\n")
    page = render_page(_figure_notebook(), notebooks / "stage.html")
    assert (notebooks / STYLESHEET).read_text() == "body { color: red; }\n"
    link = [p.name for p in notebooks.glob("style-*.css")]
    assert len(link) == 1 and f'href="{link[0]}"' in page.read_text()


def test_a_rendered_page_displays_its_linked_figure_and_stylesheet(benchmark_reports, tmp_path):
    """Headless Chromium draws the linked figure (its red) and applies the linked stylesheet
    (the code cell's grey input box, the theme's #f5f5f5); the same page moved away from
    its files draws neither."""
    import numpy as np
    from PIL import Image

    from l2g.viz import find_chromium, screenshot
    if find_chromium() is None:
        pytest.skip("no chromium on PATH")
    page = render_page(_figure_notebook(_png(RED)), benchmark_reports / "notebooks" / "stage.html")
    assert not _imgs(page)[0].startswith("data:")
    moved = tmp_path / "elsewhere" / "stage.html"
    moved.parent.mkdir()
    shutil.copy(page, moved)

    def seen(html: Path) -> tuple[int, int]:
        rgb = np.asarray(Image.open(screenshot(html, html.with_suffix(".png"), size=(800, 400))).convert("RGB"))
        return int((rgb == RED).all(axis=-1).sum()), int((rgb == 245).all(axis=-1).sum())

    red, grey = seen(page)
    assert red == 120 * 80 and grey > 5000, (red, grey)
    red, grey = seen(moved)
    assert red == 0 and grey < 100, (red, grey)     # a few anti-aliased text pixels at most


def _copy_repository(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split("\n")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _table_means(per_view: pd.DataFrame) -> pd.DataFrame:
    """Mean over each object's views, then over objects (views without a value left out)."""
    return per_view.groupby(["metric", "shape"])[TOPS].mean().groupby("metric").mean()


def _ours(table: pd.DataFrame, **labels) -> pd.DataFrame:
    sel = table["source"] == "ours"
    for k, v in labels.items():
        sel &= table[k] == v
    return table[sel].set_index("metric")[TOPS]


def _verdict(sides: list[str], rule: str) -> str:
    above, below, n = sides.count("above"), sides.count("below"), len(sides)
    if rule == "every":
        return "holds" if above == n else "does not hold" if below else "inconclusive"
    return "holds" if above > n / 2 else "does not hold" if below >= n / 2 else "inconclusive"


def check_learning_curve(repo: Path, params, log: str) -> None:
    """The smoke repro's learning curve: the study's runs as budget 1 (the same numbers as
    Table 5.1's), each curve point trained for its budget on the study's schedule shape."""
    from l2g.curve import budget_params, points, point_study

    study = Study.of(params, repo)
    curve = pd.read_csv(study.reports / "learning_curve.csv")
    expected = points(params)
    assert sorted(zip(curve["run"], curve["budget"], curve["seed"])) == sorted(expected)
    assert "stage 09_learning_curve: done in" in log
    t51 = pd.read_csv(study.reports / "table_5_1.csv")
    for row in curve.itertuples():
        p = budget_params(params, row.budget)
        method = p.train.configurations[row.run]["method"]
        history = pd.read_csv(point_study(p, row.budget, repo).training_csv(method, row.run, row.seed))
        factor = p.l2g.epochs_factor if method == "l2g" else 1
        assert row.epochs == len(history) == p.train.epochs * factor, row
        assert row.train_views == row.epochs * p.train.views_per_epoch
        assert row.final_train_total == pytest.approx(history["train_total"].iloc[-1], rel=1e-4)
        halve = p.train.lr_halve_every * factor
        lr = p.train.lr * 0.5 ** ((history["epoch"] - 1) // halve)
        assert np.allclose(history["lr"], lr), (row.run, row.budget)
        if row.budget == 1:     # one configuration, one number: Table 5.1's (seed 0, the only one)
            ours = _ours(t51, run_id=row.run).loc["simulation_success", "top10"]
            assert row.sim_top10 == pytest.approx(100 * ours, abs=0.011), row.run
        else:
            name = "03_l2g_training" if method == "l2g" else "04_gpnet_training"
            assert f"stage {name}_{row.run}_x{row.budget}_seed{row.seed}: done in" in log
            assert f" | {row.run} x{row.budget} seed {row.seed}: " in log
    assert (study.reports / "learning_curve.png").stat().st_size > 10_000


@pytest.mark.slow
def test_dvc_repro_smoke_produces_consistent_tables_and_claims(tmp_path, smoke_params):
    from l2g.report import study_runs

    repo = tmp_path / "study"
    repo.mkdir()
    _copy_repository(repo)
    params_file = repo / "params.yaml"
    params_file.write_text(smoke_params(params_file.read_text()))   # the smoke scale
    env = {**os.environ, "PYTHONPATH": str(repo / "src"),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    git = ["git", "-c", "user.email=ci@l2g", "-c", "user.name=ci"]
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    subprocess.run([*git, "add", "-A"], cwd=repo, check=True)
    subprocess.run([*git, "commit", "-qm", "copy"], cwd=repo, check=True)
    dvc = [str(Path(sys.executable).parent / "dvc")]
    r = subprocess.run([*dvc, "repro"], cwd=repo, env=env, capture_output=True, text=True, timeout=1200)
    log = r.stdout + r.stderr
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    params = load_params(params_file)
    study = Study.of(params, repo)
    reports = study.reports
    confs = params.train.configurations
    runs = study_runs(params)

    # A quiet run: each stage ends on its summary line, none of the known noise.
    assert [n for n in NOISE if n in log] == []
    assert "stage 01_data_preparation: done in" in log and "stage 08_report: done in" in log
    assert "stage 03_l2g_training_l2g_deco_seed0: done in" in log and " | l2g_deco seed 0: " in log

    # A smoke-scale model (a few hundred training views) may score every grasp below 0.5
    # and keep none: a smoke GPNet on the test objects on an AVX2 CPU (its grasp head ended
    # at the all-negative accuracy), a smoke L2G-DeCo on the shift objects on an AVX-512
    # EPYC (on the test objects it kept grasps on 1 of 8 views).  A run left empty on a split
    # is left out of that split's value checks below; at least one run of each method must
    # keep grasps on the test objects.
    empty = {(run, split) for run in runs.names for split in ("test", "shift")
             if (split == "test" or run in runs.headline)
             and len(np.load(study.predictions(run, 0, split))["shapes"]) == 0}
    for method in ("l2g", "gpnet"):
        assert {r for r in runs.names if confs[r]["method"] == method} - {r for r, s in empty if s == "test"}, \
            f"no {method} run keeps a grasp on the test objects"

    # The tables hold the means of the per-view CSVs they were built from.
    t51, t52, t54 = (pd.read_csv(reports / f"table_5_{i}.csv") for i in (1, 2, 4))
    checks = [(t51, run, "test") for run in runs.table_5_1]
    checks += [(t52, run, "shift") for run in runs.headline]
    checks += [(t54, run, "test") for run in [runs.base, *runs.variants]]
    for table, run, split in checks:
        expected = _table_means(pd.read_csv(study.evaluation_csv(run, 0, split)))
        got = _ours(table, run_id=run)
        assert set(got.index) == METRICS, (run, split)
        if (run, split) not in empty:
            assert got.loc["simulation_success"].notna().all(), (run, split)  # not an all-empty run
        pd.testing.assert_frame_equal(got.loc[sorted(METRICS)], expected.loc[sorted(METRICS)],
                                      check_names=False, rtol=1e-5, atol=1e-6, obj=f"{run} {split}")
    for table in (t51, t52, t54):  # thesis rows are filled in (issue 11)
        assert table.loc[table["source"] == "thesis", TOPS].notna().all().all()
    t53 = pd.read_csv(reports / "table_5_3.csv")
    assert (t53.loc[t53["source"] == "ours", "mean_s"] > 0).all()

    # The claims were computed: one verdict per claim, from intervals that follow the rule.
    claims = pd.read_csv(reports / "claims.csv")
    assert claims["claim"].nunique() == 5
    empty_names = {split: [runs.name(r) for r, s in empty if s == split] for split in ("test", "shift")}

    def mentions_empty(quantity, split):
        return any(f"{n}," in quantity or f"{n} " in quantity for n in empty_names[split])
    valued = claims[~claims.apply(lambda c: mentions_empty(c["quantity"], "test")
                                  or (c["claim"] == "table_5_2" and mentions_empty(c["quantity"], "shift")), axis=1)]
    assert len(valued) >= len(claims) / 2
    assert np.isfinite(valued[["estimate", "ci_low", "ci_high"]].to_numpy()).all()
    assert ((valued["ci_low"] <= valued["estimate"]) & (valued["estimate"] <= valued["ci_high"])).all()
    sides = np.where(claims["ci_low"] > claims["threshold"], "above",
                     np.where(claims["ci_high"] < claims["threshold"], "below", "undecided"))
    assert (sides == claims["side"]).all()
    for key, rows in claims.groupby("claim"):
        assert rows["verdict"].nunique() == 1
        assert rows["verdict"].iloc[0] == _verdict(list(rows["side"]), rows["rule"].iloc[0]), key
    assert "## Claims" in (reports / "tables.md").read_text()

    # Where success is lost: every test prediction counted once, its outcome shares whole.
    outcomes = pd.read_csv(reports / "outcomes_by_object.csv")
    pred = np.load(study.predictions("l2g_deco", 0, "test"))
    l2g = outcomes[outcomes["run"] == "L2G-DeCo"]
    assert l2g["grasps"].sum() == len(pred["status"])
    assert (l2g["grasps"] * l2g["success"]).sum() == pytest.approx(np.sum(pred["status"] == 0), abs=0.01)  # %.5g
    shares = outcomes[["success", "collide_ground", "collide_object", "untouched", "fallen", "timeout"]]
    assert shares.sum(axis=1).to_numpy() == pytest.approx(1.0, abs=1e-4)
    assert (reports / "figures" / "outcomes_by_object.png").stat().st_size > 10_000

    # Figure 5.1: one drawing of every headline method, and a meshcat page of each.
    from l2g.viz import foreground_fraction
    figures = reports / "figures"
    assert (figures / "figure_5_1_l2g_deco.html").stat().st_size > 100_000
    assert foreground_fraction(figures / "figure_5_1.png") >= 0.05

    check_learning_curve(repo, params, log)

    # Nothing changed: the second repro runs no stage, even where Python has written its
    # bytecode caches into the src/ folders the stages depend on (.dvcignore).
    for package in ("src/l2g", "src/l2g/models", "src/l2g/sim"):
        (repo / package / "__pycache__").mkdir(exist_ok=True)
        (repo / package / "__pycache__" / "stray.cpython-311.pyc").write_bytes(b"\x00")
    r = subprocess.run([*dvc, "repro"], cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "Running stage" not in r.stdout

    check_report_from_committed_files(repo, study, dvc, env)


def _report_files(reports: Path) -> dict[str, bytes]:
    """The report's files: its tables, claims and metrics (the folder's own files), its
    figures (Figure 5.1 included: matplotlib's, no browser's pixels) and plots."""
    paths = [*reports.glob("*.*"), *(reports / "figures").iterdir(), *(reports / "plots").iterdir()]
    return {str(p.relative_to(reports)): p.read_bytes() for p in sorted(paths) if p.is_file()}


def check_report_from_committed_files(repo: Path, study: Study, dvc: list[str], env: dict) -> None:
    """A later session on a fresh machine holds git's files alone: no models/, no
    predictions' .npz, no DVC cache (the benchmark, which `dvc repro prepare` rebuilds bit
    for bit, stays).  The report stage runs there and gives the same report, byte for byte."""
    before = _report_files(study.reports)
    assert {"table_5_1.csv", "claims.csv", "metrics.json", "diagnostics.csv", "outcomes_by_object.csv",
            "figures/diagnostics.png", "figures/figure_5_1.png", "figures/figure_5_1_l2g_deco.html"} <= set(before)
    for path in (repo / "models", study.data_dir / "eval", repo / ".dvc" / "cache"):
        shutil.rmtree(path)
    r = subprocess.run([*dvc, "repro", "-s", "-f", "report"], cwd=repo, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "stage 08_report: done in" in r.stdout + r.stderr
    after = _report_files(study.reports)
    assert sorted(after) == sorted(before)
    assert [name for name in before if after[name] != before[name]] == []
