"""core.vec3 rounds as numpy does: the per-tick float arithmetic keeps the logs bit for bit."""
import numpy as np

from drake_avic.core.vec3 import dot3, norm3, norm3_at


def _pairs(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-8, 4, (n, 2, 1))
    xy = rng.standard_normal((n, 2, 3)) * scale
    xy[: n // 10, 1] = -xy[: n // 10, 0]               # cancellations
    xy[n // 10: n // 5, :, rng.integers(3)] = 0.0      # zeros
    return xy


def test_dot3_is_numpy_matmul_bit_for_bit():
    for x, y in _pairs():
        assert dot3(x.tolist(), y.tolist()) == x @ y
    assert str(dot3([-0.0] * 3, [1.0] * 3)) == str(np.array([-0.0] * 3) @ np.ones(3))    # the sign of 0


def test_norm3_is_numpy_norm_bit_for_bit():
    for x, _ in _pairs(seed=1):
        assert norm3(x.tolist()) == np.linalg.norm(x)


def test_norm3_at_is_numpy_norm_of_the_slice_bit_for_bit():
    for x, y in _pairs(seed=2):
        v = np.concatenate([y, x])
        assert norm3_at(v, 3) == np.linalg.norm(x) and norm3_at(v, 0) == np.linalg.norm(y)
