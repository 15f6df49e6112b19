"""The report: the thesis' numbers, tables in the thesis' shape, claims, metrics.json."""
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from l2g import claims as C
from l2g import report as R
from l2g.config import load_params
from l2g.metrics import METRICS
from l2g.metrics import COUNT_COLUMNS as COUNTS
from l2g.metrics import PERCENT_COLUMNS as TOPS
from l2g.study import Study

COUNT_COLUMNS, PERCENT_COLUMNS = list(COUNTS), list(TOPS)

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("L2G_SHARED", ROOT.parent / "shared")) / "published" / "thesis_tables.csv"


@pytest.mark.skipif(not SHARED.is_file(), reason=f"{SHARED} not available")
def test_project_copy_equals_the_published_numbers():
    assert R.THESIS_CSV.read_bytes() == SHARED.read_bytes()


def test_every_thesis_cell_is_filled():
    thesis = R.thesis_by_name(R.load_thesis())
    params = load_params(ROOT / "params.yaml")
    runs = R.study_runs(params)
    for table, ids in (("5.1", runs.table_5_1), ("5.2", runs.headline), ("5.4", [runs.base, *runs.variants])):
        df = R.results_table({r: _per_view(0.5) for r in ids}, runs.names, thesis[table])
        assert not df[df["source"] == "thesis"][PERCENT_COLUMNS].isna().any().any(), table
    # Spot checks against the thesis: L2G-DeCo simulation success, top 10 %; Table 5.2's GPNet.
    assert thesis["5.1"][("L2G-DeCo", "simulation_success")][0] == pytest.approx(0.9095)
    assert thesis["5.2"][("GPNet-PointNet++", "simulation_success")][0] == pytest.approx(0.5044)
    assert thesis["5.4"][("L2G-DeCo, classifier variant", "simulation_success")][0] == pytest.approx(0.9231)


def test_a_run_the_thesis_has_no_row_for_gets_a_blank_thesis_row():
    thesis = R.thesis_by_name(R.load_thesis())
    df = R.results_table({"l2g_pointnet2": _per_view(0.5)}, {"l2g_pointnet2": "L2G-PointNet++"}, thesis["5.1"])
    assert df[df["source"] == "thesis"][PERCENT_COLUMNS].isna().all().all()


def test_bad_thesis_file_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="missing"):
        R.load_thesis(tmp_path / "none.csv")


def test_shaped_markdown_one_table_per_metric():
    """A run's row: its share of views without a grasp, ours, the thesis', the difference;
    each seed's row (several seeds) under it, ours only."""
    rows = []
    for m in METRICS:
        for run, v in (("GPNet-DeCo", 0.5), ("L2G-DeCo", 0.8)):
            rows.append({"metric": m, "run": run, "run_id": run.lower(), "source": "ours", "seed": None,
                         **dict.fromkeys(PERCENT_COLUMNS, v), "empty_rate": 0.1 if run == "L2G-DeCo" else 0.0})
            if run == "L2G-DeCo":
                rows += [{"metric": m, "run": run, "run_id": "l2g-deco", "source": "seed", "seed": k,
                          **dict.fromkeys(PERCENT_COLUMNS, v + d), "empty_rate": e}
                         for k, d, e in ((0, -0.1, 0.05), (1, 0.1, 0.15))]
            rows.append({"metric": m, "run": run, "run_id": run.lower(), "source": "thesis", "seed": None,
                         **dict.fromkeys(PERCENT_COLUMNS, 0.7534), "empty_rate": np.nan})
    md = R.shaped_markdown(pd.DataFrame(rows), "T")
    tables = [t for t in md.split("**")[1::2] if t in R.METRIC_NAMES.values()]
    assert tables == list(R.METRIC_NAMES.values())
    assert ("| L2G-DeCo | 10.0 | 80.0 | 80.0 | 80.0 | 80.0 | 75.3 | 75.3 | 75.3 | 75.3 | +4.7 | +4.7 | +4.7 | +4.7 |"
            in md)
    assert "| L2G-DeCo, seed 0 | 5.0 | 70.0 | 70.0 | 70.0 | 70.0 |  |  |" in md
    assert "| L2G-DeCo, seed 1 | 15.0 | 90.0 |" in md
    assert "| GPNet-DeCo | 0.0 | 50.0 |" in md and "-25.3" in md and "GPNet-DeCo, seed" not in md
    assert md.count("| run | views without a grasp (%) | ours, top 10 % | ours, top 30 % |") == 3


# --------------------------------------------------------------------------- the report stage
SHAPES = [f"obj_{i}" for i in range(6)]


def _per_view(level: float, empty_view: bool = False, counts: bool = False) -> pd.DataFrame:
    rows = []
    for i, s in enumerate(SHAPES):
        for v in range(2):
            empty = empty_view and i == 0 and v == 0
            for m in METRICS:
                val = np.nan if empty else level + 0.02 * i
                row = {"shape": s, "view": v, "metric": m, **dict.fromkeys(PERCENT_COLUMNS, val)}
                if counts:
                    row = {"shape": s, "view": v, "protocol": "headline", "n_grasps": 0 if empty else 10,
                           "metric": m, **dict.fromkeys(PERCENT_COLUMNS, 0.0 if empty else val),
                           **dict.fromkeys(COUNT_COLUMNS, 0.0 if empty else val)}
                rows.append(row)
    return pd.DataFrame(rows)


LEVELS = {"gpnet_pointnet2": 0.3, "gpnet_deco": 0.35, "l2g_deco": 0.7, "l2g_deco_variant": 0.72,
          "l2g_pointnet2": 0.5}
SHIFT_DROP = 0.2      # the shift objects score this much lower than the test objects


STUDY = Study("procedural")   # relative to the test's working directory (tmp_path)


def _write_evaluations(study: Study, runs, seed: int = 0, offset: float = 0.0) -> None:
    ev = study.eval_dir
    ev.mkdir(parents=True, exist_ok=True)
    for run in runs:
        level, gp = LEVELS[run] + offset, run.startswith("gpnet")
        _per_view(level, empty_view=gp).to_csv(study.evaluation_csv(run, seed, "test"), index=False)
        _per_view(level - SHIFT_DROP, empty_view=gp).to_csv(study.evaluation_csv(run, seed, "shift"), index=False)
        v = _per_view(level, empty_view=gp, counts=True)
        sym = v.assign(protocol="symmetric_rotation")
        nms = v.assign(protocol="without_nms_top100" if gp else "with_gpnet_nms")
        extra = [] if gp else [v.assign(protocol="midpoint_vs_pose")]
        pd.concat([v, sym, nms, *extra]).to_csv(study.evaluation_csv(run, seed, "test", "protocols"), index=False)
        history = study.training_csv("gpnet" if gp else "l2g", run, seed)
        history.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame({"epoch": range(1, 21), "seconds": 3.0, "train_total": np.linspace(2.0, 1.0, 20)}).to_csv(
            history, index=False)
    pd.DataFrame([{"method": "GPNet", "run": "gpnet_pointnet2", "min_s": 0.5, "max_s": 1.5, "mean_s": 1.0,
                   "machine": "test"}, {"method": "L2G", "run": "l2g_deco", "min_s": 0.01, "max_s": 0.03,
                                        "mean_s": 0.02, "machine": "test"}]).to_csv(study.timing, index=False)
    pd.DataFrame([{"method": m, "run": r, "shape": s, "seconds": t * (1 + 0.1 * i)}
                  for m, r, t in (("GPNet", "gpnet_pointnet2", 1.0), ("L2G", "l2g_deco", 0.02))
                  for i, s in enumerate(SHAPES)]).to_csv(study.timing_per_object, index=False)


@pytest.fixture()
def evaluated(tmp_path, monkeypatch):
    """Synthetic evaluation outputs: L2G clearly better than GPNet, GPNet has one empty view."""
    monkeypatch.chdir(tmp_path)
    _write_evaluations(STUDY, LEVELS)
    return tmp_path, LEVELS


def _params(tmp_path, curve: dict | None = None, **train):
    """The smoke params with other `train.*` lists (e.g. l2g_runs=[...]) and `curve.*` ones."""
    text = (ROOT / "params.yaml").read_text()
    for group, lists in (("train", train), ("curve", curve or {})):
        for key, runs in lists.items():
            at = text.index(f"\n{group}:")       # within its own group: curve: lists runs too
            text = text[:at] + text[at:].replace(f"  {key}: [", f"  {key}: [{', '.join(runs)}]  # was: [", 1)
    path = tmp_path / "params_test.yaml"
    path.write_text(text)
    return load_params(path, "smoke")


def test_build_report(evaluated):
    tmp_path, levels = evaluated
    params = load_params(ROOT / "params.yaml", "smoke")
    out = R.build_report(params, STUDY, out_dir=tmp_path / "reports")
    rep = tmp_path / "reports"
    # The tables keep their columns, and ours rows are the per-view CSVs' averages.
    t51 = pd.read_csv(rep / "table_5_1.csv")
    columns = ["metric", "run", "run_id", "source", "seed", *PERCENT_COLUMNS, "empty_rate"]
    assert list(t51.columns) == columns and list(pd.read_csv(rep / "table_5_4.csv").columns) == columns
    assert set(t51["source"]) == {"ours", "thesis"} and t51["seed"].isna().all()     # one seed: no seed rows
    assert list(pd.read_csv(rep / "table_5_3.csv").columns) == ["method", "run", "source", "min_s", "max_s",
                                                                "mean_s", "machine"]
    l2g = t51[(t51["run"] == "L2G-DeCo") & (t51["source"] == "ours")]
    assert l2g["top10"].to_numpy() == pytest.approx([levels["l2g_deco"] + 0.05] * 3)
    assert set(t51["run_id"]) == {"gpnet_pointnet2", "gpnet_deco", "l2g_deco"}    # the variant is Table 5.4's
    for t in ("table_5_1", "table_5_2", "table_5_4"):
        df = pd.read_csv(rep / f"{t}.csv")
        assert not df[df["source"] == "thesis"][PERCENT_COLUMNS].isna().any().any()
    # GPNet's empty view is left out (headline) and counted in the empty-view table.
    gp = t51[(t51["run"] == "GPNet-PointNet++") & (t51["source"] == "ours")]
    assert gp["top10"].to_numpy() == pytest.approx([0.35] * 3)
    proto = pd.read_csv(rep / "protocols.csv")
    zero = proto[(proto["run"] == "GPNet-PointNet++") & (proto["protocol"] == "empty views = 0")]
    assert zero["top10"].to_numpy() == pytest.approx([(0.15 + sum(0.3 + 0.02 * i for i in range(1, 6))) / 6] * 3)
    assert set(proto[proto["run"] == "L2G-DeCo"]["protocol"]) >= {"original L2G: contact midpoints vs poses"}
    assert "original L2G: contact midpoints vs poses" not in set(proto[proto["run"] == "GPNet-PointNet++"]["protocol"])
    empty = pd.read_csv(rep / "empty_views.csv").set_index(["run", "split"])
    assert empty.loc[("GPNet-PointNet++", "test"), "empty_views"] == 1
    assert empty.loc[("L2G-DeCo", "test"), "empty_views"] == 0
    # Claims: L2G better everywhere; speed 50x; variant only 2 pp better with no spread -> holds.
    verdicts = {c.key: c.verdict for c in out["claims"]}
    assert verdicts["table_5_1"] == "holds" and verdicts["table_5_2"] == "holds"
    assert verdicts["speed"] == "holds" and verdicts["table_5_4"] == "holds"
    assert verdicts["stability"] == "inconclusive"        # synthetic: no drop from top 10 % to 100 %
    md = (rep / "tables.md").read_text()
    assert "## Claims" in md and "Decision rule" in md and "nan" not in md.lower()
    assert "## Verdicts" in md and md.index("## Verdicts") < md.index("### Table 5.1")
    assert "seed 0 alone" not in md                           # one seed: no first-seed column
    stability = next(line for line in md.splitlines() if line.startswith("| L2G-DeCo's simulation success stays"))
    assert stability.endswith("| never (an estimate on its threshold) |")      # no drop: estimate 0
    assert md.count("**rule-based success**") >= 3
    assert "top10" not in md.replace("`", "") and "k10" not in md      # columns read "top 10 %", "first 10"
    metrics = json.loads((rep / "metrics.json").read_text())
    assert metrics["claims"]["table_5_1"] == "holds" and metrics["claims"]["stability"] == "inconclusive"
    assert metrics["l2g_deco"] == {"sim10": 75.0, "sim100": 75.0, "cov10": 75.0, "cov100": 75.0}
    assert metrics["speedup"] == 50.0
    numbers = [v for run in metrics.values() if isinstance(run, dict) for v in run.values()
               if isinstance(v, (int, float))]
    assert len(numbers) + 1 <= 25                          # a headline set, not the full tables


def test_table_5_2_reads_the_shift_objects_and_the_thesis_shift_numbers(evaluated):
    """Table 5.2's ours rows are the shift CSVs' averages (SHIFT_DROP below the test
    objects'), its thesis rows Table 5.2's, not 5.1's."""
    tmp_path, levels = evaluated
    R.build_report(load_params(ROOT / "params.yaml", "smoke"), STUDY, out_dir=tmp_path / "reports")
    t52 = pd.read_csv(tmp_path / "reports" / "table_5_2.csv")
    l2g = t52[(t52["run_id"] == "l2g_deco") & (t52["metric"] == "simulation_success")].set_index("source")
    assert l2g.loc["ours", "top10"] == pytest.approx(levels["l2g_deco"] - SHIFT_DROP + 0.05)
    assert l2g.loc["thesis", "top10"] == pytest.approx(0.4464)           # Table 5.2's L2G-DeCo
    gp = t52[(t52["run_id"] == "gpnet_pointnet2") & (t52["metric"] == "coverage")].set_index("source")
    assert gp.loc["thesis", "top100"] == pytest.approx(0.2552)           # Table 5.2's GPNet (5.1: 0.307)


def test_count_fair_leaves_empty_views_out(evaluated):
    """GPNet-PointNet++'s one empty view (obj_0, view 0) is left out of the first-k
    averages, as in the headline: obj_0 keeps its view 1 (0.3), not (0 + 0.3) / 2."""
    tmp_path, _ = evaluated
    R.build_report(load_params(ROOT / "params.yaml", "smoke"), STUDY, out_dir=tmp_path / "reports")
    fair = pd.read_csv(tmp_path / "reports" / "count_fair.csv")
    row = fair[(fair["run"] == "GPNet-PointNet++") & (fair["protocol"] == "as evaluated")
               & (fair["metric"] == "simulation_success")].iloc[0]
    assert row["k1"] == pytest.approx(np.mean([0.3 + 0.02 * i for i in range(6)]))
    assert row["grasps_per_view"] == pytest.approx(10 * 11 / 12)


def test_an_added_run_reaches_every_table_and_metric_and_a_removed_one_leaves_nothing(evaluated):
    tmp_path, _ = evaluated
    added = _params(tmp_path, l2g_runs=["l2g_deco", "l2g_deco_variant", "l2g_pointnet2"])
    rep = tmp_path / "reports"
    R.build_report(added, STUDY, out_dir=rep)
    assert "L2G-PointNet++" in (rep / "tables.md").read_text()
    assert "l2g_pointnet2" in set(pd.read_csv(rep / "table_5_1.csv")["run_id"])
    assert "L2G-PointNet++" in set(pd.read_csv(rep / "count_fair.csv")["run"])
    assert json.loads((rep / "metrics.json").read_text())["l2g_pointnet2"]["sim10"] == pytest.approx(55.0)
    removed = _params(tmp_path, l2g_runs=["l2g_deco"], gpnet_runs=["gpnet_pointnet2"])
    R.build_report(removed, STUDY, out_dir=rep)
    md = (rep / "tables.md").read_text()
    metrics = json.loads((rep / "metrics.json").read_text())
    for gone in ("L2G-PointNet++", "GPNet-DeCo", "L2G-DeCo, classifier variant"):
        assert gone not in md, gone
    assert set(metrics) == {"gpnet_pointnet2", "l2g_deco", "speedup", "claims"}
    assert "table_5_4" not in metrics["claims"] and not (rep / "table_5_4.csv").exists()


def test_several_seeds_are_read_together(evaluated):
    """With seeds [0, 1] every table cell pools both seeds' views (mutation: reading the
    first seed only, or the last, would give the one-seed level)."""
    tmp_path, levels = evaluated
    _write_evaluations(STUDY, LEVELS, seed=1, offset=0.1)
    path = tmp_path / "params_seeds.yaml"
    path.write_text((ROOT / "params.yaml").read_text().replace("\nseeds: [0]\n", "\nseeds: [0, 1]\n", 1))
    params = load_params(path, "smoke")
    assert params.seeds == [0, 1]
    R.build_report(params, STUDY, out_dir=tmp_path / "two")
    t51 = pd.read_csv(tmp_path / "two" / "table_5_1.csv")
    l2g = t51[(t51["run_id"] == "l2g_deco") & (t51["source"] == "ours")]
    assert l2g["top10"].to_numpy() == pytest.approx([levels["l2g_deco"] + 0.05 + 0.05] * 3)
    md = (tmp_path / "two" / "tables.md").read_text()
    assert "seeds 0, 1" in md and "| seed 0 alone |" in md
    # the first seed's verdicts travel in claims.csv, so the README's answer shows them too
    claims = pd.read_csv(tmp_path / "two" / "claims.csv")
    assert set(claims["first_seed"]) == {0} and claims["first_seed_verdict"].notna().all()
    from l2g.readme import answer_block
    assert "| seed 0 alone |" in answer_block(tmp_path / "two")


def _two_seeds_one_empty_view(tmp_path):
    """Seeds 0 and 1 of every run; L2G-DeCo's seed 1 scores its views apart (view 1 0.2
    higher) and leaves obj_0's view 0 without a grasp: pooling the seeds' views of obj_0
    (two of seed 0, one of seed 1) gives another mean than the mean of the seeds' means.
    Returns (params, the report, L2G-DeCo's per-view rows of both seeds)."""
    _write_evaluations(STUDY, LEVELS, seed=1, offset=0.1)
    one = _per_view(LEVELS["l2g_deco"] + 0.1)
    one.loc[one["view"] == 1, PERCENT_COLUMNS] += 0.2
    one.loc[(one["shape"] == "obj_0") & (one["view"] == 0), PERCENT_COLUMNS] = np.nan
    one.to_csv(STUDY.evaluation_csv("l2g_deco", 1, "test"), index=False)
    path = tmp_path / "params_seeds.yaml"
    path.write_text((ROOT / "params.yaml").read_text().replace("\nseeds: [0]\n", "\nseeds: [0, 1]\n", 1))
    params = load_params(path, "smoke")
    report = R.build_report(params, STUDY, out_dir=tmp_path / "two")
    both = pd.concat([pd.read_csv(STUDY.evaluation_csv("l2g_deco", k, "test")).assign(seed=k) for k in (0, 1)])
    return params, report, both


def test_a_table_cell_is_the_mean_of_its_seeds_as_the_claims_take_it(evaluated):
    """Two seeds, one of them with an empty view: Table 5.1's cell of L2G-DeCo is the mean of
    its seeds' single-seed values, the claims' run mean, so that the claim's point estimate
    is the difference of the two cells (mutation: pooling the seeds' views per object, the
    old tables' average, gives 0.850 here, not 0.858)."""
    tmp_path, levels = evaluated
    _, _, both = _two_seeds_one_empty_view(tmp_path)
    t51 = pd.read_csv(tmp_path / "two" / "table_5_1.csv")
    cell = lambda run, m, c, source="ours", seed=None: t51[  # noqa: E731
        (t51["run_id"] == run) & (t51["metric"] == m) & (t51["source"] == source)
        & (t51["seed"].isna() if seed is None else t51["seed"] == seed)][c].item()
    seed0 = levels["l2g_deco"] + 0.05                                 # 0.75 on every view
    seed1 = np.mean([np.mean([0.8 + 0.02 * i, 1.0 + 0.02 * i]) if i else 1.0 for i in range(6)])
    pooled = np.mean([np.mean([0.7, 0.7, 1.0]) if not i else 0.75 + 0.02 * i + 0.05 for i in range(6)])
    assert cell("l2g_deco", "simulation_success", "top10") == pytest.approx((seed0 + seed1) / 2)
    assert abs((seed0 + seed1) / 2 - pooled) > 0.005                  # the fixture tells the two apart
    assert cell("l2g_deco", "simulation_success", "top10", "seed", 0) == pytest.approx(seed0)
    assert cell("l2g_deco", "simulation_success", "top10", "seed", 1) == pytest.approx(seed1)
    for m in METRICS:
        for c in PERCENT_COLUMNS:
            assert cell("l2g_deco", m, c) == pytest.approx(C.run_mean(C.per_object(both, m, c))), (m, c)
    claims = pd.read_csv(tmp_path / "two" / "claims.csv").query("claim == 'table_5_1'").set_index("quantity")
    for m, c in (("simulation_success", "top10"), ("coverage", "top100")):
        label = f"L2G-DeCo - GPNet-PointNet++, {m.replace('_', ' ')}, top {c[3:]} %"
        assert claims.loc[label, "estimate"] == pytest.approx(cell("l2g_deco", m, c) - cell("gpnet_pointnet2", m, c))
    # the share of views without a grasp: 1 of seed 1's 12, none of seed 0's
    assert cell("l2g_deco", "simulation_success", "empty_rate", "seed", 1) == pytest.approx(1 / 12)
    assert cell("l2g_deco", "simulation_success", "empty_rate") == pytest.approx(1 / 24)
    empty = pd.read_csv(tmp_path / "two" / "empty_views.csv")
    l2g = empty[(empty["run"] == "L2G-DeCo") & (empty["split"] == "test")].set_index("seed", drop=False)
    assert l2g["empty_views"].tolist() == [1, 0, 1] and l2g["empty_rate"].iloc[0] == pytest.approx(1 / 24)


def test_tables_md_shows_each_seed_and_the_empty_share_beside_every_rate(evaluated):
    """With two seeds every results, count-fair and protocol row of tables.md has its
    seeds' rows under it and the share of views without a grasp beside it; the notes say
    how a cell averages the seeds."""
    tmp_path, _ = evaluated
    _two_seeds_one_empty_view(tmp_path)
    md = (tmp_path / "two" / "tables.md").read_text()
    assert "the mean of its seeds' values" in md and "pooled" not in md
    seed1 = np.mean([np.mean([0.8 + 0.02 * i, 1.0 + 0.02 * i]) if i else 1.0 for i in range(6)])
    mean, s0, s1 = (f"{100 * v:.1f}" for v in ((0.75 + seed1) / 2, 0.75, seed1))
    # Table 5.1, simulation success: the run's row, then each seed's, each with its empty share
    assert f"| L2G-DeCo | 4.2 | {mean} |" in md
    assert f"| L2G-DeCo, seed 0 | 0.0 | {s0} |" in md and f"| L2G-DeCo, seed 1 | 8.3 | {s1} |" in md
    assert md.count("| run | views without a grasp (%) | ours, top 10 % |") == 3 * 3        # Tables 5.1, 5.2, 5.4
    for section in ("### First k grasps", "### Evaluation protocol"):
        part = md[md.index(section):].split("\n### ")[0]
        assert "views without a grasp (%)" in part and "| L2G-DeCo, seed 1 |" in part, section
    table_lines = [line for line in md[md.index("### Table 5.1"):md.index("### Views without")].splitlines()
                   if line.startswith("| ") and not line.startswith("| run ") and not line.startswith("| method")
                   and "GPNet |" not in line and "L2G |" not in line]
    for line in table_lines:      # every row: a run's or a seed's; the seeds of every run listed
        label = line.split(" | ")[0][2:]
        assert label.endswith((", seed 0", ", seed 1")) or (
            f"| {label}, seed 0 |" in md and f"| {label}, seed 1 |" in md), line
    empty_section = md[md.index("### Views without a grasp"):]
    assert "| L2G-DeCo, seed 1 | test | 12 | 1 | 8.3 |" in empty_section


def test_the_headline_runs_must_be_listed(evaluated):
    tmp_path, _ = evaluated
    with pytest.raises(ValueError, match="train.gpnet_runs must list 'gpnet_pointnet2'"):
        R.study_runs(_params(tmp_path, gpnet_runs=["gpnet_deco"], curve={"gpnet_runs": []}))


def test_report_figures_one_per_table_and_per_run(evaluated):
    """The figures of a report: Tables 5.1-5.4, precision-coverage (with its dvc plots CSV)
    and each run's training curves; a run no longer listed leaves no figure."""
    tmp_path, _ = evaluated
    params = load_params(ROOT / "params.yaml", "smoke")
    for run, name in R.study_runs(params).names.items():
        pd.DataFrame({"threshold": [0.5, 0.75, 1.0], "n": [5, 3, 0], "views_kept": [2, 1, 0],
                      "coverage": [0.4, 0.2, 0.0], "precision": [0.6, 0.8, np.nan],
                      "precision_pooled": [0.5, 0.7, np.nan], "on_curve": [True, True, False],
                      "precision_max": [0.6, 0.8, np.nan]}).to_csv(STUDY.evaluation_csv(run, 0, "test", "precision"),
                                                                   index=False)
        csv = STUDY.training_csv(params.train.configurations[run]["method"], run, 0)
        csv.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame({"epoch": [1, 2, 3], "train_total": [3.0, 2.0, 1.0], "val_total": [np.nan, 2.5, 1.5]}).to_csv(
            csv, index=False)
    figures = STUDY.figures
    figures.mkdir(parents=True)
    (figures / "training_l2g_old_run_seed0.png").write_bytes(b"stale")
    report = R.build_report(params, STUDY)
    paths = R.report_figures(params, report, STUDY)
    names = sorted(p.name for p in figures.iterdir())
    assert names == sorted(["table_5_1.png", "table_5_2.png", "table_5_3.png", "table_5_4.png",
                            "precision_coverage.png", *(f"training_{r}_seed0.png" for r in report["runs"].names)])
    assert all(p.stat().st_size > 5000 for p in paths.values())
    curve = pd.read_csv(STUDY.plots / "precision_coverage.csv")
    assert set(curve["run"]) == set(report["runs"].names.values())
    assert curve["precision_pct"].max() == pytest.approx(80.0)


def test_claims_read_the_split_and_the_rule_each_claim_is_about():
    """Table 5.2's claim is about the shift objects and "most" quantities; Table 5.4's about
    the variant against the base model.  L2G wins every test quantity; on the shift
    objects it loses some metrics, and the variant loses to the base on two of three."""
    params = load_params(ROOT / "params.yaml", "smoke")
    runs = R.study_runs(params)
    levels = {r: LEVELS[r] for r in runs.names}

    def losing(df, metrics, by):
        df = df.copy()
        df.loc[df["metric"].isin(metrics), list(PERCENT_COLUMNS)] -= by
        return df

    timing = pd.DataFrame([{"method": m, "shape": s, "seconds": t * (1 + 0.1 * i)}
                           for m, t in (("GPNet", 1.0), ("L2G", 0.02)) for i, s in enumerate(SHAPES)])
    thesis = R.load_thesis()

    def verdicts(shift_losses, variant_losses):
        per_view = {(run, split): _per_view(level) for run, level in levels.items() for split in ("test", "shift")}
        per_view[("l2g_deco", "shift")] = losing(per_view[("l2g_deco", "shift")], shift_losses, 0.6)
        per_view[("l2g_deco_variant", "test")] = losing(per_view[("l2g_deco_variant", "test")],
                                                        variant_losses, 0.1)
        return {c.key: c.verdict for c in R.build_claims(params, runs, per_view, timing, thesis)}

    v = verdicts(["rule_based_success", "coverage"], ["coverage", "simulation_success"])
    assert v["table_5_1"] == "holds" and v["speed"] == "holds"
    assert v["table_5_2"] == "does not hold"        # 8 of its 12 shift quantities below
    assert v["table_5_4"] == "does not hold"        # 8 of 12 below
    v = verdicts(["coverage"], ["simulation_success"])
    assert v["table_5_2"] == "holds" and v["table_5_4"] == "holds"     # "most": 8 of 12 above


def test_build_report_same_bytes_twice(evaluated):
    tmp_path, _ = evaluated
    params = load_params(ROOT / "params.yaml", "smoke")
    R.build_report(params, STUDY, out_dir=tmp_path / "a")
    R.build_report(params, STUDY, out_dir=tmp_path / "b")
    for name in ("tables.md", "claims.csv", "metrics.json", "count_fair.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_missing_evaluation_is_a_value_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="run the evaluation stages first"):
        R.build_report(load_params(ROOT / "params.yaml", "smoke"), STUDY, out_dir=tmp_path)


# --------------------------------------------------------------------------- the NMS control
def _record(centers, scores, status=None):
    n = len(centers)
    r = {"shape": "a", "view": 0, "seconds": 0.0, "centers": np.asarray(centers, float),
         "quaternions": np.tile([1.0, 0, 0, 0], (n, 1)), "widths": np.full(n, 0.05),
         "contacts": np.zeros((n, 2, 3)), "scores": np.asarray(scores, float)}
    if status is not None:
        r["status"] = np.asarray(status, np.int8)
        r["sim_success"] = r["status"] == 0
    return r


def test_l2g_with_gpnet_nms_reuses_statuses():
    from l2g.evaluate import with_nms
    r = _record([[0, 0, 0.02], [0.01, 0, 0.02], [0.2, 0, 0.02]], [0.9, 0.8, 0.7], status=[0, 1, 2])
    (out,) = with_nms([r])
    assert out["scores"].tolist() == [0.9, 0.7]          # the near duplicate is suppressed
    assert out["status"].tolist() == [0, 2] and out["sim_success"].tolist() == [True, False]


def test_gpnet_without_nms_simulates_only_new_grasps_up_to_the_cap(monkeypatch):
    import l2g.evaluate as E
    centers = [[0.01 * i, 0, 0.02] for i in range(150)]
    scores = np.linspace(0.99, 0.5, 150)
    nms_run = [_record(centers[:1], scores[:1], status=[0])]
    simulated = []

    def fake_simulate(records, object_dir, workers=1, progress=True, simulation=None):
        for r in records:
            simulated.append(len(r["centers"]))
            r["status"] = np.full(len(r["centers"]), 3, np.int8)
            r["sim_success"] = r["status"] == 0

    monkeypatch.setattr(E, "simulate_records", fake_simulate)
    (out,) = E.without_nms([_record(centers, scores)], nms_run, "objects", progress=False)
    assert len(out["centers"]) == E.NO_NMS_CAP and simulated == [E.NO_NMS_CAP - 1]
    assert out["status"][0] == 0 and (out["status"][1:] == 3).all()
    assert out["sim_success"].sum() == 1


def test_gpnet_evaluation_runs_the_network_once_and_its_nms_gives_predicts_grasps():
    """predict_gpnet_views: one predict(nms=False) per view, then the checkpoint's NMS;
    the result equals predict() with NMS, field for field, and the NMS time is counted."""
    import l2g.evaluate as E
    from test_gpnet_model import SMALL, cylinder_view, open_gates
    from l2g.data.views import sample_points
    from l2g.models.gpnet import GPNet

    torch.manual_seed(0)
    cloud, _ = cylinder_view(n=250)
    model = GPNet(**SMALL, nms_dist=0.02, nms_angle=0.5)     # not GPNet's defaults
    open_gates(model)
    calls = []
    original = model.predict
    model.predict = lambda *a, **k: calls.append(k) or original(*a, **k)

    class Data:
        def cloud(self, shape, view):
            return cloud

        def num_views(self, shape):
            return 2

    after, before = E.predict_gpnet_views(model, Data(), ["a", "b"], 2, 200, seed=3, progress=False)
    assert len(calls) == 4 and all(k == {"nms": False} for k in calls)
    assert len(after) == len(before) == 4
    for a, b in zip(after, before):
        points = sample_points(cloud, 200, np.random.default_rng([3, a["view"]]))
        expected = original(points)
        assert 0 < len(a["scores"]) < len(b["scores"]) == expected["n_before_nms"]
        for key in ("centers", "quaternions", "widths", "contacts", "scores"):
            np.testing.assert_array_equal(a[key], expected[key])
        assert a["seconds"] >= b["seconds"] > 0


# --------------------------------------------------------------------------- where success is lost
def test_object_outcomes_on_a_hand_built_case():
    identity = [1.0, 0.0, 0.0, 0.0]                  # closing axis = world x
    annotated = {
        # a negative at y = 30 mm (listed first), positives at x = 10 mm and x = 0
        "a": {"centers": np.array([[0.0, 0.03, 0.05], [0.010, 0, 0.05], [0.0, 0, 0.05]]),
              "quats": np.array([identity] * 3), "widths": np.array([0.02, 0.07, 0.05]),
              "success": np.array([False, True, True])},
        "b": {"centers": np.array([[0.0, 0, 0.05], [0.0, 0.03, 0.05]]),
              "quats": np.array([identity] * 2), "widths": np.array([0.05, 0.05]),
              "success": np.array([True, False])},
    }
    pred = {
        "shapes": np.array(["a", "a", "a", "b"]),
        # on the x = 0 positive; 2 mm beside it along the closing axis; 15 cm away; 15 cm away
        "centers": np.array([[0.0, 0, 0.05], [0.002, 0, 0.05], [0.0, 0.15, 0.05], [0.0, 0.15, 0.05]]),
        "quaternions": np.array([identity] * 4),
        # 4 mm and 10 mm narrower than the x = 0 positive (50 mm), the nearest to both
        "widths": np.array([0.046, 0.04, 0.05, 0.05]),
        "status": np.array([0, 2, 5, 1], np.int8),
    }
    df = R.object_outcomes(pred, annotated.__getitem__).set_index("shape")
    assert list(df.index) == ["b", "a"]               # lowest simulation success first
    a, b = df.loc["a"], df.loc["b"]
    assert a["grasps"] == 3 and b["grasps"] == 1
    assert a["annotated_success"] == pytest.approx(2 / 3) and b["annotated_success"] == pytest.approx(0.5)
    assert a["rule_based_success"] == pytest.approx(2 / 3) and b["rule_based_success"] == 0
    assert (a["success"], a["collide_object"], a["fallen"], a["collide_ground"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3, 0))
    assert b["collide_ground"] == 1 and b["success"] == 0
    # median of 0 and 2 mm: each grasp is measured to its *nearest* matched positive
    assert a["axis_offset_mm"] == pytest.approx(1.0)
    assert np.isnan(b["axis_offset_mm"])              # nothing within the rule's thresholds
    assert a["width_gap_mm"] == pytest.approx(7.0) and np.isnan(b["width_gap_mm"])   # median of 4 and 10 mm
    assert (a["failure_share"], b["failure_share"]) == pytest.approx((2 / 3, 1 / 3))

    md = R.outcomes_markdown(df.reset_index().assign(run="L2G-DeCo"), worst=1)
    assert "the 1 object with the lowest simulation success holds 33.3 % of its failed grasps" in md
    assert "| b | 1 |" in md

    with pytest.raises(ValueError, match="unknown simulator status codes \\[4\\]"):
        R.object_outcomes({**pred, "status": np.array([0, 2, 4, 1], np.int8)}, annotated.__getitem__)


def test_objects_without_positives_are_named_with_what_their_candidates_did():
    """A shift object whose 10 candidates all fall is named (mutation: listing training
    objects, or the commonest verdict counted over the wrong columns)."""
    cols = dict(extent_x=0.1, extent_y=0.2, extent_z=0.05, volume=1e-4, status_1=0, status_2=2, status_3=0,
                status_6=0)
    objects = pd.DataFrame([
        {"name": "heavy", "category": "ycb_drill", "split": "shift", "mass": 0.895, "candidates": 10,
         "positives": 0, "status_0": 0, **cols, "status_5": 8},
        {"name": "fine", "category": "box", "split": "test", "mass": 0.1, "candidates": 10, "positives": 3,
         "status_0": 3, **cols, "status_5": 5},
        {"name": "train_only", "category": "box", "split": "train", "mass": 0.1, "candidates": 10, "positives": 0,
         "status_0": 0, **cols, "status_5": 8}])
    none = R.objects_without_positives(objects)
    assert list(none["object"]) == ["heavy"]
    row = none.iloc[0]
    assert row["commonest_verdict"] == "fallen" and row["share"] == pytest.approx(0.8)
    assert row["largest_side_mm"] == pytest.approx(200) and row["mass_g"] == pytest.approx(895)
    md = R.objects_without_positives_markdown(none)
    assert "| heavy | shift | ycb_drill | 200 | 895.0 | 10 | fallen (80.0) |" in md
    assert "None" in R.objects_without_positives_markdown(none.iloc[:0])
    # an object with no simulated candidate at all says so, with no empty share after it
    bare = objects.iloc[[0]].assign(candidates=0, status_5=0)
    md = R.objects_without_positives_markdown(R.objects_without_positives(bare))
    assert "| 0 | no candidate |" in md and "()" not in md


def test_diagnostics_markdown_shows_the_pooled_rows_by_outcome():
    """Only the pooled ("all") rows, the four outcome groups named as the tables name them,
    signed width errors, unsigned offsets, '-' where nothing matched (mutation: per-object
    rows leaking in, or the p10/p90 swapped)."""
    from l2g.diagnostics import SUMMARY_COLUMNS
    base = {c: np.nan for c in SUMMARY_COLUMNS}
    rows = [dict(base, run="L2G-DeCo", shape="all", group="all", grasps=10, share_of_object=1.0, matched=0.9,
                 width_error_mm_median=-2.0, width_error_mm_p10=-9.0, width_error_mm_p90=3.0,
                 axis_offset_abs_mm_median=1.5, perp_offset_mm_median=4.0),
            dict(base, run="L2G-DeCo", shape="all", group="collide_object", grasps=3, share_of_object=0.3,
                 matched=0.0),
            dict(base, run="L2G-DeCo", shape="mug_1", group="all", grasps=4, share_of_object=1.0, matched=1.0,
                 width_error_mm_median=7.0)]
    md = R.diagnostics_markdown(pd.DataFrame(rows))
    assert "| L2G-DeCo | all grasps | 10 | 100.0 | 90.0 | -2.0 (-9.0, +3.0) | 1.5 | 4.0 |" in md
    assert "| L2G-DeCo | collide object | 3 | 30.0 | 0.0 | - (-, -) | - | - |" in md
    assert "+7.0" not in md and md.count("L2G-DeCo") == 2


# --------------------------------------------------------------------------- the outcome figures
def test_outcomes_by_object_labels_an_object_a_run_kept_no_grasp_of(tmp_path):
    """A run that kept no grasp of an object has no bar on its row but the words "no grasp
    kept" (the other run's panel has none); each outcome's bars are in that outcome's one
    colour (l2g.viz.OUTCOME_COLOURS)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba

    from l2g.diagnostics import OUTCOMES
    from l2g.report.outcomes import NO_GRASP
    from l2g.viz import OUTCOME_COLOURS
    shares = dict.fromkeys(OUTCOMES.values(), 0.0)
    rows = [{"run": "GPNet-PointNet++", "shape": "box_000", "grasps": 4, "rule_based_success": 0.5,
             **shares, "success": 0.5, "fallen": 0.5},
            {"run": "GPNet-PointNet++", "shape": "mug_001", "grasps": 2, "rule_based_success": 1.0,
             **shares, "collide_ground": 1.0},
            {"run": "L2G-DeCo", "shape": "box_000", "grasps": 8, "rule_based_success": 0.75,
             **shares, "success": 0.25, "collide_object": 0.75}]
    fig = R.plot_outcomes_by_object(pd.DataFrame(rows), tmp_path)
    gpnet, l2g = fig.axes
    rows_of = dict(zip([t.get_text() for t in gpnet.get_yticklabels()], gpnet.get_yticks()))
    assert [t.get_text() for t in gpnet.texts] == []
    assert [(t.get_text(), t.get_position()[1]) for t in l2g.texts] == [(NO_GRASP, rows_of["mug_001"])]
    for ax in (gpnet, l2g):
        bars = {c.get_label(): c for c in ax.containers}
        assert list(bars) == [name.replace("_", " ") for name in OUTCOME_COLOURS]
        for name, colour in OUTCOME_COLOURS.items():
            assert {p.get_facecolor() for p in bars[name.replace("_", " ")]} == {to_rgba(colour)}
    assert (tmp_path / "outcomes_by_object.png").stat().st_size > 10_000
    plt.close(fig)


# --------------------------------------------------------------------------- Figure 5.1
FIGURE_SHAPES = ["bowl_000", "mug_001", "bowl_002"]   # the smoke scale's 2 figure objects: bowl_000, mug_001


def _figure_digest(study, run: str, counts: dict[str, int], rng) -> pd.DataFrame:
    """A run's Figure 5.1 digest as its evaluation writes it (returned as read back):
    ``counts`` grasps of view 0 of each object (and as many of view 1, higher scored, which
    the figure never draws), every simulator outcome among them, distinct scores."""
    from l2g import atomic
    from l2g import digest as G
    from l2g.diagnostics import OUTCOMES
    pred = {k: [] for k in G.NO_GRASPS}
    for shape, n in counts.items():
        for view in (0, 1):
            quats = rng.normal(size=(n, 4))
            pred["shapes"].append(np.full(n, shape)); pred["views"].append(np.full(n, view, np.int32))
            pred["centers"].append(rng.normal(0, 0.01, (n, 3)) + [0, 0, 0.04])
            pred["quaternions"].append(quats / np.linalg.norm(quats, axis=1, keepdims=True))
            pred["widths"].append(rng.uniform(0.02, 0.08, n)); pred["scores"].append(rng.permutation(n) / n + view)
            pred["status"].append(np.resize(np.array(sorted(OUTCOMES)), n)[rng.permutation(n)])
    table = G.figure_grasps({k: np.concatenate(v) for k, v in pred.items()}, FIGURE_SHAPES[:2])
    atomic.write_csv(table, study.evaluation_csv(run, 0, "test", "figure"), float_format=G.FLOAT_FORMATS["figure"])
    return G.read_digest(study, run, 0, "figure")


@pytest.fixture()
def figure_study(tmp_path, monkeypatch):
    """The smoke scale's Figure 5.1 inputs: GPNet-PointNet++ keeps 4 grasps of bowl_000's
    view 0 (fewer than the figure draws) and 15 of mug_001's, L2G-DeCo 30 of bowl_000's and
    none of mug_001's (an empty view); GPNet-DeCo has no digest.  The objects' meshes,
    clouds and cameras (which the benchmark's renders give) are a box, points on it and a
    camera in front."""
    import trimesh

    from l2g.data import layout as L
    from l2g.report import figures as F
    params = load_params(ROOT / "params.yaml", "smoke")
    study = Study(params.benchmark, tmp_path)
    L.write_splits(study.data_root, [], FIGURE_SHAPES)
    rng = np.random.default_rng(3)
    digests = {"gpnet_pointnet2": _figure_digest(study, "gpnet_pointnet2", {"bowl_000": 4, "mug_001": 15}, rng),
               "l2g_deco": _figure_digest(study, "l2g_deco", {"bowl_000": 30, "mug_001": 0}, rng)}
    box = trimesh.creation.box([0.06, 0.05, 0.08])
    box.apply_translation([0, 0, 0.04])
    monkeypatch.setattr(F, "_figure_object", lambda data, root, shape, view: {
        "mesh": box, "cloud": np.asarray(box.sample(300, seed=1)), "camera": np.array([0.3, -0.2, 0.25])})
    return params, study, digests


RUNS_5_1 = ("gpnet_pointnet2", "l2g_deco", "gpnet_deco")


def _panels(fig) -> dict:
    """{(run, shape): (its panel's words, [each drawn segment's RGBA])} of a Figure 5.1."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection
    out = {}
    for ax in fig.axes:
        if hasattr(ax, "run"):
            lines = [c for c in ax.collections if isinstance(c, Line3DCollection)]
            out[(ax.run, ax.shape)] = ([t.get_text() for t in ax.texts],
                                       [tuple(c) for col in lines for c in col.get_colors()])
    return out


def test_figure_5_1_draws_each_methods_best_k_grasps_and_says_where_it_has_none(figure_study, tmp_path):
    """Every method's panel of an object holds its best k grasps of view 0 by score (all of
    them where it kept fewer, saying so), 4 segments each in its outcome's colour; a view
    without a grasp and a run without a digest say so in their panels; one panel per
    (method, object), no empty cell; the PNG and a meshcat page per run with a digest."""
    from l2g.diagnostics import OUTCOMES
    from l2g.report import figures as F
    from l2g.viz import OUTCOME_COLOURS, foreground_fraction
    from matplotlib.colors import to_rgba
    params, study, digests = figure_study
    k = 10
    objects, panels, names, title = F.figure_5_1_panels(params, study, RUNS_5_1, k)
    assert list(objects) == FIGURE_SHAPES[:2] and panels["gpnet_deco"] is None
    assert "best 10 grasps by score on view 0" in title and "seed 0" in title
    fig = F.plot_figure_5_1(objects, panels, names, k, title)
    drawn = _panels(fig)
    assert set(drawn) == {(run, shape) for run in RUNS_5_1 for shape in FIGURE_SHAPES[:2]}
    for run, table in digests.items():
        for shape in FIGURE_SHAPES[:2]:
            mine = table[table["shape"] == shape]
            best = mine.sort_values("score", ascending=False).head(k)
            np.testing.assert_array_equal(panels[run][shape]["scores"], best["score"].to_numpy())
            words, colours = drawn[(run, shape)]
            assert sorted(colours) == sorted(to_rgba(OUTCOME_COLOURS[OUTCOMES[s]]) for s in best["status"]
                                             for _ in range(4))
            ok = int((best["status"] == 0).sum())
            expected = {30: f"{ok} of 10 succeed", 15: f"{ok} of 10 succeed", 4: f"{ok} of 4 succeed (all it kept)",
                        0: "no grasp kept\nin view 0"}[len(mine)]
            assert expected in words, (run, shape, words)
    for shape in FIGURE_SHAPES[:2]:
        assert "not evaluated:\nno digest of this run" in drawn[("gpnet_deco", shape)][0]
        assert drawn[("gpnet_deco", shape)][1] == []
        assert shape in drawn[(RUNS_5_1[0], shape)][0]          # the name heads the object's column once
        assert all(shape not in drawn[(run, shape)][0] for run in RUNS_5_1[1:])
    import matplotlib.pyplot as plt
    plt.close(fig)

    png, pages = F.figure_5_1(params, study, runs=RUNS_5_1, out_dir=tmp_path / "figures", k=k)
    assert png == tmp_path / "figures" / "figure_5_1.png" and foreground_fraction(png) > 0.03
    assert set(pages) == {"gpnet_pointnet2", "l2g_deco"} and all(p.stat().st_size > 10_000 for p in pages.values())
    assert "Figure 5.1, L2G-DeCo: its best 10 grasps by score on view 0" in pages["l2g_deco"].read_text()
    # the same bytes again (the smoke repro compares a report from committed files with it)
    again, pages_again = F.figure_5_1(params, study, runs=RUNS_5_1, out_dir=tmp_path / "again", k=k)
    assert again.read_bytes() == png.read_bytes()
    assert all(pages_again[run].read_bytes() == page.read_bytes() for run, page in pages.items())


def test_figure_5_1_writes_every_word_at_one_size_and_names_hashes_short(figure_study):
    """Every word of the figure but its title has one size; a GPNet hash name is cut to its
    first 8 characters, other names stay whole."""
    import matplotlib.pyplot as plt

    from l2g.report import figures as F
    params, study, _ = figure_study
    objects, panels, names, _ = F.figure_5_1_panels(params, study, RUNS_5_1[:2])
    fig = F.plot_figure_5_1(objects, panels, names, F.FIGURE_K, "the title")
    texts = [*fig.texts, *fig.legends[0].get_texts(), *(t for ax in fig.axes for t in ax.texts)]
    assert {t.get_fontsize() for t in texts if t.get_text() != "the title"} == {F.FONT_SIZE}
    assert fig.texts[0].get_text() == "the title" and fig.texts[0].get_fontsize() == F.TITLE_SIZE
    assert {t.get_text() for t in fig.texts} == {"the title", "GPNet-PointNet++", "L2G-DeCo"}
    plt.close(fig)
    assert F.short_name("34ae0b61b0d8aaf2d7b20fded0142d7a") == "34ae0b61\u2026"
    assert F.short_name("738d7eb5c8800842f8060bac8721179") == "738d7eb5\u2026"
    assert [F.short_name(s) for s in ("box005", "cylinder012", "toy_car_011")] == ["box005", "cylinder012",
                                                                                   "toy_car_011"]


def test_figure_5_1_fills_its_canvas():
    """Figure 5.1's objects per block divide the objects (no empty cell), a landscape canvas
    where the objects allow one: 8 objects of 2 methods in 2 blocks of 4."""
    from l2g.report import figures as F
    for n in range(1, 13):
        for runs in (1, 2, 3):
            assert n % F.figure_grid(n, runs) == 0, (n, runs)
    assert F.figure_grid(8, 2) == 4 and F.figure_grid(2, 2) == 2 and F.figure_grid(8, 3) == 4
