"""The study's convergence rule: a run is trained long enough when its loss is flat.

One rule for every method.  A training history (one row per epoch) is split into
tenths; the **last-fifth change** is the relative change of the training loss (the
method's total, ``train_total``) between the mean of the tenth that ends at 80 % of the
run and the mean of the last tenth.  A run is **converged** when that change is smaller
than :data:`FLAT` (2 %) in magnitude.  Windows of a tenth rather than a fixed number of
epochs keep the rule's noise the same at every budget: one view per step makes an
epoch's mean loss noisy (L2G-DeCo's total: ~6 % from epoch to epoch at 100 views), a
tenth of a 36,000-view run averages 3,600 views.  The original L2G's log moves 1.3 %
over its last fifth.

An annealed schedule (``train.schedule: cosine``) slows every run at its end, so the
rule says a run stopped changing, not that a longer one would not be better: that is
what the learning curve (``l2g.curve``), budgets side by side, shows.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

#: The largest last-fifth change of a converged run (a fraction).
FLAT = 0.02
#: The loss the rule reads: each method's total training loss.
LOSS = "train_total"
#: The fewest epochs with two disjoint tenths to compare.
MIN_EPOCHS = 10


def windows(n_epochs: int) -> tuple[range, range]:
    """The two windows the rule compares, as 1-based epoch numbers: the tenth ending at
    80 % of the run and the last tenth (each at least one epoch)."""
    if n_epochs < MIN_EPOCHS:
        raise ValueError(f"the convergence rule needs at least {MIN_EPOCHS} epochs, got {n_epochs}")
    width = max(1, int(round(n_epochs / 10)))
    end = int(round(0.8 * n_epochs))
    return range(end - width + 1, end + 1), range(n_epochs - width + 1, n_epochs + 1)


def last_fifth_change(history: pd.DataFrame, column: str = LOSS) -> float:
    """Relative change of `column` between the two windows (NaN where the run is shorter
    than MIN_EPOCHS or a window has no value: validation skips epochs)."""
    if column not in history or len(history) < MIN_EPOCHS:
        return float("nan")
    before, last = windows(len(history))
    values = history.set_index("epoch")[column]
    a = values[values.index.isin(before)].mean()
    b = values[values.index.isin(last)].mean()
    if not np.isfinite(a) or not np.isfinite(b) or a == 0:
        return float("nan")
    return float((b - a) / abs(a))


def is_converged(history: pd.DataFrame, column: str = LOSS) -> bool:
    """The rule: |last-fifth change| < FLAT (False where it cannot be computed)."""
    change = last_fifth_change(history, column)
    return bool(np.isfinite(change) and abs(change) < FLAT)


def convergence_table(history: pd.DataFrame, columns) -> pd.DataFrame:
    """One row per logged curve of `columns` present: the two windows' means, the
    relative change and whether it is within FLAT (the rule itself reads ``train_total``)."""
    rows = []
    for col in columns:
        if col not in history or len(history) < MIN_EPOCHS:
            continue
        before, last = windows(len(history))
        values = history.set_index("epoch")[col]
        change = last_fifth_change(history, col)
        rows.append({"curve": col, "window_at_80%": values[values.index.isin(before)].mean(),
                     "last_window": values[values.index.isin(last)].mean(),
                     "relative_change": change, "flat": bool(np.isfinite(change) and abs(change) < FLAT)})
    return pd.DataFrame(rows)
