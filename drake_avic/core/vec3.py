"""Plain-float arithmetic on 3-vectors, each sum in one defined order (no Drake import).

A control tick handles a few 3-vectors; a numpy call on one costs about a microsecond, the
same arithmetic on Python floats a tenth of that. Every sum here starts from 0.0 and adds its
terms in order, in IEEE double: the same bits on every CPU, so a tick written with these keeps
its logs identical on any machine.

numpy's `x @ y` and `np.linalg.norm(x)` agree with them to round-off, not always bit for bit:
both go through OpenBLAS's ddot, whose order of summation is the kernel's, picked for the CPU
at import. Haswell's kernel sums three terms from 0.0 in order (the same bits as here);
SkylakeX's (AVX-512) does not (on 20000 random pairs, 6324 dots differed, by a median 1 ulp).
tests/unit/test_vec3.py checks the order exactly and numpy's agreement within its error bound.

* `dot3(x, y)`: x · y;
* `norm3(x)`: |x|, the square root of x · x;
* `norm3_at(v, at)`: the same for v[at:at + 3] of a float array, inside compiled code.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

__all__ = ["dot3", "norm3", "norm3_at"]


def dot3(x: Sequence[float], y: Sequence[float]) -> float:
    """x · y of two 3-vectors, summed from 0.0 in order."""
    return 0.0 + x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def norm3(x: Sequence[float]) -> float:
    """|x| of a 3-vector: the square root of `dot3(x, x)`."""
    return math.sqrt(0.0 + x[0] * x[0] + x[1] * x[1] + x[2] * x[2])


@njit(cache=True)
def norm3_at(v: np.ndarray, at: int) -> float:
    """|v[at:at + 3]|, bit-for-bit `norm3(v[at:at + 3])` (compiled, for other kernels)."""
    return math.sqrt(0.0 + v[at] * v[at] + v[at + 1] * v[at + 1] + v[at + 2] * v[at + 2])
