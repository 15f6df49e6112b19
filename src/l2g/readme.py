"""The answer at the top of the README, generated from the committed ``reports/``.

    python -m l2g.readme            # rewrite README.md's answer block from reports/
    python -m l2g.readme --check    # exit 1 when it differs (the tests run the same check)

The block sits between :data:`BEGIN` and :data:`END`: Table 5.1's headline cells (ours
beside the thesis') and the verdict of each claim with the quantity that decides it, of
the first benchmark of :data:`LEAD` that has a report (``reports/<benchmark>/``): the
thesis' own objects when they have been run, else the procedural default.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from l2g import claims as C
from l2g.report import pct, verdicts_markdown, markdown_table

BEGIN = "<!-- answer: generated from reports/ by `python -m l2g.readme`; edit reports, not this -->"
END = "<!-- /answer -->"
#: The benchmark the answer is about: the first of these with a committed report.
LEAD = ("gpnet", "procedural")
HEADLINE_CELLS = [("simulation_success", "top10"), ("simulation_success", "top100"),
                  ("coverage", "top10"), ("coverage", "top100")]


def lead_benchmark(reports_root: str | Path = "reports") -> str:
    """The first benchmark of :data:`LEAD` with a Table 5.1 under ``reports_root``."""
    for name in LEAD:
        if (Path(reports_root) / name / "table_5_1.csv").is_file():
            return name
    raise ValueError(f"{reports_root}: no benchmark report ({', '.join(f'{b}/table_5_1.csv' for b in LEAD)}); "
                     "run `dvc repro` first")


def answer_block(reports: str | Path) -> str:
    """The README's answer: Table 5.1's headline cells and the verdicts, from one
    benchmark's report folder (``reports/<benchmark>``)."""
    reports = Path(reports)
    t51 = pd.read_csv(reports / "table_5_1.csv")
    claims = C.claims_from_table(pd.read_csv(reports / "claims.csv"))
    rows = []
    for run, g in t51.groupby("run", sort=False):
        cells = g.set_index(["source", "metric"])
        thesis = lambda m, c: (f" ({pct(cells.loc[('thesis', m), c])})"  # noqa: E731
                               if ("thesis", m) in cells.index and pct(cells.loc[("thesis", m), c]) else "")
        rows.append([run, *(pct(cells.loc[("ours", m), c]) + thesis(m, c) for m, c in HEADLINE_CELLS)])
    table = markdown_table([f"Table 5.1, `{reports.name}` test objects: ours (thesis)", "simulation success, top 10 %",
                            "top 100 %", "coverage, top 10 %", "top 100 %"], rows)
    return (f"{BEGIN}\n{table}\n" + verdicts_markdown(claims) + f"{END}")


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
    if not check and new != text:
        readme.write_text(new)
    return new == text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m l2g.readme", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when the block is stale")
    ap.add_argument("--readme", default="README.md")
    ap.add_argument("--reports", default="reports")
    args = ap.parse_args(argv)
    current = update(args.readme, args.reports, check=args.check)
    if args.check and not current:
        print(f"{args.readme}: the answer block differs from {args.reports}/ (run python -m l2g.readme)",
              file=sys.stderr)
        return 1
    print(f"{args.readme}: answer block {'up to date' if current else 'rewritten'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
