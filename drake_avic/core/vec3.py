"""Plain-float arithmetic on 3-vectors that rounds exactly as numpy does (no Drake import).

A control tick handles a few 3-vectors; a numpy call on one costs about a microsecond, the
same arithmetic on Python floats a tenth of that. These helpers give numpy's results bit for
bit (tests/unit/test_vec3.py checks them against numpy), so a tick written with them keeps
its logs identical:

* `dot3(x, y)` is `x @ y` (BLAS ddot: for three terms it sums from 0.0, in order);
* `norm3(x)` is `np.linalg.norm(x)` (the square root of x @ x);
* `norm3_at(v, at)`, the same for v[at:at + 3] of a float array, inside compiled code.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

__all__ = ["dot3", "norm3", "norm3_at"]


def dot3(x: Sequence[float], y: Sequence[float]) -> float:
    """x · y of two 3-vectors, bit-for-bit `np.asarray(x) @ np.asarray(y)`."""
    return 0.0 + x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def norm3(x: Sequence[float]) -> float:
    """|x| of a 3-vector, bit-for-bit `np.linalg.norm(x)`."""
    return math.sqrt(0.0 + x[0] * x[0] + x[1] * x[1] + x[2] * x[2])


@njit(cache=True)
def norm3_at(v: np.ndarray, at: int) -> float:
    """|v[at:at + 3]|, bit-for-bit `np.linalg.norm(v[at:at + 3])` (compiled, for other kernels)."""
    return math.sqrt(0.0 + v[at] * v[at] + v[at + 1] * v[at + 1] + v[at + 2] * v[at + 2])
