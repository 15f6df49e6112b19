"""The thesis' claims on the report's runs (the statistics: :mod:`l2g.claims`) and how
the report presents them: the verdicts, each claim's quantities, the summary line."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from l2g import claims as C
from l2g.report.markdown import markdown_table, pct, pp
from l2g.report.runs import Runs
from l2g.report.thesis import THESIS_5_3, thesis_by_name, thesis_quantities


def build_claims(params, runs: Runs, per_view: dict, timing: pd.DataFrame, thesis: dict) -> list[C.Claim]:
    """The thesis' claims from the per-view rows {(run id, split): rows} and per-object
    times; Table 5.4's claim is made for each classifier variant (none listed: none made)."""
    seed = params.seed
    by_name = thesis_by_name(thesis)
    t51, t52, t54 = (thesis_quantities(by_name[k]) for k in ("5.1", "5.2", "5.4"))
    gpnet, l2g = runs.headline
    ours = (runs.name(l2g), per_view[(l2g, "test")])
    gpnets = {runs.name(r): per_view[(r, "test")] for r in runs.table_5_1
              if params.train.configurations[r]["method"] == "gpnet"}
    out = [
        C.outperforms("table_5_1", f"{ours[0]} outperforms GPNet on every metric (Table 5.1)", "every",
                      ours, gpnets, seed, t51),
        C.more_stable(ours, gpnets, seed, t51),
        C.outperforms("table_5_2", f"{ours[0]} outperforms GPNet on most metrics under domain shift (Table 5.2)",
                      "most", (runs.name(l2g), per_view[(l2g, "shift")]),
                      {runs.name(gpnet): per_view[(gpnet, "shift")]}, seed, t52),
    ]
    times = {m: g.set_index("shape")["seconds"] for m, g in timing.groupby("method")}
    if {"L2G", "GPNet"} <= set(times):
        out.append(C.faster(("L2G", times["L2G"]), ("GPNet", times["GPNet"]), seed,
                            thesis_ratio=THESIS_5_3["GPNet"][2] / THESIS_5_3["L2G"][2]))
    for i, variant in enumerate(runs.variants):
        out.append(C.outperforms("table_5_4" if i == 0 else f"table_5_4_{variant}",
                                 f"The classifier variant ({runs.name(variant)}) improves on the base model "
                                 "(Table 5.4)", "most", (runs.name(variant), per_view[(variant, "test")]),
                                 {runs.name(runs.base): per_view[(runs.base, "test")]}, seed, t54))
    return out


def report_claims(params, runs: Runs, per_view: dict, timing: pd.DataFrame, thesis: dict) -> list[C.Claim]:
    """:func:`build_claims` over every seed; with several seeds each claim also carries the
    verdict its first seed alone gives (``first_seed``)."""
    claims = build_claims(params, runs, per_view, timing, thesis)
    seeds = params.seeds
    if len(seeds) > 1:
        alone = {k: pv[pv["seed"] == seeds[0]].drop(columns="seed") for k, pv in per_view.items()}
        first = {c.key: c.verdict for c in build_claims(params, runs, alone, timing, thesis)}
        claims = [dataclasses.replace(c, first_seed=(seeds[0], first[c.key])) for c in claims]
    return claims


# --------------------------------------------------------------------------- Markdown
def claims_markdown(claims: list[C.Claim], n_seeds: int = 1) -> str:
    parts = ["## Claims\n", f"**Decision rule.** {C.decision_rule(n_seeds)}\n"]
    for c in claims:
        rule = "every quantity" if c.rule == "every" else "most quantities"
        parts.append(f"### {c.text}: **{c.verdict}**\n\nRule: {rule} above the threshold. "
                     f"On the thesis' own numbers (point values, no interval): {c.thesis_verdict}.\n")
        fmt = _claim_format(c)
        rows = [[q.label, fmt(q.estimate) or "n/a", f"[{fmt(q.low)}, {fmt(q.high)}]" if fmt(q.low) else "n/a",
                 fmt(q.threshold) if c.unit == "x" else "0", q.side, fmt(q.thesis)] for q in c.quantities]
        unit = "ratio" if c.unit == "x" else "difference, percentage points"
        parts.append(markdown_table([f"quantity ({unit})", "ours", "95 % CI", "threshold", "side", "thesis"], rows))
    return "\n".join(parts)


def _claim_format(claim: C.Claim):
    if claim.unit == "x":
        return lambda v: "" if pd.isna(v) else f"{v:.1f}x"
    return pp


def _to_decide(claim: C.Claim) -> str:
    if claim.verdict != C.INCONCLUSIVE:
        return ""
    growth, verdict = C.samples_to_decide(claim)
    return "never (an estimate on its threshold)" if not np.isfinite(growth) else f"~{growth:.1f}x: {verdict}"


def _closest_call(claim: C.Claim) -> C.Quantity:
    """The quantity nearest to its threshold (relative to its interval): it decides the verdict."""
    return min(claim.quantities, key=lambda q: abs(q.estimate - q.threshold) / max(q.high - q.low, 1e-12)
               if not np.isnan(q.estimate) else np.inf)


def _verdict_row(claim: C.Claim, first_seed_column: bool) -> list[str]:
    fmt, q = _claim_format(claim), _closest_call(claim)
    first_seed = [claim.first_seed[1] if claim.first_seed else ""] if first_seed_column else []
    return [claim.text, f"**{claim.verdict}**", *first_seed,
            f"{sum(x.side == 'above' for x in claim.quantities)} of {len(claim.quantities)}", q.label,
            f"{fmt(q.estimate)} [{fmt(q.low)}, {fmt(q.high)}]", _to_decide(claim)]


def verdicts_markdown(claims: list[C.Claim]) -> str:
    """One line per claim: its verdict, the verdict its first seed alone gives (several
    seeds), the quantity that decides it with its interval, and for an inconclusive claim
    the growth in seeds x objects that would decide it (:func:`l2g.claims.samples_to_decide`)."""
    several = next((c.first_seed[0] for c in claims if c.first_seed), None)
    rows = [_verdict_row(c, several is not None) for c in claims]
    return (markdown_table(["claim", "verdict", *([f"seed {several} alone"] if several is not None else []),
                            "quantities above threshold", "closest call", "ours [95 % CI]",
                            "seeds x objects to decide"], rows)
            + "\n*Seeds x objects to decide*: for an inconclusive claim, how many times today's seeds x "
            "objects would decide it, and how, were its estimates to stay and its intervals narrow as "
            "1/sqrt(n).\n")


def summary_line(claims: list, t51: pd.DataFrame, l2g: str) -> str:
    """The report stage's `summary:` line (l2g.pipeline repeats it): the verdicts and L2G's headline figure."""
    verdicts = [c.verdict for c in claims]
    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in (C.HOLDS, C.INCONCLUSIVE, C.FAILS))
    row = t51[(t51["run"] == l2g) & (t51["source"] == "ours") & (t51["metric"] == "simulation_success")]
    value = pct(row["top10"].iloc[0]) if len(row) else ""
    return (f"summary: {len(claims)} claims ({counts}); {l2g} simulation success top 10 % "
            + (f"{value} %" if value else "n/a (no grasp)"))
