"""The statistics every report uses: one spread (the sample standard deviation) and one test
(Welch's), so a "mean +- std" means the same thing in every table and figure."""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

SPREAD = "the sample standard deviation (ddof 1)"
"""How every report states its spread (the ``spread`` field of its JSON)."""


def sample_std(values: Sequence[float]) -> float | None:
    """The sample standard deviation (ddof 1) of ``values``; None with fewer than two (a single
    value has no spread to estimate)."""
    if len(values) < 2:
        return None
    return float(np.std(np.asarray(values, dtype=float), ddof=1))


def welch_p(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Two-sided Welch's t-test p-value of ``a`` against ``b`` (None with fewer than 2 values in
    either or no variance at all)."""
    from scipy import stats

    if len(a) < 2 or len(b) < 2 or (np.var(a) == 0 and np.var(b) == 0):
        return None
    with warnings.catch_warnings():
        # One sample without variance ("never" on every run, counted as the budget) is a valid
        # Welch test; scipy's moment check would still warn of precision loss on it.
        warnings.filterwarnings("ignore", "Precision loss occurred", RuntimeWarning)
        return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def plus_minus(mean: float, std: float | None, digits: int = 2, grouped: bool = False) -> str:
    """``mean +- std`` at ``digits`` decimals (``grouped``: with thousands separators, ``20,214``),
    or the mean alone where there is no spread."""
    spec = f"{',' if grouped else ''}.{digits}f"
    return f"{mean:{spec}}" if std is None else f"{mean:{spec}} +- {std:{spec}}"
