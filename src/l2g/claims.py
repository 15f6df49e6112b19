"""The thesis' claims, each with a verdict computed from per-object results.

Every claim rests on a few quantities (differences between two methods' averages, or a
speed ratio), each compared with a threshold (0, or 20 for "dozens of times faster").
A method's average is the mean over its training seeds of the mean over the test objects
(one seed: the mean over the objects), the report's table cell (:func:`l2g.metrics.summarize`;
:func:`run_mean`).  Each quantity gets a 95 % bootstrap confidence
interval over the objects and, with several seeds, the seeds: each of ``N_BOOT`` resamples
(fixed seed) draws the objects with replacement, the same objects for both methods and for
every quantity of a claim (paired), and for each method its seeds with replacement (drawn
apart from the objects, so that with one seed the draws are the objects-only ones); the
drawn seeds apply to every drawn object, a seed being one trained model evaluated on all
objects.  The interval is the 2.5th-97.5th percentile of the resampled quantity.

No maintained library fits this two-level paired design: ``scipy.stats.bootstrap``
resamples one axis (``paired=True``: one index array for all samples), a single level;
rliable 1.2.0's ``StratifiedBootstrap(task_bootstrap=True)`` resamples tasks but draws the
runs afresh within each task (runs nested in tasks, not one seed across all objects), gives
every array the same indices (the methods' seeds would be paired too; its independent
variant resamples no tasks) and draws from numpy's global ``np.random.choice``, not its
``random_state``.  So it is numpy here.

Decision rule (:func:`decision_rule`, printed in the report; :data:`DECISION_RULE` for one seed):

* a quantity is *above* its threshold when its whole interval is above it, *below* when
  its whole interval is below it, *undecided* otherwise;
* "every" claims: **holds** if every quantity is above; **does not hold** if some
  quantity is below; **inconclusive** otherwise;
* "most" claims: with n quantities, **holds** if more than n/2 are above; **does not
  hold** if at least n/2 are below (a majority above is then impossible); **inconclusive**
  otherwise.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from l2g.metrics import METRICS, PERCENT_COLUMNS, object_means, seed_mean

N_BOOT = 2000
LEVEL = 0.95
DOZENS = 20.0
HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive"

def decision_rule(n_seeds: int = 1) -> str:
    """The decision rule as the report prints it, for runs of `n_seeds` training seeds."""
    if n_seeds == 1:
        interval = (f"over the test objects ({N_BOOT} resamples of the objects with replacement, paired: "
                    f"the same resampled objects for both methods, fixed seed)")
    else:
        interval = (f"over the {n_seeds} training seeds and the test objects ({N_BOOT} resamples, fixed seed, "
                    f"each drawing the objects with replacement, paired: the same for both methods, and each "
                    f"method's seeds with replacement; a method's average is the mean over the drawn seeds of "
                    f"each one's mean over the drawn objects)")
    return (f"Each claim rests on quantities (a difference of two averages, or a speed ratio) with a "
            f"{LEVEL:.0%} bootstrap confidence interval {interval}. "
            f"A quantity is *above* its threshold (0, or {DOZENS:g}x for the speed ratio) when its whole "
            f"interval is above it, *below* when its whole interval is below it, else *undecided*. "
            f"Claims about **every** quantity: holds if all are above, does not hold if any is below, "
            f"else inconclusive. Claims about **most** quantities (n of them): holds if more than n/2 are "
            f"above, does not hold if at least n/2 are below, else inconclusive.")


DECISION_RULE = decision_rule(1)


@dataclasses.dataclass
class Quantity:
    label: str
    estimate: float
    low: float
    high: float
    threshold: float = 0.0
    thesis: float = np.nan       # the same quantity on the thesis' published numbers

    @property
    def side(self) -> str:
        if self.low > self.threshold:
            return "above"
        if self.high < self.threshold:
            return "below"
        return "undecided"


@dataclasses.dataclass
class Claim:
    key: str
    text: str
    rule: str                    # "every" or "most"
    quantities: list
    unit: str = "pp"             # "pp" (percentage points of a fraction) or "x" (ratio)
    #: with several seeds: (the first seed, the verdict that seed's models alone give)
    first_seed: tuple[int, str] | None = None

    @property
    def verdict(self) -> str:
        return decide([q.side for q in self.quantities], self.rule)

    @property
    def thesis_verdict(self) -> str:
        """The claim on the thesis' own point values (no interval): holds / does not hold / n/a."""
        vals = [(q.thesis, q.threshold) for q in self.quantities]
        if any(np.isnan(v) for v, _ in vals):
            return "n/a"
        above = sum(v > t for v, t in vals)
        ok = above == len(vals) if self.rule == "every" else above > len(vals) / 2
        return HOLDS if ok else FAILS


def samples_to_decide(claim: Claim) -> tuple[float, str]:
    """How many times its samples (seeds x objects) an undecided claim would need to be
    decided, and the verdict it would then reach: each interval narrowed as 1/sqrt(n)
    about its estimate (the estimates staying where they are), the smallest growth at
    which :func:`decide` gives holds or does not hold.  (1.0, verdict) for a decided claim;
    (inf, inconclusive) when no growth decides it (an estimate on its threshold)."""
    if claim.verdict != INCONCLUSIVE:
        return 1.0, claim.verdict

    def growth(q: Quantity) -> float:       # the growth at which q's interval clears its threshold
        gap = q.estimate - q.threshold
        if np.isnan(gap) or gap == 0:
            return np.inf
        half = q.estimate - q.low if gap > 0 else q.high - q.estimate
        return max((half / abs(gap)) ** 2, 1.0)

    growths = [growth(q) for q in claim.quantities]
    for f in sorted(set(growths) - {np.inf}):
        sides = ["undecided" if g > f else "above" if q.estimate > q.threshold else "below"
                 for q, g in zip(claim.quantities, growths)]
        verdict = decide(sides, claim.rule)
        if verdict != INCONCLUSIVE:
            return float(f), verdict
    return np.inf, INCONCLUSIVE


def decide(sides: list[str], rule: str) -> str:
    """The decision rule of the module docstring on the quantities' sides."""
    if rule not in ("every", "most"):
        raise ValueError(f"unknown rule {rule!r} (every or most)")
    if not sides:
        return INCONCLUSIVE
    n, above, below = len(sides), sides.count("above"), sides.count("below")
    if rule == "every":
        return HOLDS if above == n else FAILS if below else INCONCLUSIVE
    return HOLDS if above > n / 2 else FAILS if below >= n / 2 else INCONCLUSIVE


# --------------------------------------------------------------------------- bootstrap
def per_object(per_view: pd.DataFrame, metric: str, column: str) -> pd.Series | pd.DataFrame:
    """Per-object value of one metric / column: the mean over the object's views (NaN left
    out; :func:`l2g.metrics.object_means`, the tables' own).

    A Series indexed by shape when `per_view` has no ``seed`` column (one seed); else a
    DataFrame with one row per seed and one column per shape (NaN where a seed lacks it)."""
    means = object_means(per_view[per_view["metric"] == metric], [column])[column].droplevel("metric")
    return means.droplevel("seed") if "seed" not in per_view else means.unstack("shape")


def resample(n_objects: int, seed: int, n_boot: int = N_BOOT) -> np.ndarray:
    """(n_boot, n_objects) object indices, drawn with replacement from a fixed seed."""
    if n_objects < 1:
        raise ValueError("bootstrap: no objects to resample")
    return np.random.default_rng(seed).integers(0, n_objects, size=(n_boot, n_objects))


def resample_seeds(n_seeds: int, seed: int, method: int, n_boot: int = N_BOOT) -> np.ndarray:
    """(n_boot, n_seeds) seed indices of the `method`-th method of a quantity, drawn with
    replacement from a stream of their own (the object draws of :func:`resample` stay as they are)."""
    return np.random.default_rng([seed, 1 + method]).integers(0, n_seeds, size=(n_boot, n_seeds))


def _nanmean_last(v: np.ndarray) -> np.ndarray:
    """Mean over the last axis, NaN left out (all NaN gives NaN)."""
    ok = ~np.isnan(v)
    count = ok.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.where(ok, v, 0.0).sum(axis=-1) / np.maximum(count, 1), np.nan)


def _seed_means(values: np.ndarray, objects: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """`values` (n_seeds, n_objects); per resample, the mean over the drawn `seeds` (n_boot, n_seeds)
    of each drawn seed's mean over the drawn `objects` (n_boot, n_objects), NaN left out.  The drawn
    seeds apply to every drawn object: a seed is one trained model, evaluated on all objects."""
    per_seed = _nanmean_last(values[:, objects])            # (n_seeds, n_boot)
    return _nanmean_last(np.take_along_axis(per_seed.T, seeds, axis=1))


def _aligned(*tables: pd.Series | pd.DataFrame) -> tuple[list[np.ndarray], int]:
    """Each per-object Series (one seed) or seeds x shapes DataFrame as an (n_seeds, n_objects)
    array over the union of their objects, sorted."""
    tables = [t.to_frame().T if isinstance(t, pd.Series) else t for t in tables]
    shapes = sorted(set().union(*(t.columns for t in tables)))
    return [t.reindex(columns=shapes).to_numpy(float) for t in tables], len(shapes)


def _interval(estimate: float, boots: np.ndarray) -> tuple[float, float]:
    boots = boots[~np.isnan(boots)]
    if not len(boots) or np.isnan(estimate):
        return np.nan, np.nan
    a = (1 - LEVEL) / 2
    return float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))


def _bootstrap(tables: list, methods: list[int], combine, seed: int, n_boot: int) -> tuple[float, float, float]:
    """combine(mean of each table) and its interval.  `tables`: per-object Series / seeds x shapes
    DataFrames; `methods`: the method each comes from (tables of one method share its seed draws)."""
    arrays, n = _aligned(*tables)
    objects = resample(n, seed, n_boot)
    seeds = {}
    for m, v in zip(methods, arrays):
        seeds.setdefault(m, resample_seeds(len(v), seed, m, n_boot))
    est = combine(*(run_mean(t) for t in tables))
    return (float(est), *_interval(est, combine(*(_seed_means(v, objects, seeds[m])
                                                   for v, m in zip(arrays, methods)))))


def paired_difference(a, b, seed: int, n_boot: int = N_BOOT) -> tuple[float, float, float]:
    """mean(a) - mean(b) (per-object Series or seeds x shapes DataFrames) and its bootstrap interval."""
    return _bootstrap([a, b], [0, 1], lambda x, y: x - y, seed, n_boot)


def paired_ratio(a, b, seed: int, n_boot: int = N_BOOT) -> tuple[float, float, float]:
    """mean(a) / mean(b) and its bootstrap interval."""
    return _bootstrap([a, b], [0, 1], lambda x, y: x / y, seed, n_boot)


def run_mean(values: pd.Series | pd.DataFrame) -> float:
    """A run's average as the claims and the tables take it (:func:`per_object`'s output):
    :func:`l2g.metrics.seed_mean` of each seed's mean over the objects, NaN left out; the
    point estimate of every quantity (:func:`_bootstrap`), which the resamples redraw."""
    per_seed = values.to_frame().T if isinstance(values, pd.Series) else values
    return float(seed_mean(per_seed.mean(axis=1)))


def compare_runs(a: pd.DataFrame, b: pd.DataFrame, seed: int, metrics=METRICS, columns=PERCENT_COLUMNS,
                 n_boot: int = N_BOOT) -> pd.DataFrame:
    """Run a against run b (per-view rows, a ``seed`` column for several seeds), one row per
    metric and column: metric, column, a, b (:func:`run_mean`), difference (a - b), low,
    high (:func:`paired_difference`'s interval) and side (of 0, :attr:`Quantity.side`); fractions."""
    rows = []
    for metric in metrics:
        for column in columns:
            sa, sb = per_object(a, metric, column), per_object(b, metric, column)
            q = Quantity(f"{metric}, {column}", *paired_difference(sa, sb, seed, n_boot))
            rows.append({"metric": metric, "column": column, "a": run_mean(sa), "b": run_mean(sb),
                         "difference": q.estimate, "low": q.low, "high": q.high, "side": q.side})
    return pd.DataFrame(rows)


def drop_difference(a: pd.DataFrame, b: pd.DataFrame, seed: int, first: str = "top10", last: str = "top100",
                    n_boot: int = N_BOOT) -> tuple[float, float, float]:
    """(drop of b) - (drop of a), drop = simulation success at `first` minus at `last`;
    > 0 when a's success is the more stable one.  `a`, `b`: per-view rows (``seed`` column optional)."""
    s = [per_object(df, "simulation_success", col) for df in (a, b) for col in (first, last)]
    return _bootstrap(s, [0, 0, 1, 1], lambda a1, a2, b1, b2: (b1 - b2) - (a1 - a2), seed, n_boot)


def object_interval(per_view: pd.DataFrame, metric: str, column: str, seed: int,
                    n_boot: int = N_BOOT) -> tuple[float, float]:
    """The interval of one run's mean (a table cell), resampled as the claims resample it."""
    values = per_object(per_view, metric, column)
    if not values.size:
        return np.nan, np.nan
    return _bootstrap([values], [0], lambda x: x, seed, n_boot)[1:]


# --------------------------------------------------------------------------- the claims
def _column(col: str) -> str:
    """top10 -> 'top 10 %' (of each view's grasps), k10 -> 'first 10'."""
    return f"top {col[3:]} %" if col.startswith("top") else f"first {col[1:]}"


def outperforms(key: str, text: str, rule: str, ours: tuple[str, pd.DataFrame], others: dict[str, pd.DataFrame],
                seed: int, thesis: dict | None = None, columns=PERCENT_COLUMNS, n_boot: int = N_BOOT) -> Claim:
    """`ours` better than each of `others` on every metric and column (differences of means).

    `ours` = (label, per-view rows, a ``seed`` column for several seeds); `others` =
    {label: per-view rows}; `thesis` = {(label, metric, column): fraction} for the thesis'
    value of each quantity.
    """
    name, mine = ours
    thesis = thesis or {}
    quantities = []
    for other, theirs in others.items():
        for metric in METRICS:
            for col in columns:
                est, lo, hi = paired_difference(per_object(mine, metric, col), per_object(theirs, metric, col),
                                                seed, n_boot)
                t = thesis.get((name, metric, col), np.nan) - thesis.get((other, metric, col), np.nan)
                quantities.append(Quantity(f"{name} - {other}, {metric.replace('_', ' ')}, {_column(col)}", est, lo, hi,
                                           thesis=t))
    return Claim(key, text, rule, quantities)


def more_stable(ours: tuple[str, pd.DataFrame], others: dict[str, pd.DataFrame], seed: int,
                thesis: dict | None = None, n_boot: int = N_BOOT) -> Claim:
    """`ours`' simulation success drops less from top 10 % to top 100 % than each of `others`'."""
    name, mine = ours
    thesis = thesis or {}
    quantities = []
    for other, theirs in others.items():
        est, lo, hi = drop_difference(mine, theirs, seed, n_boot=n_boot)
        drop = lambda lab: (thesis.get((lab, "simulation_success", "top10"), np.nan)  # noqa: E731
                            - thesis.get((lab, "simulation_success", "top100"), np.nan))
        quantities.append(Quantity(f"drop top 10 % -> top 100 % of {other} - drop of {name}", est, lo, hi,
                                   thesis=drop(other) - drop(name)))
    return Claim("stability", f"{name}'s simulation success stays more stable than GPNet's as lower-scored "
                 "grasps are included (its drop from top 10 % to top 100 % is smaller)", "every", quantities)


def faster(fast: tuple[str, pd.Series], slow: tuple[str, pd.Series], seed: int, thesis_ratio: float = np.nan,
           factor: float = DOZENS, n_boot: int = N_BOOT) -> Claim:
    """mean per-object time of `slow` / that of `fast` >= `factor` ('dozens of times' = 20x)."""
    est, lo, hi = paired_ratio(slow[1], fast[1], seed, n_boot)
    q = Quantity(f"mean time {slow[0]} / mean time {fast[0]}", est, lo, hi, threshold=factor, thesis=thesis_ratio)
    return Claim("speed", f"{fast[0]} is dozens of times faster than {slow[0]} (read as: at least {factor:g}x, "
                 "ratio of the mean per-object inference times)", "every", [q], unit="x")


def claims_table(claims: list[Claim]) -> pd.DataFrame:
    """One row per quantity: claim, text, rule, verdict, thesis_verdict, quantity, estimate,
    ci_low, ci_high, threshold, side, thesis, unit, first_seed, first_seed_verdict (empty
    with one seed)."""
    return pd.DataFrame([{"claim": c.key, "text": c.text, "rule": c.rule, "verdict": c.verdict,
                          "thesis_verdict": c.thesis_verdict, "quantity": q.label, "estimate": q.estimate,
                          "ci_low": q.low, "ci_high": q.high, "threshold": q.threshold, "side": q.side,
                          "thesis": q.thesis, "unit": c.unit,
                          "first_seed": c.first_seed[0] if c.first_seed else None,
                          "first_seed_verdict": c.first_seed[1] if c.first_seed else None}
                         for c in claims for q in c.quantities])


def claims_from_table(table: pd.DataFrame) -> list[Claim]:
    """The claims back from :func:`claims_table`'s rows (e.g. a committed claims.csv)."""
    out = []
    for key, rows in table.groupby("claim", sort=False):
        first = rows.iloc[0]
        alone = (int(first["first_seed"]), first["first_seed_verdict"]) if pd.notna(
            first.get("first_seed")) else None
        out.append(Claim(key, first["text"], first["rule"],
                         [Quantity(r.quantity, r.estimate, r.ci_low, r.ci_high, r.threshold, r.thesis)
                          for r in rows.itertuples()], unit=first["unit"], first_seed=alone))
    return out
