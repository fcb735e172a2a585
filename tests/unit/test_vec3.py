"""core.vec3 sums in one defined order, on every CPU; numpy's BLAS agrees within round-off."""
import numpy as np

from drake_avic.core.vec3 import dot3, norm3, norm3_at

_U = 2.0 ** -53                      # unit round-off of a double
_GAMMA3 = 3 * _U / (1 - 3 * _U)      # bound on the relative error of a 3-term dot, any order


def _pairs(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-8, 4, (n, 2, 1))
    xy = rng.standard_normal((n, 2, 3)) * scale
    xy[: n // 10, 1] = -xy[: n // 10, 0]               # cancellations
    xy[n // 10: n // 5, :, rng.integers(3)] = 0.0      # zeros
    return xy


def _in_order(x, y):
    """Row-wise dot summed from 0.0 in order: numpy's elementwise ufuncs round each step alone."""
    return 0.0 + x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1] + x[:, 2] * y[:, 2]


def test_dot3_sums_from_zero_in_order_bit_for_bit():
    xy = _pairs()
    expected = _in_order(xy[:, 0], xy[:, 1])
    assert all(dot3(x.tolist(), y.tolist()) == e for (x, y), e in zip(xy, expected))
    assert str(dot3([-0.0] * 3, [1.0] * 3)) == "0.0"            # 0.0 + (-0.0): the sign of 0
    assert dot3([1.0, 1e16, -1e16], [1.0, 1.0, 1.0]) == 0.0     # in order: (1 + 1e16) rounds the 1 away


def test_dot3_agrees_with_numpy_matmul_within_round_off():
    """Both are within γ3·Σ|x_i y_i| of the exact dot, whatever order numpy's BLAS kernel sums in."""
    for x, y in _pairs(seed=3):
        assert abs(dot3(x.tolist(), y.tolist()) - x @ y) <= 2 * _GAMMA3 * (np.abs(x) @ np.abs(y))


def test_norm3_is_the_root_of_the_in_order_sum_and_agrees_with_numpy_norm():
    xy = _pairs(seed=1)
    x = xy[:, 0]
    expected = np.sqrt(_in_order(x, x))
    for row, e in zip(x, expected):
        got = norm3(row.tolist())
        assert got == e
        assert abs(got - np.linalg.norm(row)) <= (_GAMMA3 + 2 * _U) * e   # each root: ≤ γ3/2 + u


def test_norm3_at_is_norm3_of_the_slice_bit_for_bit():
    for x, y in _pairs(seed=2):
        v = np.concatenate([y, x])
        assert norm3_at(v, 3) == norm3(x.tolist()) and norm3_at(v, 0) == norm3(y.tolist())
