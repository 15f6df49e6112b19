"""The numbers a reader sees first, generated from the committed ``reports/``.

    python -m l2g.readme            # rewrite README.md's answer block, reports/tables.md and docs/findings.md's tables
    python -m l2g.readme --check    # exit 1 naming each that differs (the tests run the same check)

The block sits between :data:`BEGIN` and :data:`END`: Table 5.1's headline cells (ours
beside the thesis') and the verdict of each claim with the quantity that decides it, of
the first benchmark of :data:`LEAD` that has a report (``reports/<benchmark>/``): the
thesis' own objects when they have been run, else the procedural default.
``reports/tables.md`` is the index of every benchmark's report, in the same order: each
with its headline cells and verdicts and a link to its full ``tables.md``.
``docs/findings.md``'s tables that copy a committed report (:data:`FINDINGS_TABLES`: GPNet's
Table 5.1 and its seeds, the claims, Table 5.3, the procedural Table 5.1) sit each between
its own pair of markers (:func:`table_markers`); the prose around them is written by hand.
A missing or repeated marker is an error naming the file and the block.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import pandas as pd

from l2g import atomic
from l2g import claims as C
from l2g import metrics as M
from l2g.report import TOPS, markdown_table, pct, verdicts_markdown
from l2g.report.runs import evaluated_runs, read_seeds
from l2g.study import Study

BEGIN = "<!-- answer: generated from reports/ by `python -m l2g.readme`; edit reports, not this -->"
END = "<!-- /answer -->"
#: The benchmark the answer is about: the first of these with a committed report.
LEAD = ("gpnet", "procedural")
#: What each benchmark is, for the index (a user's own benchmark: its name only).
DESCRIPTIONS = {
    "gpnet": "GPNet's objects, the thesis' own benchmark: 196 training and 30 test objects of GPNet's "
             "ShapeNetSem-8 release (20 boxes, 20 cylinders, 186 ShapeNetSem meshes), and YCB objects at "
             "their real size for the shift set (Table 5.2).",
    "procedural": "Our extension: procedural stand-ins for GPNet's eight categories (195 training, 30 test "
                  "objects) generated from the seed, and a 15-object shift set of pybullet meshes and "
                  "procedural shapes outside the eight categories. No download.",
}
HEADLINE_CELLS = [("simulation_success", "top10"), ("simulation_success", "top100"),
                  ("coverage", "top10"), ("coverage", "top100")]


def lead_benchmark(reports_root: str | Path = "reports") -> str:
    """The first benchmark of :data:`LEAD` with a Table 5.1 under ``reports_root``."""
    for name in LEAD:
        if (Path(reports_root) / name / "table_5_1.csv").is_file():
            return name
    raise ValueError(f"{reports_root}: no benchmark report ({', '.join(f'{b}/table_5_1.csv' for b in LEAD)}); "
                     "run `dvc repro` first")


def _seeds(t51: pd.DataFrame) -> list[int]:
    """The seeds whose own rows Table 5.1 holds (source ``seed``: a report of several seeds)."""
    if "seed" not in t51:
        return []
    return sorted(int(s) for s in t51.loc[t51["source"] == "seed", "seed"].dropna().unique())


def _value(t51: pd.DataFrame, run: str, metric: str, column: str, thesis: bool = False) -> str:
    """A run's cell as the report's Table 5.1 holds it (the mean of its seeds' values),
    the thesis' value in parentheses (``thesis``, where the thesis has one) and each seed's
    value in brackets where there are several: ``41.8 (91.0) [36.7 / 36.1 / 52.6]``."""
    rows = t51[(t51["run"] == run) & (t51["metric"] == metric)]
    text = pct(rows.loc[rows["source"] == "ours", column].iloc[0])
    published = pct(rows.loc[rows["source"] == "thesis", column].iloc[0]) if (
        thesis and (rows["source"] == "thesis").any()) else ""
    seeds = rows[rows["source"] == "seed"].sort_values("seed") if "seed" in rows else rows.iloc[:0]
    return (text + (f" ({published})" if published else "")
            + (f" [{' / '.join(pct(v) for v in seeds[column])}]" if len(seeds) else ""))


def _empty(t51: pd.DataFrame, run: str) -> list[str]:
    """The run's share of views without a grasp (%), each seed's after it; [] for a report
    written before Table 5.1 held it."""
    if "empty_rate" not in t51:
        return []
    return [_value(t51[t51["metric"] == "simulation_success"], run, "simulation_success", "empty_rate")]


def answer_block(reports: str | Path) -> str:
    """The README's answer: Table 5.1's headline cells and the verdicts, from one
    benchmark's report folder (``reports/<benchmark>``).  Each cell is the report's (the
    mean of the seeds' values, the claims' average) with the thesis' in parentheses and,
    for several seeds, each seed's in brackets; beside them, the run's share of test views
    without a grasp."""
    reports = Path(reports)
    t51 = pd.read_csv(reports / "table_5_1.csv")
    claims = C.claims_from_table(pd.read_csv(reports / "claims.csv"))
    seeds = _seeds(t51)
    rows = []
    for run, g in t51.groupby("run", sort=False):
        rows.append([run, *(_value(g, run, m, c, thesis=True) for m, c in HEADLINE_CELLS), *_empty(g, run)])
    label = f"Table 5.1, `{reports.name}` test objects: ours (thesis)" + (
        f" [seed {' / '.join(map(str, seeds))}]" if seeds else "")
    empty = ["test views without a grasp (%)"] if "empty_rate" in t51 else []
    table = markdown_table([label, "simulation success, top 10 %", "top 100 %", "coverage, top 10 %", "top 100 %",
                            *empty], rows)
    return (f"{BEGIN}\n{table}\n" + verdicts_markdown(claims) + f"{END}")


def benchmarks(reports_root: str | Path) -> list[str]:
    """The benchmarks with a report under ``reports_root``: :data:`LEAD`'s first, then others by name."""
    found = sorted(p.parent.name for p in Path(reports_root).glob("*/table_5_1.csv"))
    return [b for b in LEAD if b in found] + [b for b in found if b not in LEAD]


def comparison(reports_root: str | Path, names: list[str]) -> str:
    """The benchmarks side by side: each run's headline cells and each claim's verdict on
    every benchmark (the first column is the lead's)."""
    root = Path(reports_root)
    tables = {n: pd.read_csv(root / n / "table_5_1.csv") for n in names}
    cells = {n: t.query("source == 'ours'").set_index(["run", "metric"]) for n, t in tables.items()}
    runs = list(dict.fromkeys(r for n in names for r in cells[n].index.get_level_values("run")))
    rows = []
    for run in runs:
        for metric, col in HEADLINE_CELLS:
            label = f"{run}, {metric.replace('_', ' ')}, {col.removeprefix('top')} %"
            rows.append([label, *(_value(tables[n], run, metric, col) if (run, metric) in cells[n].index else ""
                                  for n in names)])
        if any("empty_rate" in t for t in tables.values()):
            rows.append([f"{run}, test views without a grasp (%)",
                         *((_empty(tables[n], run) or [""])[0] if (run, "simulation_success") in cells[n].index
                           else "" for n in names)])
    verdicts = {n: {c.key: c for c in C.claims_from_table(pd.read_csv(root / n / "claims.csv"))} for n in names}
    texts = dict(kv for n in names for kv in ((k, c.text) for k, c in verdicts[n].items()))
    claim_rows = [[text, *(verdicts[n][key].verdict if key in verdicts[n] else "" for n in names)]
                  for key, text in texts.items()]
    header = [f"`{n}`" for n in names]
    return ("## Between the benchmarks\n\n"
            "Ours on each benchmark, from its committed report (its scale and seed: the report's first "
            "lines). Table 5.1 (%" + ("; several seeds: their mean, each seed's in brackets"
                                      if any(_seeds(t) for t in tables.values()) else "") + "):\n\n"
            + markdown_table(["run, metric, top k %", *header], rows).rstrip("\n") + "\n\nThe verdicts:\n\n"
            + markdown_table(["claim", *header], claim_rows).rstrip("\n") + "\n")


def index_page(reports_root: str | Path = "reports") -> str:
    """reports/tables.md: every benchmark's headline and verdicts, the thesis' benchmark first."""
    names = benchmarks(reports_root)
    if not names:
        lead_benchmark(reports_root)   # raises, naming what is missing
    parts = ["# Results by benchmark\n",
             "Generated by `python -m l2g.readme` from each benchmark's report; the full tables, claims and "
             "figures of each are in its folder. Ours beside the thesis' published numbers, GPNet's protocol.\n"]
    for name in names:
        block = answer_block(Path(reports_root) / name).removeprefix(BEGIN + "\n").removesuffix(END)
        parts += [f"## `{name}`\n", DESCRIPTIONS.get(name, f"A user's benchmark, `{name}`.") + "\n",
                  f"Full report: [`{name}/tables.md`]({name}/tables.md); figures: `{name}/figures/`.\n", block]
    if len(names) > 1:
        parts.append(comparison(reports_root, names))
    return "\n".join(parts)


# --------------------------------------------------------------------------- docs/findings.md's tables
#: How findings.md names each benchmark and scale (a user's benchmark: its name).
LABELS = {"gpnet": "GPNet's objects", "procedural": "procedural"}
SCALES = {"default": "1x", "long": "10x"}
#: Each claim's short name in findings.md (another claim: its own text).
CLAIM_LABELS = {"table_5_1": "L2G-DeCo beats GPNet on every metric (Table 5.1)",
                "stability": "L2G-DeCo's sim drops less from top 10 to 100 %",
                "table_5_2": "L2G-DeCo beats GPNet on most shift metrics (Table 5.2)",
                "speed": "L2G is at least 20x faster",
                "table_5_4": "the classifier variant beats the base (Table 5.4)"}


def _results(bench: Path) -> tuple[pd.DataFrame, list[str]]:
    """Table 5.1 with Table 5.4's classifier variants, and its runs' ids, L2G's first."""
    t51 = pd.read_csv(bench / "table_5_1.csv")
    if (bench / "table_5_4.csv").is_file():
        t54 = pd.read_csv(bench / "table_5_4.csv")
        t51 = pd.concat([t51, t54[~t54["run_id"].isin(t51["run_id"])]], ignore_index=True)
    ids = list(dict.fromkeys(t51["run_id"]))
    return t51.set_index("run_id"), sorted(ids, key=lambda r: not r.startswith("l2g"))


def results_table(bench: Path, cells: list[tuple[str, str, list[str]]], thesis: bool) -> str:
    """One row per run: for each (header, metric, columns) of ``cells`` ours at those top k %
    joined by " / ", with ``thesis`` the thesis' after them in parentheses."""
    t, ids = _results(bench)

    def cell(run_id: str, metric: str, columns: list[str], source: str) -> str:
        rows = t.loc[[run_id]].query("metric == @metric and source == @source")
        return " / ".join(pct(rows[c].iloc[0]) for c in columns) if len(rows) else ""
    rows = [[t.loc[[r], "run"].iloc[0], *(cell(r, m, cols, "ours") + (
        f" ({published})" if thesis and (published := cell(r, m, cols, "thesis")) else "") for _, m, cols in cells)]
            for r in ids]
    return markdown_table(["run", *(h for h, _, _ in cells)], rows)


def seeds_table(bench: Path) -> str:
    """Each run's simulation success at top 10 / 100 % per seed (:func:`l2g.metrics.seed_summaries`
    of ``eval/<run>_seed<k>_test.csv``) and each seed's test views without a grasp."""
    t, ids = _results(bench)
    study = Study(benchmark=bench.name, root=bench.parent.parent)     # bench is <root>/reports/<name>
    evaluated = evaluated_runs(study, "test")
    per_seed, empty = {}, {}
    for run_id in ids:
        if run_id not in evaluated:
            raise ValueError(f"{study.eval_dir}: no {run_id}_seed<k>_test.csv")
        views = read_seeds(study, run_id, evaluated[run_id], "test")
        per_seed[run_id] = M.seed_summaries(views).xs("simulation_success", level="metric")
        empty[run_id] = M.empty_views(views).groupby(level="seed").sum()
    seeds = sorted({s for v in per_seed.values() for s in v.index})
    rows = [[t.loc[[r], "run"].iloc[0],
             *(f"{pct(per_seed[r].loc[s, 'top10'])} / {pct(per_seed[r].loc[s, 'top100'])}"
               if s in per_seed[r].index else "" for s in seeds),
             " / ".join(str(int(empty[r][s])) for s in seeds if s in empty[r].index)] for r in ids]
    return markdown_table(["run", *(f"seed {s}" for s in seeds), "empty views"], rows)


def _claims(bench: Path) -> dict[str, C.Claim]:
    return {c.key: c for c in C.claims_from_table(pd.read_csv(bench / "claims.csv"))}


def _ratio(q: C.Quantity) -> str:
    return f"{q.estimate:.1f}x [{q.low:.1f}, {q.high:.1f}]"


def _scale_and_seeds(bench: Path) -> str:
    """"1x, 3 seeds" from the first lines of the benchmark's tables.md ("scale `default`, seeds 0, 1, 2";
    a report of the learning curve's points: "scale `default` x8, seed 0", 8x)."""
    found = re.search(r"scale `([^`]+)`(?: x(\d+))?, (seeds? \d+(?:, \d+)*)", (bench / "tables.md").read_text()[:2000])
    if not found:
        raise ValueError(f"{bench / 'tables.md'}: no \"scale `<scale>`, seed(s) <k>\" in its first lines")
    scale, budget = found.group(1), found.group(2)
    label = SCALES.get(scale, f"scale `{scale}`")
    if budget:
        label = f"{budget}x" if scale == "default" else f"{label} x{budget}"
    seeds = found.group(3).split(" ", 1)[1].split(", ")
    return f"{label}, " + (f"{len(seeds)} seeds" if len(seeds) > 1 else f"seed {seeds[0]}")


def claims_overview(root: Path) -> str:
    """Each claim's verdict on every benchmark (how many of its quantities lie above their
    threshold; the speed claim's ratio) and on the thesis' own numbers."""
    names = benchmarks(root)
    claims = {n: _claims(root / n) for n in names}
    keys = list(dict.fromkeys(k for n in names for k in claims[n]))

    def cell(c: C.Claim | None) -> str:
        if c is None:
            return ""
        above = sum(q.side == "above" for q in c.quantities)
        return (f"{c.verdict}, {_ratio(c.quantities[0])}" if c.unit == "x"
                else f"{c.verdict} ({above} of {len(c.quantities)} above)")
    rows = []
    for key in keys:
        first = next(claims[n][key] for n in names if key in claims[n])
        thesis = first.thesis_verdict + (f", {first.quantities[0].thesis:g}x" if first.unit == "x" else "")
        rows.append([CLAIM_LABELS.get(key, first.text), *(cell(claims[n].get(key)) for n in names), thesis])
    return markdown_table(["claim", *(f"{LABELS.get(n, f'`{n}`')}, {_scale_and_seeds(root / n)}" for n in names),
                           "thesis' own numbers"], rows)


def speed_table(root: Path) -> str:
    """Table 5.3 of every benchmark (seconds per object, GPNet's and L2G's min / max / mean),
    the speed claim's ratio and GPNet's proposals per object (``eval/timing.csv``); the thesis' last."""
    def times(t53: pd.DataFrame, source: str, fmt: str) -> list[str]:
        rows = t53[t53["source"] == source].set_index("method")
        return [" / ".join(format(rows.loc[m, c], fmt) for c in ("min_s", "max_s", "mean_s")) for m in ("GPNet", "L2G")]
    rows, thesis = [], None
    for name in benchmarks(root):
        bench = root / name
        t53, speed = pd.read_csv(bench / "table_5_3.csv"), _claims(bench)["speed"].quantities[0]
        timing = pd.read_csv(bench / "eval" / "timing.csv").set_index("method")
        rows.append([LABELS.get(name, f"`{name}`"), *times(t53, "ours", ".3f"), _ratio(speed),
                     f"{timing.loc['GPNet', 'proposals_mean']:,.0f}"])
        thesis = thesis or ["the thesis (GPU)", *times(t53, "thesis", "g"), f"{speed.thesis:g}x", ""]
    return markdown_table(["benchmark", "GPNet min / max / mean", "L2G min / max / mean", "ratio [95 % CI]",
                           "GPNet proposals, mean"], rows + [thesis])


_TOPS_10_100 = ["top10", "top100"]
#: docs/findings.md's generated tables: name -> (the report files it copies, its generator
#: of the reports folder).  Each sits between :func:`table_markers`.
FINDINGS_TABLES = {
    "gpnet-table-5.1": ("reports/gpnet/table_5_1.csv and table_5_4.csv", lambda root: results_table(
        root / "gpnet", [("sim", "simulation_success", TOPS), ("rule", "rule_based_success", TOPS),
                         ("cov", "coverage", TOPS)], thesis=True)),
    "gpnet-seeds": ("reports/gpnet/eval/<run>_seed<k>_test.csv", lambda root: seeds_table(root / "gpnet")),
    "claims": ("reports/*/claims.csv (scale and seeds: reports/*/tables.md)", claims_overview),
    "table-5.3": ("reports/*/table_5_3.csv, claims.csv and eval/timing.csv", speed_table),
    "procedural-table-5.1": ("reports/procedural/table_5_1.csv and table_5_4.csv", lambda root: results_table(
        root / "procedural", [("sim top 10 / 30 / 50 / 100 %", "simulation_success", TOPS),
                              ("rule top 10 / 100 %", "rule_based_success", _TOPS_10_100),
                              ("cov top 10 / 100 %", "coverage", _TOPS_10_100)], thesis=False)),
}


def table_markers(name: str) -> tuple[str, str]:
    """The comments that open and close findings.md's generated table ``name``."""
    return (f"<!-- table {name}: generated from {FINDINGS_TABLES[name][0]} by `python -m l2g.readme`; "
            "edit reports, not this -->", f"<!-- /table {name} -->")


def splice(text: str, begin: str, end: str, block: str, where: str) -> str:
    """``text`` with everything from ``begin`` to ``end`` (both included) replaced by ``block``;
    a ValueError naming ``where`` when a marker is missing or repeated, or ``end`` comes first."""
    for marker in (begin, end):
        if (n := text.count(marker)) != 1:
            raise ValueError(f"{where}: marker {marker!r} {'missing' if n == 0 else f'found {n} times'}")
    if text.index(end) < text.index(begin):
        raise ValueError(f"{where}: marker {end!r} before {begin!r}")
    head, rest = text.split(begin, 1)
    return head + block + rest.split(end, 1)[1]


def findings_tables(text: str, reports: str | Path, where: str = "docs/findings.md") -> tuple[str, list[str]]:
    """findings.md's ``text`` with every table of :data:`FINDINGS_TABLES` generated from the
    reports folder ``reports``, and the names of those that changed."""
    unknown = sorted(set(re.findall(r"<!-- /?table ([^\s:]+)", text)) - set(FINDINGS_TABLES))
    if unknown:
        raise ValueError(f"{where}: unknown table {', '.join(unknown)} (known: {', '.join(FINDINGS_TABLES)})")
    changed = []
    for name, (_, make) in FINDINGS_TABLES.items():
        begin, end = table_markers(name)
        new = splice(text, begin, end, f"{begin}\n{make(Path(reports))}\n{end}", f"{where}, table {name}")
        changed += [name] if new != text else []
        text = new
    return text, changed


# --------------------------------------------------------------------------- writing
def regenerate(readme: str | Path = "README.md", reports: str | Path = "reports", findings: str | Path | None = None,
               check: bool = False) -> list[str]:
    """Rewrite (or, with ``check``, only compare) README.md's answer block (from the lead
    benchmark's report under ``reports``), ``reports/tables.md`` and, given ``findings``,
    its tables; returns what was stale (nothing written until all is generated)."""
    readme, index = Path(readme), Path(reports) / "tables.md"
    answer = answer_block(Path(reports) / lead_benchmark(reports))
    outputs = [(readme, splice(readme.read_text(), BEGIN, END, answer, f"{readme}'s answer block"),
                [f"{readme}'s answer block"]), (index, index_page(reports), [str(index)])]
    if findings is not None:
        new, changed = findings_tables(Path(findings).read_text(), reports, str(findings))
        outputs.append((Path(findings), new, [f"{findings}'s table {name}" for name in changed]))
    stale = []
    for path, new, parts in outputs:
        if not path.is_file() or path.read_text() != new:
            stale += parts
            if not check:
                atomic.write_text(path, new)
    return stale


def update(readme: str | Path = "README.md", reports: str | Path = "reports", check: bool = False,
           findings: str | Path | None = None) -> bool:
    """:func:`regenerate`; True when everything was already up to date."""
    return not regenerate(readme, reports, findings, check)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m l2g.readme", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 naming what is stale")
    ap.add_argument("--readme", default="README.md")
    ap.add_argument("--reports", default="reports")
    ap.add_argument("--findings", help="default: docs/findings.md beside --readme")
    args = ap.parse_args(argv)
    findings = args.findings or Path(args.readme).parent / "docs" / "findings.md"
    try:
        stale = regenerate(args.readme, args.reports, findings, check=args.check)
    except (ValueError, OSError) as e:
        print(f"python -m l2g.readme: {e}", file=sys.stderr)
        return 2
    if args.check and stale:
        print(f"stale, differs from {args.reports}/: {'; '.join(stale)} (run python -m l2g.readme)", file=sys.stderr)
        return 1
    print(f"{args.readme}, {args.reports}/tables.md and {findings}'s tables: "
          + ("up to date" if not stale else f"rewritten ({'; '.join(stale)})"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
