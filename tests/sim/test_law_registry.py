"""Adding a law is its module and one registry line (issue 35, item 3): a toy law written in a
temporary module runs a real trial through a scenario file."""
from __future__ import annotations

import importlib
import sys
import textwrap

import numpy as np
import pytest

from conftest import simulate
from drake_avic.core.laws import registry

TOY_MODULE = '''
"""A toy law: a constant task-space wrench (no feedback), its section `toy: {wrench: [...]}`."""
from dataclasses import dataclass, field

import numpy as np

from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, LawOutput, force_gains
from drake_avic.core.laws.registry import LawSpec, register


@dataclass
class ToyParams:
    wrench: list[float] = field(default_factory=lambda: [0.0] * 6)    # N, N·m

    def check(self, check):
        if len(self.wrench) != 6:
            check.fail("wrench", f"expected 6 values, got {len(self.wrench)}")


class ToyLaw(HybridForceImpedanceLaw):
    def __init__(self, stiffness, wrench, **force):
        super().__init__(stiffness, **force)
        self.wrench = np.asarray(wrench, dtype=float)

    @classmethod
    def from_params(cls, params, gains):
        return cls(gains.stiffness_free, params.wrench, **force_gains(gains))

    def compute(self, s, memory, learned):
        return LawOutput(wrench=self.wrench.copy(), stiffness=self.stiffness_, force_error=np.zeros(3)), memory, learned


register(LawSpec("toy", ToyParams, ToyLaw))
'''

SCENE = """\
name: toy_trial
plan:
  start: [0.6, 0.0, 0.4]
  segments:
    - {to: [0.6, 0.0, 0.4], duration: 1.0}
controller:
  toy: {wrench: [0, 0, 2.0, 0, 0, 0]}
"""


@pytest.fixture
def toy_law(tmp_path, monkeypatch):
    (tmp_path / "toy_law.py").write_text(textwrap.dedent(TOY_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "LAWS", dict(registry.LAWS))      # the registry as it was, afterwards
    monkeypatch.delitem(sys.modules, "toy_law", raising=False)
    yield importlib.import_module("toy_law")
    sys.modules.pop("toy_law", None)


def test_a_law_in_a_module_of_its_own_runs_a_trial_from_a_scenario_file(toy_law, tmp_path):
    from drake_avic.config import ScenarioError, load_scenario

    scene = tmp_path / "toy.yaml"
    scene.write_text(SCENE)
    scenario = load_scenario(scene)
    assert scenario.controller.kind == "toy" and scenario.controller.law.wrench == [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
    with pytest.raises(ScenarioError, match="^--set: controller.toy.wrench: expected 6 values, got 2$"):
        load_scenario(scene, ["controller.toy.wrench=[0, 1]"])

    log = simulate(SCENE, duration_s=0.3)
    assert log["t"][-1] == pytest.approx(0.3)
    np.testing.assert_array_equal(log["commanded_wrench"], np.tile([0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
                                                                   (len(log["t"]), 1)))
    # Nothing holds the tool: the 2 N push (gravity compensated by the host) lifts it off the plan's point.
    rise = log["tool_pose"][:, 2] - log["tool_pose"][0, 2]
    assert 1e-3 < rise[-1] < 0.02 and np.all(np.diff(rise[len(rise) // 10:]) > 0)
