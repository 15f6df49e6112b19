"""Claims and their verdicts on synthetic per-object results whose answer is known."""
import numpy as np
import pandas as pd
import pytest

from l2g import claims as C
from l2g.metrics import METRICS, PERCENT_COLUMNS

SHAPES = [f"obj_{i:02d}" for i in range(30)]


def per_view(values) -> pd.DataFrame:
    """Per-view rows, two identical views per object; `values(metric, column, i)` -> value."""
    rows = [{"shape": s, "view": v, "metric": m, **{c: values(m, c, i) for c in PERCENT_COLUMNS}}
            for i, s in enumerate(SHAPES) for v in range(2) for m in METRICS]
    return pd.DataFrame(rows)


BASE = per_view(lambda m, c, i: 0.5 + 0.01 * (i % 7))


@pytest.mark.parametrize("sides,rule,expected", [
    (["above"] * 3, "every", C.HOLDS), (["above", "below", "above"], "every", C.FAILS),
    (["above", "undecided", "above"], "every", C.INCONCLUSIVE),
    (["above", "above", "undecided"], "most", C.HOLDS), (["below", "below", "above", "above"], "most", C.FAILS),
    (["above", "below", "undecided"], "most", C.INCONCLUSIVE)])
def test_decision_rule(sides, rule, expected):
    assert C.decide(sides, rule) == expected


def test_unknown_rule_is_a_value_error():
    with pytest.raises(ValueError, match="unknown rule"):
        C.decide(["above"], "some")


def test_outperforms_holds_fails_and_is_inconclusive():
    better = per_view(lambda m, c, i: 0.5 + 0.01 * (i % 7) + 0.2)
    claim = C.outperforms("t", "t", "every", ("A", better), {"B": BASE}, seed=0)
    assert claim.verdict == C.HOLDS and len(claim.quantities) == 12
    assert all(q.estimate == pytest.approx(0.2) and q.low > 0 for q in claim.quantities)

    worse_coverage = per_view(lambda m, c, i: 0.5 + 0.01 * (i % 7) + (-0.2 if m == "coverage" else 0.2))
    assert C.outperforms("t", "t", "every", ("A", worse_coverage), {"B": BASE}, seed=0).verdict == C.FAILS
    # ... but it still wins 8 of 12 quantities: "most" holds.
    assert C.outperforms("t", "t", "most", ("A", worse_coverage), {"B": BASE}, seed=0).verdict == C.HOLDS

    # Differences of +-0.1 alternating over objects: mean 0, the interval straddles 0.
    even = per_view(lambda m, c, i: 0.5 + 0.01 * (i % 7) + (0.1 if i % 2 else -0.1))
    claim = C.outperforms("t", "t", "every", ("A", even), {"B": BASE}, seed=0)
    assert claim.verdict == C.INCONCLUSIVE
    assert all(q.low < 0 < q.high and q.estimate == pytest.approx(0) for q in claim.quantities)


def test_bootstrap_is_paired_seeded_and_deterministic():
    a = pd.Series(np.linspace(0, 1, 30), index=SHAPES)
    # b = a + 0.05 on every object: a paired bootstrap has no spread at all.
    assert C.paired_difference(a + 0.05, a, seed=3) == pytest.approx((0.05, 0.05, 0.05))
    noisy = a + np.random.default_rng(1).normal(0, 0.1, 30)
    assert C.paired_difference(noisy, a, seed=3) == C.paired_difference(noisy, a, seed=3)
    assert C.paired_difference(noisy, a, seed=3) != C.paired_difference(noisy, a, seed=4)


def test_interval_is_the_95_percent_bootstrap_of_the_mean_difference():
    """Differences of +-0.1 over 30 objects (mean 0.05, sd 0.1): the mean of 30 resampled
    objects has a standard error of 0.1 / sqrt(30), so its central 95 % spans
    +-1.96 of them (a 90 % interval would span +-1.64, a 50 % one +-0.67)."""
    a = pd.Series(np.linspace(0, 1, 30), index=SHAPES)
    d = 0.05 + np.where(np.arange(30) % 2, 0.1, -0.1)
    est, lo, hi = C.paired_difference(a + d, a, seed=0)
    assert est == pytest.approx(0.05)
    half = 1.96 * 0.1 / np.sqrt(30)
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.08)
    assert (lo + hi) / 2 == pytest.approx(0.05, abs=0.2 * half)


def test_nan_objects_are_left_out_like_the_averages():
    a = pd.Series([1.0, np.nan, 1.0, 1.0], index=SHAPES[:4])
    b = pd.Series([0.0, 0.0, 0.0, 0.0], index=SHAPES[:4])
    est, lo, hi = C.paired_difference(a, b, seed=0)
    assert est == lo == hi == 1.0


def test_stability_claim():
    flat = per_view(lambda m, c, i: 0.8)
    dropping = per_view(lambda m, c, i: 0.8 - (0.3 if c == "top100" else 0.0) + 0.01 * (i % 5))
    claim = C.more_stable(("L2G", flat), {"GPNet": dropping}, seed=0)
    assert claim.verdict == C.HOLDS and claim.quantities[0].estimate == pytest.approx(0.3)
    assert C.more_stable(("L2G", dropping), {"GPNet": flat}, seed=0).verdict == C.FAILS
    assert C.more_stable(("L2G", flat), {"GPNet": flat}, seed=0).verdict == C.INCONCLUSIVE


@pytest.mark.parametrize("slow,expected", [(50.0, C.HOLDS), (10.0, C.FAILS), (None, C.INCONCLUSIVE)])
def test_speed_claim(slow, expected):
    fast = pd.Series(1.0, index=SHAPES)
    # None: 10 s and 30 s alternating, a mean ratio of exactly 20 with an interval around it.
    slow_s = pd.Series([10.0, 30.0] * 15, index=SHAPES) if slow is None else pd.Series(slow, index=SHAPES)
    claim = C.faster(("L2G", fast), ("GPNet", slow_s), seed=0, thesis_ratio=128.0)
    assert claim.verdict == expected
    assert claim.thesis_verdict == C.HOLDS
    q = claim.quantities[0]
    assert q.low <= q.estimate <= q.high and q.threshold == 20


def test_thesis_verdict_from_the_published_values():
    thesis = {(lab, m, c): v for lab, v in (("A", 0.6), ("B", 0.5)) for m in METRICS for c in PERCENT_COLUMNS}
    claim = C.outperforms("t", "t", "every", ("A", BASE), {"B": BASE}, seed=0, thesis=thesis)
    assert claim.thesis_verdict == C.HOLDS and claim.verdict == C.INCONCLUSIVE
    table = C.claims_table([claim])
    assert len(table) == 12 and np.allclose(table["thesis"], 0.1)
