"""The study's convergence rule (l2g.convergence): the tenth ending at 80 % of a run
against the last tenth, flat within 2 %."""
import numpy as np
import pandas as pd
import pytest

from l2g.convergence import FLAT, convergence_table, is_converged, last_fifth_change, windows


def _history(loss):
    return pd.DataFrame({"epoch": np.arange(1, len(loss) + 1), "train_total": loss})


def test_the_windows_are_the_tenth_ending_at_80_percent_and_the_last_tenth():
    assert windows(100) == (range(71, 81), range(91, 101))
    assert windows(36) == (range(26, 30), range(33, 37))     # tenths of 3.6 epochs round to 4
    assert windows(15) == (range(10, 13), range(13, 16))     # at least 3 epochs each, still disjoint
    with pytest.raises(ValueError, match="at least 15 epochs"):
        windows(12)                                          # GPNet's default run: not decided


def test_a_curve_still_falling_is_not_converged_and_a_plateau_is():
    falling = _history(np.linspace(1.0, 0.5, 100))
    # window means: epochs 71-80 and 91-100 of the line
    a, b = np.linspace(1.0, 0.5, 100)[70:80].mean(), np.linspace(1.0, 0.5, 100)[90:].mean()
    assert last_fifth_change(falling) == pytest.approx((b - a) / a)
    assert not is_converged(falling)
    plateau = _history(np.r_[np.linspace(1.0, 0.5, 60), np.full(40, 0.5)])
    assert last_fifth_change(plateau) == 0.0 and is_converged(plateau)


def test_the_threshold_is_two_percent_either_way():
    base = np.full(100, 1.0)
    for change, flat in ((0.019, True), (0.021, False), (-0.019, True), (-0.021, False)):
        loss = base.copy()
        loss[90:] = 1.0 + change
        assert is_converged(_history(loss)) is flat
    assert FLAT == 0.02


def test_a_run_too_short_for_two_tenths_is_never_converged():
    assert np.isnan(last_fifth_change(_history(np.ones(12))))
    assert not is_converged(_history(np.ones(12)))


def test_validation_curves_use_the_epochs_they_have():
    h = _history(np.ones(40))
    # windows 29-32 and 37-40: validated every seventh epoch, none lies in the first
    h["val_bce"] = np.where(h["epoch"] % 7 == 0, 0.1 * h["epoch"], np.nan)
    assert np.isnan(last_fifth_change(h, "val_bce"))
    h["val_bce"] = np.where(h["epoch"] % 2 == 0, 0.1 * h["epoch"], np.nan)
    assert last_fifth_change(h, "val_bce") == pytest.approx((3.9 - 3.1) / 3.1)   # (30, 32) and (38, 40)
    table = convergence_table(h, ["train_total", "val_bce", "absent"]).set_index("curve")
    assert list(table.index) == ["train_total", "val_bce"]
    assert table.loc["train_total", "flat"] and not table.loc["val_bce", "flat"]
    assert table.loc["val_bce", "window_at_80%"] == pytest.approx(3.1)
