"""Claims and their verdicts on synthetic per-object results whose answer is known."""
import dataclasses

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


@pytest.mark.parametrize("n", [2, 4, 6])
def test_most_needs_more_than_half_above(n):
    """A claim about "most" quantities: exactly half of them above is no majority (the
    rest undecided: inconclusive; the rest below: does not hold); one more above holds."""
    half = n // 2
    assert C.decide(["above"] * half + ["undecided"] * half, "most") == C.INCONCLUSIVE
    assert C.decide(["above"] * half + ["below"] * half, "most") == C.FAILS
    assert C.decide(["above"] * (half + 1) + ["undecided"] * (half - 1), "most") == C.HOLDS


def _claim_on_thesis_values(rule, values, threshold=0.0):
    """A claim whose quantities' published (thesis) values are `values`; the intervals are
    all undecided, so only the thesis verdict is at stake."""
    quantities = [C.Quantity(f"q{i}", 0.0, -1.0, 1.0, threshold=threshold, thesis=v) for i, v in enumerate(values)]
    return C.Claim("t", "t", rule, quantities)


def test_the_thesis_verdict_of_most_needs_more_than_half_above():
    """The report's verdict on the thesis' own numbers: with exactly half of a "most"
    claim's published quantities above the threshold the claim does not hold."""
    assert _claim_on_thesis_values("most", [0.1, 0.2, -0.1, -0.2]).thesis_verdict == C.FAILS
    assert _claim_on_thesis_values("most", [0.1, -0.1]).thesis_verdict == C.FAILS
    assert _claim_on_thesis_values("most", [0.1, 0.2, 0.3, -0.2]).thesis_verdict == C.HOLDS
    assert _claim_on_thesis_values("most", [0.1, 0.2, -0.1]).thesis_verdict == C.HOLDS
    # on its threshold is not above it (20x for the speed ratio)
    assert _claim_on_thesis_values("most", [20.0, 30.0, 20.0], threshold=20.0).thesis_verdict == C.FAILS
    # "every": one published quantity not above is enough to fail
    assert _claim_on_thesis_values("every", [0.1, 0.2, 0.3, -0.2]).thesis_verdict == C.FAILS
    assert _claim_on_thesis_values("every", [0.1, 0.2]).thesis_verdict == C.HOLDS
    # the verdict survives the claims.csv round trip the report reads
    claim = _claim_on_thesis_values("most", [0.1, 0.2, -0.1, -0.2])
    (back,) = C.claims_from_table(C.claims_table([claim]))
    assert back.thesis_verdict == C.FAILS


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



def test_speed_claim_names_its_methods_and_resamples_with_its_seed_and_n_boot():
    rng = np.random.default_rng(5)
    fast = pd.Series(rng.uniform(0.5, 1.5, len(SHAPES)), index=SHAPES)
    slow = pd.Series(rng.uniform(10.0, 40.0, len(SHAPES)), index=SHAPES)
    claim = C.faster(("L2G", fast), ("GPNet", slow), seed=3, n_boot=300)
    q = claim.quantities[0]
    assert (claim.key, claim.rule, claim.unit) == ("speed", "every", "x")
    assert q.label == "mean time GPNet / mean time L2G"
    assert claim.text == ("L2G is dozens of times faster than GPNet (read as: at least 20x, "
                          "ratio of the mean per-object inference times)")
    assert (q.estimate, q.low, q.high) == C.paired_ratio(slow, fast, 3, 300)
    assert (q.low, q.high) != C.paired_ratio(slow, fast, 3)[1:]          # n_boot is used


def test_stability_claim_names_its_quantity_and_takes_the_thesis_drops_and_n_boot():
    flat = per_view(lambda m, c, i: 0.8 + 0.01 * (i % 3))
    dropping = per_view(lambda m, c, i: 0.8 - (0.3 + 0.02 * (i % 4) if c == "top100" else 0.0))
    thesis = {("L2G", "simulation_success", "top10"): 0.9, ("L2G", "simulation_success", "top100"): 0.85,
              ("GPNet", "simulation_success", "top10"): 0.8, ("GPNet", "simulation_success", "top100"): 0.6}
    claim = C.more_stable(("L2G", flat), {"GPNet": dropping}, seed=0, thesis=thesis, n_boot=300)
    q = claim.quantities[0]
    assert claim.key == "stability" and claim.text == (
        "L2G's simulation success stays more stable than GPNet's as lower-scored grasps are included "
        "(its drop from top 10 % to top 100 % is smaller)")
    assert q.label == "drop top 10 % -> top 100 % of GPNet - drop of L2G"
    assert q.thesis == pytest.approx((0.8 - 0.6) - (0.9 - 0.85))
    assert (q.estimate, q.low, q.high) == C.drop_difference(flat, dropping, 0, n_boot=300)
    assert (q.low, q.high) != C.drop_difference(flat, dropping, 0)[1:]          # n_boot is used


def test_outperforms_names_each_quantity_and_resamples_with_its_n_boot():
    a = per_view(lambda m, c, i: 0.7 + 0.01 * (i % 4))
    b = per_view(lambda m, c, i: 0.5 + 0.01 * (i % 3))
    a["k10"], b["k10"] = a["top10"], b["top10"]
    claim = C.outperforms("k", "A beats B", "every", ("A", a), {"B": b}, seed=1, columns=("top10", "k10"),
                          n_boot=300)
    assert (claim.key, claim.text) == ("k", "A beats B")
    assert [q.label for q in claim.quantities] == [f"A - B, {m.replace('_', ' ')}, {c}" for m in METRICS
                                                   for c in ("top 10 %", "first 10")]
    first = claim.quantities[0]
    want = C.paired_difference(C.per_object(a, METRICS[0], "top10"), C.per_object(b, METRICS[0], "top10"), 1, 300)
    assert (first.estimate, first.low, first.high) == want


def test_per_object_is_sorted_by_shape_and_seed():
    rows = pd.DataFrame({"shape": ["b", "a", "b", "a"], "view": [0, 0, 1, 1], "metric": "coverage",
                         "top10": [1.0, 0.0, 0.5, 0.5]})
    assert C.per_object(rows, "coverage", "top10").index.tolist() == ["a", "b"]
    table = C.per_object(rows.assign(seed=[1, 1, 0, 0]), "coverage", "top10")
    assert table.index.tolist() == [0, 1] and table.columns.tolist() == ["a", "b"]
    assert table.loc[1].tolist() == [0.0, 1.0]

def test_thesis_verdict_from_the_published_values():
    thesis = {(lab, m, c): v for lab, v in (("A", 0.6), ("B", 0.5)) for m in METRICS for c in PERCENT_COLUMNS}
    claim = C.outperforms("t", "t", "every", ("A", BASE), {"B": BASE}, seed=0, thesis=thesis)
    assert claim.thesis_verdict == C.HOLDS and claim.verdict == C.INCONCLUSIVE
    table = C.claims_table([claim])
    assert len(table) == 12 and np.allclose(table["thesis"], 0.1)


# --------------------------------------------------------------------------- several seeds
def seeded(*frames) -> pd.DataFrame:
    """Per-view rows of several seeds: frame k gets ``seed`` = k."""
    return pd.concat([f.assign(seed=k) for k, f in enumerate(frames)], ignore_index=True)


def _ref_means(v, idx):
    """Today's (objects-only) claims._means, copied so that the reference cannot drift."""
    v = v[idx]
    ok = ~np.isnan(v)
    count = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.where(ok, v, 0.0).sum(axis=1) / np.maximum(count, 1), np.nan)


def _reference(series, combine, seed, n_boot=C.N_BOOT):
    """The objects-only bootstrap as it stood before seeds: per-object Series -> (est, low, high)."""
    shapes = sorted(set().union(*(s.index for s in series)))
    values = [s.reindex(shapes).to_numpy(float) for s in series]
    n = len(shapes)
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    est = combine(*(float(_ref_means(v, np.arange(n)[None])[0]) for v in values))
    boots = combine(*(_ref_means(v, idx) for v in values))
    boots = boots[~np.isnan(boots)]
    a = (1 - 0.95) / 2                    # as the old code had it (0.025000000000000022, not 0.025)
    return est, float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))


def _noisy(shift: float, nan_every: int = 0, rng_seed: int = 0, sd: float = 0.2) -> pd.DataFrame:
    """Per-view rows, two views per object that differ, some cells NaN."""
    rng = np.random.default_rng(rng_seed)
    rows = [{"shape": s, "view": v, "metric": m,
             **{c: np.nan if nan_every and (i + v) % nan_every == 0 else 0.5 + shift + sd * rng.standard_normal()
                for c in PERCENT_COLUMNS}}
            for i, s in enumerate(SHAPES) for v in range(2) for m in METRICS]
    return pd.DataFrame(rows)


def _obj(df, metric="coverage", col="top10"):
    rows = df[df["metric"] == metric]
    return rows.groupby("shape")[col].mean()


@pytest.mark.parametrize("seed_column", [None, 0, 7])
@pytest.mark.parametrize("boot_seed", [0, 11])
def test_one_seed_is_bit_identical_to_the_objects_only_bootstrap(seed_column, boot_seed):
    # Guards against any change of the one-seed numbers: a different RNG stream or draw
    # order for the objects, seed draws taken from the object stream, a different NaN
    # handling or summation order. Exact equality, no tolerance.
    a, b = _noisy(0.1, nan_every=5, rng_seed=1), _noisy(0.0, nan_every=7, rng_seed=2)
    ref = {"diff": _reference([_obj(a), _obj(b)], lambda x, y: x - y, boot_seed),
           "ratio": _reference([_obj(a), _obj(b)], lambda x, y: x / y, boot_seed),
           "drop": _reference([_obj(a, "simulation_success", "top10"), _obj(a, "simulation_success", "top100"),
                               _obj(b, "simulation_success", "top10"), _obj(b, "simulation_success", "top100")],
                              lambda a1, a2, b1, b2: (b1 - b2) - (a1 - a2), boot_seed),
           "cell": _reference([_obj(a)], lambda x: x, boot_seed)[1:]}
    if seed_column is not None:
        a, b = a.assign(seed=seed_column), b.assign(seed=seed_column)
    pa, pb = C.per_object(a, "coverage", "top10"), C.per_object(b, "coverage", "top10")
    assert C.paired_difference(pa, pb, boot_seed) == ref["diff"]
    assert C.paired_ratio(pa, pb, boot_seed) == ref["ratio"]
    assert C.drop_difference(a, b, boot_seed) == ref["drop"]
    assert C.object_interval(a, "coverage", "top10", boot_seed) == ref["cell"]
    q = C.outperforms("t", "t", "every", ("A", a), {"B": b}, seed=boot_seed).quantities[
        list(METRICS).index("coverage") * len(PERCENT_COLUMNS) + list(PERCENT_COLUMNS).index("top10")]
    assert (q.estimate, q.low, q.high) == ref["diff"]


def test_one_seed_decision_rule_is_unchanged_and_several_seeds_say_so():
    # Guards against the report printing the objects-only rule for runs of several seeds
    # (or the one-seed text changing).
    assert C.decision_rule(1) == C.DECISION_RULE == C.decision_rule()      # one seed by default
    assert "over the test objects (2000 resamples" in C.DECISION_RULE and "seeds" not in C.DECISION_RULE
    assert "over the 3 training seeds and the test objects" in C.decision_rule(3)


def test_seed_offsets_widen_the_interval():
    # Guards against ignoring the seeds in the resamples (always averaging all of them) and
    # against drawing a seed afresh for each object (runs nested in objects, as rliable's
    # task bootstrap does): a seed's offset would then average out over the 30 objects and
    # widen the interval by about 14 % here, against 120 % with the seeds drawn once per resample.
    b = _noisy(0.0, rng_seed=2, sd=0.1)
    a1 = _noisy(0.1, rng_seed=1, sd=0.1)
    a2 = seeded(_noisy(0.15, rng_seed=1, sd=0.1), _noisy(0.05, rng_seed=1, sd=0.1))  # a1 +- 0.05
    est1, lo1, hi1 = C.paired_difference(_obj(a1), _obj(b), 0)
    est2, lo2, hi2 = C.paired_difference(C.per_object(a2, "coverage", "top10"), _obj(b), 0)
    assert est2 == pytest.approx(est1)
    assert hi2 - lo2 > 1.5 * (hi1 - lo1)


def test_identical_seeds_keep_the_one_seed_interval():
    # Guards against seeds adding spread where they do not differ, and against the seed
    # draws shifting the object draws (e.g. seeds drawn first from the object generator:
    # a slightly different interval).
    a, b = _noisy(0.1, rng_seed=1), _noisy(0.0, rng_seed=2)
    one = C.paired_difference(_obj(a), _obj(b), 3)
    two = C.paired_difference(C.per_object(seeded(a, a), "coverage", "top10"),
                              C.per_object(seeded(b, b, b), "coverage", "top10"), 3)
    assert two == pytest.approx(one, rel=1e-9)


def test_estimate_is_the_mean_over_seeds_of_the_object_means():
    # Guards against pooling all (seed, object) values into one mean: here that gives
    # 30 / 40 = 0.75, the mean over seeds of the per-seed means 0.5.
    full = pd.Series(1.0, index=SHAPES)
    part = pd.Series(0.0, index=SHAPES[:10])
    a = pd.DataFrame([full, part], index=[0, 1])          # seeds x shapes, NaN where seed 1 lacks an object
    zero = pd.Series(0.0, index=SHAPES)
    assert C.paired_difference(a, zero, 0)[0] == pytest.approx(0.5)
    assert C.object_interval(seeded(per_view(lambda m, c, i: 0.2), per_view(lambda m, c, i: 0.6)),
                             "coverage", "top10", 0) == pytest.approx((0.2, 0.6))
    # The ratio (the speed claim's form) takes seeds the same way: mean over seeds 2 / 1.
    times = pd.DataFrame([pd.Series(1.0, index=SHAPES), pd.Series(3.0, index=SHAPES)])
    assert C.paired_ratio(times, pd.Series(1.0, index=SHAPES), 0) == pytest.approx((2.0, 1.0, 3.0))


def test_seeds_are_drawn_apart_for_each_method():
    # Guards against one seed draw shared by both methods: with the same +-0.05 seed
    # offsets on both sides the offsets would then cancel in every resample and leave a
    # zero-width interval; drawn apart, the difference of drawn offsets spans +-0.1.
    base = _noisy(0.0, rng_seed=1)
    two = seeded(_noisy(0.05, rng_seed=1), _noisy(-0.05, rng_seed=1))
    est, lo, hi = C.paired_difference(C.per_object(two, "coverage", "top10"),
                                      C.per_object(two, "coverage", "top10"), 0)
    assert est == pytest.approx(0) and C.paired_difference(_obj(base), _obj(base), 0) == (0, 0, 0)
    assert lo == pytest.approx(-0.1) and hi == pytest.approx(0.1)


def test_the_resamples_are_fixed_streams_of_objects_and_of_each_method_s_seeds():
    """Objects are drawn with replacement from the claims' seed, one object too; each method's
    seeds from a stream of its own, the same on every call."""
    assert C.resample(1, 0, 5).tolist() == [[0]] * 5
    with pytest.raises(ValueError, match="no objects"):
        C.resample(0, 0, 5)
    draws = C.resample_seeds(3, 7, 0, 400)
    assert draws.shape == (400, 3) and set(np.unique(draws)) == {0, 1, 2}
    assert np.array_equal(draws, C.resample_seeds(3, 7, 0, 400))
    assert not np.array_equal(draws, C.resample_seeds(3, 7, 1, 400))


def test_a_resample_s_value_is_the_mean_over_its_drawn_seeds_of_each_one_s_mean_over_the_drawn_objects():
    values = np.array([[1.0, 2.0, 3.0], [10.0, 20.0, 30.0]])           # 2 seeds x 3 objects
    objects = np.array([[0, 1, 2], [2, 2, 2]])                          # 2 resamples
    seeds = np.array([[0, 1], [1, 1]])
    # seed means 2 / 20 and 3 / 30; drawn seeds (0, 1) -> 11, (1, 1) -> 30
    np.testing.assert_array_equal(C._seed_means(values, objects, seeds), [11.0, 30.0])
    # NaN left out: a seed with no value on the drawn objects drops out, all NaN is NaN
    holed = np.array([[np.nan, np.nan, 3.0], [10.0, np.nan, 30.0]])
    np.testing.assert_array_equal(C._seed_means(holed, np.array([[0, 1, 0], [1, 1, 1]]), seeds)[:1], [10.0])
    assert np.isnan(C._seed_means(holed, np.array([[0, 1, 0], [1, 1, 1]]), seeds)[1])


def test_runs_are_paired_by_object_name_whatever_their_order_or_objects():
    a = pd.Series({"mug": 0.2, "box": 0.4, "can": 0.9})
    est, lo, hi = C.paired_difference(a, a[::-1], 0, 300)              # the same run, listed backwards
    assert (est, lo, hi) == (0.0, 0.0, 0.0)
    b = pd.Series({"box": 0.4, "can": 0.9, "jar": 0.5})                 # one object each the other lacks
    est, lo, hi = C.paired_difference(a, b, 0, 300)
    assert est == pytest.approx(0.5 - 0.6) and lo <= est <= hi


def test_drop_uses_one_seed_draw_per_method_for_both_columns():
    # Guards against drawing seeds per table rather than per method: a seed's offset,
    # the same at top 10 % and top 100 %, cancels in its own drop only when both columns
    # see the same drawn seeds; then the interval is the one-seed one.
    flat = per_view(lambda m, c, i: 0.8)
    dropping = per_view(lambda m, c, i: 0.8 - (0.3 if c == "top100" else 0.0) + 0.01 * (i % 5))
    shifted = seeded(per_view(lambda m, c, i: 0.9), per_view(lambda m, c, i: 0.7))   # flat +- 0.1
    one = C.drop_difference(flat, dropping, 0)
    two = C.drop_difference(shifted, dropping, 0)
    assert two == pytest.approx(one, rel=1e-9) and one[0] == pytest.approx(0.3)
    # ... and for the second method (b) as for the first
    assert C.drop_difference(dropping, shifted, 0) == pytest.approx(C.drop_difference(dropping, flat, 0), rel=1e-9)
    claim = C.more_stable(("L2G", shifted), {"GPNet": seeded(dropping, dropping)}, seed=0)
    assert claim.verdict == C.HOLDS


# --------------------------------------------------------------------------- what would decide
def _claim(rule: str, *intervals) -> C.Claim:
    return C.Claim("k", "k", rule, [C.Quantity(f"q{i}", e, lo, hi) for i, (e, lo, hi) in enumerate(intervals)])


def test_samples_to_decide_narrows_each_interval_as_one_over_root_n():
    # 2 [-1, 5]: the lower half-width 3 must shrink to the gap 2, (3/2)^2 = 2.25 times the samples
    assert C.samples_to_decide(_claim("every", (2.0, -1.0, 5.0))) == (2.25, C.HOLDS)
    # below the threshold the upper half-width counts: -2 [-9, 1] -> (3/2)^2, does not hold
    assert C.samples_to_decide(_claim("every", (-2.0, -9.0, 1.0))) == (2.25, C.FAILS)
    # an estimate on its threshold is never decided; a decided claim needs nothing more
    assert C.samples_to_decide(_claim("every", (0.0, -1.0, 1.0))) == (np.inf, C.INCONCLUSIVE)
    assert C.samples_to_decide(_claim("every", (2.0, 1.0, 3.0))) == (1.0, C.HOLDS)


def test_samples_to_decide_follows_the_claims_rule():
    # above already, above at 4x, above at 9x, below at 16x
    qs = [(2.0, 1.0, 3.0), (1.0, -1.0, 2.0), (1.0, -2.0, 2.0), (-1.0, -2.0, 3.0)]
    # every: the one quantity below decides first that it does not hold ... at 16x
    assert C.samples_to_decide(_claim("every", *qs)) == (16.0, C.FAILS)
    # most (4 quantities): 3 above at 9x, more than half
    assert C.samples_to_decide(_claim("most", *qs)) == (9.0, C.HOLDS)
    # every, without the one below: holds once all three are above, at 9x
    assert C.samples_to_decide(_claim("every", *qs[:3])) == (9.0, C.HOLDS)


def test_the_first_seeds_verdict_survives_the_claims_csv(tmp_path):
    one = _claim("every", (2.0, -1.0, 5.0))
    several = C.Claim("s", "s", "every", [C.Quantity("q", 2.0, 1.0, 3.0)], first_seed=(0, C.INCONCLUSIVE))
    C.claims_table([one, several]).to_csv(tmp_path / "claims.csv", index=False)
    back = {c.key: c for c in C.claims_from_table(pd.read_csv(tmp_path / "claims.csv"))}
    assert back["k"].first_seed is None and back["s"].first_seed == (0, C.INCONCLUSIVE)
    assert back["s"].verdict == C.HOLDS



def test_samples_to_decide_measures_gaps_from_the_threshold_and_never_below_one():
    # a speed ratio 30 [5, 45] against 20x: the lower half-width 25 must shrink to the gap 10, (25/10)^2
    ratio = C.Quantity("ratio", 30.0, 5.0, 45.0, threshold=20.0)
    assert C.samples_to_decide(C.Claim("speed", "s", "every", [ratio])) == (6.25, C.HOLDS)
    # most of 3: one above already (its growth is 1, not less), one above at 1.5x, one never
    qs = [C.Quantity("a", 2.0, 1.0, 3.0), C.Quantity("b", 1.0, 1.0 - np.sqrt(1.5), 2.0),
          C.Quantity("c", 0.0, -1.0, 1.0)]
    assert C.samples_to_decide(C.Claim("m", "m", "most", qs)) == (pytest.approx(1.5), C.HOLDS)


def test_the_claims_csv_keeps_every_field_and_the_claims_order(tmp_path):
    speed = C.Claim("speed", "fast", "every", [C.Quantity("ratio", 30.0, 25.0, 35.0, 20.0, 128.0)], unit="x")
    most = C.Claim("a_most", "most", "most", [C.Quantity("q0", 0.1, 0.05, 0.2, thesis=0.1),
                                             C.Quantity("q1", -0.1, -0.2, 0.05, thesis=-0.1)])
    table = C.claims_table([speed, most])
    assert table["side"].tolist() == ["above", "above", "undecided"]
    # a reader of the CSV sees each claim's verdict and the thesis' beside every quantity
    assert table["verdict"].tolist() == [speed.verdict, most.verdict, most.verdict]
    assert table["thesis_verdict"].tolist() == [speed.thesis_verdict, most.thesis_verdict, most.thesis_verdict]
    assert table["quantity"].tolist() == ["ratio", "q0", "q1"]
    table.to_csv(tmp_path / "claims.csv", index=False)
    back = C.claims_from_table(pd.read_csv(tmp_path / "claims.csv"))
    assert [c.key for c in back] == ["speed", "a_most"]                  # the table's order, not sorted
    for got, want in zip(back, (speed, most)):
        assert (got.text, got.rule, got.unit, got.verdict) == (want.text, want.rule, want.unit, want.verdict)
        assert [dataclasses.astuple(q) for q in got.quantities] == [dataclasses.astuple(q) for q in want.quantities]

def test_compare_runs_averages_seeds_as_the_claims_and_pairs_the_objects():
    """compare_runs (l2g compare): A better than B by 20 points on every object is "above" at
    every metric and k; B's two seeds are averaged (seed mean of object means, an object
    one seed leaves empty left out of that seed); each row is paired_difference's."""
    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 0.7, size=len(SHAPES))
    a = per_view(lambda m, c, i: base[i] + 0.2).assign(seed=0)
    b = pd.concat([per_view(lambda m, c, i: base[i] + 0.05).assign(seed=1),
                   per_view(lambda m, c, i: base[i] - 0.05).assign(seed=3)], ignore_index=True)
    table = C.compare_runs(a, b, seed=0, n_boot=200)
    assert list(zip(table["metric"], table["column"])) == [(m, c) for m in METRICS for c in PERCENT_COLUMNS]
    assert np.allclose(table["difference"], 0.2) and np.allclose(table["a"], base.mean() + 0.2)
    assert np.allclose(table["b"], base.mean()) and np.allclose(table["a"] - table["b"], table["difference"])
    assert (table["low"] > 0).all() and set(table["side"]) == {"above"}
    assert set(C.compare_runs(b, a, seed=0, n_boot=200)["side"]) == {"below"}
    noisy = b.assign(top10=b["top10"] + rng.normal(0, 0.05, len(b)))    # intervals that move with the draws
    one = C.compare_runs(a, noisy, 3, metrics=["coverage"], columns=["top10"], n_boot=200)
    want = C.paired_difference(C.per_object(a, "coverage", "top10"), C.per_object(noisy, "coverage", "top10"), 3, 200)
    assert len(one) == 1 and tuple(one.loc[0, ["difference", "low", "high"]]) == pytest.approx(want)
    assert want != pytest.approx(C.paired_difference(C.per_object(a, "coverage", "top10"),
                                                     C.per_object(noisy, "coverage", "top10"), 4, 200))
    # seed 3 leaves the first object without a grasp: that seed's mean is over the others
    holed = b.copy()
    holed.loc[(holed["seed"] == 3) & (holed["shape"] == SHAPES[0]), PERCENT_COLUMNS] = np.nan
    got = C.compare_runs(a, holed, 0, metrics=["simulation_success"], columns=["top10"], n_boot=200).loc[0, "b"]
    assert got == pytest.approx(((base + 0.05).mean() + (base[1:] - 0.05).mean()) / 2)
    assert C.run_mean(C.per_object(holed, "simulation_success", "top10")) == pytest.approx(got)
