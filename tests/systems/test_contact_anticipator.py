"""ContactAnticipator: the next region along the motion, its distance and the in-region flag."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.systems.contact_anticipator import ContactAnticipator

BELIEFS = [{"name": "wall", "kind": "collision", "position": [0.5, 0.2, 0.22], "std": [0.01, 0.01, 0.01]},
           {"name": "patch", "kind": "impactless", "position": [0.5, -0.1, 0.22], "std": [0.02, 0.02, 0.02]}]


def _outputs(p, v):
    builder = DiagramBuilder()
    anticipator = builder.AddSystem(ContactAnticipator(ContactBeliefs.from_expected(BELIEFS), region_n_std=2.0))
    pose = builder.AddSystem(ConstantVectorSource(np.concatenate([p, [np.pi, 0.0, np.pi]])))
    vel = builder.AddSystem(ConstantVectorSource(np.concatenate([v, np.zeros(3)])))
    builder.Connect(pose.get_output_port(), anticipator.GetInputPort("tool_pose"))
    builder.Connect(vel.get_output_port(), anticipator.GetInputPort("tool_velocity"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.002)
    ctx = anticipator.GetMyContextFromRoot(sim.get_context())
    return {name: anticipator.GetOutputPort(name).Eval(ctx) for name in
            ("next_contact_position", "next_contact_kind", "distance_to_region", "in_region")}


def test_the_next_region_along_the_motion_and_the_distance_to_its_boundary():
    out = _outputs(np.array([0.5, 0.0, 0.22]), np.array([0.0, 0.1, 0.0]))      # moving +y: the wall
    assert np.allclose(out["next_contact_position"], [0.5, 0.2, 0.22])
    assert out["next_contact_kind"][0] == 0.0                                     # a collision
    assert out["distance_to_region"][0] == pytest.approx(0.2 - 2 * 0.01, abs=1e-9)
    assert out["in_region"][0] == 0.0
    back = _outputs(np.array([0.5, 0.0, 0.22]), np.array([0.0, -0.1, 0.0]))     # moving -y: the patch
    assert back["next_contact_kind"][0] == 1.0
    assert back["distance_to_region"][0] == pytest.approx(0.1 - 2 * 0.02, abs=1e-9)


def test_inside_a_region_and_with_nothing_ahead():
    inside = _outputs(np.array([0.5, 0.19, 0.22]), np.array([0.0, 0.1, 0.0]))
    assert inside["in_region"][0] == 1.0 and inside["distance_to_region"][0] == 0.0
    nothing = _outputs(np.array([0.5, 0.0, 0.22]), np.array([0.1, 0.0, 0.0]))    # moving +x: no belief
    assert nothing["next_contact_kind"][0] == -1.0 and np.isnan(nothing["next_contact_position"]).all()


def test_a_felt_collision_is_no_longer_anticipated_in_the_trial():
    anticipator = ContactAnticipator(ContactBeliefs.from_expected(BELIEFS), region_n_std=2.0)
    ctx = anticipator.CreateDefaultContext()
    (beliefs, _), fresh = anticipator.learned_state(ctx), anticipator.memory(ctx)
    p, v = np.array([0.5, 0.19, 0.22]), np.array([0.0, 0.1, 0.0])
    out, memory = anticipator.anticipate(beliefs, fresh, p, v, 0.0, 1.0)
    assert out[4] == 0.0                                               # inside the wall's region
    out, memory = anticipator.anticipate(beliefs, memory, p, v, 1.0, 1.001)   # the detector felt it
    assert out[3] == -1.0 and np.isnan(out[:3]).all()                  # nothing else ahead along +y
    assert out[6] == 1.001 and np.isnan(out[7:]).all()                 # collision_times: when it was felt
    out, _ = anticipator.anticipate(beliefs, fresh, p, v, 0.0, 0.0)    # a new trial: anticipated again
    assert out[4] == 0.0
