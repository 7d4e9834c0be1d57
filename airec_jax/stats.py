"""Summary statistics of per-episode returns (numpy only)."""
from __future__ import annotations

import numpy as np


def mean_se(x):
    """Mean and standard error with the population variance
    (docs/models.md#search-and-statistics)."""
    x = np.asarray(x, np.float64)
    return float(x.mean()), float(np.sqrt(x.var() / len(x)))
