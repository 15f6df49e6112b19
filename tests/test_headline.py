"""`dvc metrics show`: every committed benchmark's runs, one table that fits a terminal."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from l2g.headline import FOLDER, headline, main, write_headline

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = sorted(p.parent for p in (ROOT / "reports").glob("*/metrics.json"))
TIMING = pd.DataFrame({"method": ["GPNet", "L2G", "GPNet"], "run": ["gpnet_pointnet2", "l2g_deco", "gpnet_pointnet2"],
                       "source": ["ours", "ours", "thesis"], "mean_s": [1.25, 0.05, 10.24]})


def test_a_row_per_run_with_its_numbers_and_the_timed_runs_speedup():
    metrics = {"gpnet_pointnet2": {"sim10": 55.8, "sim100": 42.2, "cov10": 3.9, "cov100": 12.9},
               "l2g_deco": {"sim10": 43.5, "sim100": 32.6, "cov10": 8.8, "cov100": None},
               "l2g_deco_variant": {"sim10": 36.0, "sim100": 32.9, "cov10": 8.4, "cov100": 20.1},
               "speedup": 25.0, "claims": {"table_5_1": "does not hold"}}
    rows = headline(metrics, TIMING)
    assert list(rows) == ["gpnet_pointnet2", "l2g_deco", "l2g_deco_variant"]     # not speedup, not claims
    assert rows["gpnet_pointnet2"] == {**metrics["gpnet_pointnet2"], "speedup": 1.0}
    assert rows["l2g_deco"] == {**metrics["l2g_deco"], "speedup": 25.0}       # the thesis' row is not ours
    assert rows["l2g_deco_variant"] == metrics["l2g_deco_variant"]            # not timed: no speedup
    assert headline(metrics) == {run: {k: v for k, v in row.items() if k != "speedup"} for run, row in rows.items()}


def test_the_files_follow_metrics_json(tmp_path):
    reports = tmp_path / "reports" / "bench"
    reports.mkdir(parents=True)
    (reports / FOLDER).mkdir()
    (reports / FOLDER / "dropped_run.json").write_text("{}")
    (reports / "metrics.json").write_text(json.dumps({"a": {"sim10": 1.0, "sim100": 2.0, "cov10": 3.0, "cov100": 4.0}}))
    TIMING.assign(run=["a", "b", "a"]).to_csv(reports / "table_5_3.csv", index=False)
    assert main([str(reports)]) == 0
    assert sorted(p.name for p in (reports / FOLDER).iterdir()) == ["a.json"]
    assert json.loads((reports / FOLDER / "a.json").read_text()) == {"sim10": 1.0, "sim100": 2.0, "cov10": 3.0,
                                                                     "cov100": 4.0, "speedup": 1.0}
    assert main([str(tmp_path / "nowhere")]) == 2


@pytest.mark.parametrize("reports", COMMITTED, ids=lambda p: p.name)
def test_the_committed_headline_is_its_reports(reports, tmp_path):
    copy = tmp_path / reports.name
    copy.mkdir()
    for name in ("metrics.json", "table_5_3.csv"):
        shutil.copy(reports / name, copy / name)
    write_headline(copy)
    made = {p.name: p.read_text() for p in (copy / FOLDER).iterdir()}
    assert made == {p.name: p.read_text() for p in (reports / FOLDER).iterdir()}, \
        f"{reports / FOLDER} differs from its metrics.json: python -m l2g.headline {reports.relative_to(ROOT)}"


def test_dvc_metrics_show_lists_every_benchmark_in_a_terminal_wide_table(tmp_path):
    section = yaml.safe_load((ROOT / "dvc.yaml").read_text())["metrics"]
    assert sorted(section) == sorted(str(r.relative_to(ROOT) / FOLDER) for r in COMMITTED), \
        "dvc.yaml's metrics: name every benchmark whose report is committed"
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"metrics": section}))
    for folder in section:
        shutil.copytree(ROOT / folder, tmp_path / folder)
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    subprocess.run([sys.executable, "-m", "dvc", "init", "-q"], cwd=tmp_path, check=True)
    r = subprocess.run([sys.executable, "-m", "dvc", "metrics", "show"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120, env=dict(os.environ, DVC_NO_ANALYTICS="1"))
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    lines = r.stdout.strip().splitlines()
    assert max(map(len, lines)) <= 110, r.stdout
    assert lines[0].split() == ["Path", "cov10", "cov100", "sim10", "sim100", "speedup"]
    rows = {line.split()[0] for line in lines[1:]}
    expected = {f"{folder}/{p.name}" for folder in section for p in (ROOT / folder).glob("*.json")}
    assert rows == expected and len(rows) >= 2 * 4
