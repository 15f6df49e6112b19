"""The README is a reader's page: the answer first, numbers that match the committed
reports, links to the works it reproduces, nothing outside the repository; the tables of
docs/findings.md that copy a committed report are generated from it."""
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from l2g import readme

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FINDINGS = ROOT / "docs" / "findings.md"
#: The files of each benchmark's committed report that `python -m l2g.readme` reads.
REPORT_FILES = ("table_5_*.csv", "claims.csv", "tables.md", "eval/*_test.csv", "eval/timing.csv")


def test_the_answer_block_matches_the_committed_reports():
    assert readme.update(README, ROOT / "reports", check=True), \
        "README.md's answer block differs from reports/: run `python -m l2g.readme`"


def test_a_changed_report_makes_the_check_fail(tmp_path):
    """The check reads the numbers: one changed cell of Table 5.1 makes it fail."""
    lead = readme.lead_benchmark(ROOT / "reports")
    reports = tmp_path / "reports"
    (reports / lead).mkdir(parents=True)
    for name in ("table_5_1.csv", "claims.csv"):
        (reports / lead / name).write_text((ROOT / "reports" / lead / name).read_text())
    t51 = (reports / lead / "table_5_1.csv").read_text().splitlines()
    row = next(i for i, line in enumerate(t51) if line.startswith("simulation_success,") and ",ours," in line)
    cells = t51[row].split(",")
    cells[-4] = str(float(cells[-4]) + 0.1)                     # top10 up by 10 points
    t51[row] = ",".join(cells)
    (reports / lead / "table_5_1.csv").write_text("\n".join(t51) + "\n")
    copy = tmp_path / "README.md"
    copy.write_text(README.read_text())
    assert not readme.update(copy, reports, check=True)
    assert readme.update(copy, reports) is False and readme.update(copy, reports, check=True)


def _copy_of_the_reports(tmp_path) -> tuple[Path, Path]:
    """README.md, docs/findings.md and each committed benchmark's files that
    `python -m l2g.readme` reads (:data:`REPORT_FILES`) under tmp_path, brought up to date
    by it: (readme, reports)."""
    reports = tmp_path / "reports"
    for name in readme.benchmarks(ROOT / "reports"):
        for pattern in REPORT_FILES:
            for f in (ROOT / "reports" / name).glob(pattern):
                (reports / name / f.parent.relative_to(ROOT / "reports" / name)).mkdir(parents=True, exist_ok=True)
                shutil.copyfile(f, reports / name / f.relative_to(ROOT / "reports" / name))
    copy = tmp_path / "README.md"
    copy.write_text(README.read_text())
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "findings.md").write_text(FINDINGS.read_text())
    assert readme.main(["--readme", str(copy), "--reports", str(reports)]) == 0
    return copy, reports


def test_the_check_fails_when_the_reports_index_is_stale(tmp_path, capsys):
    """`python -m l2g.readme --check` exits 1 when reports/tables.md is not what the
    reports generate, the README's answer block being up to date (a line added, a number
    changed, the file missing), and writes nothing; a rewrite mends it."""
    copy, reports = _copy_of_the_reports(tmp_path)
    check = ["--check", "--readme", str(copy), "--reports", str(reports)]
    index = reports / "tables.md"
    text, readme_text = index.read_text(), copy.read_text()
    number = re.search(r"\| (\d+\.\d) ", text)
    for stale in (text + "\nAn old line.\n", text.replace(number.group(0), f"| {float(number.group(1)) + 1:.1f} ", 1),
                  None):
        if stale is None:
            index.unlink()
        else:
            index.write_text(stale)
        capsys.readouterr()
        assert readme.main(check) == 1, stale
        assert "tables.md" in capsys.readouterr().err
        assert (index.read_text() if index.is_file() else None) == stale       # --check writes nothing
        assert copy.read_text() == readme_text
    assert readme.main(check[1:]) == 0 and index.read_text() == text
    assert readme.main(check) == 0


def test_the_committed_reports_index_is_what_the_reports_generate():
    assert (ROOT / "reports" / "tables.md").read_text() == readme.index_page(ROOT / "reports"), \
        "reports/tables.md differs from reports/: run `python -m l2g.readme`"


def test_the_answer_comes_first_and_the_page_stays_short():
    """Table 5.1's headline and the verdicts end within the first 40 lines."""
    lines = README.read_text().splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines"
    assert lines.index(readme.END) < 40


def test_links_to_the_works_it_reproduces():
    text = README.read_text()
    for url in ("arxiv.org/abs/2203.05585", "arxiv.org/abs/2009.12606", "github.com/antoalli/L2G",
                "github.com/mrudorfer/GPNet-simulator", "github.com/mrudorfer/grasp-evaluator"):
        assert url in text, url
    assert (ROOT / "LICENSE").is_file() and (ROOT / "CITATION.cff").is_file()


def test_no_committed_text_points_outside_the_repository():
    files = subprocess.run(["git", "ls-files", "*.md", "*.py", "*.yaml", "*.cff", "*.ipynb", "*.sh", "*.txt"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    outside = re.compile(r"\.\./shared|/work/")
    offenders = [f for f in files if not f.startswith("tests/") and outside.search((ROOT / f).read_text())]
    assert offenders == []


def test_the_index_leads_with_the_thesis_benchmark_and_links_each_report(tmp_path):
    """reports/tables.md: the thesis' benchmark (gpnet) before the procedural one, whatever
    the folders' order; each section links its own full report."""
    lead = readme.lead_benchmark(ROOT / "reports")
    for name in ("procedural", "gpnet"):
        (tmp_path / name).mkdir()
        for f in ("table_5_1.csv", "claims.csv"):
            (tmp_path / name / f).write_text((ROOT / "reports" / lead / f).read_text())
    page = readme.index_page(tmp_path)
    assert page.index("## `gpnet`") < page.index("## `procedural`")
    assert "(gpnet/tables.md)" in page and "(procedural/tables.md)" in page
    assert readme.lead_benchmark(tmp_path) == "gpnet"
    (tmp_path / "gpnet" / "table_5_1.csv").unlink()
    assert readme.lead_benchmark(tmp_path) == "procedural" and "## `gpnet`" not in readme.index_page(tmp_path)


def test_the_index_sets_the_benchmarks_side_by_side_cell_by_cell(tmp_path):
    """Between the benchmarks: each run's headline cells and each claim's verdict, one
    column per benchmark, from that benchmark's own report (a changed cell shows only in
    its column); with a single benchmark there is no such section."""
    lead = ROOT / "reports" / readme.lead_benchmark(ROOT / "reports")
    for name in ("gpnet", "procedural"):
        (tmp_path / name).mkdir()
        for f in ("table_5_1.csv", "claims.csv"):
            (tmp_path / name / f).write_text((lead / f).read_text())
    t51 = pd.read_csv(tmp_path / "procedural" / "table_5_1.csv")
    hit = (t51["run"] == "L2G-DeCo") & (t51["metric"] == "simulation_success") & (t51["source"] == "ours")
    t51.loc[hit, "top10"] = 0.123
    t51.to_csv(tmp_path / "procedural" / "table_5_1.csv", index=False)
    claims = pd.read_csv(tmp_path / "procedural" / "claims.csv")
    speed = claims["claim"] == "speed"       # the verdict follows from the interval, not a column
    claims.loc[speed, ["estimate", "ci_low", "ci_high"]] = [5.0, 4.0, 6.0]
    claims.loc[speed, "verdict"] = "holds"   # a stale column is not what the page shows
    claims.to_csv(tmp_path / "procedural" / "claims.csv", index=False)
    section = readme.index_page(tmp_path).split("## Between the benchmarks")[1]
    ours = pd.read_csv(lead / "table_5_1.csv").query("source == 'ours' and run == 'L2G-DeCo' and "
                                                     "metric == 'simulation_success'")["top10"].iloc[0]
    assert f"| L2G-DeCo, simulation success, 10 % | {100 * ours:.1f} | 12.3 |" in section
    from l2g.claims import claims_from_table
    speed = next(c for c in claims_from_table(pd.read_csv(lead / "claims.csv")) if c.key == "speed")
    assert f"| {speed.text} | {speed.verdict} | does not hold |" in section
    (tmp_path / "procedural" / "table_5_1.csv").unlink()
    assert "Between the benchmarks" not in readme.index_page(tmp_path)


def test_the_ablations_baseline_row_matches_the_committed_procedural_metrics():
    """The README's ablation table: its baseline row ("main") must be the committed
    procedural run's headline metrics and params, column by column."""
    text = README.read_text()
    block = text[text.index("<!-- ablation:"):]
    rows = [[cell.strip() for cell in line.strip().strip("|").split("|")]
            for line in block.splitlines()[1:] if line.startswith("|")]
    header, main = rows[0][1:], next(row[1:] for row in rows if row[0] == "main")
    assert len(header) == len(main) >= 5
    metrics = json.loads((ROOT / "reports" / "procedural" / "metrics.json").read_text())
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    for column, shown in zip(header, main):
        value = metrics if column.split(".")[0] in metrics else params
        for key in column.split("."):
            value = value[key]
        if isinstance(value, str):
            assert shown == value, column
        else:
            assert float(shown) == pytest.approx(value), column


def test_the_answer_shows_the_claims_mean_each_seed_and_the_empty_share(tmp_path):
    """A report of two seeds, seed 1 leaving one view without a grasp: the answer's cell is
    the mean of the seeds' values (the claims' run mean, so that the verdicts' estimate is
    the difference of two cells; mutation: the seeds' views pooled per object show 35.6,
    not 33.3), each seed's value after it, and the share of test views left without a
    grasp beside every row; the index's side-by-side rows show them too."""
    import numpy as np

    from l2g import claims as C
    from l2g import report as R
    from l2g.metrics import METRICS, PERCENT_COLUMNS

    def per_view(level, seed, holed=False):
        rows = pd.DataFrame([{"shape": s, "view": v, "metric": m, "seed": seed,
                              **dict.fromkeys(PERCENT_COLUMNS, level + 0.1 * i + (0.2 if v and holed else 0.0))}
                             for i, s in enumerate("abc") for v in (0, 1) for m in METRICS])
        if holed:
            rows.loc[(rows["shape"] == "a") & (rows["view"] == 1), PERCENT_COLUMNS] = np.nan
        return rows

    l2g = pd.concat([per_view(0.4, 0), per_view(0.0, 1, holed=True)], ignore_index=True)
    gpnet = pd.concat([per_view(0.2, 0), per_view(0.2, 1)], ignore_index=True)
    names = {"gpnet_pointnet2": "GPNet-PointNet++", "l2g_deco": "L2G-DeCo"}
    thesis = R.thesis_by_name(R.load_thesis())["5.1"]
    reports = tmp_path / "reports" / "gpnet"
    reports.mkdir(parents=True)
    R.results_table({"gpnet_pointnet2": gpnet, "l2g_deco": l2g}, names, thesis).to_csv(
        reports / "table_5_1.csv", index=False)
    claim = C.outperforms("table_5_1", "L2G-DeCo outperforms GPNet", "every", ("L2G-DeCo", l2g),
                          {"GPNet-PointNet++": gpnet}, 0, n_boot=200)
    C.claims_table([claim]).to_csv(reports / "claims.csv", index=False)
    block = readme.answer_block(reports)
    seed0, seed1 = 0.5, np.mean([0.0, 0.2, 0.3])                 # object a: view 0 only
    mean = C.run_mean(C.per_object(l2g, "simulation_success", "top10"))
    pooled = l2g[l2g["metric"] == "simulation_success"].groupby("shape")["top10"].mean().mean()
    assert mean == pytest.approx((seed0 + seed1) / 2) and abs(mean - pooled) > 0.02
    assert "ours (thesis) [seed 0 / 1]" in block and "| test views without a grasp (%) |" in block
    assert f"| L2G-DeCo | {100 * mean:.1f} (91.0) [{100 * seed0:.1f} / {100 * seed1:.1f}] |" in block
    assert block.splitlines()[4].endswith(f"| {100 / 12:.1f} [0.0 / {100 / 6:.1f}] |")     # L2G-DeCo's row
    assert "| GPNet-PointNet++ | 30.0 (90.0) [30.0 / 30.0] |" in block
    quantity = next(q for q in claim.quantities if q.label.endswith("simulation success, top 10 %"))
    assert quantity.estimate == pytest.approx(mean - 0.3)
    shutil.copytree(reports, tmp_path / "reports" / "procedural")
    section = readme.index_page(tmp_path / "reports").split("## Between the benchmarks")[1]
    assert "each seed's in brackets" in section
    cells = f"{100 * mean:.1f} [{100 * seed0:.1f} / {100 * seed1:.1f}]"
    assert f"| L2G-DeCo, simulation success, 10 % | {cells} |" in section
    assert f"| L2G-DeCo, test views without a grasp (%) | {100 / 12:.1f} [0.0 / {100 / 6:.1f}] |" in section


def test_the_findings_tables_match_the_committed_reports(capsys):
    """`python -m l2g.readme --check` on the repository passes with docs/findings.md's
    generated tables (found beside the README by default), each of them present once."""
    assert readme.main(["--check", "--readme", str(README), "--reports", str(ROOT / "reports")]) == 0, \
        capsys.readouterr().err
    text = FINDINGS.read_text()
    for name in readme.FINDINGS_TABLES:
        begin, end = readme.table_markers(name)
        assert text.count(begin) == text.count(end) == 1, name


def test_the_findings_table_5_1_is_the_committed_reports():
    """GPNet's Table 5.1 in findings: each run's row holds the report's own cells (Table
    5.1's runs, Table 5.4's variant), ours and then the thesis' in parentheses."""
    block = _block(FINDINGS.read_text(), "gpnet-table-5.1")
    t = pd.concat([pd.read_csv(ROOT / "reports" / "gpnet" / f) for f in ("table_5_1.csv", "table_5_4.csv")])
    for run, g in t.groupby("run"):
        row = next(line for line in block.splitlines() if line.startswith(f"| {run} |"))
        for metric, m in g.groupby("metric"):
            ours, thesis = (" / ".join(f"{100 * v:.1f}" for v in m.loc[m["source"] == source, readme.TOPS].iloc[0])
                            for source in ("ours", "thesis"))
            assert f" {ours} ({thesis}) |" in row, (run, metric)


def _block(text: str, name: str) -> str:
    """What findings.md holds between table ``name``'s markers."""
    begin, end = readme.table_markers(name)
    return text.split(begin, 1)[1].split(end, 1)[0]


def _prose(text: str) -> str:
    """findings.md without its generated tables."""
    return re.sub(r"<!-- table (\S+):.*?<!-- /table \1 -->", "", text, flags=re.S)


def _set(csv: Path, where: dict, column, value) -> None:
    """A report file with ``column`` set to ``value`` on the rows that match ``where``."""
    t = pd.read_csv(csv)
    hit = np.logical_and.reduce([t[k] == v for k, v in where.items()])
    assert hit.any(), where
    t.loc[hit, column] = value
    t.to_csv(csv, index=False)


@pytest.mark.parametrize("source, where, column, value, tables, shown", [
    ("gpnet/table_5_4.csv", {"run_id": "l2g_deco_variant", "metric": "simulation_success", "source": "ours"},
     "top10", 0.123, ["gpnet-table-5.1"], "| L2G-DeCo, classifier variant | 12.3 / "),
    ("gpnet/eval/l2g_deco_seed1_test.csv", {"metric": "simulation_success"}, "top10", 1.0, ["gpnet-seeds"],
     " | 100.0 / "),
    ("gpnet/eval/gpnet_pointnet2_seed2_test.csv", {"metric": "simulation_success"}, "top100", np.nan,
     ["gpnet-seeds"], "| 0 / 0 / 150 |"),
    ("procedural/claims.csv", {"claim": "speed"}, ["estimate", "ci_low", "ci_high"], [5.0, 4.0, 6.0],
     ["claims", "table-5.3"], "| does not hold, 5.0x [4.0, 6.0] |"),
    ("gpnet/eval/timing.csv", {"method": "GPNet"}, "proposals_mean", 12345, ["table-5.3"], "| 12,345 |"),
    ("procedural/table_5_1.csv", {"run_id": "gpnet_deco", "metric": "simulation_success", "source": "ours"},
     "top10", 0.5, ["procedural-table-5.1"], "| GPNet-DeCo | 50.0 / "),
])
def test_a_changed_report_stales_its_findings_table_and_a_rewrite_shows_it(tmp_path, capsys, source, where, column,
                                                                           value, tables, shown):
    """One changed value in a copy of a committed report file: `--check` exits 1 naming
    exactly the findings tables that show it, and writes nothing; `python -m l2g.readme`
    rewrites those tables with the new value (the prose around them untouched), after
    which the check passes."""
    copy, reports = _copy_of_the_reports(tmp_path)
    findings = tmp_path / "docs" / "findings.md"
    before = findings.read_text()
    assert shown not in _block(before, tables[0])
    _set(reports / source, where, column, value)
    check = ["--check", "--readme", str(copy), "--reports", str(reports)]
    capsys.readouterr()
    assert readme.main(check) == 1
    err = capsys.readouterr().err
    assert set(re.findall(rf"{re.escape(str(findings))}'s table (\S+?)[; ]", err)) == set(tables), err
    assert findings.read_text() == before                                  # --check writes nothing
    assert readme.main(check[1:]) == 0
    after = findings.read_text()
    assert shown in _block(after, tables[0]) and _prose(after) == _prose(before)
    assert [n for n in readme.FINDINGS_TABLES if _block(after, n) != _block(before, n)] == tables
    assert readme.main(check) == 0


@pytest.mark.parametrize("damage, says", [
    (lambda text, begin, end: text.replace(end, "", 1), "table claims: marker {end!r} missing"),
    (lambda text, begin, end: text.replace(begin, "", 1), "table claims: marker {begin!r} missing"),
    (lambda text, begin, end: text.replace(end, f"{end}\n\n{end}"), "table claims: marker {end!r} found 2 times"),
    (lambda text, begin, end: text + f"\n{begin}\n", "table claims: marker {begin!r} found 2 times"),
    (lambda text, begin, end: text.replace(begin, "@@").replace(end, begin).replace("@@", end),
     "table claims: marker {end!r} before {begin!r}"),
    (lambda text, begin, end: text.replace("table claims", "table claim"), "unknown table claim "),
])
def test_a_findings_table_without_its_markers_is_a_one_line_error(tmp_path, capsys, damage, says):
    """A generated table whose opening or closing marker is missing, repeated or out of
    order, or a marker of no known table: `python -m l2g.readme` (with or without
    `--check`) exits 2 with one line naming the file and the table, and writes nothing."""
    copy, reports = _copy_of_the_reports(tmp_path)
    findings = tmp_path / "docs" / "findings.md"
    begin, end = readme.table_markers("claims")
    damaged = damage(findings.read_text(), begin, end)
    findings.write_text(damaged)
    (reports / "gpnet" / "eval" / "timing.csv").write_text(
        (reports / "gpnet" / "eval" / "timing.csv").read_text().replace("32405", "12345"))   # a stale table too
    readme_text, index_text = copy.read_text(), (reports / "tables.md").read_text()
    for args in (["--check"], []):
        capsys.readouterr()
        assert readme.main([*args, "--readme", str(copy), "--reports", str(reports)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(findings) in err and says.format(begin=begin, end=end) in err, err
        assert findings.read_text() == damaged and copy.read_text() == readme_text
        assert (reports / "tables.md").read_text() == index_text


@pytest.mark.parametrize("scale,reported,seeds,label", [
    ("default", "", [0, 1, 2], "1x, 3 seeds"),
    ("default", "variants/x8/", [0], "8x, seed 0"),
    ("long", "variants/x3/", [0, 1], "10x x3, 2 seeds"),
])
def test_a_reports_budget_and_seeds_reach_the_claims_overview(tmp_path, scale, reported, seeds, label):
    """The report's notes name its scale, the budget of the points it presents and its seeds;
    the findings' claims table labels each benchmark's column with them (a report of the
    8x points is never shown as the 1x study's)."""
    from dataclasses import replace

    from l2g.config import load_params
    from l2g.report.markdown import notes_markdown
    params = load_params(ROOT / "params.yaml")
    params = replace(params, scale=scale, seeds=seeds, curve=replace(params.curve, reported=reported))
    notes = notes_markdown(params, {"l2g_deco": "L2G-DeCo"})
    assert (f"*x{reported[10:-1]}*: the learning curve's points" in notes) == bool(reported)
    bench = tmp_path / "gpnet"
    bench.mkdir()
    (bench / "tables.md").write_text(f"# Results\n\n{notes}")
    assert readme._scale_and_seeds(bench) == label
