"""CollisionDetector, ContactAnticipator and TrajectoryRetimer keep every tick's memory in their
Context: outputs are pure, and a Context cloned mid-run re-runs to the same values bit for bit."""
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.motion.plan import TaskPlan
from drake_avic.core.motion.transition_schedule import TransitionSchedule, TransitionWindow
from drake_avic.systems.collision_detector import CollisionDetector
from drake_avic.systems.contact_anticipator import ContactAnticipator
from drake_avic.systems.trajectory_retimer import TrajectoryRetimer

PLAN = TaskPlan([0.5, 0.0, 0.22], [[0.5, 0.3, 0.22]], [6.0], [np.zeros(3)])
WALL_Y, SPEED, STIFFNESS = 0.1, 0.05, 3000.0
BELIEFS = [{"name": "wall", "kind": "collision", "position": [0.5, 0.1, 0.22], "std": 0.01},
           {"name": "patch", "kind": "impactless", "position": [0.5, 0.25, 0.22], "std": 0.02}]


def _tool_motion():
    """The tool moving +y at SPEED into a spring wall at WALL_Y (stops there) for 4 s, as a
    [pose(6), velocity(6), force(3)] trajectory sampled at 1 ms."""
    t = np.arange(0.0, 4.0, 1e-3)
    y = np.minimum(SPEED * t, WALL_Y + 0.002 * (1 - np.exp(-(t - WALL_Y / SPEED).clip(0) / 0.01)))
    vy = np.gradient(y, t)
    force = -STIFFNESS * np.clip(y - WALL_Y, 0.0, None)
    rows = np.zeros((15, len(t)))
    rows[0], rows[1], rows[2], rows[7], rows[13] = 0.5, y, 0.22, vy, force
    rows[3], rows[5] = np.pi, np.pi
    return PiecewisePolynomial.FirstOrderHold(t, rows)


def _diagram():
    builder = DiagramBuilder()
    motion = builder.AddSystem(TrajectorySource(_tool_motion()))
    detector = builder.AddSystem(CollisionDetector())
    anticipator = builder.AddSystem(ContactAnticipator(ContactBeliefs.from_expected(BELIEFS)))
    window = TransitionWindow("wall", "collision", 1.0, 3.0, 0.5)
    retimer = builder.AddSystem(TrajectoryRetimer(PLAN, TransitionSchedule([window], 0.3),
                                                  collision_stiffness=np.full(6, 500.0)))
    demux = builder.AddSystem(Demultiplexer([6, 6, 3]))
    builder.Connect(motion.get_output_port(), demux.get_input_port())
    for system in (detector, anticipator):
        builder.Connect(demux.get_output_port(0), system.GetInputPort("tool_pose"))
        builder.Connect(demux.get_output_port(1), system.GetInputPort("tool_velocity"))
    builder.Connect(demux.get_output_port(2), detector.GetInputPort("measured_force"))
    builder.Connect(detector.GetOutputPort("collision_count"), anticipator.GetInputPort("collision_count"))
    builder.Connect(anticipator.GetOutputPort("collision_times"), retimer.GetInputPort("collision_times"))
    return builder.Build(), detector, anticipator, retimer


def _values(diagram, systems, context):
    """Every output port of the systems, and their discrete state, in the root context."""
    out = []
    for s in systems:
        ctx = s.GetMyContextFromRoot(context)
        out += [s.get_output_port(i).Eval(ctx).copy() for i in range(s.num_output_ports())]
        out += [ctx.get_discrete_state(i).value().copy() for i in range(ctx.num_discrete_state_groups())]
    return out


def _attributes(system) -> dict:
    """What vars(system) holds, by value for plain data, by identity otherwise (a copy of vars()
    would hold references that pydrake's port lookup refuses)."""
    plain = (int, float, str, tuple, list, dict, set, np.ndarray, type(None))
    return {k: repr(v) if isinstance(v, plain) else id(v) for k, v in vars(system).items()}


def _same(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b))


def test_a_collision_is_felt_and_ends_the_window_through_the_ports():
    diagram, detector, anticipator, retimer = _diagram()
    sim = Simulator(diagram)
    sim.AdvanceTo(3.0)
    ctx = sim.get_context()
    (event,) = detector.events(detector.GetMyContextFromRoot(ctx))
    assert abs(event.position[1] - WALL_Y) < 2e-3
    times = anticipator.GetOutputPort("collision_times").Eval(anticipator.GetMyContextFromRoot(ctx))
    felt = times[~np.isnan(times)]
    assert len(felt) == 1 and event.t < felt[0] < event.t + 0.2
    r_ctx = retimer.GetMyContextFromRoot(ctx)
    (sw,) = retimer.schedule(r_ctx).scheduled
    assert abs(sw.t3 - felt[0]) < 1e-9                                  # the window ended when felt
    # the wall is no longer anticipated in this trial: the patch is next along +y
    assert anticipator.GetOutputPort("next_contact_kind").Eval(anticipator.GetMyContextFromRoot(ctx))[0] == 1.0


def test_outputs_are_pure_and_leave_the_systems_unchanged():
    diagram, *systems = _diagram()
    sim = Simulator(diagram)
    sim.AdvanceTo(2.5)
    attributes = [_attributes(s) for s in systems]
    first = _values(diagram, systems, sim.get_context())
    assert _same(first, _values(diagram, systems, sim.get_context()))
    assert [_attributes(s) for s in systems] == attributes


def test_a_context_cloned_mid_run_re_runs_bit_for_bit():
    diagram, *systems = _diagram()
    sim = Simulator(diagram)
    sim.AdvanceTo(1.5)                               # before the impact (at 2 s)
    saved = sim.get_context().Clone()
    sim.AdvanceTo(3.5)
    reference = _values(diagram, systems, sim.get_context())
    again = Simulator(diagram, saved)
    again.AdvanceTo(3.5)
    assert _same(reference, _values(diagram, systems, again.get_context()))
    # and a new trial from a fresh context on the same systems gives the same again
    fresh = Simulator(diagram)
    fresh.AdvanceTo(3.5)
    assert _same(reference, _values(diagram, systems, fresh.get_context()))
