"""The study's convergence rule: a run is trained long enough when its loss is flat.

One rule for every method.  A training history (one row per epoch) is split into
tenths; the **last-fifth change** is the relative change of the training loss (the
method's total, ``train_total``) between the mean of the tenth that ends at 80 % of the
run and the mean of the last tenth.  A run is **converged** when that change is smaller
than :data:`FLAT` (2 %) in magnitude.  A window is a tenth of the run but at least
:data:`MIN_WINDOW` epochs, so a run needs ``5 x MIN_WINDOW`` epochs to be judged
(GPNet's 12 default epochs are too few: NaN, "not decided").  One view per step makes
an epoch's mean loss noisy: in the 36,000-view L2G-DeCo run the total moves about 6.6 %
from epoch to epoch, so a tenth (36 epochs) has about 1.1 % of noise and the change
between two tenths about 1.6 % (one standard deviation): the rule is a coarse one, and
a run near the threshold is read with its seeds.  The original L2G's log moves 1.3 %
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
#: The fewest epochs a window averages (one epoch alone is noise: ~6 % at 100 views).
MIN_WINDOW = 3
#: The fewest epochs with two disjoint windows to compare.
MIN_EPOCHS = 5 * MIN_WINDOW


def windows(n_epochs: int) -> tuple[range, range]:
    """The two windows the rule compares, as 1-based epoch numbers: the tenth ending at
    80 % of the run and the last tenth (each at least MIN_WINDOW epochs)."""
    if n_epochs < MIN_EPOCHS:
        raise ValueError(f"the convergence rule needs at least {MIN_EPOCHS} epochs, got {n_epochs}")
    width = max(MIN_WINDOW, int(round(n_epochs / 10)))
    end = int(round(0.8 * n_epochs))
    return range(end - width + 1, end + 1), range(n_epochs - width + 1, n_epochs + 1)


def window_means(history: pd.DataFrame, column: str = LOSS) -> tuple[float, float]:
    """The means of `column` over the two windows (NaN where the run is shorter than
    MIN_EPOCHS, or a window has no value: validation skips epochs)."""
    if column not in history or len(history) < MIN_EPOCHS:
        return float("nan"), float("nan")
    values = history.set_index("epoch")[column]
    return tuple(float(values[values.index.isin(w)].mean()) for w in windows(len(history)))


def last_fifth_change(history: pd.DataFrame, column: str = LOSS) -> float:
    """Relative change of `column` between the two windows (NaN where either mean is)."""
    a, b = window_means(history, column)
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
        before, last = window_means(history, col)
        change = last_fifth_change(history, col)
        rows.append({"curve": col, "window_at_80%": before, "last_window": last,
                     "relative_change": change, "flat": bool(np.isfinite(change) and abs(change) < FLAT)})
    return pd.DataFrame(rows)
