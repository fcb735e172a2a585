"""The wrist sensor's first-order low-pass filter, y += α (x − y) at the sample period (numba; no Drake)."""
from __future__ import annotations

import numpy as np
from numba import njit


def low_pass_alpha(cutoff_hz: float, period_s: float) -> float:
    """The gain α of the filter sampled at period_s for a cutoff of cutoff_hz (1: none)."""
    return 1.0 - np.exp(-2.0 * np.pi * cutoff_hz * period_s) if cutoff_hz > 0 else 1.0


@njit(cache=True)
def low_pass_into(y: np.ndarray, x: np.ndarray, alpha: float) -> None:
    """y += α (x − y), in place, rounded as numpy's y + α * (x − y)."""
    for i in range(y.shape[0]):
        y[i] = y[i] + alpha * (x[i] - y[i])
