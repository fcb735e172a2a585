"""eq:ctrl_interp: u = (1 − α) u1 + α u2, with u2 the transition-phase law of eq:transition_ctrl_law."""
import copy

import numpy as np
import pytest

from drake_avic.core.laws.avic import AVICLaw
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, TaskSpaceState
from drake_avic.core.laws.transition import TransitionBlendLaw

K_FREE = np.array([300.0] * 3 + [30.0] * 3)
K_MAX = np.array([2000.0] * 3 + [150.0] * 3)
K_STAR = np.array([500.0] * 3 + [50.0] * 3)


class Run:
    """A law and its own memory and learned state, advanced one tick per call."""

    def __init__(self, law):
        self.law, self.memory, self.learned = law, law.initial_memory(), law.initial_learned()

    def __call__(self, s):
        out, self.memory, self.learned = self.law.compute(s, self.memory, self.learned)
        return out


def _state(rng, alpha, kind):
    v = rng.normal(size=6) * 0.05
    return TaskSpaceState(t=0.0, dt=1e-3, pose_error=rng.normal(size=6) * 0.01,
                          velocity_error=rng.normal(size=6) * 0.01, tool_velocity=v,
                          inertia=np.diag(rng.uniform(1, 20, 6)), measured_force=rng.normal(size=3) * 5,
                          measured_torque=rng.normal(size=3), force_target=np.array([0, 0, -10.0]),
                          force_axes=np.array([0, 0, 1.0]), desired_velocity=v,
                          inputs={"mode": np.array([0.0]), "force_max_stiffness": np.array([0.0]),
                                  "transition_alpha": np.array([alpha]), "transition_stiffness": K_STAR,
                                  "transition_kind": np.array([kind])})


@pytest.mark.parametrize("alpha, kind", [(0.0, 0.0), (0.3, 1.0), (1.0, 1.0), (0.6, 0.0)])
def test_the_blend_is_the_weighted_sum_of_the_base_and_the_transition_law(alpha, kind):
    """u2 carries the base's live feed-forward (impact-less, or a collision not yet at p_c)."""
    rng = np.random.default_rng(1)
    law = TransitionBlendLaw(AVICLaw(K_FREE, K_MAX))
    base, transition = Run(law.base), Run(HybridForceImpedanceLaw(K_STAR))
    blend = Run(law)
    for _ in range(50):                    # let AVIC learn a model so that u_ff is not zero
        s = _state(rng, alpha, kind)
        out = blend(s)
        u1 = base(s)
        u2 = transition(s)
    expected = (1 - alpha) * u1.wrench + alpha * (u2.wrench + u1.feed_forward)
    assert np.allclose(out.wrench, expected, atol=1e-9)
    assert np.allclose(out.stiffness, (1 - alpha) * u1.stiffness + alpha * K_STAR)
    if alpha > 0:
        assert np.abs(u1.feed_forward).max() > 0       # the base's feed-forward is in u2
    assert set(law.INPUTS) == {"mode", "force_max_stiffness", "transition_alpha", "transition_stiffness",
                               "transition_kind"}
    assert law.OUTPUTS == law.base.OUTPUTS


def test_at_a_collision_u2_holds_the_feed_forward_of_the_blend_in():
    """α 0.5 for ticks 0..29, 1 from tick 30: the held feed-forward is the base's mean over the
    ticks with 0 < α (tick 30 included), and it stays while the live one moves on."""
    rng = np.random.default_rng(2)
    law = TransitionBlendLaw(AVICLaw(K_FREE, K_MAX))
    blend, base, transition = Run(law), Run(law.base), Run(HybridForceImpedanceLaw(K_STAR))
    seen = []
    for k in range(60):
        s = _state(rng, 1.0 if k >= 30 else 0.5, 0.0)
        out = blend(s)
        u1, u2 = base(s), transition(s)
        if k <= 30:
            seen.append(u1.feed_forward.copy())
    held = np.mean(seen, axis=0)
    assert np.abs(held).max() > 0
    assert not np.allclose(u1.feed_forward, held)                      # the live one has moved on
    assert np.allclose(out.wrench, u2.wrench + held, atol=1e-9)


def _laws():
    from drake_avic.core.laws.aic import AICLaw
    from drake_avic.core.laws.avic import FixedGMMLaw
    from drake_avic.core.laws.bac import BACLaw
    from drake_avic.core.laws.mrac import MRACLaw

    return {"impedance": HybridForceImpedanceLaw(K_FREE), "avic": AVICLaw(K_FREE, K_MAX),
            "fixed_gmm": FixedGMMLaw(K_FREE, K_MAX), "blend": TransitionBlendLaw(AVICLaw(K_FREE, K_MAX)),
            "mrac": MRACLaw(), "aic": AICLaw(), "bac": BACLaw(max_ticks=200)}


@pytest.mark.parametrize("name", sorted(_laws()))
def test_a_law_is_a_function_of_its_memory(name):
    """compute writes no attribute (but AVIC's bindings of its models to the buffers it is given,
    views that hold no state), updates the given arrays in place, and repeats on the same input."""
    law = _laws()[name]
    rng = np.random.default_rng(4)
    params = _parameters(law)
    memory, learned = law.initial_memory(), law.initial_learned()
    assert memory.shape == (law.MEMORY.size,) and learned.shape == (law.LEARNED.size,)
    for k in range(100):
        s = _state(rng, 0.6 if k < 60 else 1.0, float(k % 2))
        s.t = k * s.dt
        if k == 80:
            before = memory.copy(), learned.copy()
        out, m, l = law.compute(s, memory, learned)
        assert m is memory and l is learned                  # in place: the host's next-state buffers
        if k == 80:
            after = memory.copy(), learned.copy()
            again, m2, l2 = law.compute(s, before[0].copy(), before[1].copy())
            np.testing.assert_array_equal(again.wrench, out.wrench)
            np.testing.assert_array_equal(m2, after[0])
            np.testing.assert_array_equal(l2, after[1])
    assert np.isfinite(out.wrench).all()
    assert not np.array_equal(memory, law.initial_memory())   # it remembered something
    assert _same(_parameters(law), params)


def _parameters(law) -> dict:
    return copy.deepcopy({k: _parameters(v) if hasattr(v, "__dict__") and not isinstance(v, type) else v
                          for k, v in vars(law).items()})


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    if hasattr(a, "__dict__") and not isinstance(a, type):
        return type(a) is type(b) and _same(vars(a), vars(b))
    return a == b
