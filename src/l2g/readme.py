"""The answer at the top of the README, generated from the committed ``reports/``.

    python -m l2g.readme            # rewrite README.md's answer block and reports/tables.md
    python -m l2g.readme --check    # exit 1 when either differs (the tests run the same check)

The block sits between :data:`BEGIN` and :data:`END`: Table 5.1's headline cells (ours
beside the thesis') and the verdict of each claim with the quantity that decides it, of
the first benchmark of :data:`LEAD` that has a report (``reports/<benchmark>/``): the
thesis' own objects when they have been run, else the procedural default.
``reports/tables.md`` is the index of every benchmark's report, in the same order: each
with its headline cells and verdicts and a link to its full ``tables.md``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from l2g import atomic
from l2g import claims as C
from l2g.report import pct, verdicts_markdown, markdown_table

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


def update(readme: str | Path = "README.md", reports: str | Path = "reports", check: bool = False) -> bool:
    """Rewrite (or, with ``check``, only compare) the README's answer block from the lead
    benchmark's report under ``reports``; True when it was already up to date."""
    readme = Path(readme)
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{readme}: no answer block ({BEGIN!r} ... {END!r})")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + answer_block(Path(reports) / lead_benchmark(reports)) + tail
    index = Path(reports) / "tables.md"
    new_index = index_page(reports)
    current = new == text and index.is_file() and index.read_text() == new_index
    if not check:
        if new != text:
            atomic.write_text(readme, new)
        if not index.is_file() or index.read_text() != new_index:
            atomic.write_text(index, new_index)
    return current


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m l2g.readme", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when the block is stale")
    ap.add_argument("--readme", default="README.md")
    ap.add_argument("--reports", default="reports")
    args = ap.parse_args(argv)
    current = update(args.readme, args.reports, check=args.check)
    if args.check and not current:
        print(f"{args.readme}'s answer block or {args.reports}/tables.md differs from {args.reports}/ "
              "(run python -m l2g.readme)", file=sys.stderr)
        return 1
    print(f"{args.readme} and {args.reports}/tables.md: {'up to date' if current else 'rewritten'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
