"""TaskSpaceController: the task-space machinery every control law shares.

One periodic discrete update at the control rate computes, from the robot
state and the controller's own arm-and-tool plant:

    τ = Jᵀ [Λ (ẍ_d − J̇q̇) + law(Δx, Δẋ, …)] + C(q, q̇)q̇ − τ_g(q) + Nᵀ τ_posture

i.e. `eq:basic_ctrl` with H = Λ(ẍ_d − J̇q̇) plus Coriolis and gravity
compensation in operational-space form; Λ = (J M⁻¹ Jᵀ)⁻¹. A null-space
posture term keeps the elbow near its initial posture, and τ is saturated at
the joints' effort limits. The result (and what it was computed from) is
published through state output ports: a zero-order hold, as on a real arm.

Discrete state, three groups: the published outputs; the law's per-trial
`memory` (layout `law.MEMORY`, initially `law.initial_memory()`); its `learned`
state (layout `law.LEARNED`), carried from trial to trial by the runner
(`learned` / `set_learned`). The control runs once at initialization (so the
plant's first step sees real torques) and then periodically from one period
on: exactly one tick at t = 0.

Known, left as it is (docs/architecture.md, "Where state lives"): Drake places a periodic
event at offset + k·period, so with the offset of one period a quarter of the ticks fall one
rounding error (2e-18 s) after the plant's step, where the Simulator takes two steps and the
controller sees the plant after its step (a loop delay of 0 instead of 1 tick).
"""
from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import EventStatus, InputPort, LeafSystem

from drake_avic.arm import TOOL_FRAME
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, TaskSpaceState
from drake_avic.core.laws.transition import TransitionBlendLaw
from drake_avic.core.motion.plan import PLAN_SAMPLE
from drake_avic.core.task_space import NullSpaceGains, control_torques, task_space_terms
from drake_avic.systems.scratch import declare_scratch, scratch
from drake_avic.systems.state_outputs import SUCCEEDED, declare_state_outputs

_ORIGIN = np.zeros(3)                   # of the tool frame: the point whose motion is controlled
_DESIRED_POSE, _DESIRED_VELOCITY, _DESIRED_ACCELERATION, _FORCE_TARGET, _FORCE_AXES = (
    PLAN_SAMPLE.slices[name] for name in ("desired_pose", "desired_velocity", "desired_acceleration",
                                          "force_target", "force_axes"))

# The outputs every law has, in the discrete state: name -> size. The law's own
# OUTPUTS follow them; each is also an output port.
_STATE_LAYOUT = {"joint_torques": 7, "stiffness": 6, "force_error": 3, "commanded_wrench": 6,
                 "tool_pose": 6, "tool_velocity": 6}


def control_tick_times(period_s: float, until_s: float) -> np.ndarray:
    """The times of the controller's ticks up to `until_s`, as Drake computes them: 0 (the
    initialization event), then offset + k·period with the offset of one period."""
    k = np.arange(int(np.ceil(until_s / period_s)) + 1, dtype=float)
    return np.concatenate([[0.0], period_s + k * period_s])


class TaskSpaceController(LeafSystem):
    """A task-space control law on the iiwa: `eq:basic_ctrl` in operational-space form (the
    module's docstring), the law (`self.law`) supplying its terms, at `period_s`.

    Memory: three discrete state groups, the published outputs (the `signals`, end to end), the
    law's per-trial `memory` (`law.MEMORY`) and its `learned` state (`law.LEARNED`, carried from
    trial to trial); no parameters. A scratch plant Context per Context (a cache entry,
    `systems.scratch`). The law adds its inputs (`law.INPUTS`, optional: their defaults when
    unconnected) and outputs (`law.OUTPUTS`):

    .. pydrake_system::

        name: TaskSpaceController
        input_ports:
        - robot_state
        - plan_sample
        - measured_wrench
        - <law.INPUTS>
        output_ports:
        - joint_torques
        - stiffness
        - force_error
        - commanded_wrench
        - tool_pose
        - tool_velocity
        - <law.OUTPUTS>
        - signals
    """

    def __init__(self, plant: MultibodyPlant, law: HybridForceImpedanceLaw | TransitionBlendLaw,
                 period_s: float = 1e-3,
                 nominal_posture: np.ndarray | None = None,
                 nullspace_stiffness: float = NullSpaceGains.nullspace_stiffness,
                 nullspace_damping: float = NullSpaceGains.nullspace_damping, tool_frame_name: str = TOOL_FRAME,
                 compensate_gravity: bool = True) -> None:
        super().__init__()
        self._plant = plant
        # Per Context (a cache entry, `systems.scratch`): a plant Context and the force elements'
        # MultibodyForces, both rewritten at every tick before they are read.
        self._scratch_entry = declare_scratch(self, "scratch plant context and forces",
                                              lambda: (plant.CreateDefaultContext(), MultibodyForces(plant)))
        self._frame = plant.GetFrameByName(tool_frame_name)
        self._world = plant.world_frame()
        self.law = law
        self._period = period_s
        n = self._n = plant.num_positions()
        self._q_nominal = np.zeros(n) if nominal_posture is None else np.asarray(nominal_posture, float)
        self._k_null, self._d_null = float(nullspace_stiffness), float(nullspace_damping)
        self._compensate_gravity = compensate_gravity   # False: the iiwa's torque-only driver adds g(q)
        self._zero_acceleration = np.zeros(plant.num_velocities())
        self._effort = np.array([plant.get_joint_actuator(i).effort_limit()
                                 for i in plant.GetJointActuatorIndices()])

        # Three vectors, not eight: a port evaluation costs about 2 µs a tick inside the loop.
        self._robot_state_port = self.DeclareVectorInputPort("robot_state", 2 * n)
        self._plan_port = self.DeclareVectorInputPort("plan_sample", PLAN_SAMPLE.size)
        self._wrench_port = self.DeclareVectorInputPort("measured_wrench", 6)
        self._law_inputs = {name: (self.DeclareVectorInputPort(name, size), np.full(size, default))
                            for name, (size, default) in law.INPUTS.items()}

        self._state_index, self.signal_slices = declare_state_outputs(self, {**_STATE_LAYOUT, **law.OUTPUTS})
        self._law_outputs = list(law.OUTPUTS)       # published after _STATE_LAYOUT's, in this order
        self._memory_index = self.DeclareDiscreteState(law.initial_memory())
        self._learned_index = self.DeclareDiscreteState(law.initial_learned())
        # The initialization event is the tick at t = 0; the periodic ones follow from one period on
        # (`control_tick_times`).
        self.DeclareInitializationDiscreteUpdateEvent(self.CalcControl)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, period_s, self.CalcControl)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_robot_state_input_port(self) -> InputPort:
        return self._robot_state_port

    def get_plan_sample_input_port(self) -> InputPort:
        return self._plan_port

    def get_measured_wrench_input_port(self) -> InputPort:
        return self._wrench_port

    def get_law_input_port(self, name: str) -> InputPort:
        """The input of the law's `INPUTS` named `name`."""
        return self._law_inputs[name][0]

    # --- the state the runner carries between trials ----------------------------------------
    def memory(self, context) -> np.ndarray:
        """The law's per-trial memory in `context` (a copy; layout `law.MEMORY`)."""
        return context.get_discrete_state(self._memory_index).value().copy()

    def learned(self, context) -> np.ndarray:
        """The law's learned state in `context` (a copy; layout `law.LEARNED`)."""
        return context.get_discrete_state(self._learned_index).value().copy()

    def set_learned(self, context, learned: np.ndarray) -> None:
        """Start `context` from a learned state (from `learned` of an earlier trial's context)."""
        context.get_mutable_discrete_state(self._learned_index).SetFromVector(learned)

    def learned_state(self, context) -> dict[str, np.ndarray]:
        """The learned state in `context`, by part name."""
        return self.law.LEARNED.as_dict(context.get_discrete_state(self._learned_index).value())

    def export_learned_state(self, context) -> dict:
        """JSON-able learned state of `context` (`learned_state.json`'s `controller_state`)."""
        return self.law.export_learned_state(context.get_discrete_state(self._learned_index).value())

    def import_learned_state(self, state: dict) -> np.ndarray:
        """The learned vector of what `export_learned_state` wrote (for `set_learned`)."""
        return self.law.import_learned_state(state)

    # --- learned.LearningSystem: the law's learned state, from trial to trial -------------
    learned_part = "controller_state"

    def learned_groups(self) -> dict[str, int]:
        return {"learned": self._learned_index}

    def dump_learned(self, groups) -> dict:
        return self.law.export_learned_state(groups["learned"])

    def load_learned(self, part) -> dict[str, np.ndarray]:
        return {"learned": self.law.import_learned_state(part)}

    def _bias_torques(self, ctx, force_elements: MultibodyForces) -> np.ndarray:
        """C(q, q̇)q̇ − τ_g(q), or C(q, q̇)q̇ alone when the driver adds gravity: inverse dynamics at
        zero acceleration under the model's force elements, one recursion where the bias term and
        gravity take two. Those are gravity and joint damping, which would be compensated too;
        models/iiwa14.sdf sets it to 0."""
        plant = self._plant
        if not self._compensate_gravity:
            return plant.CalcBiasTerm(ctx)
        plant.CalcForceElementsContribution(ctx, force_elements)
        return plant.CalcInverseDynamics(ctx, self._zero_acceleration, force_elements)

    def CalcControl(self, context, discrete_state) -> EventStatus:
        t = context.get_time()
        plant, T, W = self._plant, self._frame, self._world
        ctx, force_elements = scratch(self._scratch_entry, context)      # this Context's own
        x = self._robot_state_port.Eval(context)
        q, v = x[:self._n], x[self._n:]
        plant.SetPositionsAndVelocities(ctx, x)

        X_WT = T.CalcPoseInWorld(ctx)
        J_wv = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, T, _ORIGIN, W, W)
        bias_wv = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, T, _ORIGIN, W, W).get_coeffs()
        M = plant.CalcMassMatrix(ctx)
        bias = self._bias_torques(ctx, force_elements)

        R_WT = X_WT.rotation()
        p_WT = X_WT.translation()
        plan = self._plan_port.Eval(context)
        desired_velocity = plan[_DESIRED_VELOCITY]
        J, M_inv, Lambda, V, Jdot_v, pose_error, velocity_error = task_space_terms(
            M, J_wv, bias_wv, v, plan[_DESIRED_POSE], p_WT, R_WT.matrix(), desired_velocity)
        wrench = self._wrench_port.Eval(context)
        state = TaskSpaceState(
            t=t, dt=self._period, pose_error=pose_error,
            velocity_error=velocity_error, tool_velocity=V,
            inertia=Lambda, measured_force=wrench[:3], measured_torque=wrench[3:],
            force_target=plan[_FORCE_TARGET], force_axes=plan[_FORCE_AXES],
            desired_velocity=desired_velocity,
            inputs={name: port.Eval(context) if port.HasValue(context) else default
                    for name, (port, default) in self._law_inputs.items()})
        memory = discrete_state.get_mutable_value(self._memory_index)     # pre-filled: the current state
        learned = discrete_state.get_mutable_value(self._learned_index)
        out, _, _ = self.law.compute(state, memory, learned)
        tau = control_torques(J, M_inv, Lambda, plan[_DESIRED_ACCELERATION], Jdot_v, out.wrench,
                              bias, self._q_nominal, q, v, self._k_null, self._d_null, self._effort)
        # _STATE_LAYOUT's parts in its order (tool_pose = [p; rpy]), then the law's OUTPUTS.
        np.concatenate([tau, out.stiffness, out.force_error, out.wrench, p_WT, R_WT.ToRollPitchYaw().vector(), V,
                        *(out.extras[name] for name in self._law_outputs)],
                       out=discrete_state.get_mutable_value(self._state_index))
        return SUCCEEDED
